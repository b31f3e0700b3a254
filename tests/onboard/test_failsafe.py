"""A fleet that fails safe: kill -9 of the supervisor (dead-man in every agent, the fleet
found and stopped from fleet.json, the run rebuilt from disk), and a full disk (a file-size limit
on the supervisor's process tree: HOLD, exit 1, one clear line, nothing half-written)."""

from __future__ import annotations

import contextlib
import json
import os
import resource
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import yaml
from _support import CONFIGS, PYTHON, REPO, cli_env
from pymavlink import mavutil

MODE_HOLD = 4
MODE_LOITER = 5
EXP2 = CONFIGS / "paper/exp2_path_following.yaml"


def mission_file(tmp: Path, **top: object) -> Path:
    raw = yaml.safe_load(EXP2.read_text())
    raw.update(top)
    f = tmp / "m.yaml"
    f.write_text(yaml.safe_dump(raw, sort_keys=False))
    return f


def start_ticks(pid: int) -> int | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return None if fields[0] == "Z" else int(fields[19])


def running(entries: list[dict]) -> list[dict]:
    return [e for e in entries if start_ticks(e["pid"]) == e["start_ticks"]]


def wait_for(pred, timeout_s: float, step_s: float = 0.1) -> bool:
    end = time.time() + timeout_s
    while time.time() < end:
        if pred():
            return True
        time.sleep(step_s)
    return pred()


def last_autopilot_mode(tlog: Path, sysid: int) -> int | None:
    """The autopilot's mode at the end of its tlog: its last HEARTBEAT, or a DO_SET_MODE it
    accepted (COMMAND_ACK result 0) after it, whichever came last."""
    m = mavutil.mavlink_connection(str(tlog), robust_parsing=True)
    mode = pending = None
    try:
        while (msg := m.recv_match(type=["HEARTBEAT", "COMMAND_LONG", "COMMAND_ACK"])) is not None:
            t = msg.get_type()
            if t == "HEARTBEAT" and msg.get_srcSystem() == sysid and msg.get_srcComponent() == 1:
                mode = msg.custom_mode
            elif t == "COMMAND_LONG" and msg.command == 176 and msg.target_system == sysid:  # MAV_CMD_DO_SET_MODE
                pending = int(msg.param2)
            elif t == "COMMAND_ACK" and msg.command == 176 and msg.get_srcSystem() == sysid and msg.result == 0 and pending is not None:
                mode, pending = pending, None
    finally:
        m.close()
    return mode


def events(run: Path) -> list[dict]:
    p = run / "events.jsonl"
    return [json.loads(line) for line in p.read_text().splitlines() if line.strip()] if p.exists() else []


@contextlib.contextmanager
def flying(tmp: Path, mission: Path, into_flight_wall_s: float) -> Iterator[tuple[subprocess.Popen, Path, dict]]:
    """`fleetctl mission` at 5x in its own session, ``into_flight_wall_s`` past its go: yields the
    supervisor, its run folder and its fleet.json; afterwards kills what the test left running."""
    run = tmp / "run"
    log = (tmp / "mission.log").open("w")
    p = subprocess.Popen([PYTHON, "-m", "fleetctl", "mission", str(mission), "--speedup", "5", "--out", str(run)], stdout=log,
                         stderr=subprocess.STDOUT, cwd=REPO, env=cli_env(), start_new_session=True)
    entries: list[dict] = []
    try:
        assert wait_for(lambda: any(e["kind"] == "go" for e in events(run)), 60), (tmp / "mission.log").read_text()[-2000:]
        time.sleep(into_flight_wall_s)
        fleet = json.loads((run / "fleet.json").read_text())
        entries = fleet["processes"]
        yield p, run, fleet
    finally:
        if p.poll() is None:
            os.kill(p.pid, signal.SIGCONT)
            os.kill(p.pid, signal.SIGKILL)
        for e in running(entries):
            os.kill(e["pid"], signal.SIGKILL)
        log.close()


