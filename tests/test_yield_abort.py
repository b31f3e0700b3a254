"""The pilot and the autopilot outrank the agent; the operator can stop the fleet (issue 22).

Real processes: `fleetctl mission --speedup 5` (emulators, agents, supervisor), a ground station
outside the fleet on the `--gcs` port (tests/_ground_station.py, sysid 255), `fleetctl abort`
from a second process. Each mission is short (an 80 m line, ≈ 30 s wall)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from _ground_station import GroundStation
from _support import PYTHON, REPO, cli_env

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

MODE_HOLD, MODE_LOITER, MODE_RTL, MODE_GUIDED = 4, 5, 11, 15
MAV_CMD_DO_SET_MODE, MAV_CMD_ARM = 176, 400
SPEEDUP = 5.0
FIVE = {
    "name": "yield5", "duration_s": 90, "seed": 3,
    "fleet": {"count": 5, "start": {"kind": "parallel", "center_m": [0, 0], "spacing_m": 8, "heading_deg": 0}},
    "path": {"kind": "line", "start_m": [0, 0], "end_m": [80, 0]},
}


def mission(tmp: Path, **over: object) -> Path:
    raw = {**FIVE, **over}
    f = tmp / "m.yaml"
    f.write_text(yaml.safe_dump(raw, sort_keys=False))
    return f


def start(f: Path, run: Path, *extra: str, stdin: int | None = subprocess.DEVNULL) -> subprocess.Popen:
    return subprocess.Popen([PYTHON, "-m", "fleetctl", "mission", str(f), "--speedup", str(SPEEDUP), "--out", str(run), *extra],
                            cwd=REPO, env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=stdin)


def wait_flying(gs: GroundStation, ids: set[int], timeout_s: float = 40.0) -> None:
    end = time.time() + timeout_s
    while time.time() < end and not all(gs.mode.get(i) == MODE_GUIDED and gs.armed.get(i) for i in ids):
        time.sleep(0.05)
    assert all(gs.mode.get(i) == MODE_GUIDED and gs.armed.get(i) for i in ids), (gs.mode, gs.armed)


def after_takeover(tlog: Path, sysid: int, taken: callable) -> dict[str, list]:
    """What boat ``sysid``'s tlog holds after the first message ``taken(msg)`` is true of: the
    autopilot's modes and armed flags (HEARTBEATs), and what its agent (component 191) sent."""
    m = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    out: dict[str, list] = {"modes": [], "armed": [], "agent_modes": [], "agent_arms": [], "setpoints": []}
    on = False
    try:
        while (msg := m.recv_match()) is not None:
            if not on:
                on = taken(msg)
                continue
            kind, comp = msg.get_type(), msg.get_srcComponent()
            if kind == "HEARTBEAT" and msg.get_srcSystem() == sysid and comp == 1:
                out["modes"].append(msg.custom_mode)
                out["armed"].append(bool(msg.base_mode & 128))
            elif comp == 191 and kind == "COMMAND_LONG" and msg.command == MAV_CMD_DO_SET_MODE:
                out["agent_modes"].append(int(msg.param2))
            elif comp == 191 and kind == "COMMAND_LONG" and msg.command == MAV_CMD_ARM:
                out["agent_arms"].append(msg.param1)
            elif comp == 191 and kind == "SET_POSITION_TARGET_LOCAL_NED":
                out["setpoints"].append(msg)
    finally:
        m.close()
    assert on, f"{tlog.name}: the takeover is not in it"
    return out


def test_a_ground_station_sets_boat_2_to_hold_and_its_agent_yields(tmp_path: Path) -> None:
    gs = GroundStation()
    run = tmp_path / "run"
    try:
        p = start(mission(tmp_path), run, "--gcs", gs.endpoint)
        assert gs.wait_boats({1, 2, 3, 4, 5}, 40)
        wait_flying(gs, {1, 2, 3, 4, 5})
        time.sleep(12.0 / SPEEDUP)  # 12 s of the flight
        assert gs.set_mode(2, MODE_HOLD) == 0
        out, err = p.communicate(timeout=120)
    finally:
        gs.close()
    s = json.loads((run / "summary.json").read_text())
    assert p.returncode == 0, err[-2000:]
    ev = [e for e in s["events"] if e["kind"] == "yielded"]
    assert [e["boat"] for e in ev] == [2] and ev[0]["detail"].startswith("HOLD, "), ev
    assert "yielded boat 2: HOLD" in out + err  # the console line
    assert list(s["yielded"]) == ["2"]
    # the other 4 finished the path; nobody entered 2η (the emulators' truth, boat 2 included:
    # measured min 6.84 m against 2η = 6 m)
    assert any(e["kind"] == "end" and e["detail"] == "path done" for e in s["events"])
    assert s["path_progress"] > 0.99 and not s["lost_boats"] and not s["failures"]
    assert s["collisions"] == 0 and s["collisions_from"].startswith("emulators'")
    # boat 2 stayed in HOLD to the end: its agent sent no mode, no arming after the ground
    # station's DO_SET_MODE (the old agent set GUIDED and re-armed within 2 s), and its setpoints
    # stopped at the autopilot's next HEARTBEAT (1 Hz: at most 10 at 10 Hz; measured 4)
    a = after_takeover(run / "vehicle_2.tlog", 2, lambda m: m.get_type() == "COMMAND_LONG" and m.get_srcSystem() == 255)
    assert a["modes"] and set(a["modes"]) == {MODE_HOLD}, set(a["modes"])
    assert a["agent_modes"] == [] and a["agent_arms"] == [] and len(a["setpoints"]) <= 11, (a["agent_modes"], len(a["setpoints"]))


