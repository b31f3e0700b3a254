"""Several emulated boats in one process: ``python -m vehicle_sim.multi BOAT [::: BOAT ...]``.

Each ``BOAT`` is the argument list of one ``vehicle-sim`` (``--sysid 3 --start=... --mavlink
udpin:... --tlog ...``), parsed and built by the same code (``vehicle_sim.__main__.build``): every
boat keeps its own endpoints, autopilot, plant, disturbance stream, tlog and stats file. What
they share is the loop: one ``select()`` over every boat's sockets and one physics grid, so a
process of K boats wakes up about as often as one boat does (the streams of all boats fall due
on the same emulated instants), which is what makes 64 boats fit on two cores.

    python -m vehicle_sim.multi --sysid 1 --mavlink udpin:127.0.0.1:14561 --speedup 1 \\
        ::: --sysid 2 --mavlink udpin:127.0.0.1:14562 --speedup 1

Every boat must have the same ``--speedup`` and physics step (one clock). ``--duration`` is
taken from the first boat. Prints one line, flushed, once every endpoint listens:
``READY <endpoints of boat 1> <endpoints of boat 2> ...``.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pymap3d

from missionfile import ConfigError
from missionfile.files import write_json_atomic
from missionfile.logs import configure_logging
from missionfile.process_groups import split_groups  # the A ::: B grammar

from .__main__ import (
    UsageError,
    build,
    close_follower,
    parent_gone_check,
    parser,
    stats_extra,
    stop_on_signals,
)
from .mavlink.link import Endpoint
from .mavlink.vehicle import MavlinkVehicle
from .recordings import Tlog
from .sim_loop import LoopStats, Plant, run

STATS_EVERY_S = 2.0  # wall seconds between stats-file writes


@dataclass(frozen=True)
class Boat:
    """One boat of the process, as ``build`` made it."""

    vehicle: MavlinkVehicle
    plant: Plant
    endpoints: list[Endpoint]
    tlog: Tlog | None
    wall0: float
    stats_file: str | None


class PlantGroup:
    """The boats of a process stepped as one plant by :func:`vehicle_sim.sim_loop.run`.

    ``run`` drives any object with ``dt_s``, ``k``, ``t_s`` and ``step``. Here a step is one
    physics step of every boat, each with the references of its own autopilot and followed by
    its own due telemetry, in the order a lone boat does them; so the loop's ``control`` and
    ``after_step`` are no-ops (:meth:`step` ignores the references it is given).
    """

    def __init__(self, boats: Sequence[Boat]) -> None:
        dts = {b.plant.dt_s for b in boats}
        if len(dts) != 1:
            raise UsageError(f"every boat of a process needs the same physics step, got {sorted(dts)}")
        self.boats = list(boats)
        self.dt_s = dts.pop()
        homes = {b.vehicle.origin for b in self.boats}  # the EKF origin the positions are about (not home: it moves)
        self._home = homes.pop() if len(homes) == 1 else None
        self._geo_k = -1
        if self._home is not None:
            for b in self.boats:
                b.vehicle.geodetic_hook = self._fill_geodetic

    def _fill_geodetic(self) -> None:
        """Every boat's latitude and longitude at this step in one vectorised pymap3d call: one
        call per boat and position message was a quarter of a 16-boat process's time."""
        if self._geo_k == self.k or self._home is None:
            return
        ne = np.array([b.vehicle.nav_position_ne for b in self.boats], dtype=float)  # what each boat's EKF believes
        h = self._home
        lat, lon, alt = pymap3d.ned2geodetic(ne[:, 0], ne[:, 1], np.zeros(len(ne)), h.lat, h.lon, h.alt_m)
        for b, la, lo, al in zip(self.boats, np.atleast_1d(lat).tolist(), np.atleast_1d(lon).tolist(), np.atleast_1d(alt).tolist()):
            b.vehicle.set_geodetic(b.plant.k, la, lo, al)
        self._geo_k = self.k

    @property
    def k(self) -> int:
        return self.boats[0].plant.k

    @property
    def t_s(self) -> float:
        return self.boats[0].plant.t_s

    def step(self, *_refs: float) -> None:
        # every boat steps, then every boat's telemetry goes out: per boat the order of a lone
        # one, and all positions of this step are there for one geodetic conversion
        for b in self.boats:
            speed_ref, heading_ref = b.vehicle.control(b.plant.t_s)
            b.plant.step(speed_ref, heading_ref)
        for b in self.boats:
            b.vehicle.service_streams(b.plant.t_s)

    def next_due(self, t_s: float) -> float:
        """The earliest message due out of any boat (emulated s)."""
        return min(b.vehicle.next_due(t_s) for b in self.boats)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    configure_logging()
    boats: list[Boat] = []
    try:
        arg_sets = [parser().parse_args(g) for g in split_groups(argv)]
        if len({a.speedup for a in arg_sets}) != 1:
            raise UsageError("every boat of a process needs the same --speedup")
        if len({a.sysid for a in arg_sets}) != len(arg_sets):
            raise UsageError("two boats with the same --sysid")
        for a in arg_sets:
            vehicle, plant, endpoints, tlog, wall0 = build(a)
            boats.append(Boat(vehicle, plant, endpoints, tlog, wall0, a.stats_file))
        group = PlantGroup(boats)
    except (UsageError, ConfigError, ValueError) as exc:
        for b in boats:
            for e in b.endpoints:
                e.close()
        print(f"vehicle-sim: error: {exc}", file=sys.stderr, flush=True)
        return 2

    stop = stop_on_signals()
    parent_gone = parent_gone_check(any(a.die_with_parent for a in arg_sets), arg_sets[0].parent_pid)
    speedup = arg_sets[0].speedup
    loop_stats = LoopStats()
    fd_boat = {e.fileno(): b for b in boats for e in b.endpoints}
    fds = list(fd_boat)
    print("READY " + " ".join(e.address for b in boats for e in b.endpoints), flush=True)

    def write_stats() -> None:
        for b in boats:
            if b.stats_file:
                extra = stats_extra(speedup, b.wall0, loop_stats, b.tlog, boats_in_process=len(boats))
                write_json_atomic(b.stats_file, b.vehicle.stats(b.plant.t_s, extra))

    last_stats = [loop_stats.started_wall]

    def on_idle() -> None:
        for b in boats:
            if b.tlog is not None:
                b.tlog.maybe_flush()
        if time.time() - last_stats[0] >= STATS_EVERY_S:
            write_stats()
            last_stats[0] = time.time()

    def on_readable(ready: Sequence[int]) -> None:
        by_boat: dict[int, set[int]] = {}
        for fd in ready:
            by_boat.setdefault(id(fd_boat[fd]), set()).add(fd)
        for b in boats:
            mine = by_boat.get(id(b))
            if mine:
                b.vehicle.handle_readable(b.plant.t_s, mine)

    def mark(t_s: float) -> None:
        for b in boats:
            b.vehicle.step_mark(t_s, b.wall0)

    def awaiting_setpoint(named: Sequence[int]) -> list[int]:
        return [b.vehicle.sysid for b in boats if b.vehicle.awaits_setpoint(named)]

    session = follower = None
    first = arg_sets[0]
    try:
        if first.lockstep_connect:  # the supervisor's steps are the clock (vehicle_sim/lockstep.py)
            from .lockstep import connect_follower, run_lockstep

            session, follower = connect_follower(first.lockstep_connect, first.lockstep_fleet, first.lockstep_mode, first.sysid)
            run_lockstep(
                group, follower, control=lambda t: (0.0, 0.0), after_step=lambda t: None,  # type: ignore[arg-type]
                on_readable=on_readable, fds=lambda: fds, should_stop=lambda: stop["flag"] or parent_gone(), on_idle=on_idle,
                until_t_s=first.duration, stats=loop_stats, mark=mark, awaiting_setpoint=awaiting_setpoint,
            )
        else:
            run(
                group,  # type: ignore[arg-type]  # duck-typed: dt_s, k, t_s, step
                speedup,
                control=lambda t: (0.0, 0.0),
                after_step=lambda t: None,
                on_readable=on_readable,
                fds=lambda: fds,
                should_stop=lambda: stop["flag"] or parent_gone(),
                on_idle=on_idle,
                next_due=group.next_due,
                until_t_s=first.duration,
                stats=loop_stats,
            )
    finally:
        close_follower(follower, session)
        if parent_gone():  # ending with the launcher: every boat stops in HOLD, recorded in its tlog
            for b in boats:
                b.vehicle.hold_before_exit(b.plant.t_s)
        write_stats()
        for b in boats:
            if b.tlog is not None:
                b.tlog.close()
            for e in b.endpoints:
                e.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
