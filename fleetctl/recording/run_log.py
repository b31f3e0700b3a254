"""What a mission hears, appended to the run folder as it arrives, so a crash loses at most
:data:`FLUSH_WALL_S` of it (``kill -9`` of the supervisor included: the lines are in the
kernel's page cache the moment they are written).

- ``telemetry.jsonl``: one line per agent telemetry message (fleetctl.fleet_protocol.Telemetry
  without its link statistics, which the agents' stats files hold), written every FLUSH_WALL_S;
- ``events.jsonl``: one line per supervisor event, written at once.

``fleetctl report RUN_DIR`` rebuilds summary.json, telemetry.csv and the plots from these two
files (a torn last line, from a kill in the middle of a write, is skipped). A write that fails
(disk full, folder gone) is kept in :attr:`RunLog.error`: the supervisor then lands the fleet.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from fleetctl.fleet_protocol import Telemetry

__all__ = ["FLUSH_WALL_S", "RunLog", "read_events", "read_telemetry"]

FLUSH_WALL_S = 0.1
TELEMETRY_FILE, EVENTS_FILE = "telemetry.jsonl", "events.jsonl"


class RunLog:
    def __init__(self, out: Path) -> None:
        self.out = out
        self.error: OSError | None = None
        self._lock = threading.Lock()
        self._pending: list[str] = []
        self._tel = (out / TELEMETRY_FILE).open("a", encoding="utf-8")
        self._ev = (out / EVENTS_FILE).open("a", encoding="utf-8")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="run-log", daemon=True)
        self._thread.start()

    def telemetry(self, t: Telemetry) -> None:
        d = t.to_dict()
        d.pop("link", None)
        line = json.dumps(d, separators=(",", ":"))
        with self._lock:
            self._pending.append(line)

    def event(self, doc: dict[str, Any]) -> None:
        self._write(self._ev, [json.dumps(doc, separators=(",", ":"))])

    def flush(self) -> None:
        with self._lock:
            lines, self._pending = self._pending, []
        self._write(self._tel, lines)

    def _write(self, fh: Any, lines: list[str]) -> None:
        if not lines or self.error is not None or fh.closed:
            return
        try:
            fh.write("\n".join(lines) + "\n")
            fh.flush()
        except OSError as exc:
            exc.filename = exc.filename or fh.name  # name the file in the one-line message
            self.error = exc  # the recording stops here; the supervisor lands the fleet

    def _loop(self) -> None:
        while not self._stop.wait(FLUSH_WALL_S):
            self.flush()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.flush()
        for fh in (self._tel, self._ev):
            try:
                fh.close()
            except OSError as exc:
                self.error = self.error or exc


def _lines(path: Path) -> Iterator[Any]:
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        return
    for line in text.splitlines():
        try:
            yield json.loads(line)
        except ValueError:
            continue  # a line torn by a kill mid-write


def read_telemetry(out: Path) -> list[Telemetry]:
    return [t for d in _lines(out / TELEMETRY_FILE) if (t := Telemetry.from_dict(d)) is not None]


def read_events(out: Path) -> list[dict[str, Any]]:
    return [d for d in _lines(out / EVENTS_FILE) if isinstance(d, dict)]