def test_kill_9_of_the_supervisor_leaves_every_boat_holding_and_nothing_running(tmp_path: Path) -> None:
    # the dead-man at 5 s of fleet time, a second of wall at 5x: the emulators' HOLD (they die with
    # their parent) must reach the agents before it, and at 2 s (0.4 s of wall) it did not on a busy
    # machine (one agent of four in a second pass run two at a time: its neighbours' states stale)
    f = mission_file(tmp_path, failsafe={"supervisor_timeout_s": 5.0})
    with flying(tmp_path, f, 4.0) as (p, run, fleet):  # 20 s emulated into the flight
        entries = fleet["processes"]
        assert {e["role"] for e in entries} == {"vehicle-sim", "agent"} and len(entries) == 8
        assert fleet["supervisor"]["pid"] == p.pid
        t_kill = time.time()
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=5)
        agents = [e for e in entries if e["role"] == "agent"]
        # the dead-man: every agent puts its boat in HOLD and exits (failsafe.supervisor_timeout_s 5 s emulated)
        assert wait_for(lambda: not running(agents), 10.0), running(agents)
        t_agents = time.time() - t_kill
        # what is left (the emulators, unless they die with their parent) is found and stopped from fleet.json
        r = subprocess.run([PYTHON, "-m", "fleetctl", "stop", str(run)], capture_output=True, text=True, timeout=20, cwd=REPO, env=cli_env())
        assert r.returncode == 0, r.stderr
        t_all = time.time() - t_kill
        assert not running(entries) and t_all < 10.0, (running(entries), t_all)
        print(f"kill -9 → agents gone {t_agents:.1f} s, every process {t_all:.1f} s")
    for vid in range(1, 5):
        stats = json.loads((run / f"agent_{vid}.stats.json").read_text())
        assert any("supervisor lost" in line and "failsafe" in line for line in stats["log"]), stats["log"][-5:]
        # launched emulators die with their supervisor (vehicle-sim --die-with-parent), leaving
        # their boats in HOLD before the dead-man's 5 s: the agents yield to that HOLD (it is not
        # theirs) rather than put their failsafe.action (LOITER) over it
        assert any("yielded: HOLD" in line for line in stats["log"]), stats["log"][-5:]
        assert last_autopilot_mode(run / f"vehicle_{vid}.tlog", vid) == MODE_HOLD
    # telemetry on disk up to the kill: the fleet clock at the kill against the newest line
    clock_at_kill = (t_kill - fleet["epoch_wall_s"]) * fleet["speedup"]
    last = max(json.loads(line)["t_s"] for line in (run / "telemetry.jsonl").read_text().splitlines()[:-1])
    lost_s = clock_at_kill - last
    print(f"telemetry lost at the kill: {lost_s:.2f} s emulated ({lost_s / fleet['speedup']:.2f} s wall)")
    assert lost_s <= 1.0
    assert not (run / "summary.json").exists()  # the supervisor never got to write it
    r = subprocess.run([PYTHON, "-m", "fleetctl", "report", str(run)], capture_output=True, text=True, timeout=60, cwd=REPO, env=cli_env())
    assert r.returncode == 0, r.stderr
    s = json.loads((run / "summary.json").read_text())
    assert s["rebuilt_from_disk"] and s["partial"] and s["samples_on_disk"] > 500
    assert 0.2 < s["path_progress"] < 0.9 and s["collisions"] == 0
    for name in ("telemetry.csv", "trajectory.png"):
        assert (run / name).stat().st_size > 1000


def test_stop_on_a_folder_without_a_fleet(tmp_path: Path) -> None:
    r = subprocess.run([PYTHON, "-m", "fleetctl", "stop", str(tmp_path)], capture_output=True, text=True, timeout=20, cwd=REPO, env=cli_env())
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "fleet.json" in r.stderr


def _limit_file_size(limit: int):
    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, resource.RLIM_INFINITY))
    return apply


