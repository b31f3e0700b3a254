"""`fleetctl mission --lockstep`: fleet time driven by the supervisor (docs/architecture.md, "The clock").

Real emulator and agent processes, real MAVLink over UDP and real Zenoh, only the clock shared:
so these flights test the fleet's logic, not the machine's speed. Nothing here has a threshold
that depends on load: the same mission and seed must give the same flight, figure for figure
and telemetry.csv byte for byte, beside two processes that eat both cores or not.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from _support import CONFIGS, PYTHON, REPO, assert_all_reaped, centroid_track, cli_env

from fleetctl.ground.lockstep import check_lockstep
from missionfile import load_mission
from missionfile.errors import BadInput

EXP2 = CONFIGS / "paper/exp2_path_following.yaml"
# what differs between two flights of one mission by construction: where and when they ran
NOT_THE_FLIGHT = {"wall_time_s", "created", "argv", "fleet", "zenoh_endpoint", "processes", "lockstep"}


def fleetctl(*args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([PYTHON, "-m", "fleetctl", *args], capture_output=True, text=True, timeout=timeout, cwd=REPO, env=cli_env())


def fleetctl_together(*commands: list[str], timeout: float = 180) -> list[int]:
    """Several ``fleetctl`` commands at once (each the others' load); their exit codes."""
    procs = [subprocess.Popen([PYTHON, "-m", "fleetctl", *c], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                              cwd=REPO, env=cli_env()) for c in commands]
    try:
        return [p.wait(timeout=timeout) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()


def flight(summary: dict) -> dict:
    """The summary without what says where and when it ran."""
    return {k: v for k, v in summary.items() if k not in NOT_THE_FLIGHT}


def track_rms_m(a: Path, b: Path) -> float:
    """RMS distance between two runs' centroid tracks over the times both have [m]."""
    ta, ca = centroid_track(a)
    tb, cb = centroid_track(b)
    t = ta[(ta >= tb[0]) & (ta <= min(ta[-1], tb[-1]))]
    pa = np.stack([np.interp(t, ta, ca[:, k]) for k in range(2)], axis=1)
    pb = np.stack([np.interp(t, tb, cb[:, k]) for k in range(2)], axis=1)
    return float(np.sqrt(np.mean(np.sum((pa - pb) ** 2, axis=1))))


class Hogs:
    """Two processes spinning on the CPU (both cores of the reference machine), ended by their pids."""

    def __enter__(self) -> Hogs:
        self.procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
        return self

    def __exit__(self, *exc: object) -> None:
        for p in self.procs:
            os.kill(p.pid, signal.SIGKILL)
            p.wait(timeout=10)


@pytest.fixture(scope="module")
def exp2_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("lockstep") / "exp2"
    r = fleetctl("mission", str(EXP2), "--lockstep", "--no-plots", "--out", str(out))
    assert r.returncode == 0, r.stderr[-2000:]
    return out, json.loads((out / "summary.json").read_text())


def test_exp2_in_lockstep_passes_and_flies_as_simulate_does(exp2_run: tuple[Path, dict], tmp_path: Path) -> None:
    out, s = exp2_run
    assert s["failures"] == [] and s["partial"] is False and s["collisions"] == 0
    assert s["clock"] == "lockstep" and s["lockstep"]["steps"] > 700 and s["lockstep"]["steps_per_wall_s"] > 0
    assert s["path_progress"] >= 0.99
    assert s["setpoints"]["rate_hz"] == pytest.approx(10.0, abs=0.1)  # one setpoint a step, in fleet time
    net = s["network"]
    # every state delivered but those of the last step, still on the wire when the flight ended
    assert net["sent"] > 7000 and net["sent"] - net["delivered"] == 4 * 3 and net["dropped"] == 0
    assert 95 < net["latency_p50_ms"] < 105  # a state of one step is used at the next: one period
    assert_all_reaped(s)
    for vid in range(1, 5):  # what the ticks cost, in each agent's stats (docs/benchmarks.md, "Lockstep")
        c = json.loads((out / f"agent_{vid}.stats.json").read_text())["tick_cost"]
        assert c["ticks"] >= s["lockstep"]["steps"] - 5, c  # one a step (the last ones may fall after the end)
        assert 0 < c["decide_cpu_s"] < c["cpu_s"] <= 1.05 * c["wall_s"] and c["decide_wall_s"] < c["wall_s"], c
    full, own = tmp_path / "full", tmp_path / "own"
    assert fleetctl_together(["simulate", str(EXP2), "--no-plots", "--out", str(full)],
                             ["simulate", str(EXP2), "--information", "own", "--no-plots", "--out", str(own)]) == [0, 0]
    sf = json.loads((full / "summary.json").read_text())
    # measured: the centroid tracks 0.031 m RMS apart (the own-view batch: 0.061 from full information);
    # cross-track RMS 0.0443 against 0.0409 m, min distance 6.7814 against 6.7817 m (real time at 3x: 1.5 m, 1.0 m asserted)
    lock_vs_full, own_vs_full = track_rms_m(out, full), track_rms_m(own, full)
    assert lock_vs_full < 0.05, f"lockstep and simulate: centroid tracks {lock_vs_full:.3f} m RMS apart"
    assert lock_vs_full < own_vs_full, f"lockstep {lock_vs_full:.3f} m from simulate, the own-view batch {own_vs_full:.3f} m"
    assert s["centroid_cross_track_rms_m"] == pytest.approx(sf["centroid_cross_track_rms_m"], abs=0.01)
    assert s["min_pair_distance_m"] == pytest.approx(sf["min_pair_distance_m"], abs=0.01)


def test_exp2_in_lockstep_is_the_same_flight_beside_two_cpu_hogs(exp2_run: tuple[Path, dict], tmp_path: Path) -> None:
    first, s1 = exp2_run
    second = tmp_path / "again"
    with Hogs():
        r = fleetctl("mission", str(EXP2), "--lockstep", "--no-plots", "--out", str(second))
    assert r.returncode == 0, r.stderr[-2000:]
    s2 = json.loads((second / "summary.json").read_text())
    assert flight(s2) == flight(s1)
    assert (second / "telemetry.csv").read_bytes() == (first / "telemetry.csv").read_bytes()
    assert_all_reaped(s2)


def degraded_mission(tmp: Path) -> Path:
    """exp2's law and boats, six of them on a 12 m line, over a lossy, late and jittery radio."""
    raw = yaml.safe_load(EXP2.read_text())
    raw.update(name="lockstep-degraded-6", path={"kind": "line", "start_m": [0, 0], "end_m": [0, 12]},
               network={"dropout": 0.2, "latency_ms": 150, "jitter_ms": 40})
    raw["fleet"]["count"] = 6
    f = tmp / "degraded6.yaml"
    f.write_text(yaml.safe_dump(raw, sort_keys=False))
    return f


def test_a_degraded_six_boat_mission_in_lockstep_flies_the_same_flight_twice(tmp_path: Path) -> None:
    """Two fleets of the same mission at once, on one machine: each is the other's load."""
    f = degraded_mission(tmp_path)
    assert fleetctl_together(*(["mission", str(f), "--lockstep", "--no-plots", "--out", str(tmp_path / name)] for name in ("one", "two"))) == [0, 0]
    runs = [json.loads((tmp_path / name / "summary.json").read_text()) for name in ("one", "two")]
    s = runs[0]
    assert flight(runs[1]) == flight(s)
    assert (tmp_path / "two/telemetry.csv").read_bytes() == (tmp_path / "one/telemetry.csv").read_bytes()
    net = s["network"]
    assert 0.17 < net["dropped_by_cause"]["dropout"] / net["sent"] < 0.23  # the model's 0.2, drawn per link and message
    assert 150 <= net["latency_p50_ms"] <= 260  # 150 ms ± 40, on the 100 ms grid of the steps
    assert s["collisions"] == 0 and s["failures"] == []
    assert_all_reaped(s)


def test_a_killed_agent_stops_the_lockstep_flight_naming_it(tmp_path: Path) -> None:
    out = tmp_path / "run"
    p = subprocess.Popen([PYTHON, "-m", "fleetctl", "mission", str(EXP2), "--lockstep", "--boats-per-process", "1", "--no-plots", "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO, env=cli_env())
    try:
        end = time.monotonic() + 90
        victim = None
        while victim is None and time.monotonic() < end and p.poll() is None:
            events, samples = out / "events.jsonl", out / "telemetry.jsonl"
            # a few seconds into the flight: the go, then 200 telemetry samples (50 steps of 4 boats)
            if events.exists() and '"go"' in events.read_text() and samples.read_text().count("\n") >= 200:
                fleet = json.loads((out / "fleet.json").read_text())
                victim = next(e["pid"] for e in fleet["processes"] if e["role"] == "agent" and e["boats"] == [2])
            else:
                time.sleep(0.05)
        assert victim is not None, "the flight never started"
        os.kill(victim, signal.SIGKILL)
        _, stderr = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 1, stderr[-2000:]
    failed = [line for line in stderr.splitlines() if line.startswith("FAILED:")]
    # the death said first: another agent may still be computing its step (seen beside two CPU hogs)
    assert failed and failed[0].startswith("FAILED: lockstep: step ") and ": agent 2 exited with code -9" in failed[0], stderr[-2000:]
    s = json.loads((out / "summary.json").read_text())  # the recordings are there and readable
    assert s["clock"] == "lockstep" and "agent 2 exited" in s["failures"][0]
    assert (out / "telemetry.csv").stat().st_size > 1000 and (out / "vehicle_2.tlog").stat().st_size > 1000
    assert_all_reaped(s)


def test_lockstep_refuses_what_it_cannot_fly(tmp_path: Path) -> None:
    r = fleetctl("mission", str(EXP2), "--lockstep", "--no-launch")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "--lockstep: needs the fleet's processes launched here" in r.stderr
    mission = load_mission(EXP2)
    with pytest.raises(BadInput, match="--speedup means nothing; got 5"):
        check_lockstep(mission, 5.0, launch=True)
    raw = yaml.safe_load(EXP2.read_text())
    raw["vehicles"] = [{"id": 2, "mavlink": "udpin:127.0.0.1:14571"}]
    (tmp_path / "own.yaml").write_text(yaml.safe_dump(raw))
    with pytest.raises(BadInput, match="a boat's own MAVLink connection is a real autopilot"):
        check_lockstep(load_mission(tmp_path / "own.yaml"), 1.0, launch=True)


def test_a_direct_abort_of_a_lockstep_fleet_is_refused_naming_why(exp2_run: tuple[Path, dict]) -> None:
    """`fleetctl abort --direct` goes round the supervisor, stamping its commands with the wall's
    fleet clock; a lockstep fleet's clock is the supervisor's steps, so its agents would refuse
    them as stale and the client would report "no answer" from every boat. Refused, one line."""
    out, _ = exp2_run
    assert json.loads((out / "fleet.json").read_text())["clock"] == "lockstep"
    r = fleetctl("abort", str(out), "--direct", timeout=60)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, (r.returncode, r.stdout, r.stderr)
    assert "flies in lockstep" in r.stderr and "without --direct" in r.stderr, r.stderr
