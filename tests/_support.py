"""Shared test helpers (imported as _support). Tests run against the real package, real files and processes."""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from fleetctl.ground.rig import VERDICT as RIG_VERDICT  # the rig check's first words

REPO = Path(__file__).resolve().parent.parent
TESTS = REPO / "tests"  # the shared helpers and the strangers' scripts (tests/_*.py), the data
CONFIGS = REPO / "configs"


def failures_but_the_rig(summary: dict) -> list[str]:
    """A flight's failures other than the rig check's verdict: a real-time flight on a machine that
    could not keep its clock (a shared VM's steal, another test's load) has that one alone."""
    return [str(f) for f in summary.get("failures") or [] if not str(f).startswith(RIG_VERDICT)]


def rig_judged(summary: dict) -> bool:
    """Whether the rig check's verdict is among a flight's failures (its figures are the rig's)."""
    return any(str(f).startswith(RIG_VERDICT) for f in summary.get("failures") or [])


def rig_only(summary: dict) -> bool:
    """Whether the rig check's verdict is a flight's only failure: the machine fell behind, and
    said so, while the fleet flew the mission."""
    return rig_judged(summary) and not failures_but_the_rig(summary)


def summaries(*runs: Path) -> list[dict]:
    """The summary.json of each run folder that has one."""
    return [json.loads((r / "summary.json").read_text()) for r in runs if (r / "summary.json").exists()]


T = TypeVar("T")


def fly_again_if_rig_judged(fly: Callable[[str], T], summaries: Callable[[T], list[dict]]) -> T:
    """``fly("first")``, and once more, ``fly("again")``, if the rig check judged any of its
    flights (``summaries`` of what ``fly`` returned): for a test whose subject is the figures, which
    are the fleet's only where the rig kept up, a host that fell behind (its designed answer, exit
    1 naming it: a shared VM's steal) gets the flight flown again, as a user would. Once: a second
    verdict fails the test on its own assertions."""
    got = fly("first")
    judged = [f for s in summaries(got) if rig_judged(s) for f in s["failures"]]
    if judged:
        print("judged by the rig check, flown again:", judged)
        got = fly("again")
    return got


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


def normal_priority() -> None:
    """``preexec_fn`` of a stranger's process (another computer on the fleet's network): back at
    normal priority when the test runs in `make test`'s logic pass under ``nice``
    (tests/run_passes.py), so how fast it attacks is its own, not the niced pass's share of the
    machine; without the privilege to raise a priority it stays as it is."""
    try:
        os.nice(-os.nice(0))
    except PermissionError:
        pass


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
