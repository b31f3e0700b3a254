"""Shared test helpers (imported as _support). Tests run against the real package, real files and processes."""

from __future__ import annotations

import os
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
TESTS = REPO / "tests"  # the shared helpers and the strangers' scripts (tests/_*.py), the data
CONFIGS = REPO / "configs"

# the first words of the rig check's verdict (fleetctl/ground/rig.py): a real-time flight on a
# machine that could not keep its clock ends with exit 1 and this failure alone
RIG_VERDICT = "the rig could not keep up"


def rig_only(summary: dict) -> bool:
    """Whether a real-time flight's only failure is the rig check's verdict: the machine (a shared
    VM's steal, another test's load) fell behind, and said so, while the fleet flew the mission."""
    failures = summary.get("failures") or []
    return bool(failures) and all(str(f).startswith(RIG_VERDICT) for f in failures)


def assert_flown(code: int | None, summary: dict, context: str = "") -> None:
    """A real-time flight ended well: exit 0, or exit 1 with the rig check's verdict its only
    failure (its designed answer on a loaded host, tests/ground/test_rig.py) in a test whose
    subject is not the flight's figures (a key rotation, a deployment): the caller
    goes on to assert its subject on the same flight. Any other failure fails the test."""
    if code == 1 and rig_only(summary):
        print(f"judged by the rig check (the subject is asserted still): {summary['failures'][0]}")
        return
    assert code == 0, (summary.get("failures"), context[-3000:])


def cli_env() -> dict[str, str]:
    """The environment of a command a test runs: this checkout first on the path, and maths on
    one thread, as the supervisor gives its fleet's processes (fleetctl.ground.launch.child_env):
    two workers on two cores, each command single-threaded."""
    from fleetctl.ground.launch import child_env

    env = child_env()
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


PYTHON = sys.executable


def alive(pid: int) -> bool:
    """A process of ours still runs (a zombie does not count: the supervisor reaps its children)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def assert_all_reaped(summary: dict) -> None:
    """Every process the supervisor recorded in summary.json has ended and been reaped."""
    assert summary["processes"], "the supervisor recorded no processes"
    left = [p for p in summary["processes"] if alive(p["pid"])]
    assert not left, f"left running: {left}"


def centroid_track(run: Path):  # -> tuple[np.ndarray, np.ndarray]: (t (k,), centroid (k, 2)) from telemetry.csv
    import csv

    import numpy as np

    with (run / "telemetry.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    by_t: dict[float, list[tuple[float, float]]] = {}
    for r in rows:
        by_t.setdefault(round(float(r["t_s"]), 2), []).append((float(r["x_m"]), float(r["y_m"])))
    t = np.array(sorted(by_t))
    return t, np.array([np.mean(by_t[k], axis=0) for k in t])


def rig_verdict(run: Path) -> str | None:
    """The supervisor's verdict on the rig of a real-time flight (fleetctl/ground/rig.py), or
    None when the machine kept up (or the run left no summary)."""
    import json

    try:
        return (json.loads((run / "summary.json").read_text()).get("rig") or {}).get("verdict")
    except (OSError, ValueError):
        return None
