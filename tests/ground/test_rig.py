"""The rig watching itself in real time (issue 27; fleetctl/ground/rig.py).

A starved rig is a process the machine does not run when its time comes. That is made here on
purpose, the same every time: boat 2's agent (a process our supervisor started, found by its pid
in fleet.json) is stopped for 0.6 s of wall time (SIGSTOP, then SIGCONT) in the middle of exp2 at
3×: 1.8 s of the boats' time, 18 guidance periods without a tick, against the 10 allowed, and
well inside the emulator's setpoint timeout and the agents' dead-man (3 s each). At 5× with 0.5 s
(2.5 s of the boats' time) a loaded machine added the rest: the stopped boat's emulator timed out
to HOLD or its agent's dead-man fired, the boat left the fleet and another boat's lag was named
instead (a second pass run two at a time, 2026-12-21). (Four
CPU hogs beside a 15× flight starved it too, but not the same way twice: sometimes ticks were
missed, sometimes an agent went silent first; docs/benchmarks.md, "The rig watching itself".)
The supervisor must say so first, exit 1 naming the rig and suggesting --lockstep, with the
figures it measured in the summary's ``rig`` block, rather than report the rig's lag as the
fleet's collisions. A flight the rig keeps up with has no verdict
(tests/onboard/test_clock_sync.py asserts it of its two flights).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _support import CONFIGS, REPO, cli_env, fly_again_if_rig_judged, rig_judged, rig_only
from test_mission_hil import assert_all_reaped

pytestmark = pytest.mark.slow


SPEEDUP = 3
STOP_WALL_S = 0.6
# the longest gap the stop may show: 1.8–2.1 s of the boats' time alone (2.9 was the bound); a
# loaded host adds its own starvation after SIGCONT, which is what the rig check is for: measured
# 3.74 s for boat 2 (and 4.44 s for boat 4) beside the logic pass on a fresh clone in a slow hour
GAP_MAX_S = 5.0


def test_a_starved_real_time_flight_names_the_rig(tmp_path: Path) -> None:
    run = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "fleetctl", "mission", str(CONFIGS / "paper" / "exp2_path_following.yaml"),
                          "--speedup", str(SPEEDUP), "--no-plots", "--out", str(run)],
                         cwd=REPO, env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        def gone() -> bool:
            ev = run / "events.jsonl"
            return ev.exists() and '"kind":"go"' in ev.read_text().replace(" ", "")

        end = time.time() + 90
        while not gone():
            assert p.poll() is None and time.time() < end, "the flight never went"
            time.sleep(0.1)
        time.sleep(10.0 / SPEEDUP)  # 10 s into the flight
        agent = next(q for q in json.loads((run / "fleet.json").read_text())["processes"] if q["role"] == "agent" and q["boats"] == [2])
        os.kill(agent["pid"], signal.SIGSTOP)
        try:
            time.sleep(STOP_WALL_S)
        finally:
            os.kill(agent["pid"], signal.SIGCONT)
        out, err = p.communicate(timeout=180)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    s = json.loads((run / "summary.json").read_text())
    print(json.dumps(s.get("rig")), s["failures"])
    assert p.returncode == 1, err[-2000:]
    rig = s["rig"]
    assert rig["verdict"] is not None and s["failures"][0] == rig["verdict"], s["failures"]
    assert s["failures"][0].startswith("the rig could not keep up: ") and s["failures"][0].endswith("fly it with --lockstep")
    assert "the rig could not keep up" in out + err
    # the gap boat 2's agent measured itself: the stop (1.8 s of the boats' time at 3×), not less
    gap2 = json.loads((run / "agent_2.stats.json").read_text())["ticks"]["max_gap_s"]
    assert STOP_WALL_S * SPEEDUP - 0.3 <= gap2 <= GAP_MAX_S, gap2
    # the verdict names the agent that went longest without a tick: boat 2's, unless the machine
    # starved another one longer still (beside two CPU hogs and the logic pass: boat 3's 1.94 s
    # against boat 2's stop); either way a gap of the stop's length at least, and named as the rig's
    assert "without a tick" in rig["verdict"] and rig["max_tick_gap_s"] >= gap2, rig
    if "boat 2's agent went" not in rig["verdict"]:
        print(f"another agent starved longer than the stopped one: {rig['verdict']}")
    assert rig["max_tick_gap_s"] <= GAP_MAX_S, rig
    assert_all_reaped(s)


def test_the_tests_read_the_verdict_as_the_rig_check_words_it(tmp_path: Path) -> None:
    """tests/_support.rig_only, which lets a real-time test whose subject is not the figures take
    the verdict alone as flown (docs/architecture.md, "Tests"), matches the verdict rig_summary
    gives, and only a summary whose every failure is that verdict; rig_judged (fly again once)
    any summary that has it among others."""
    from fleetctl.ground.rig import rig_summary

    starved = {v: {"steered_s": 30.0, "ticks": 240, "max_gap_s": 0.12, "missed": 0, "late": 0} for v in (1, 2)}
    verdict = rig_summary(tmp_path, (1, 2), 10.0, starved)["verdict"]
    assert verdict is not None and "setpoints at 8.0 Hz of 10" in verdict
    assert rig_only({"failures": [verdict]})
    assert not rig_only({"failures": [verdict, "path not done: progress 0.50"]})
    assert rig_judged({"failures": ["path not done: progress 0.50", verdict]}) and not rig_judged({"failures": ["path not done"]})
    assert not rig_only({"failures": []}) and not rig_only({})
    assert rig_summary(tmp_path, (1, 2), 10.0, {v: {**t, "ticks": 300} for v, t in starved.items()})["verdict"] is None


def test_a_flight_judged_by_the_rig_is_flown_once_more_and_only_once() -> None:
    """tests/_support.fly_again_if_rig_judged: a second flight on the verdict, none otherwise, and
    never a third (the second's own failures are the test's to assert)."""
    verdict = "the rig could not keep up: setpoints at 8.0 Hz of 10: ...; fly it with --lockstep"
    flown: list[str] = []

    def fly(outcomes: list[list[str]]):
        def one(tag: str) -> dict:
            flown.append(tag)
            return {"failures": outcomes[len(flown) - 1]}
        return one

    assert fly_again_if_rig_judged(fly([[], [verdict]]), lambda s: [s]) == {"failures": []} and flown == ["first"]
    flown.clear()
    assert fly_again_if_rig_judged(fly([[verdict], [verdict], []]), lambda s: [s]) == {"failures": [verdict]}
    assert flown == ["first", "again"]
