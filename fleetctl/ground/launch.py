"""How the supervisor lays a fleet out in processes and on the Zenoh network.

- ``--boats-per-process K``: boats 1..n in groups of K consecutive ids; per group one
  ``python -m vehicle_sim.multi`` (its emulators) and one ``fleetctl agent A ::: B ...`` (its
  agents, one shared Zenoh session). K = 1 (the default) is one process per emulator and per
  agent, as a real fleet is: the commands of a group are exactly the one-boat commands joined
  by ``:::``, so every option a boat gets alone (keys, tlog, stats) it gets in a group.
- The launch plan is pure (:class:`ProcessPlan`: what runs, for which boats, with which command
  line and log): :func:`emulator_plans` and :func:`agent_plans` build it from the fleet's
  :class:`FleetArgs` and each boat's endpoints; the supervisor (fleetctl/ground/supervisor.py) only starts,
  watches and stops what the plan says.
- Ports: an emulator launched by fleetctl binds MAVLink port 0 (:data:`ANY_PORT`) and reports
  the port the system gave it on its READY line (:func:`ready_endpoints`), so no port is picked
  free and then lost to another program before the emulator binds it. Agents' Zenoh listen
  endpoints are still picked free beforehand: in a mesh every agent must know the others'
  endpoints when it starts.
- Topology: ``mesh`` (every agent process a peer, listening on its own port, connected to the
  supervisor and every other agent process) or ``router`` (the supervisor's session is a
  Zenoh router; every agent process is a client of it). ``auto``: router above
  :data:`MESH_MAX_PARTICIPANTS` agent processes, where a full mesh of Python peers saturates two
  cores (docs/conventions.md: ≈ 20 peers fine, 40 saturated).
"""

from __future__ import annotations

import os
import re
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Protocol

from fleetctl.ground.security import RunKeys
from missionfile.process_groups import group_command  # the A ::: B grammar

ANY_PORT = "udpin:127.0.0.1:0"  # an emulator's MAVLink endpoint before it is bound: the system picks the port

MESH_MAX_PARTICIPANTS = 16
# --boats-per-process auto: one boat per process up to this many boats (a real fleet's layout,
# and what faults need); beyond, the fleet in AUTO_GROUPS groups, which keeps 32 and 64 boats on
# time at 1× on 2 cores (the CPU and memory per boat: docs/benchmarks.md, "Big fleets at 1×")
AUTO_ONE_PER_PROCESS_MAX = 16
AUTO_GROUPS = 4
TOPOLOGIES = ("auto", "mesh", "router")


# Every process the supervisor starts runs one thread of guidance or physics; numpy's OpenBLAS
# would start a thread per core at import, in each of a fleet's processes, for no matrix large
# enough to use them (docs/benchmarks.md, "The test suite": the start-up CPU this saves). A value
# the user set is kept.
SINGLE_THREADED_MATHS = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}