def test_fleetctl_abort_rtl_from_another_terminal(tmp_path: Path) -> None:
    gs = GroundStation()
    run = tmp_path / "run"
    try:
        p = start(mission(tmp_path), run, "--gcs", gs.endpoint)
        assert gs.wait_boats({1, 2, 3, 4, 5}, 40)
        wait_flying(gs, {1, 2, 3, 4, 5})
        time.sleep(10.0 / SPEEDUP)
        t_abort = time.time()
        r = subprocess.run([PYTHON, "-m", "fleetctl", "abort", str(run), "--action", "rtl"], capture_output=True, text=True,
                           timeout=60, cwd=REPO, env=cli_env())
        took_wall = time.time() - t_abort
        out, err = p.communicate(timeout=120)
    finally:
        gs.close()
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.count(": RTL") == 5, r.stdout
    assert p.returncode == 1
    failed = [line for line in err.splitlines() if line.startswith("FAILED")]
    assert failed and failed[0].startswith("FAILED: aborted by the operator (fleetctl): rtl"), err[-2000:]
    s = json.loads((run / "summary.json").read_text())
    ab = s["abort"]
    assert ab["action"] == "rtl" and ab["boats"] == [1, 2, 3, 4, 5]
    assert all(a["ok"] and a["detail"] == "RTL" for a in ab["acks"].values()), ab["acks"]
    # every boat in RTL within 1 s emulated of the command: its agent acked after its autopilot's
    # COMMAND_ACK (measured 0.12–0.22 s), and the autopilot's next HEARTBEAT (1 Hz) said RTL
    assert max(ab["ack_after_s"].values()) <= 1.0, ab
    assert len(ab["reported_after_s"]) == 5 and max(ab["reported_after_s"].values()) <= 2.0, ab
    kinds = [e["kind"] for e in s["events"]]
    assert "abort" in kinds and "abort_done" in kinds and "end" not in kinds
    assert s["partial"] is False and (run / "telemetry.csv").exists() and (run / "events.jsonl").exists()
    print(f"abort: {took_wall:.2f} s wall for `fleetctl abort`; acks after {ab['ack_after_s']} s emulated")
    for vid in range(1, 6):  # none taken back: RTL to the end, no setpoint, no other mode from the agent
        a = after_takeover(run / f"vehicle_{vid}.tlog", vid,
                           lambda m: m.get_type() == "COMMAND_LONG" and m.command == MAV_CMD_DO_SET_MODE and int(m.param2) == MODE_RTL)
        assert a["modes"] and set(a["modes"]) == {MODE_RTL}, (vid, set(a["modes"]))
        assert a["agent_modes"] == [] and a["agent_arms"] == [] and len(a["setpoints"]) <= 1, (vid, a)


def test_abort_hold_typed_on_the_supervisors_console(tmp_path: Path) -> None:
    gs = GroundStation()
    run = tmp_path / "run"
    try:
        p = start(mission(tmp_path), run, "--gcs", gs.endpoint, stdin=subprocess.PIPE)
        assert gs.wait_boats({1, 2, 3, 4, 5}, 40)
        wait_flying(gs, {1, 2, 3, 4, 5})
        time.sleep(8.0 / SPEEDUP)
        assert p.stdin is not None
        p.stdin.write("abort hold 2-3\n")
        p.stdin.flush()
        out, err = p.communicate(timeout=120)
    finally:
        gs.close()
    assert p.returncode == 1 and "FAILED: aborted by the operator (console): hold" in err, err[-2000:]
    s = json.loads((run / "summary.json").read_text())
    assert s["abort"]["boats"] == [2, 3] and set(s["abort"]["reported_after_s"]) == {"2", "3"}
    assert "console: boat 2: HOLD; boat 3: HOLD" in out + err
    # the boats not aborted were landed as usual (HOLD, disarmed); 2 and 3 kept the abort's HOLD, armed
    assert gs.mode.get(2) == MODE_HOLD and gs.mode.get(3) == MODE_HOLD and gs.armed.get(2)


def test_abort_and_rejoin_refuse_bad_input(tmp_path: Path) -> None:
    r = subprocess.run([PYTHON, "-m", "fleetctl", "abort", str(tmp_path)], capture_output=True, text=True, timeout=30, cwd=REPO, env=cli_env())
    assert r.returncode == 2 and "fleet.json" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    r = subprocess.run([PYTHON, "-m", "fleetctl", "abort", str(tmp_path), "--action", "sink"], capture_output=True, text=True, timeout=30,
                       cwd=REPO, env=cli_env())
    assert r.returncode == 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-v"]))
