"""Reading ``fleet.mcap`` back with the mcap library, whole or cut short.

A recording whose writer was killed has no summary section and ends inside a record: the
records are read in file order with the mcap stream reader, which stops at the first record it
cannot complete (everything up to the last complete chunk is kept).
"""

from __future__ import annotations

import json
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader


@dataclass
class Recording:
    """What a recording holds, in file order."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    events: list[dict[str, Any]] = field(default_factory=list)  # the "event N" metadata records, in order
    complete: bool = True  # False: the file ends mid-record (a killed writer)


def iter_records(file: FsPath, rec: Recording) -> Iterator[tuple[Channel, Message]]:
    """(channel, message) in file order; fills ``rec`` with schemas, channels and metadata."""
    with open(file, "rb") as fh:
        reader = StreamReader(fh, validate_crcs=True)
        try:
            for r in reader.records:
                if isinstance(r, Schema):
                    rec.schemas[r.id] = r
                elif isinstance(r, Channel):
                    rec.channels[r.id] = r
                elif isinstance(r, Metadata):
                    if r.name.startswith("event "):
                        d = dict(r.metadata)
                        rec.events.append({"t_s": float(d["t_s"]) if d.get("t_s") else None, "kind": d.get("kind", ""),
                                           "boat": int(d["boat"]) if d.get("boat") else None, "detail": d.get("detail", "")})
                    else:
                        rec.metadata[r.name] = dict(r.metadata)
                elif isinstance(r, Message):
                    ch = rec.channels.get(r.channel_id)
                    if ch is not None:
                        yield ch, r
        except (McapError, struct.error, EOFError, ValueError, RuntimeError):
            # RuntimeError: zstd of a chunk cut short
            rec.complete = False


def read_json_topics(file: FsPath, prefixes: tuple[str, ...]) -> tuple[Recording, dict[str, list[tuple[int, dict[str, Any]]]]]:
    """The JSON messages of the topics starting with any of ``prefixes``: ``{topic: [(log_time_ns, doc)]}``."""
    rec = Recording()
    out: dict[str, list[tuple[int, dict[str, Any]]]] = {}
    for ch, m in iter_records(file, rec):
        if ch.message_encoding == "json" and ch.topic.startswith(prefixes):
            out.setdefault(ch.topic, []).append((m.log_time, json.loads(m.data)))
    return rec, out
