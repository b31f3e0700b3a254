"""Writing a bench's rows as they come: JSON (all fields) and a Markdown table (the bench's own)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path


def save_rows(rows: list[dict], json_path: Path | None, md_path: Path | None, markdown: Callable[[list[dict]], str]) -> None:
    """``rows`` to ``json_path`` and ``markdown(rows)`` to ``md_path`` (either None: not written)."""
    for path, text in ((json_path, lambda: json.dumps(rows, indent=1)), (md_path, lambda: markdown(rows))):
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text())


def parse_swarm(text: str) -> dict:
    """``"key=value,key=value"`` (a bench's ``--swarm``) → the mission's ``swarm:`` keys, values read as YAML."""
    import yaml

    out = {}
    for item in filter(None, (t.strip() for t in text.split(","))):
        k, v = item.split("=", 1)
        out[k.strip()] = yaml.safe_load(v)
    return out
