"""How the supervisor lays a fleet out in processes and on the Zenoh network.

- ``--boats-per-process K``: boats 1..n in groups of K consecutive ids; per group one
  ``python -m vehicle_sim.multi`` (its emulators) and one ``fleetctl agent A ::: B ...`` (its
  agents, one shared Zenoh session). K = 1 (the default) is one process per emulator and per
  agent, as a real fleet is: the commands of a group are exactly the one-boat commands joined
  by ``:::``, so every option a boat gets alone (keys, tlog, stats) it gets in a group.
- Topology: ``mesh`` (every agent process a peer, listening on its own port, connected to the
  supervisor and every other agent process) or ``router`` (the supervisor's session is a
  Zenoh router; every agent process is a client of it). ``auto``: router above
  :data:`MESH_MAX_PARTICIPANTS` agent processes, where a full mesh of Python peers saturates two
  cores (SPEC.md: ≈ 20 peers fine, 40 saturated).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

from fleetctl.grouping import SEPARATOR, group_command  # noqa: F401  (the A ::: B grammar)

if TYPE_CHECKING:
    from fleetctl.mission import BoatProcs, Supervisor

MESH_MAX_PARTICIPANTS = 16
# --boats-per-process auto: one boat per process up to this many boats (a real fleet's layout,
# and what faults need); beyond, the fleet in AUTO_GROUPS groups. 16 boats one per process cost
# 6.4 % of a core each and 161 MB; 32 in 4 groups 2.7 % and 20 MB, 64 in 4 groups 2.2 % and
# 11 MB, all on time (docs/benchmarks.md, "Big fleets at 1×")
AUTO_ONE_PER_PROCESS_MAX = 16
AUTO_GROUPS = 4
TOPOLOGIES = ("auto", "mesh", "router")


@dataclass(frozen=True)
class Layout:
    """Where a mission's boats run and how the fleet's processes meet.

    boats_per_process: K (above). topology: ``auto``, ``mesh`` or ``router``. epoch: the fleet
    clock's zero [Unix s]; None: now when the supervisor launches the fleet (it hands the epoch
    to every process it starts), 0 with ``--no-launch`` (the fleet clock is then Unix time, what
    ``fleetctl agent`` uses by default, so agents started by hand on other computers agree with
    the supervisor as long as their clocks are synchronised, e.g. by NTP or GPS). fleet: the
    name in the key expressions (None: the supervisor's default). zenoh_listen: the
    supervisor's endpoint (None: a free loopback port).
    """

    boats_per_process: int = 1
    topology: str = "auto"
    epoch: float | None = None
    fleet: str | None = None
    zenoh_listen: str | None = None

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


def share_group_endpoints(sup: "Supervisor") -> None:
    """The boats of one agent process share its Zenoh session: one listen endpoint per group."""
    for group in groups_of(sorted(sup.boats), sup.boats_per_process):
        for vid in group[1:]:
            sup.boats[vid].zenoh_listen = sup.boats[group[0]].zenoh_listen


def _name(kind: str, boats: Sequence["BoatProcs"]) -> str:
    return f"{kind} {boats[0].vid}" if len(boats) == 1 else f"{kind} {boats[0].vid}-{boats[-1].vid}"


def emulator_groups(sup: "Supervisor") -> list[list["BoatProcs"]]:
    """The boats whose emulators one process holds (K consecutive ids; only boats we launch)."""
    out = []
    for group in groups_of(sorted(sup.boats), sup.boats_per_process):
        emus = [sup.boats[v] for v in group if sup.boats[v].launch_emulator]
        if emus:
            out.append(emus)
    return out


def start_emulator_group(sup: "Supervisor", emus: Sequence["BoatProcs"]) -> None:
    """One ``vehicle_sim.multi`` process for the emulators of ``emus`` (one boat: the plain one)."""
    if len(emus) == 1:
        sup.start_emulator(emus[0], sup.start_pose[emus[0].vid])
        return
    py = sys.executable
    cmd = group_command([sup._emulator_cmd(b, sup.start_pose[b.vid]) for b in emus], [py, "-m", "vehicle_sim"], [py, "-m", "vehicle_sim.multi"])
    p = sup._spawn(cmd, emulator_log(emus), "vehicle-sim", tuple(b.vid for b in emus))
    for b in emus:
        b.emulator, b.emulator_starts = p, b.emulator_starts + 1
    emus[0].history.append((_name("vehicle-sim", emus), p.pid))


def emulator_log(emus: Sequence["BoatProcs"]) -> str:
    """The log file (in the run folder's logs/) of the process holding the emulators ``emus``."""
    return f"vehicle_{emus[0].vid}.log" if len(emus) == 1 else f"vehicles_{emus[0].vid}-{emus[-1].vid}.log"


def launch_agent_groups(sup: "Supervisor") -> None:
    """Start one agent process per group of K boats."""
    py = sys.executable
    for group in groups_of(sorted(sup.boats), sup.boats_per_process):
        boats = [sup.boats[v] for v in group]
        head = [py, "-m", "fleetctl", "agent"]
        p = sup._spawn(group_command([sup._agent_cmd(b) for b in boats], head, head), f"agents_{boats[0].vid}-{boats[-1].vid}.log",
                       "agent", tuple(b.vid for b in boats))
        for b in boats:
            b.agent, b.agent_starts = p, b.agent_starts + 1
        boats[0].history.append((_name("agent", boats), p.pid))
