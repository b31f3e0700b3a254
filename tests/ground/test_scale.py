"""Several boats per process: `fleetctl mission --boats-per-process K`, in both Zenoh topologies.

Six boats in two emulator processes and two agent processes (one shared Zenoh session each),
accelerated, against the same mission flown by `fleetctl simulate`.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from _support import CONFIGS
from test_mission_hil import assert_all_reaped, centroid_track, fleetctl

from fleetctl.ground.launch import auto_boats_per_process, group_command, groups_of, resolve_topology


def test_groups_and_topology() -> None:
    assert [auto_boats_per_process(n, False) for n in (1, 4, 16, 17, 32, 64)] == [1, 1, 1, 5, 8, 16]
    assert auto_boats_per_process(64, True) == 1  # faults restart one boat's processes
    assert groups_of([1, 2, 3, 4, 5], 2) == [[1, 2], [3, 4], [5]]
    assert resolve_topology("auto", 64, 16) == "mesh"  # 4 agent processes
    assert resolve_topology("auto", 32, 1) == "router"
    assert group_command([["py", "-m", "x", "a"], ["py", "-m", "x", "b"]], ["py", "-m", "x"], ["py", "-m", "y"]) == ["py", "-m", "y", "a", ":::", "b"]


@pytest.mark.parametrize("topology", ["router", "mesh"])
def test_six_boats_in_two_processes(tmp_path: Path, topology: str) -> None:
    raw = yaml.safe_load((CONFIGS / "scale_32.yaml").read_text())
    raw["fleet"]["count"] = 6
    raw["fleet"]["start"]["radius_m"] = 15
    raw["duration_s"] = 40
    f = tmp_path / "six.yaml"
    f.write_text(yaml.safe_dump(raw, sort_keys=False))
    # in lockstep: the processes' grouping and the topology are logic, not the machine's speed (issue 27)
    run = tmp_path / "run"
    r = fleetctl("mission", str(f), "--lockstep", "--boats-per-process", "3", "--zenoh-topology", topology, "--out", str(run), "--no-plots")
    s = json.loads((run / "summary.json").read_text())
    assert r.returncode in (0, 1), r.stderr[-2000:]
    assert s["collisions"] == 0 and not s["lost_boats"], s["failures"]
    assert {p["name"] for p in s["processes"]} == {"vehicle-sim 1-3", "vehicle-sim 4-6", "agent 1-3", "agent 4-6"}
    # every state delivered but those of the last step (one from each boat to each other), still on the wire at the end
    assert s["network"]["sent"] > 10_000 and s["network"]["sent"] - s["network"]["delivered"] == 6 * 5
    assert 9.0 <= s["setpoints"]["rate_hz"] <= 10.5
    for i in range(1, 7):  # every boat keeps its own recordings
        assert (run / f"vehicle_{i}.tlog").stat().st_size > 10_000
        st = json.loads((run / f"vehicle_{i}.stats.json").read_text())
        assert st["boats_in_process"] == 3 and st["setpoints_accepted"] > 100
    assert_all_reaped(s)
    assert fleetctl("simulate", str(f), "--out", str(tmp_path / "sim"), "--no-plots").returncode in (0, 1)
    th, ch = centroid_track(run)
    ts, cs = centroid_track(tmp_path / "sim")
    import numpy as np

    t = th[(th >= ts[0]) & (th <= min(th[-1], ts[-1]))]
    d = np.stack([np.interp(t, th, ch[:, k]) - np.interp(t, ts, cs[:, k]) for k in range(2)], 1)
    assert float(np.sqrt(np.mean(np.sum(d**2, 1)))) < 1.5


def test_faults_need_one_boat_per_process(tmp_path: Path) -> None:
    raw = yaml.safe_load((CONFIGS / "scale_32.yaml").read_text())
    raw["faults"] = [{"at_s": 5, "kill_agent": 2}]
    f = tmp_path / "f.yaml"
    f.write_text(yaml.safe_dump(raw, sort_keys=False))
    r = fleetctl("mission", str(f), "--boats-per-process", "4", "--out", str(tmp_path / "run"))
    assert r.returncode == 2 and "faults" in r.stderr
    r = fleetctl("mission", str(f), "--boats-per-process", "four", "--out", str(tmp_path / "run"))
    assert r.returncode == 2 and "--boats-per-process" in r.stderr and "'four'" in r.stderr


@pytest.mark.parametrize("per_process", [1, 2])
def test_emulators_bind_their_own_ports(tmp_path: Path, per_process: int) -> None:
    """No free port is picked and then raced for: every emulator binds MAVLink port 0 and says
    on its READY line which port it got; the supervisor gives the agents those ports (fleet.json
    has them) and the fleet flies. A squatter on a port the old launcher would have handed out
    changes nothing."""
    import json
    import socket

    import fleetctl.ground.supervisor as mission_mod
    from missionfile import load_mission

    squatter = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    squatter.bind(("127.0.0.1", 0))
    raw = yaml.safe_load((CONFIGS / "scale_32.yaml").read_text())
    raw["fleet"]["count"], raw["fleet"]["start"]["radius_m"], raw["duration_s"] = 2, 10, 6
    f = tmp_path / "two.yaml"
    f.write_text(yaml.safe_dump(raw, sort_keys=False))
    try:
        outcome = mission_mod.run_mission(
            load_mission(f), tmp_path / "run", speedup=5.0, log=lambda _: None, layout=mission_mod.Layout(boats_per_process=per_process),
        )
    finally:
        squatter.close()
    s = outcome.summary
    assert s["setpoints"]["sent"] > 0 and not s["lost_boats"], outcome.failures
    assert all(v > 0 for v in s["setpoints"]["per_boat"].values())
    ports = {v: int(c.rsplit(":", 1)[1]) for v, c in json.loads((tmp_path / "run" / "fleet.json").read_text())["mavlink"].items()}
    ready = " ".join(p.read_text() for p in (tmp_path / "run" / "logs").glob("vehicle*.log"))
    assert all(port > 0 and f"udpin:127.0.0.1:{port}" in ready for port in ports.values()), (ports, ready)
    assert_all_reaped(s)


def test_group_telemetry_is_recorded_and_checked() -> None:
    """A process's telemetry of boats 1..3 in one message, over real Zenoh sessions: every item
    is recorded as its boat's; an item outside the key's range and a payload that is not a list
    are counted invalid, not recorded."""
    import time

    import zenoh

    from comms.zenoh_config import fleet_config, free_tcp_port
    from fleetctl.fleet_protocol import Telemetry, telemetry_group_key
    from fleetctl.ground.inbox import Inbox

    port = free_tcp_port()
    rx = zenoh.open(fleet_config(listen=[f"tcp/127.0.0.1:{port}"]))
    tx = zenoh.open(fleet_config(connect=[f"tcp/127.0.0.1:{port}"]))
    rec = Inbox(n=6)
    sub = rx.declare_subscriber(telemetry_group_key("t", "*"), rec.on_telemetry_group)
    try:
        time.sleep(0.5)
        pub = tx.declare_publisher(telemetry_group_key("t", 1, 3))
        items = [Telemetry(vehicle_id=v, t_s=1.0, phase="flying", x_m=float(v), heard=(1, 2, 3)) for v in (1, 2, 3)]
        pub.put(Telemetry.encode_group(items))
        pub.put(Telemetry.encode_group([Telemetry(vehicle_id=5, t_s=1.0, phase="flying")]))  # not boats 1..3
        pub.put(b'{"vehicle_id": 1}')  # not a list
        end = time.time() + 5
        while time.time() < end and (len(rec.latest) < 3 or rec.invalid < 2):
            time.sleep(0.05)
        assert sorted(rec.latest) == [1, 2, 3] and rec.latest[2].x_m == 2.0 and rec.latest[3].heard == (1, 2, 3)
        assert rec.invalid == 2 and 5 not in rec.latest
        pub.undeclare()
    finally:
        sub.undeclare()
        tx.close()
        rx.close()
