"""The supervisor split (issue 15): a pure launch plan (fleetctl/ground/launch.py) that knows nothing of
the Supervisor, ports bound by the emulators themselves (port 0, reported on READY), the agent
free of the batch simulator, path_for with the paths."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from _support import REPO, cli_env

from fleetctl.ground.launch import ANY_PORT, FleetArgs, agent_plans, emulator_plans, group_listen, ready_endpoints
from fleetctl.ground.security import RunKeys


@dataclass
class Boat:
    vid: int
    mavlink: str = ANY_PORT
    zenoh_listen: str = ""
    launch_emulator: bool = True
    emulator_starts: int = 0

    @property
    def agent_mavlink(self) -> str:
        return self.mavlink.replace("udpin:", "udpout:", 1)


FLEET = FleetArgs("m.yaml", Path("/run"), 5.0, "f", 1000.0, "mesh", "tcp/127.0.0.1:7000", python="py")


def _boats(n: int, k: int) -> dict[int, Boat]:
    listen = group_listen(range(1, n + 1), k, {v: f"tcp/127.0.0.1:{7000 + v}" for v in range(1, n + 1)})
    return {v: Boat(v, f"udpin:127.0.0.1:{14000 + v}", listen[v]) for v in range(1, n + 1)}


def test_one_process_per_boat_plan() -> None:
    boats = _boats(3, 1)
    boats[3].launch_emulator = False  # the mission gives boat 3 its own autopilot
    emus = emulator_plans(FLEET, boats, 1, {v: (0.0, 4.0 * v, 90.0) for v in boats}, RunKeys())
    assert [(p.role, p.boats, p.log, p.name) for p in emus] == [
        ("vehicle-sim", (1,), "vehicle_1.log", "vehicle-sim 1"), ("vehicle-sim", (2,), "vehicle_2.log", "vehicle-sim 2")]
    a = emus[1].argv
    assert a[:3] == ("py", "-m", "vehicle_sim") and a[a.index("--mavlink") + 1] == "udpin:127.0.0.1:14002"
    assert "--start=0.000,8.000,90.00" in a and "--die-with-parent" in a and a[a.index("--tlog") + 1] == "/run/vehicle_2.tlog"
    assert a[a.index("--parent-pid") + 1] == str(os.getpid())  # the supervisor's own pid: an orphan at start ends too
    agents = agent_plans(FLEET, boats, 1, RunKeys(command_files={1: "/dev/fd/9", 2: "/dev/fd/10"}))
    assert [p.boats for p in agents] == [(1,), (2,), (3,)]
    a = agents[0].argv
    assert a[a.index("--mavlink") + 1] == "udpout:127.0.0.1:14001" and a[a.index("--zenoh-listen") + 1] == "tcp/127.0.0.1:7001"
    connects = [a[i + 1] for i, x in enumerate(a) if x == "--zenoh-connect"]
    assert connects == ["tcp/127.0.0.1:7000", "tcp/127.0.0.1:7002", "tcp/127.0.0.1:7003"]  # the supervisor, then every peer
    assert a[-2:] == ("--command-key-file", "/dev/fd/9") and "--exit-without-supervisor" in a
    assert agents[1].argv[-2:] == ("--command-key-file", "/dev/fd/10") and "--command-key-file" not in agents[2].argv  # each its own


def test_grouped_plan_shares_one_session_and_joins_commands() -> None:
    boats = _boats(5, 2)
    assert [boats[v].zenoh_listen for v in boats] == ["tcp/127.0.0.1:7001"] * 2 + ["tcp/127.0.0.1:7003"] * 2 + ["tcp/127.0.0.1:7005"]
    emus = emulator_plans(FLEET, boats, 2, {v: (0.0, 0.0, 0.0) for v in boats}, RunKeys())
    assert [(p.boats, p.log) for p in emus] == [((1, 2), "vehicles_1-2.log"), ((3, 4), "vehicles_3-4.log"), ((5,), "vehicle_5.log")]
    assert emus[0].argv[:3] == ("py", "-m", "vehicle_sim.multi") and emus[0].argv.count(":::") == 1
    agents = agent_plans(FLEET, boats, 2, RunKeys())
    assert [(p.boats, p.log, p.name) for p in agents][0] == ((1, 2), "agents_1-2.log", "agent 1-2")
    router = agent_plans(FleetArgs(**{**FLEET.__dict__, "topology": "router"}), boats, 2, RunKeys())
    a = router[0].argv
    assert "--zenoh-listen" not in a and [a[i + 1] for i, x in enumerate(a) if x == "--zenoh-connect"] == ["tcp/127.0.0.1:7000"] * 2


def test_ready_line_gives_the_bound_ports() -> None:
    line = "READY udpin:127.0.0.1:40001 udpout:127.0.0.1:14550 udpin:127.0.0.1:40002 udpout:127.0.0.1:14550\n"
    assert ready_endpoints("starting\n" + line, 2, 2) == ["udpin:127.0.0.1:40001", "udpin:127.0.0.1:40002"]
    assert ready_endpoints(line.rstrip("\n"), 2, 2) is None  # not yet whole
    assert ready_endpoints(line, 3, 1) is None
    # a real emulator on port 0 says which port it got
    p = subprocess.Popen([sys.executable, "-m", "vehicle_sim", "--sysid", "1", "--mavlink", ANY_PORT], stdout=subprocess.PIPE,
                         text=True, cwd=REPO, env=cli_env())
    try:
        first = p.stdout.readline() if p.stdout else ""
        (ep,) = ready_endpoints(first, 1, 1) or [None]
        assert ep is not None and ep.startswith("udpin:127.0.0.1:") and int(ep.rsplit(":", 1)[1]) > 0, first
    finally:
        p.kill()
        p.wait(timeout=10)


def test_agent_and_launch_plan_import_no_simulator_and_no_supervisor() -> None:
    code = ("import sys, fleetctl.onboard.agent, fleetctl.ground.launch; "
            "print(sorted(m for m in sys.modules if m.startswith(('fleetctl.sim', 'vehicle_sim', 'fleetctl.ground.supervisor'))))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=REPO, env=cli_env())
    assert r.returncode == 0 and r.stdout.strip() == "[]", (r.stdout, r.stderr[-1000:])
    from fleetctl.guidance.paths import path_for
    from fleetctl.sim.batch import path_for as batch_path_for

    assert batch_path_for is path_for  # the re-export


def test_lockstep_auto_layout_one_group_for_a_small_fleet_one_per_core_above() -> None:
    """`--boats-per-process auto` in lockstep (docs/benchmarks.md, "One group or one per core"):
    up to ONE_GROUP_MAX_BOATS the whole fleet in one group, above it one group per core."""
    from fleetctl.ground.lockstep import ONE_GROUP_MAX_BOATS, lockstep_boats_per_process

    assert ONE_GROUP_MAX_BOATS == 4
    assert [lockstep_boats_per_process(n, cores=2) for n in (1, 2, 3, 4)] == [1, 2, 3, 4]
    assert [lockstep_boats_per_process(n, cores=2) for n in (5, 6, 8, 16, 64)] == [3, 3, 4, 8, 32]
    assert lockstep_boats_per_process(8, cores=4) == 2 and lockstep_boats_per_process(5, cores=8) == 1
