"""One fleet clock across computers, and a supervisor that refuses to fly blind.

The default fleet clock is Unix time (epoch 0, speedup 1: docs/deployment.md, "The fleet
clock"), so states must carry it; the supervisor measures each agent's clock from its telemetry
and refuses `go` naming the computer that is off (here one agent run with the testing-only
`--clock-offset-s 3`), refuses a fleet whose agents hear nobody, and boats starting inside 2η.
Real processes on loopback: a router, emulators, agents (Zenoh clients), `fleetctl mission
--no-launch`, as docs/deployment.md lays them out.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

from _support import CONFIGS, PYTHON, REPO, cli_env

MISSION = CONFIGS / "deployment.yaml"


def test_states_on_unix_time_are_valid() -> None:
    from comms.payload import StateMsg, decode, encode

    now = time.time()
    for t in (now, 100.0 * now):  # the default clock, and epoch 0 at --speedup 100
        msg, _ = decode(encode(StateMsg(1, 0, t, now, 1.0, 2.0, 0.5, 0.0, 0.1, 3.0, 1.0)))
        assert msg.t_s == t


def test_clock_problem_names_the_computer_off() -> None:
    from fleetctl.ground.readiness import clock_problem, start_problem
    from missionfile import load_mission

    m = load_mission(str(MISSION))  # network.stale_after_s 1 s: ±0.25 s allowed
    assert clock_problem({1: -0.004, 2: -0.002, 3: 0.01, 4: -0.003}, m) is None
    why = clock_problem({1: -0.004, 2: -0.002, 3: 3.0, 4: 2.999}, m)
    assert why is not None and "boats 3, 4 is 3.00 s ahead" in why and "chronyc" in why, why
    assert "boat 1 is 0.40 s behind" in clock_problem({1: -0.4, 2: 0.0, 3: 0.0}, m)
    assert start_problem({1: (0.0, 0.0), 2: (8.0, 0.0)}, 3.0) is None
    assert "boats 1 and 3 start 0.00 m apart" in start_problem({1: (0.0, 0.0), 2: (8.0, 0.0), 3: (0.0, 0.0)}, 3.0)


def test_expected_neighbours_follow_the_network_model() -> None:
    import dataclasses

    from fleetctl.ground.readiness import expected_neighbours
    from missionfile import Partition, load_mission

    m = load_mission(str(MISSION))
    pos = {1: (0.0, 0.0), 2: (8.0, 0.0), 3: (60.0, 0.0)}
    assert expected_neighbours(m, pos) == {1: {2, 3}, 2: {1, 3}, 3: {1, 2}}
    ranged = dataclasses.replace(m, network=dataclasses.replace(m.network, range_m=20.0))
    assert expected_neighbours(ranged, pos) == {1: {2}, 2: {1}, 3: set()}
    split = dataclasses.replace(m, network=dataclasses.replace(m.network, partitions=(Partition(0.0, 10.0, ((1,), (2, 3))),)))
    assert expected_neighbours(split, pos) == {1: set(), 2: {3}, 3: {2}}
    assert expected_neighbours(split, pos, 10.0)[1] == {2, 3}


class Fleet:
    """Processes of a loopback fleet, each in its own session, ended by pid."""

    def __init__(self, tmp: Path) -> None:
        self.tmp, self.procs = tmp, []

    def start(self, name: str, *args: str) -> subprocess.Popen:
        log = (self.tmp / f"{name}.log").open("wb")
        p = subprocess.Popen([PYTHON, *args], cwd=REPO, env=cli_env(), stdout=log, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, start_new_session=True)
        self.procs.append(p)
        return p

    def end(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                os.kill(p.pid, signal.SIGTERM)
        deadline = time.time() + 5
        for p in self.procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.time()))
            except subprocess.TimeoutExpired:
                os.kill(p.pid, signal.SIGKILL)
                p.wait(timeout=5)


def _fly(tmp: Path, agents: list[list[str]], router: bool = True, emulator_args: tuple[str, ...] = ()) -> tuple[subprocess.CompletedProcess, dict]:
    """Emulators of boats 1..4 (one process, starts from the mission), the agents' processes
    (each a list of `fleetctl agent` arguments per boat, joined by :::) and the supervisor."""
    from comms.mavlink import free_udp_port
    from comms.zenoh_config import free_tcp_port

    fleet = Fleet(tmp)
    ports = {i: free_udp_port() for i in range(1, 5)}
    zenoh = f"tcp/127.0.0.1:{free_tcp_port()}"
    try:
        emu: list[str] = ["-m", "vehicle_sim.multi"]
        for i in ports:
            emu += [":::"] * (i > 1) + ["--sysid", str(i), "--mission", str(MISSION), "--mavlink", f"udpin:127.0.0.1:{ports[i]}", *emulator_args]
        if router:
            fleet.start("router", "-m", "comms.router", "--listen", zenoh)
        fleet.start("emulators", *emu)
        for k, boats in enumerate(agents):
            cmd = ["-m", "fleetctl", "agent"]
            for j, (boat, *extra) in enumerate(boats):
                cmd += [":::"] * (j > 0) + ["--mission", str(MISSION), "--boat", str(boat), "--mavlink", f"udpout:127.0.0.1:{ports[boat]}",
                                            *(["--zenoh-mode", "client"] if router else []), "--zenoh-connect", zenoh, *extra]
            fleet.start(f"agents{k}", *cmd)
        sup = ["-m", "fleetctl", "mission", str(MISSION), "--no-launch", "--insecure", "--out", str(tmp / "run")]  # no keys: the clock is the subject
        sup += ["--zenoh-connect", zenoh] if router else ["--zenoh-listen", zenoh]
        r = subprocess.run([PYTHON, *sup], cwd=REPO, env=cli_env(), capture_output=True, text=True, timeout=100)
    finally:
        fleet.end()
    summary = json.loads((tmp / "run" / "summary.json").read_text())
    return r, summary


def test_a_computer_3_s_off_is_named_and_refused_at_go(tmp_path: Path) -> None:
    r, s = _fly(tmp_path, [[(1,), (2,), (3,)], [(4, "--clock-offset-s", "3")]])
    assert r.returncode == 1, r.stderr[-2000:]
    why = s["failures"][0]
    assert "clocks disagree: the computer of boat 4 is 3.00 s ahead" in why, s["failures"]
    assert "chronyc tracking" in r.stderr and not any(e["kind"] == "go" for e in s["events"])


def test_agents_that_hear_nobody_are_refused_at_go(tmp_path: Path) -> None:
    # Zenoh peers connected only to the supervisor (a peer: it routes for nobody): the
    # supervisor hears every agent, no agent hears another
    r, s = _fly(tmp_path, [[(1,)], [(2,)], [(3,)], [(4,)]], router=False)
    assert r.returncode == 1, r.stderr[-2000:]
    assert s["failures"][0].startswith("flying blind: no agent hears any other"), s["failures"]
    assert not any(e["kind"] == "go" for e in s["events"])


def test_boats_starting_inside_2_eta_are_refused(tmp_path: Path) -> None:
    r, s = _fly(tmp_path, [[(1,), (2,), (3,), (4,)]], emulator_args=("--start=0,0,90",))
    assert r.returncode == 1, r.stderr[-2000:]
    assert s["failures"][0].startswith("boats 1 and 2 start 0.00 m apart, inside 2η = 6.00 m"), s["failures"]


def test_flying_blind_in_flight_is_named_unless_the_network_model_explains_it() -> None:
    """`blind_in_flight` on the supervisor's real Inbox fed the telemetry of four boats that
    heard each other until 2 s into the flight and nobody after."""
    import dataclasses

    from fleetctl.fleet_protocol import Telemetry
    from fleetctl.ground.inbox import Inbox
    from fleetctl.ground.readiness import blind_in_flight
    from missionfile import Partition, load_mission

    m = load_mission(str(MISSION))
    rec = Inbox(4)
    t0 = 1000.0
    for k in range(0, 81):  # 8 s at 10 Hz
        for v in range(1, 5):
            heard = tuple(j for j in range(1, 5) if j != v) if k <= 20 else ()
            rec._record(Telemetry(v, t0 + k / 10, "flying", x_m=8.0 * v, y_m=0.0, heard=heard,
                                  link={"links": [{"delivered": 20}], "invalid": {"time_window": 60}}), 0.0)

    latest = list(rec.latest.values())
    assert blind_in_flight(rec, m, 6.9, t0, latest) is None  # heard 4.9 s ago: within the 5 s window
    why = blind_in_flight(rec, m, 8.0, t0, latest)
    assert why is not None and why.startswith("flying blind: no boat has heard another for 5 s") and "time_window 240" in why, why
    # a partition that cuts every boat off from every other explains it
    alone = dataclasses.replace(m, network=dataclasses.replace(m.network, partitions=(Partition(0.0, 60.0, ((1,), (2,), (3,), (4,))),)))
    assert blind_in_flight(rec, alone, 8.0, t0, latest) is None
