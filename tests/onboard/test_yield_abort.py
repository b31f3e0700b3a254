"""The pilot and the autopilot outrank the agent; the operator can stop the fleet (issue 22).

Real processes: `fleetctl mission --lockstep` (emulators, agents, supervisor), a ground station
outside the fleet on the `--gcs` port (tests/_ground_station.py, sysid 255), `fleetctl abort`
from a second process. In lockstep (issue 27): who commands a boat is logic, not the machine's
speed, and a loaded machine made these flights the rig's (late ticks, "no autopilot heard");
the ground station acts at times of the boats' clock (``sleep_boat_s``), whatever its pace. Each
mission is short (an 80 m line or less, ≈ 10–15 s wall); the HOLD, RC-switch and GCS-failsafe
takeovers share one flight (fixture ``takeovers``)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import yaml
from _ground_station import GroundStation
from _support import PYTHON, REPO, cli_env

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

MODE_HOLD, MODE_LOITER, MODE_RTL, MODE_GUIDED = 4, 5, 11, 15
MAV_CMD_DO_SET_MODE, MAV_CMD_ARM = 176, 400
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


LOCKSTEP = ("--lockstep",)
# `fleetctl abort --direct` is the way round a supervisor that does not answer: in lockstep
# there is no flight without it (its steps are the fleet's clock), so that one flies in real time
REAL_TIME = ("--speedup", "5")


def start(f: Path, run: Path, *extra: str, stdin: int | None = subprocess.DEVNULL, clock: tuple[str, ...] = LOCKSTEP) -> subprocess.Popen:
    # --no-plots: no test here looks at the PNGs (test_no_plots_leaves_the_pngs_to_fleetctl_report checks the option)
    return subprocess.Popen([PYTHON, "-m", "fleetctl", "mission", str(f), *clock, "--out", str(run), "--no-plots", *extra],
                            cwd=REPO, env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=stdin)


def wait_flying(gs: GroundStation, ids: set[int], timeout_s: float = 40.0) -> None:
    end = time.time() + timeout_s
    while time.time() < end and not all(gs.mode.get(i) == MODE_GUIDED and gs.armed.get(i) for i in ids):
        time.sleep(0.05)
    assert all(gs.mode.get(i) == MODE_GUIDED and gs.armed.get(i) for i in ids), (gs.mode, gs.armed)


def flying(f: Path, run: Path, gs: GroundStation, count: int = 5, stdin: int | None = subprocess.DEVNULL,
           clock: tuple[str, ...] = LOCKSTEP) -> subprocess.Popen:
    """The mission started with the ground station on its --gcs port, once every boat flies."""
    p = start(f, run, "--gcs", gs.endpoint, stdin=stdin, clock=clock)
    ids = set(range(1, count + 1))
    assert gs.wait_boats(ids, 40)
    wait_flying(gs, ids)
    return p


def fly_with_ground_station(f: Path, run: Path, act, count: int = 5, stdin: int | None = subprocess.DEVNULL,
                            timeout_s: float = 150, clock: tuple[str, ...] = LOCKSTEP) -> tuple[subprocess.Popen, str, str, GroundStation]:
    """The mission flying with a ground station on its --gcs port; ``act(gs, p)`` once every boat
    flies; then to its end. Returns the process, its stdout and stderr, and the ground station."""
    gs = GroundStation()
    try:
        p = flying(f, run, gs, count=count, stdin=stdin, clock=clock)
        act(gs, p)
        out, err = p.communicate(timeout=timeout_s)
    finally:
        gs.close()
    return p, out, err, gs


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


@dataclass(frozen=True)
class Takeovers:
    """The one flight of the three takeovers (fixture ``takeovers``)."""

    run: Path
    returncode: int
    console: str  # stdout + stderr
    summary: dict


def _emulator_has(*names: str) -> bool:
    from vehicle_sim.params import PARAM_SPECS

    have = {p.name for p in PARAM_SPECS}
    return all(n in have for n in names)


@pytest.fixture(scope="module")
def takeovers(tmp_path_factory: pytest.TempPathFactory) -> Takeovers:
    """One flight of the 5-boat line, three boats taken from their agents by three different
    authorities, each test below asserting its own boat (they were three flights of the same
    mission): boat 5's GCS failsafe (FS_GCS_ENABLE 1, FS_ACTION 2: HOLD) fires when the ground
    station's heartbeats stop at 4 s (FS_GCS_TIMEOUT 5 s + FS_TIMEOUT 1.5 s: ≈ 10.5 s); the pilot's
    RC switch takes boat 1 to MANUAL at 6 s; a ground station sets boat 2 to HOLD at 12 s. The
    taken boats are 1 and 2 on the west edge and 5 on the east (the parallel start puts boat k at
    East (k − 3)·8 m): boats 3 and 4 fly the path between them. (An RTL would drive its boat back
    through the fleet: the battery's RTL flies alone, below.)"""
    tmp = tmp_path_factory.mktemp("takeovers")
    run = tmp / "run"
    rc_switch = _emulator_has("MODE_CH", "MODE1")

    def act(gs: GroundStation, p: subprocess.Popen) -> None:
        t_fly = gs.boat_s

        def at(t_s: float) -> None:  # t_s of the flight (the boats' clock) after every boat flies
            gs.sleep_boat_s(max(0.0, t_fly + t_s - gs.boat_s))

        # sysid 255 = SYSID_MYGCS: the failsafe counts these, at 1 Hz of the boats' clock (a GCS's
        # rate: tests/_ground_station.py; 1 Hz of the wall's at 5× was one every 5 s emulated,
        # and the 4 s below could pass without one, the failsafe then never armed)
        gs.heartbeat_to.add(5)
        gs.set_param(5, "FS_ACTION", 2)
        gs.set_param(5, "FS_GCS_ENABLE", 1)
        if rc_switch:
            gs.set_param(1, "MODE1", 0)
        at(4.0)
        gs.heartbeat_to.clear()  # the link to the ground station lost
        at(6.0)
        if rc_switch:
            end = gs.boat_s + 2.0
            while gs.boat_s < end:  # the pilot holds the switch 2 s (overrides time out on Rover: RC_OVERRIDE_TIME 3 s)
                gs._send(1, gs.mav.rc_channels_override_encode(1, 1, *([65535] * 7 + [1000]), *([0] * 10)))
                gs.sleep_boat_s(0.1)
        at(12.0)
        assert gs.set_mode(2, MODE_HOLD) == 0

    # a 50 m line, not 80: the last takeover is at 12–14 s, the closest any boat comes to a taken
    # one is by 13 s (measured 7.1–7.5 m, always between the stopped boats 1 and 2), and 35 s
    # of flight after it still show every taken boat kept in its mode and the others finishing
    line = {"kind": "line", "start_m": [0, 0], "end_m": [50, 0]}
    p, out, err, gs = fly_with_ground_station(mission(tmp, path=line), run, act)
    return Takeovers(run, p.returncode, out + err, json.loads((run / "summary.json").read_text()))


def _yielded(s: dict, boat: int) -> list[dict]:
    return [e for e in s["events"] if e["kind"] == "yielded" and e["boat"] == boat]


def test_only_the_three_boats_taken_over_yielded_and_the_others_finished(takeovers: Takeovers) -> None:
    s = takeovers.summary
    boats = sorted(e["boat"] for e in s["events"] if e["kind"] == "yielded")
    assert boats == ([1, 2, 5] if _emulator_has("MODE_CH", "MODE1") else [2, 5]), s["events"]
    assert list(s["yielded"]) == [str(b) for b in boats]
    assert any(e["kind"] == "end" and e["detail"] == "path done" for e in s["events"])
    assert s["path_progress"] > 0.99 and not s["lost_boats"] and s["collisions_from"].startswith("emulators'")
    assert takeovers.returncode == 0 and not s["failures"] and s["collisions"] == 0, s["failures"]
    # the two boats still flying ended in failsafe.end_action, LOITER by default (their agents' last DO_SET_MODE)
    for vid in (3, 4):
        b = after_takeover(takeovers.run / f"vehicle_{vid}.tlog", vid, lambda m: m.get_type() == "SET_POSITION_TARGET_LOCAL_NED")
        assert b["agent_modes"][-1:] == [MODE_LOITER], (vid, b["agent_modes"])


def test_no_plots_leaves_the_pngs_to_fleetctl_report(takeovers: Takeovers, tmp_path: Path) -> None:
    """`fleetctl mission --no-plots`: the run folder without its three PNGs (and the console's
    report line without them); `fleetctl report RUN_DIR` draws them from the run log."""
    run = takeovers.run
    assert not list(run.glob("*.png")), sorted(p.name for p in run.glob("*.png"))
    line = next(ln for ln in takeovers.console.splitlines() if ln.startswith("report: "))
    assert ".png" not in line and "summary.json" in line, line
    assert (run / "report.html").stat().st_size > 1000 and (run / "telemetry.csv").stat().st_size > 1000
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    # a bound against a hang, not a figure: three PNGs are seconds of CPU, and in the niced logic
    # pass beside two CPU hogs they took more than 60 s (docs/benchmarks.md, "The test suite")
    r = subprocess.run([PYTHON, "-m", "fleetctl", "report", str(copy)], capture_output=True, text=True, timeout=300, cwd=REPO, env=cli_env())
    assert r.returncode in (0, 1), r.stderr  # 1: the flight's own failures, if a loaded machine gave it any
    for png in ("trajectory.png", "profiles.png", "network.png"):
        assert (copy / png).stat().st_size > 1000, png


def test_a_ground_station_sets_boat_2_to_hold_and_its_agent_yields(takeovers: Takeovers) -> None:
    run, s = takeovers.run, takeovers.summary
    ev = _yielded(s, 2)
    assert len(ev) == 1 and ev[0]["detail"].startswith("HOLD, "), ev
    assert "yielded boat 2: HOLD" in takeovers.console  # the console line
    assert "2" in s["yielded"]
    # nobody entered 2η of boat 2 (the emulators' truth; measured as the one boat taken: min 6.84,
    # 6.9, 6.26 m against 2η = 6 m; starved runs: 5.5 and 4.4 m, between two boats flying the
    # formation, never boat 2)
    t, pos = _true_tracks(run, 5, _t0(run))
    d2 = np.linalg.norm(pos[:, [0, 2, 3, 4], :] - pos[:, [1], :], axis=-1)
    assert d2.min() > 2 * 3.0, f"min distance to boat 2: {d2.min():.2f} m"
    # boat 2 stayed in HOLD to the end: its agent sent no mode, no arming after the ground
    # station's DO_SET_MODE (the old agent set GUIDED and re-armed within 2 s), and its setpoints
    # stopped at the autopilot's next HEARTBEAT (1 Hz: at most 10 at 10 Hz; measured 4)
    a = after_takeover(run / "vehicle_2.tlog", 2, lambda m: m.get_type() == "COMMAND_LONG" and m.get_srcSystem() == 255)
    assert a["modes"] and set(a["modes"]) == {MODE_HOLD}, set(a["modes"])
    assert a["agent_modes"] == [] and a["agent_arms"] == [] and len(a["setpoints"]) <= 11, (a["agent_modes"], len(a["setpoints"]))


def test_fleetctl_abort_rtl_from_another_terminal(tmp_path: Path) -> None:
    run = tmp_path / "run"
    cli: dict = {}

    def act(gs: GroundStation, p: subprocess.Popen) -> None:
        gs.sleep_boat_s(10.0)
        t_abort = time.time()
        cli["r"] = subprocess.run([PYTHON, "-m", "fleetctl", "abort", str(run), "--action", "rtl"], capture_output=True, text=True,
                                  timeout=60, cwd=REPO, env=cli_env())
        cli["wall_s"] = time.time() - t_abort

    p, out, err, gs = fly_with_ground_station(mission(tmp_path), run, act)
    r, took_wall = cli["r"], cli["wall_s"]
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
    run = tmp_path / "run"

    def act(gs: GroundStation, p: subprocess.Popen) -> None:
        gs.sleep_boat_s(8.0)
        assert p.stdin is not None
        p.stdin.write("abort hold 2-3\n")
        p.stdin.flush()

    p, out, err, gs = fly_with_ground_station(mission(tmp_path), run, act, stdin=subprocess.PIPE)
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


def _t0(run: Path) -> float:
    return next(e["t0_s"] for e in map(json.loads, (run / "events.jsonl").read_text().splitlines()))


def _true_tracks(run: Path, n: int, t0_s: float, step_s: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """Mission times ``(T,)`` and every boat's true position ``(T, n, 2)`` from the emulators' truth files."""
    from fleetctl.evaluation.truth import _truth_tracks

    fleet = json.loads((run / "fleet.json").read_text())
    tracks = [_truth_tracks(run, v, fleet["epoch_wall_s"], fleet["speedup"]) for v in range(1, n + 1)]
    end = min(t[-1] for t, _ in tracks) - t0_s  # type: ignore[index]
    grid = np.arange(0.0, end, step_s)
    pos = np.stack([np.stack([np.interp(grid + t0_s, t, p[:, 0]), np.interp(grid + t0_s, t, p[:, 1])], axis=1)
                    for t, p in tracks], axis=1)  # type: ignore[misc]
    return grid, pos


@pytest.mark.slow  # ≈ 35–40 s wall on a loaded 2-core machine
def test_a_20_s_gps_loss_of_one_boat_of_6(tmp_path: Path) -> None:
    """Boat 3's GPS off for 20 s (SIM_GPS_DISABLE from the ground station): its autopilot's EKF
    failsafe puts it in HOLD, its agent yields and publishes its last fix with a growing disc
    (no_fix), the others fly round it and finish."""
    # a 60 m line, not 80: the loss is over at 50 s and the fleet has passed boat 3 by then; the
    # 10 m after it show the others finishing
    raw = {**FIVE, "name": "gps6", "duration_s": 110, "fleet": {**FIVE["fleet"], "count": 6},
           "path": {"kind": "line", "start_m": [0, 0], "end_m": [60, 0]},
           # the stiff loops of configs/paper: the default dynamic boat's 6-boat lattice comes
           # within 2η on its own on a loaded machine (measured min 3.1 m without any fault)
           "vehicle": {"model": "transfer_function", "heading_loop_pole_rps": 12, "speed_loop_sigma_ps": 12, "speed_loop_omega_n_rps": 0}}
    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump(raw, sort_keys=False))
    run = tmp_path / "run"

    def act(gs: GroundStation, p: subprocess.Popen) -> None:
        gs.sleep_boat_s(30.0)  # the formation settled
        gs.set_param(3, "SIM_GPS_DISABLE", 1)
        gs.sleep_boat_s(20.0)
        gs.set_param(3, "SIM_GPS_DISABLE", 0)

    p, out, err, gs = fly_with_ground_station(f, run, act, count=6)
    s = json.loads((run / "summary.json").read_text())
    ev = {(e["kind"], e["boat"]): e for e in s["events"]}
    assert ("yielded", 3) in ev and "EKF failsafe" in ev[("yielded", 3)]["detail"], s["events"]
    assert ("no_fix", 3) in ev and ("fix_back", 3) in ev
    assert ev[("fix_back", 3)]["t_s"] - ev[("no_fix", 3)]["t_s"] > 12.0  # 20 s less the 2 s before no_fix is reported
    assert any(e["kind"] == "end" and e["detail"] == "path done" for e in s["events"]) and not s["lost_boats"]
    # nobody came within 2η of boat 3 where it truly was (measured min 6.4–8 m; on the 60 m line 7.08, 7.36, 7.39 m; 2η = 6 m)
    t, pos = _true_tracks(run, 6, _t0(run))
    d3 = np.linalg.norm(pos[:, [0, 1, 3, 4, 5], :] - pos[:, [2], :], axis=-1)
    assert d3.min() > 2 * 3.0, f"min distance to boat 3: {d3.min():.2f} m"
    # no pair entered 2η from the loss on (entries before it are the 6-boat lattice's own on a
    # loaded machine: measured 0–2 in runs without any fault, 2η − 2.2 m at worst; docs/agent.md)
    t_loss = ev[("yielded", 3)]["t_s"]
    i, j = np.triu_indices(6, 1)
    d = np.linalg.norm(pos[:, i] - pos[:, j], axis=-1)[t >= t_loss]
    entries = int(((d[1:] <= 6.0) & (d[:-1] > 6.0)).sum())
    print(f"GPS loss: min distance to boat 3 {d3.min():.2f} m; entries after the loss {entries}; "
          f"whole flight: collisions {s['collisions']}, min {s['min_pair_distance_m']} m")
    assert entries == 0, f"{entries} entries into 2η after the loss"


def test_a_boat_at_half_the_top_speed_falls_behind_and_the_fleet_goes_on(tmp_path: Path) -> None:
    """Boat 3 makes 0.75 m/s at most, half the fleet's 1.5 (the formation flies at 1 m/s): its
    thrust is cut to the drag at 0.75 m/s (77.6·0.75 + 20·0.75² ≈ 70 N: a fouled propeller), so its
    autopilot still believes 1.5 (a lower max_speed_mps is refused before sailing by eq. 30's band).
    Reported `fell_behind` once 8 m behind the shared target; it leaves the formation, and the four
    others finish at the fleet's pace, not the slow boat's."""
    f = mission(tmp_path, duration_s=120, failsafe={"fell_behind_m": 8}, vehicles=[{"id": 3, "boat": {"max_thrust_n": 70.0}}])
    run = tmp_path / "run"
    p = start(f, run)
    out, err = p.communicate(timeout=150)
    s = json.loads((run / "summary.json").read_text())
    assert p.returncode == 0, err[-2000:]
    behind = [e for e in s["events"] if e["kind"] == "fell_behind"]
    assert [e["boat"] for e in behind] == [3] and "behind the fleet's target (bound 8 m)" in behind[0]["detail"]
    end = next(e for e in s["events"] if e["kind"] == "end")
    # measured: reported at 43 s, path done at 82 s (with no bound, fell_behind_m 1e5: no event,
    # done at 86.5 s: ‖ug‖ = u* keeps the fleet going, the slow boat drags the centroid back); at
    # the slow boat's 0.75 m/s the 80 m line alone takes 107 s
    assert end["detail"] == "path done" and end["t_s"] < 95.0, end
    assert s["collisions"] == 0 and not s["lost_boats"]


@pytest.mark.slow  # ≈ 35–40 s wall on a loaded 2-core machine
def test_rejoin_is_refused_in_the_pilots_hold_and_taken_once_he_hands_back_guided(tmp_path: Path) -> None:
    """The console's ``rejoin 2`` (the same request as `fleetctl rejoin RUN_DIR --boat 2`, which
    takes seconds to start on a loaded machine: 25 s of flight at 5×)."""
    run = tmp_path / "run"

    def act(gs: GroundStation, p: subprocess.Popen) -> None:
        assert p.stdin is not None
        gs.sleep_boat_s(8.0)
        assert gs.set_mode(2, MODE_HOLD) == 0
        gs.sleep_boat_s(3.0)
        p.stdin.write("rejoin 2\n")
        p.stdin.flush()
        gs.sleep_boat_s(2.0)
        assert gs.set_mode(2, MODE_GUIDED) == 0  # the pilot hands the boat back
        gs.sleep_boat_s(1.0)
        p.stdin.write("rejoin 2\n")
        p.stdin.flush()

    p, out, err, gs = fly_with_ground_station(mission(tmp_path), run, act, stdin=subprocess.PIPE)
    assert "console: boat 2: refused" in err and "console: boat 2: rejoined: GUIDED" in err, err[-3000:]
    s = json.loads((run / "summary.json").read_text())
    why = next(e["detail"] for e in s["events"] if e["kind"] == "rejoin_refused")
    assert why.endswith("boat 2: in HOLD, a mode its pilot or autopilot chose; refused"), why
    kinds = [(e["kind"], e["boat"]) for e in s["events"]]
    assert kinds.index(("yielded", 2)) < kinds.index(("rejoin_refused", 2)) < kinds.index(("rejoin", 2)), kinds
    assert p.returncode == 0, err[-2000:]
    assert s["collisions"] == 0 and s["path_progress"] > 0.99
    # flown again by its agent after the pilot's GUIDED, never re-armed by it
    a = after_takeover(run / "vehicle_2.tlog", 2, lambda m: m.get_type() == "COMMAND_LONG" and m.get_srcSystem() == 255
                       and m.command == MAV_CMD_DO_SET_MODE and int(m.param2) == MODE_GUIDED)
    assert len(a["setpoints"]) > 100 and a["agent_arms"] == []


def test_abort_straight_to_the_boats_with_the_fleet_key(tmp_path: Path) -> None:
    """`fleetctl abort --direct`: sealed with the mission's fleet key, over the Zenoh endpoints of
    fleet.json, around the supervisor (the way when none answers); the supervisor sees the boats
    aborted in their telemetry, records the abort as its own and exits 1."""
    r = subprocess.run([PYTHON, "-m", "fleetctl", "keys", "fleet", "--out", str(tmp_path / "keys")], capture_output=True, text=True,
                       timeout=30, cwd=REPO, env=cli_env())
    assert r.returncode == 0, r.stderr
    f = mission(tmp_path, fleet={**FIVE["fleet"], "count": 3}, security={"fleet_key_file": "keys/fleet.key"})
    run = tmp_path / "run"

    cli: dict = {}

    def act(gs: GroundStation, p: subprocess.Popen) -> None:
        gs.sleep_boat_s(6.0)
        cli["r"] = subprocess.run([PYTHON, "-m", "fleetctl", "abort", str(run), "--direct", "--action", "loiter"],
                                  capture_output=True, text=True, timeout=60, cwd=REPO, env=cli_env())

    p, out, err, gs = fly_with_ground_station(f, run, act, count=3, clock=REAL_TIME)
    r = cli["r"]
    assert r.returncode == 0 and "(sent straight to the fleet)" in r.stdout and r.stdout.count(": LOITER") == 3, r.stdout + r.stderr
    assert p.returncode == 1 and "FAILED: aborted by the operator (straight to the boats): loiter" in err, err[-2000:]
    s = json.loads((run / "summary.json").read_text())
    assert s["abort"]["boats"] == [1, 2, 3] and len(s["abort"]["reported_after_s"]) == 3
    assert s["security"]["commands_rejected"]["bad_mac"] == 0


def test_the_autopilots_gcs_failsafe_is_yielded_to(takeovers: Takeovers) -> None:
    """Boat 5's GCS failsafe (FS_GCS_ENABLE 1, FS_ACTION 2: HOLD) fires when the ground station's
    heartbeats stop: Rover's own failsafe outranks the agent, which yields and names it. (With
    FS_ACTION 1, RTL, the autopilot's U-turn home drove a boat into its neighbour: 3.5 m, 2η = 6 m;
    nothing the agents do can stop an autopilot's RTL path: docs/agent.md.)"""
    run, s = takeovers.run, takeovers.summary
    ev = _yielded(s, 5)
    assert len(ev) == 1 and ev[0]["detail"] == "HOLD, autopilot: GCS Failsafe", ev
    a = after_takeover(run / "vehicle_5.tlog", 5, lambda m: m.get_type() == "STATUSTEXT" and m.text == "GCS Failsafe")
    assert a["agent_modes"] == [] and a["agent_arms"] == [] and len(a["setpoints"]) <= 11, (a["agent_modes"], len(a["setpoints"]))
    assert a["modes"] and set(a["modes"]) == {MODE_HOLD}, set(a["modes"])
    assert takeovers.returncode == 0, takeovers.console[-2000:]
    assert takeovers.summary["collisions"] == 0 and s["path_progress"] > 0.99


@pytest.mark.skipif(not _emulator_has("MODE_CH", "MODE1"), reason="the emulator has no RC_CHANNELS_OVERRIDE / MODE_CH yet (issue 22, item 2)")
def test_the_pilots_rc_switch_to_manual_is_yielded_to(takeovers: Takeovers) -> None:
    """Rover's mode switch: RC_CHANNELS_OVERRIDE on MODE_CH (8) at 1000 µs selects MODE1 (set
    to MANUAL 0 here) on boat 1; the agent yields to the pilot and never takes the boat back."""
    run, s = takeovers.run, takeovers.summary
    ev = _yielded(s, 1)
    assert len(ev) == 1 and ev[0]["detail"].startswith("MANUAL, "), ev
    a = after_takeover(run / "vehicle_1.tlog", 1, lambda m: m.get_type() == "RC_CHANNELS_OVERRIDE")
    # the switch takes 0.2 s to debounce (Rover's RC mode switch) and the agent sees the new mode in
    # the next HEARTBEAT (1 Hz): up to 1.2 s of setpoints at 10 Hz, measured 14 under load
    assert a["agent_modes"] == [] and a["agent_arms"] == [] and len(a["setpoints"]) <= 15, len(a["setpoints"])
    assert s["collisions"] == 0 and s["path_progress"] > 0.99


@pytest.mark.slow
@pytest.mark.skipif(not _emulator_has("BATT_LOW_VOLT", "BATT_FS_LOW_ACT"), reason="the emulator has no battery model yet (issue 22, item 2)")
def test_the_battery_failsafes_rtl_is_yielded_to(tmp_path: Path) -> None:
    """AP_BattMonitor: a voltage under BATT_LOW_VOLT (raised above the pack's here) for
    BATT_LOW_TIMER triggers BATT_FS_LOW_ACT 1 (RTL); the agent yields and names the battery."""
    run = tmp_path / "run"

    def act(gs: GroundStation, p: subprocess.Popen) -> None:
        gs.set_param(2, "BATT_FS_LOW_ACT", 1)
        gs.sleep_boat_s(8.0)
        gs.set_param(2, "BATT_LOW_VOLT", 60.0)

    # 45 s, not the path's 81: the failsafe fires at ≈ 19 s (8 s + BATT_LOW_TIMER 10 s) and nothing
    # below needs the path's end; the 26 s after it are RTL's drive home (then LOITER there)
    p, out, err, gs = fly_with_ground_station(mission(tmp_path, duration_s=45), run, act)
    s = json.loads((run / "summary.json").read_text())
    ev = [e for e in s["events"] if e["kind"] == "yielded"]
    assert [e["boat"] for e in ev] == [2] and ev[0]["detail"].startswith("RTL, autopilot: "), ev
    assert "batt" in ev[0]["detail"].lower()
    a = after_takeover(run / "vehicle_2.tlog", 2, lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 2
                       and m.get_srcComponent() == 1 and m.custom_mode == MODE_RTL)
    assert a["agent_modes"] == [] and a["agent_arms"] == [] and len(a["setpoints"]) <= 11
    assert set(a["modes"]) <= {MODE_RTL, MODE_LOITER}  # RTL, then loitering at home