def test_a_full_disk_lands_the_fleet_with_exit_1_and_one_clear_line(tmp_path: Path) -> None:
    run = tmp_path / "run"
    # every file of the run may grow to 200 kB: the supervisor's telemetry log reaches it first
    # (≈ 14 kB a second of fleet time), long before any tlog (≈ 2.6 kB); in lockstep, since what
    # is asserted is the landing, not the rig's speed: the same flight whatever the load
    r = subprocess.run([PYTHON, "-m", "fleetctl", "mission", str(EXP2), "--lockstep", "--no-plots", "--out", str(run)], capture_output=True,
                       text=True, timeout=120, cwd=REPO, env=cli_env(), preexec_fn=_limit_file_size(200_000))
    assert r.returncode == 1, r.stderr[-2000:]
    assert "Traceback" not in r.stderr
    first = [line for line in r.stderr.splitlines() if line.startswith("FAILED")][0]
    assert first == "FAILED: recording failed, every boat put in HOLD: telemetry.jsonl: File too large (disk full)", r.stderr
    assert not list(run.glob("*.tmp")) and not list(run.glob("**/*.tmp"))
    s = json.loads((run / "summary.json").read_text())  # small: still written, whole
    assert s["failures"][0].startswith("recording failed") and s["path_progress"] < 0.9
    for vid in range(1, 5):
        assert last_autopilot_mode(run / f"vehicle_{vid}.tlog", vid) == MODE_HOLD


def test_a_stalled_supervisor_leaves_every_agent_up_and_its_boat_seen(tmp_path: Path) -> None:
    """The supervisor stopped (SIGSTOP) for longer than the dead-man's timeout but within the
    Zenoh lease: a starved or stalled ground station, not a dead one. Every agent puts its boat in
    its failsafe and stays up, publishing the boat's state (its neighbours keep seeing it), and
    the supervisor, going on, records why each boat stopped and, none left to fly, ends, leaving
    each boat in its failsafe's mode. An agent that exited on its dead-man alone left its boat
    loitering unseen by the others."""
    # failsafe.supervisor_timeout_s 3 s emulated: 0.6 s of wall at 5x; the Zenoh lease 6 s (wall),
    # so that a stop stretched by a loaded machine (the test's own sleep) still ends well inside it
    f = mission_file(tmp_path, network={"lease_s": 6.0})
    with flying(tmp_path, f, 3.0) as (p, run, fleet):  # 15 s emulated into the flight
        entries = fleet["processes"]
        agents = [e for e in entries if e["role"] == "agent"]
        os.kill(p.pid, signal.SIGSTOP)
        time.sleep(2.0)  # 10 s emulated: the dead-man (3 s) fires; the lease (6 s of wall) holds
        alive_during = len(running(agents))
        os.kill(p.pid, signal.SIGCONT)
        # the supervisor, going on, records each boat's failsafe from its telemetry, and with no
        # boat left to fly ends the mission (exit 1) instead of waiting for its duration
        assert p.wait(timeout=30) == 1, (tmp_path / "mission.log").read_text()[-2000:]
    assert alive_during == 4, alive_during  # and none left afterwards but by the supervisor's quit (below)
    s = json.loads((run / "summary.json").read_text())
    kinds = [e["kind"] for e in s["events"]]
    held = {e["boat"]: e["detail"] for e in s["events"] if e["kind"] == "held"}
    assert held == {v: "supervisor lost: LOITER" for v in (1, 2, 3, 4)} and s["held"] == {str(v): d for v, d in held.items()}, held
    assert s["failures"][0].startswith("every boat stopped by its failsafe, nothing left to fly: boat 1 supervisor lost: LOITER"), s["failures"]
    assert "lost" not in kinds, s["events"]  # seen throughout: none went silent
    # the landing leaves each boat in its failsafe's mode (failsafe.action, LOITER): not HOLD over it
    assert "landed" not in kinds and s["collisions"] == 0 and not running(entries), s["events"]
    for vid in range(1, 5):
        assert last_autopilot_mode(run / f"vehicle_{vid}.tlog", vid) == MODE_LOITER
        stats = json.loads((run / f"agent_{vid}.stats.json").read_text())
        assert any("supervisor lost" in line and "failsafe" in line for line in stats["log"]), stats["log"][-5:]
        assert not any("supervisor gone" in line for line in stats["log"]), stats["log"][-5:]
