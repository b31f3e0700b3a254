"""The processes of a fleet: who runs, recorded in ``fleet.json``, and how a later command finds
and stops a fleet whose supervisor is gone (``fleetctl stop RUN_DIR``).

A pid alone is not a process: after a reboot or a long run it may name someone else's. Every
entry carries the process's start time (``/proc/<pid>/stat`` field 22, clock ticks since boot),
and a process is ours only if both match. Linux only, like the rest of the launcher.
"""

from __future__ import annotations

import json
import os
import signal
import time
from dataclasses import asdict, dataclass
from pathlib import Path

__all__ = ["ProcessEntry", "start_ticks", "is_running", "read_fleet_file", "stop_fleet"]


@dataclass(frozen=True)
class ProcessEntry:
    """One process of a fleet: pid, its start (clock ticks since boot), role (``supervisor``,
    ``vehicle-sim``, ``agent``) and the boats it holds."""

    pid: int
    start_ticks: int
    role: str
    boats: tuple[int, ...] = ()

    def to_dict(self) -> dict:
        return {**asdict(self), "boats": list(self.boats)}

    @staticmethod
    def from_dict(d: dict) -> ProcessEntry:
        return ProcessEntry(int(d["pid"]), int(d["start_ticks"]), str(d["role"]), tuple(int(b) for b in d.get("boats", ())))


def start_ticks(pid: int) -> int | None:
    """The start time of process ``pid`` [clock ticks since boot], None if there is none."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    # the command name (field 2) may hold spaces and parentheses: split after its last ')'
    fields = stat.rsplit(")", 1)[1].split()
    return int(fields[19]) if fields[0] != "Z" else None  # a zombie has finished


def is_running(e: ProcessEntry) -> bool:
    return start_ticks(e.pid) == e.start_ticks


def read_fleet_file(run_dir: Path) -> dict:
    """``RUN_DIR/fleet.json`` (OSError / ValueError if it is missing or unreadable)."""
    doc = json.loads((run_dir / "fleet.json").read_text())
    if not isinstance(doc, dict):
        raise ValueError("fleet.json: not a JSON object")
    return doc


def _signal(e: ProcessEntry, sig: int) -> None:
    if is_running(e):
        try:
            os.kill(e.pid, sig)
        except ProcessLookupError:
            pass


def _wait_gone(entries: list[ProcessEntry], timeout_s: float) -> list[ProcessEntry]:
    end = time.time() + timeout_s
    left = [e for e in entries if is_running(e)]
    while left and time.time() < end:
        time.sleep(0.05)
        left = [e for e in left if is_running(e)]
    return left


def stop_fleet(run_dir: Path, grace_s: float = 5.0, log=print) -> list[ProcessEntry]:
    """Stop what is left of the fleet of ``run_dir``: its supervisor first (SIGTERM: it lands the
    boats itself), then the agents (SIGTERM: each puts its boat in HOLD before it exits), then the
    emulators; SIGKILL to anything still there after ``grace_s``. Returns what could not be stopped."""
    doc = read_fleet_file(run_dir)
    entries = [ProcessEntry.from_dict(d) for d in doc.get("processes", [])]
    if "supervisor" in doc:
        entries.insert(0, ProcessEntry.from_dict(doc["supervisor"]))
    running = [e for e in entries if is_running(e)]
    if not running:
        log(f"{run_dir}: nothing left running ({len(entries)} processes recorded)")
        return []
    for role in ("supervisor", "agent", "vehicle-sim"):
        batch = [e for e in running if e.role == role]
        for e in batch:
            _signal(e, signal.SIGTERM)
        left = _wait_gone(batch, grace_s if role == "supervisor" else grace_s / 2)
        for e in left:
            _signal(e, signal.SIGKILL)
        for e in batch:
            how = "killed (SIGKILL)" if e in left else "stopped"
            log(f"{role} {','.join(map(str, e.boats)) or ''} pid {e.pid}: {how}".replace("  ", " "))
    return _wait_gone(running, 2.0)