def child_env(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """The environment of a fleet process: ``base`` (default: this process's) with
    :data:`SINGLE_THREADED_MATHS` where it does not say otherwise."""
    env = dict(os.environ if base is None else base)
    for key, value in SINGLE_THREADED_MATHS.items():
        env.setdefault(key, value)
    return env


@dataclass(frozen=True)
class Layout:
    """Where a mission's boats run and how the fleet's processes meet.

    boats_per_process: K (above). topology: ``auto``, ``mesh`` or ``router``. epoch: the fleet
    clock's zero [Unix s]; None: now when the supervisor launches the fleet (it hands the epoch
    to every process it starts), 0 with ``--no-launch`` (the fleet clock is then Unix time, what
    ``fleetctl agent`` uses by default, so agents started by hand on other computers agree with
    the supervisor as long as their clocks are synchronised, e.g. by NTP or GPS). fleet: the
    name in the key expressions (None: the supervisor's default). zenoh_listen: the
    supervisor's endpoint (None: a free loopback port). zenoh_config: a Zenoh configuration
    file for the supervisor's own session (`fleetctl pki`'s supervisor.json5: TLS to the router).
    command_keys: the folder of every boat's command keyring (`fleetctl pki`'s supervisor/keys/).
    """

    boats_per_process: int = 1
    topology: str = "auto"
    epoch: float | None = None
    fleet: str | None = None
    zenoh_listen: str | None = None
    zenoh_config: str | None = None
    command_keys: str | None = None

    def fleet_epoch(self, launch: bool) -> float:
        """The fleet clock's epoch [Unix s] (see the class docstring)."""
        if self.epoch is not None:
            return self.epoch
        return time.time() if launch else 0.0


def auto_boats_per_process(n: int, has_faults: bool) -> int:
    """K for ``--boats-per-process auto``: 1 for small fleets and for missions with faults (which
    kill and restart one boat's processes), else n split into :data:`AUTO_GROUPS` groups."""
    if has_faults or n <= AUTO_ONE_PER_PROCESS_MAX:
        return 1
    return -(-n // AUTO_GROUPS)


def groups_of(vids: Sequence[int], k: int) -> list[list[int]]:
    """Consecutive groups of at most ``k`` ids: ``groups_of([1..5], 2)`` → ``[[1, 2], [3, 4], [5]]``."""
    if k < 1:
        raise ValueError(f"boats per process must be >= 1, got {k}")
    v = list(vids)
    return [v[i : i + k] for i in range(0, len(v), k)]


def resolve_topology(topology: str, n: int, k: int) -> str:
    """``mesh`` or ``router`` for n boats in processes of k (``auto``: by the participant count)."""
    if topology not in TOPOLOGIES:
        raise ValueError(f"topology must be one of {', '.join(TOPOLOGIES)}, got {topology!r}")
    if topology != "auto":
        return topology
    return "router" if len(groups_of(range(n), k)) > MESH_MAX_PARTICIPANTS else "mesh"


class BoatEndpoints(Protocol):
    """What the plan reads of a boat (fleetctl.ground.supervisor.BoatProcs has it)."""

    vid: int
    mavlink: str  # the emulator's udpin (ANY_PORT before its first start), or the mission's connection
    zenoh_listen: str
    launch_emulator: bool
    emulator_starts: int

    @property
    def agent_mavlink(self) -> str: ...


@dataclass(frozen=True)
class FleetArgs:
    """What every process of one fleet is told: the mission, the run folder, the fleet clock
    (epoch [Unix s] and speedup), the fleet name, the topology (``mesh`` or ``router``), the
    supervisor's Zenoh endpoint and a ground station's MAVLink endpoint (``gcs``)."""

    mission_source: str
    out: FsPath
    speedup: float
    fleet: str
    epoch_wall_s: float
    topology: str
    supervisor_endpoint: str
    gcs: str | None = None
    python: str = sys.executable
    lockstep: bool = False  # fleet time is the supervisor's step (fleetctl/ground/lockstep.py)


@dataclass(frozen=True)
class ProcessPlan:
    """One process to start: ``role`` (``vehicle-sim`` or ``agent``), the boats it holds, its
    command line, its log file (in the run folder's logs/) and its name in the summary."""

    role: str
    boats: tuple[int, ...]
    argv: tuple[str, ...]
    log: str
    name: str


def emulator_argv(f: FleetArgs, b: BoatEndpoints, start: tuple[float, float, float], keys: RunKeys) -> list[str]:
    """The ``vehicle_sim`` command of boat ``b`` at ``start`` = (North m, East m, heading deg)."""
    tag = "" if b.emulator_starts == 0 else f".restart{b.emulator_starts}"
    cmd = [
        f.python, "-m", "vehicle_sim", "--sysid", str(b.vid), "--mission", f.mission_source,
        f"--start={start[0]:.3f},{start[1]:.3f},{start[2]:.2f}", "--mavlink", b.mavlink,
        "--speedup", f"{f.speedup:g}", "--tlog", str(f.out / f"vehicle_{b.vid}{tag}.tlog"), "--truth",
        "--stats-file", str(f.out / f"vehicle_{b.vid}{tag}.stats.json"),
        "--die-with-parent",  # a launched emulator ends with its supervisor, its tlog flushed
        "--parent-pid", str(os.getpid()),  # ... also if the supervisor dies while the emulator starts
    ] + keys.signing_args(b.vid)
    if f.gcs:
        cmd += ["--mavlink", f.gcs]
    if f.lockstep:  # stepped by the supervisor over Zenoh (vehicle_sim/lockstep.py)
        cmd += ["--lockstep-connect", f.supervisor_endpoint, "--lockstep-fleet", f.fleet, "--lockstep-epoch", repr(f.epoch_wall_s),
                "--lockstep-mode", "client" if f.topology == "router" else "peer"]
    return cmd


def agent_argv(f: FleetArgs, b: BoatEndpoints, peers: Sequence[str], keys: RunKeys) -> list[str]:
    """The ``fleetctl agent`` command of boat ``b``. mesh: it listens on its endpoint and
    connects to the supervisor and ``peers`` (every other agent process's endpoint); router: a
    client of the supervisor's router."""
    cmd = [
        f.python, "-m", "fleetctl", "agent", "--mission", f.mission_source, "--boat", str(b.vid),
        "--allow-infeasible",  # the supervisor checked the path before it launched anything
        "--mavlink", b.agent_mavlink, "--fleet", f.fleet,
        "--epoch", repr(f.epoch_wall_s), "--speedup", f"{f.speedup:g}",
        *(["--zenoh-mode", "client"] if f.topology == "router" else ["--zenoh-listen", b.zenoh_listen]),
        "--zenoh-connect", f.supervisor_endpoint,
        "--stats-file", str(f.out / f"agent_{b.vid}.stats.json"),
        "--exit-without-supervisor",  # the dead-man: HOLD, then exit, if this supervisor dies
        "--degrade",  # an emulated fleet on loopback: the mission's network model is the radio
    ]
    if f.topology != "router":
        for o in peers:
            cmd += ["--zenoh-connect", o]
    if f.lockstep:
        cmd += ["--lockstep"]
    return cmd + keys.signing_args(b.vid) + keys.command_args(b.vid)


def _name(kind: str, vids: Sequence[int]) -> str:
    return f"{kind} {vids[0]}" if len(vids) == 1 else f"{kind} {vids[0]}-{vids[-1]}"


def emulator_log(vids: Sequence[int]) -> str:
    """The log file (in the run folder's logs/) of the process holding the emulators of ``vids``."""
    return f"vehicle_{vids[0]}.log" if len(vids) == 1 else f"vehicles_{vids[0]}-{vids[-1]}.log"


def emulator_plan(f: FleetArgs, emus: Sequence[BoatEndpoints], starts: Mapping[int, tuple[float, float, float]], keys: RunKeys) -> ProcessPlan:
    """One process for the emulators of ``emus``: the plain ``vehicle_sim`` for one boat, else
    ``vehicle_sim.multi`` with the one-boat commands joined by ``:::``."""
    vids = tuple(b.vid for b in emus)
    cmds = [emulator_argv(f, b, starts[b.vid], keys) for b in emus]
    argv = cmds[0] if len(cmds) == 1 else group_command(cmds, [f.python, "-m", "vehicle_sim"], [f.python, "-m", "vehicle_sim.multi"])
    return ProcessPlan("vehicle-sim", vids, tuple(argv), emulator_log(vids), _name("vehicle-sim", vids))


def emulator_plans(f: FleetArgs, boats: Mapping[int, BoatEndpoints], k: int, starts: Mapping[int, tuple[float, float, float]],
                   keys: RunKeys) -> list[ProcessPlan]:
    """The emulator processes of the fleet: K consecutive ids each, only the boats we launch."""
    out = []
    for group in groups_of(sorted(boats), k):
        emus = [boats[v] for v in group if boats[v].launch_emulator]
        if emus:
            out.append(emulator_plan(f, emus, starts, keys))
    return out


def agent_plan(f: FleetArgs, group: Sequence[BoatEndpoints], all_boats: Mapping[int, BoatEndpoints], keys: RunKeys) -> ProcessPlan:
    """One agent process for the boats of ``group`` (one boat: the plain ``fleetctl agent``)."""
    vids = tuple(b.vid for b in group)
    own = group[0].zenoh_listen
    peers = sorted({o.zenoh_listen for o in all_boats.values() if o.zenoh_listen != own})
    cmds = [agent_argv(f, b, peers, keys) for b in group]
    head = [f.python, "-m", "fleetctl", "agent"]
    argv = cmds[0] if len(cmds) == 1 else group_command(cmds, head, head)
    log = f"agent_{vids[0]}.log" if len(vids) == 1 else f"agents_{vids[0]}-{vids[-1]}.log"
    return ProcessPlan("agent", vids, tuple(argv), log, _name("agent", vids))


def agent_plans(f: FleetArgs, boats: Mapping[int, BoatEndpoints], k: int, keys: RunKeys) -> list[ProcessPlan]:
    """One agent process per group of K boats."""
    return [agent_plan(f, [boats[v] for v in group], boats, keys) for group in groups_of(sorted(boats), k)]


def group_listen(vids: Sequence[int], k: int, listen: Mapping[int, str]) -> dict[int, str]:
    """Each boat's Zenoh listen endpoint when the boats of one agent process share its session:
    the group's first boat's."""
    return {v: listen[group[0]] for group in groups_of(sorted(vids), k) for v in group}


def ready_endpoints(text: str, boats: int, per_boat: int) -> list[str] | None:
    """Each boat's MAVLink endpoint from an emulator process's ``READY`` line (the bound ports
    of ``--mavlink`` port 0): the first of every ``per_boat`` endpoints (the rest: ``--gcs``).
    None until the line is complete, or if it does not hold ``boats × per_boat`` endpoints."""
    m = re.search(r"^READY (.*)\n", text, re.M)  # a whole line: the process flushes it at once
    if m is None:
        return None
    eps = m.group(1).split()
    if len(eps) != boats * per_boat:
        return None
    return [eps[i * per_boat] for i in range(boats)]
