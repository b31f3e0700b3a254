"""Files written whole or not at all, for every package (missionfile is the lowest one: comms,
vehicle_sim and fleetctl all import it). A reader — a test, ``fleetctl report``, a person's
tool — never sees half a summary, stats file or page, and a write that fails (a full disk, a
signal) leaves the previous file and no temporary behind."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

__all__ = ["atomic_path", "write_atomic", "write_json_atomic"]


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; renamed onto ``path`` when the block ends
    normally, removed when it raises (anything, KeyboardInterrupt included)."""
    dest = Path(path)
    tmp = dest.with_name(f".{dest.name}.{os.getpid()}.tmp")  # one per process: two writers never share it
    try:
        yield tmp
        os.replace(tmp, dest)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_atomic(path: str | os.PathLike[str], data: str | bytes) -> Path:
    """``data`` (text as UTF-8) into ``path``, whole or not at all."""
    with atomic_path(path) as tmp:
        if isinstance(data, bytes):
            tmp.write_bytes(data)
        else:
            tmp.write_text(data, encoding="utf-8")
    return Path(path)


def write_json_atomic(path: str | os.PathLike[str], doc: Any, *, indent: int = 1, sort_keys: bool = False) -> Path:
    """``doc`` as JSON (a newline at the end) into ``path``, whole or not at all."""
    return write_atomic(path, json.dumps(doc, indent=indent, sort_keys=sort_keys, ensure_ascii=False) + "\n")
