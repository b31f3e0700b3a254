"""The mission launcher's side of docs/security.md: which key file each process gets, and the
``security`` block of summary.json.

Keys reach processes only as file paths (``--signing-key-file``; the fleet key through the
mission's ``security.fleet_key_file``, which each agent reads itself): a command line is visible
to every user of the machine (``ps``) and lands in logs. With ``security.mavlink_signing`` and no
key in the mission, :func:`provision` makes fresh per-boat keys for this run in a private
temporary folder (mode 0700, files 0600) outside the run folder, removed by :meth:`RunKeys.close`.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

from comms.auth import REJECT_REASONS
from fleetctl.keys import boat_key_name, read_key_file, write_boat_keys
from missionfile import Mission

__all__ = ["EMULATOR_COUNTERS", "RunKeys", "check_keys", "provision", "security_summary"]

EMULATOR_COUNTERS = ("unsigned_rejected", "bad_signature", "replayed")


@dataclass(frozen=True)
class RunKeys:
    """Per boat, the MAVLink key file its emulator and agent get (empty: signing off)."""

    mavlink: dict[int, Path] = field(default_factory=dict)
    scratch: Path | None = None  # a folder made for this run, removed by close()

    def signing_args(self, vehicle_id: int) -> list[str]:
        """``["--signing-key-file", PATH]`` for boat ``vehicle_id``'s processes, or ``[]``."""
        p = self.mavlink.get(vehicle_id)
        return [] if p is None else ["--signing-key-file", str(p)]

    def close(self) -> None:
        if self.scratch is not None:
            shutil.rmtree(self.scratch, ignore_errors=True)


def check_keys(mission: Mission) -> None:
    """Read every key file the mission names (fleet key; MAVLink key or per-boat keys): raises
    :class:`fleetctl.keys.KeyFileError` for a missing, malformed or world-readable one, so a
    mission fails before any process is launched rather than in every agent."""
    sec = mission.security
    paths = [sec.fleet_key_file] + [sec.mavlink_key_path(i) for i in range(1, mission.count + 1)]
    for p in dict.fromkeys(p for p in paths if p is not None):
        read_key_file(p)


def provision(mission: Mission, vehicle_ids: Iterable[int]) -> RunKeys:
    """Key files for a run (see the module docstring); raises like :func:`check_keys`."""
    sec = mission.security
    ids = list(vehicle_ids)
    check_keys(mission)
    if not sec.mavlink_signing:
        return RunKeys()
    if sec.mavlink_key_file is None and sec.mavlink_key_dir is None:
        scratch = Path(tempfile.mkdtemp(prefix="usvfleet-keys-"))  # mode 0700
        write_boat_keys(max(ids), scratch)
        return RunKeys({i: scratch / boat_key_name(i) for i in ids}, scratch)
    return RunKeys({i: Path(sec.mavlink_key_path(i)) for i in ids})  # type: ignore[arg-type]


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def security_summary(out: Path, mission: Mission, vehicle_ids: Iterable[int]) -> dict[str, Any]:
    """Rejection counters from the run folder's stats files.

    ``mavlink``: per boat and in total, what its emulator(s) refused (``vehicle_<i>.stats.json``
    and those of restarts, ``vehicle_<i>.restart<k>.stats.json``). ``fleet_states``: per boat and
    in total, the states its agent dropped as ``unauthenticated`` / ``bad_mac`` /
    ``time_window`` / ``replayed`` (``agent_<i>.stats.json``)."""
    sec = mission.security
    mav: dict[str, dict[str, int]] = {}
    states: dict[str, dict[str, int]] = {}
    for vid in vehicle_ids:
        docs = [d for f in sorted(out.glob(f"vehicle_{vid}.*stats.json")) if (d := _read_json(f)) is not None]
        mav[str(vid)] = {k: sum(int(d.get(k, 0)) for d in docs) for k in EMULATOR_COUNTERS}
        agent = _read_json(out / f"agent_{vid}.stats.json") or {}
        states[str(vid)] = {k: int(agent.get("invalid", {}).get(k, 0)) for k in REJECT_REASONS}

    def total(per: dict[str, dict[str, int]], keys: tuple[str, ...]) -> dict[str, int]:
        return {k: sum(v[k] for v in per.values()) for k in keys}

    return {
        "mavlink_signing": sec.mavlink_signing,
        "fleet_auth": sec.fleet_key_file is not None,
        "fleet_time_window_s": sec.fleet_time_window_s,
        "mavlink_rejected": {**total(mav, EMULATOR_COUNTERS), "per_boat": mav},
        "fleet_states_rejected": {**total(states, REJECT_REASONS), "per_boat": states},
    }
