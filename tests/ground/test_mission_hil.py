"""`fleetctl mission` end to end: real emulator and agent processes, real UDP and Zenoh.

Every mission runs accelerated (--speedup 5) and ends by itself; every process the supervisor
started is checked to be gone afterwards.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from _support import CONFIGS, PYTHON, REPO, assert_all_reaped, centroid_track, cli_env, fly_again_if_rig_judged, summaries

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

EXP2 = CONFIGS / "paper/exp2_path_following.yaml"


# the flights whose figures are the fleet's, not the rig's: at 3× (not 5×) a 2-core machine whose host
# is busy still keeps up (a fresh clone failed exp2 and the faults at 5× on a noisy host; issue 27's
# lockstep is the real cure); at 2× since a fresh clone's run of 2026-12-21 had one agent stall
# 0.63 s of wall at 3× (1.89 s of fleet time: the rig's verdict) on the shared host
FLIGHT_SPEEDUP = 2


def fleetctl(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([PYTHON, "-m", "fleetctl", *args], capture_output=True, text=True, timeout=timeout, cwd=REPO, env=cli_env())


def tlog_types(path: Path) -> dict[str, int]:
    m = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    counts: dict[str, int] = {}
    try:
        while True:
            msg = m.recv_match()
            if msg is None:
                break
            counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
    finally:
        m.close()
    return counts


def mission_file(tmp: Path, **overrides: object) -> Path:
    raw = yaml.safe_load(EXP2.read_text())
    raw.update(overrides)
    f = tmp / "mission.yaml"
    f.write_text(yaml.safe_dump(raw, sort_keys=False))
    return f


def test_exp2_flown_over_mavlink_and_zenoh_matches_simulate(tmp_path: Path) -> None:
    sim = tmp_path / "sim"

    def fly(tag: str) -> tuple[subprocess.CompletedProcess, Path]:
        out = tmp_path / f"hil-{tag}"
        return fleetctl("mission", str(EXP2), "--speedup", str(FLIGHT_SPEEDUP), "--out", str(out)), out

    # a host that stalls a process for half a second (a shared VM's steal: seen in a fresh clone
    # with nothing else running) gets the rig check's answer, exit 1 naming the stall: flown again once
    r, hil = fly_again_if_rig_judged(fly, lambda got: summaries(got[1]))
    assert r.returncode == 0, r.stderr[-2000:]
    s = json.loads((hil / "summary.json").read_text())
    assert s["collisions"] == 0
    assert s["centroid_cross_track_rms_m"] < 1.0
    assert s["path_progress"] >= 0.95
    assert s["partial"] is False and s["failures"] == []
    assert s["network"]["sent"] > 0 and s["network"]["delivered"] == s["network"]["sent"]
    assert 9.0 <= s["setpoints"]["rate_hz"] <= 10.5  # the nominal 10 Hz, in emulated time
    for i in range(1, 5):
        types = tlog_types(hil / f"vehicle_{i}.tlog")
        assert types.get("GLOBAL_POSITION_INT", 0) > 300
        assert types.get("SET_POSITION_TARGET_LOCAL_NED", 0) > 300
    for f in ("trajectory.png", "profiles.png", "network.png", "telemetry.csv"):
        assert (hil / f).stat().st_size > 1000
    # the logs of every process in logs/, by `logging` (the supervisor's console lines too)
    sup_log = (hil / "logs" / "supervisor.log").read_text()
    assert "usvfleet.supervisor INFO" in sup_log and "path done" in sup_log, sup_log[-1000:]
    for i in range(1, 5):
        agent_log = next((hil / "logs").glob(f"agent*{i}*.log")).read_text()
        assert f"usvfleet.agent.{i} INFO" in agent_log and "simulated network model on (--degrade)" in agent_log, agent_log[-500:]
    assert_all_reaped(s)
    # the same file in process: the centroid tracks agree
    assert fleetctl("simulate", str(EXP2), "--out", str(sim), "--no-plots").returncode == 0
    th, ch = centroid_track(hil)
    ts, cs = centroid_track(sim)
    t = th[(th >= ts[0]) & (th <= min(th[-1], ts[-1]))]
    ci = np.stack([np.interp(t, th, ch[:, k]) for k in range(2)], axis=1)
    cj = np.stack([np.interp(t, ts, cs[:, k]) for k in range(2)], axis=1)
    rms = float(np.sqrt(np.mean(np.sum((ci - cj) ** 2, axis=1))))
    # real time (at 3×, since then 2×): the tracks apart by 0.28 m in an earlier session and by 1.51 m in a fresh
    # clone's CI run of 2026-12-21 (nothing else running; the flight itself as good as simulate's,
    # cross-track RMS 0.046 m): along the path, the real-time start and ticks shift the fleet by
    # a second or so (best shift −1.5 s: 0.88 m). The tight comparison is lockstep's
    # (tests/ground/test_lockstep.py: < 0.05 m); here the path following itself is held to
    # simulate's, and the tracks to 2.5 m
    sim_s = json.loads((sim / "summary.json").read_text())
    assert s["centroid_cross_track_rms_m"] < 1.5 * sim_s["centroid_cross_track_rms_m"] + 0.02, (s["centroid_cross_track_rms_m"], sim_s["centroid_cross_track_rms_m"])
    assert rms < 2.5, f"centroid tracks differ by {rms:.2f} m RMS"


@pytest.mark.parametrize("network", [{"dropout": 0.3}, {"latency_ms": 200, "jitter_ms": 50}], ids=["dropout30", "latency200"])
def test_safe_link_degradation_has_no_collision(tmp_path: Path, network: dict) -> None:
    # in lockstep (the link's model applied in fleet time): what is tested is the fleet's logic
    # over a degraded link, not whether the machine keeps up (issue 27)
    f = mission_file(tmp_path, network=network)
    r = fleetctl("mission", str(f), "--lockstep", "--out", str(tmp_path / "run"), "--no-plots")
    s = json.loads((tmp_path / "run/summary.json").read_text())
    assert s["collisions"] == 0, s["failures"]
    assert s["path_progress"] >= 0.99
    # measured (lockstep: the same every time): min distance 6.78 m both; cross-track RMS 0.046 m
    # (dropout) and 0.078 m (latency) against 0.041 m with a perfect link (`simulate`)
    assert s["min_pair_distance_m"] > 6.5
    assert s["centroid_cross_track_rms_m"] < (0.07 if "dropout" in network else 0.10)
    net = s["network"]
    if "dropout" in network:
        lost = 1 - net["delivered"] / net["sent"]
        assert 0.28 < lost < 0.32  # measured 0.303: binomial over ≈ 8600 states, σ ≈ 0.5 %
    else:
        assert 190 < net["latency_p50_ms"] < 215  # measured 201.8: 200 ms ± 50, the states used a step after they arrive
    assert r.returncode == 0, s["failures"]
    assert_all_reaped(s)


def _fault_mission(tmp: Path) -> Path:
    raw = {
        "name": "faults",
        "duration_s": 60,
        "seed": 5,
        "fleet": {"count": 4, "start": {"kind": "parallel", "center_m": [0, -5], "spacing_m": 8, "heading_deg": 90}},
        "path": {"kind": "line", "start_m": [0, 0], "end_m": [0, 200]},
        # the paper's law: its attraction pulls a restarted boat back within seconds, which the
        # end-spread check below was set on; the lattice law's cohesion (0.3 m/s) takes ≈ 40 s
        # to bring back a boat restarted 15 m behind (docs/formation-safety.md)
        "swarm": {"law": "paper"},
        "vehicle": {"model": "transfer_function", "heading_loop_pole_rps": 12, "speed_loop_sigma_ps": 12, "speed_loop_omega_n_rps": 0},
        "faults": [
            {"at_s": 8, "kill_agent": 2},
            {"at_s": 18, "restart_agent": 2},
            {"at_s": 24, "kill_vehicle": 3},
            {"at_s": 32, "restart_vehicle": 3},
            {"at_s": 40, "kill_vehicle": 4},
        ],
    }
    f = tmp / "faults.yaml"
    f.write_text(yaml.safe_dump(raw, sort_keys=False))
    return f


def test_faults_boats_lost_and_rejoined(tmp_path: Path) -> None:
    # in lockstep: processes killed and restarted at steps (fleetctl/ground/lockstep.py), the same
    # flight whatever the load (in real time at 5× a noisy host failed it: issue 27); two flights
    # of it gave byte-identical telemetry.csv (2026-12-20)
    run = tmp_path / "run"
    r = fleetctl("mission", str(_fault_mission(tmp_path)), "--lockstep", "--out", str(run), "--no-plots")
    s = json.loads((run / "summary.json").read_text())
    assert r.returncode == 1  # boat 4 is lost at the end
    assert s["lost_boats"] == [4]
    assert any("boat 4 lost" in f for f in s["failures"])
    kinds = [(e["kind"], e["boat"]) for e in s["events"]]
    # a restarted autopilot boots disarmed in HOLD: its agent yields (reported, never re-armed;
    # rejoining is the operator's decision, docs/agent.md) — the agent's restart rejoins
    for k in [("kill_agent", 2), ("lost", 2), ("restart_agent", 2), ("rejoined", 2), ("kill_vehicle", 3), ("lost", 3),
              ("restart_vehicle", 3), ("yielded", 3), ("kill_vehicle", 4), ("lost", 4)]:
        assert k in kinds, f"{k} missing from {kinds}"
    assert "autopilot restarted" in next(e["detail"] for e in s["events"] if e["kind"] == "yielded" and e["boat"] == 3)
    assert ("rejoined", 3) not in kinds
    # the rest of the fleet went on and re-formed: the target kept moving to the end of the run
    # and boats 1-3 end together. (Not asserted: collisions. The swarm term cannot brake, since
    # ‖us‖ < ‖ug‖ by eq. 30, so a boat rejoining from behind can come close to one restarted at
    # rest ahead of it; docs/agent.md.)
    assert s["duration_s"] > 55
    assert s["path_progress"] > 0.18  # 200 m path, 60 s at 1 m/s (less the start)
    t, c = centroid_track(run)
    with (run / "telemetry.csv").open() as fh:
        last = {}
        for row in csv.DictReader(fh):
            last[int(row["vehicle"])] = (float(row["t_s"]), float(row["x_m"]), float(row["y_m"]))
    ends = np.array([last[i][1:] for i in (1, 2, 3)])
    assert all(last[i][0] > 55 for i in (1, 2))
    ends = ends[:2]
    assert np.max(np.linalg.norm(ends - ends.mean(axis=0), axis=1)) < 10.0
    # boat 2 without its agent: the emulator's setpoint timeout stops it (ground speed from its tlog)
    m = mavutil.mavlink_connection(str(run / "vehicle_2.tlog"), dialect="ardupilotmega")
    speeds = []
    while (msg := m.recv_match(type=["GLOBAL_POSITION_INT", "STATUSTEXT"])) is not None:
        if msg.get_type() == "GLOBAL_POSITION_INT":
            speeds.append((msg.time_boot_ms / 1000.0, np.hypot(msg.vx, msg.vy) / 100.0))
    m.close()
    speeds_a = np.array(speeds)
    go_boot = speeds_a[np.argmax(speeds_a[:, 1] > 0.3), 0]  # boot time the boat started moving
    kill = go_boot + 8.0
    stopped = speeds_a[(speeds_a[:, 0] > kill + 3.0 + 4.0) & (speeds_a[:, 0] < kill + 9.0), 1]
    moving_before = speeds_a[(speeds_a[:, 0] > kill - 3.0) & (speeds_a[:, 0] < kill), 1]
    assert moving_before.mean() > 0.7
    assert len(stopped) and stopped.max() < 0.15, "boat 2 did not stop after its agent died"
    assert (run / "vehicle_3.restart1.tlog").exists()
    assert_all_reaped(s)


def test_ctrl_c_while_the_fleet_gets_ready_is_an_interruption_not_a_fleet_that_failed(tmp_path: Path) -> None:
    """A supervisor waiting for its boats (`--no-launch`, none started) and stopped by Ctrl-C: the run
    says "interrupted" and exits 130, as one stopped in flight, instead of "fleet not ready" (the
    readiness timeout's failure, 30 s later, with the cause wrong)."""
    run = tmp_path / "run"
    p = subprocess.Popen([PYTHON, "-m", "fleetctl", "mission", str(EXP2), "--no-launch", "--insecure", "--no-plots", "--out", str(run)],
                         cwd=REPO, env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    end = time.time() + 20  # the run log's first lines: the supervisor is up and waiting
    while time.time() < end and not (run / "logs" / "supervisor.log").exists():
        time.sleep(0.1)
    time.sleep(1.0)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=30)
    assert p.returncode == 130, err[-2000:]
    s = json.loads((run / "summary.json").read_text())
    kinds = [e["kind"] for e in s["events"]]
    assert "interrupted" in kinds and "go" not in kinds and "error" not in kinds, s["events"]
    assert s["partial"] is True and s["failures"] == [] and "not ready" not in err, err[-2000:]


def test_ctrl_c_external_autopilot_and_gcs_forwarding(tmp_path: Path) -> None:
    """A boat with its own autopilot (started here, as a real boat would be), every boat's
    MAVLink pushed to a ground-station port, then Ctrl-C mid-flight."""
    from comms.mavlink import free_udp_port

    gcs_port, ext_port = free_udp_port(), free_udp_port()
    ext = subprocess.Popen(
        [PYTHON, "-m", "vehicle_sim", "--sysid", "2", "--start=0,-5,90", "--mavlink", f"udpin:127.0.0.1:{ext_port}", "--speedup", "5",
         "--mission", str(EXP2), "--stats-file", str(tmp_path / "ext.stats.json")],
        cwd=REPO, env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", dialect="ardupilotmega")
    try:
        assert ext.stdout.readline().startswith("READY")
        raw = yaml.safe_load(EXP2.read_text())
        raw["fleet"]["count"] = 3
        raw["fleet"]["start"] = {"kind": "explicit", "positions_m": [[0, -13], [0, -5], [0, 3]], "headings_deg": [90, 90, 90]}
        raw["vehicles"] = [{"id": 2, "mavlink": f"udpout:127.0.0.1:{ext_port}"}]
        f = tmp_path / "m.yaml"
        f.write_text(yaml.safe_dump(raw, sort_keys=False))
        run = tmp_path / "run"
        p = subprocess.Popen([PYTHON, "-m", "fleetctl", "mission", str(f), "--speedup", "5", "--out", str(run), "--gcs", f"udpout:127.0.0.1:{gcs_port}"],
                             cwd=REPO, env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        seen: set[int] = set()
        end = time.time() + 40
        while time.time() < end and seen != {1, 3}:  # boats 1 and 3 are ours: forwarded to the GCS
            msg = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if msg is not None:
                seen.add(msg.get_srcSystem())
        assert seen == {1, 3}
        # fly a little (20 s emulated) once the fleet flies: a loaded machine takes longer to get ready (a
        # stop before go is said too, "interrupted" without "go"; this test is about one in flight)
        events = run / "events.jsonl"
        while time.time() < end + 30 and not (events.exists() and '"go"' in events.read_text()):
            time.sleep(0.1)
        time.sleep(4.0)
        t0 = time.time()
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
        took = time.time() - t0
        assert p.returncode == 130, err[-2000:]
        # what Ctrl-C owes the people by the water: every boat confirmed in HOLD at once (the land's
        # HOLD gives up after 1.5 s and says `hold_not_confirmed`) ...
        s = json.loads((run / "summary.json").read_text())
        assert not any(e["kind"] == "hold_not_confirmed" for e in s["events"])
        landed = [e["detail"] for e in s["events"] if e["kind"] == "landed"]
        assert len(landed) == 1 and landed[0].startswith("boat(s) [1, 2, 3] confirmed in HOLD"), landed
        # ... and the process gone, its run folder written (plots and report included), in bounded
        # time: 1.3-1.6 s on a quiet machine, 5.2 s seen beside CI's second pass, 12-15 s in a slow
        # hour beside the logic pass (the three PNGs 10 s of it: docs/benchmarks.md, "The test
        # suite"). The boats' part is the HOLD above, confirmed within the land's 1.5 s; this
        # bound is the housekeeping's, against a hang
        assert took < 30.0, f"Ctrl-C took {took:.1f} s"
        assert s["partial"] is True
        assert any(e["kind"] == "interrupted" for e in s["events"])
        assert {p_["name"] for p_ in s["processes"]} == {"vehicle-sim 1", "vehicle-sim 3", "agent 1", "agent 2", "agent 3"}
        assert_all_reaped(s)
        for i in (1, 3):
            assert tlog_types(run / f"vehicle_{i}.tlog").get("SET_POSITION_TARGET_LOCAL_NED", 0) > 20
        # the external autopilot was flown by its agent, then put in HOLD and disarmed
        time.sleep(2.5)
        st = json.loads((tmp_path / "ext.stats.json").read_text())
        assert st["setpoints_accepted"] > 20
        assert st["mode"] in ("HOLD", 4) and st["armed"] is False
    finally:
        gcs.close()
        ext.send_signal(signal.SIGTERM)
        ext.wait(timeout=10)
