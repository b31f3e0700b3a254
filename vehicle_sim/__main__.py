"""``vehicle-sim``: one boat that speaks MAVLink like an ArduPilot Rover boat.

    vehicle-sim --sysid N [--home LAT,LON] [--start X,Y,HEADING_DEG] [--mavlink CONN ...]
                [--speedup F] [--signing-key-file PATH] [--tlog PATH]
                [--mission MISSION.yaml] [--gcs-failsafe S] [--ready-file PATH]
                [--stats-file PATH] [--duration S]

Thin: parse, build the objects, run the loop. Bad input → one line on stderr and exit 2.
On start it prints one line, flushed: ``READY udpin:127.0.0.1:14560 [more endpoints]``.
"""

from __future__ import annotations

import argparse
import errno
import math
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np

from comms.mavlink import (
    SigningError,
    default_connection,
    load_private_key_file,
    parse_connection,
    setup_signing,
)
from missionfile import BoatParams, ConfigError, Disturbance, Home, load_mission
from missionfile.errors import BadInput
from missionfile.files import write_json_atomic
from missionfile.logs import configure_logging
from missionfile.start import start_pose

from .autopilot import Autopilot, AutopilotParams
from .battery import Battery, BatteryPack
from .disturbance import boat_keys
from .gps import GPS_PRESETS, Gps
from .mavlink.link import Counters, Endpoint
from .mavlink.vehicle import MavlinkVehicle
from .params import ParamTable
from .recordings import Tlog, TruthTrack
from .sim_loop import LoopStats, Plant, run

STATS_EVERY_S = 2.0  # wall seconds between stats-file writes


class UsageError(BadInput):
    """Bad input: reported as one line, exit code 2."""


def _floats(text: str, n: int, what: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise UsageError(f"{what}: expected {n} comma-separated numbers, got {text!r}") from None
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise UsageError(f"{what}: expected {n} comma-separated finite numbers, got {text!r}")
    return vals


def _param(text: str) -> tuple[str, float]:
    """``NAME=VALUE`` of a parameter in the table (vehicle_sim.params)."""
    name, sep, value = text.partition("=")
    table = ParamTable()
    if not sep or name not in table.index:
        raise UsageError(f"--param: expected NAME=VALUE with NAME one of {', '.join(table.index)}, got {text!r}")
    try:
        v = float(value)
    except ValueError:
        raise UsageError(f"--param {name}: {value!r} is not a number") from None
    if not math.isfinite(v):
        raise UsageError(f"--param {name}: {value!r} is not finite")
    return name, v


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="vehicle-sim", description="One emulated boat speaking MAVLink 2 like ArduPilot Rover.",
        epilog="Several boats in one process: python -m vehicle_sim.multi ARGS ::: ARGS ..., each ARGS the arguments of one "
               "vehicle-sim, e.g. --sysid 1 --mission M ::: --sysid 2 --mission M (docs/deployment.md)",
    )
    ap.add_argument("--sysid", type=int, required=True, help="MAVLink system id of the boat (1..254)")
    ap.add_argument("--home", help="LAT,LON of the local NED origin (degrees; default: the mission's home)")
    ap.add_argument("--start", help="X,Y,HEADING_DEG start pose in local NED (m, m, deg from North); default: with --mission "
                    "this boat's place in the mission's fleet.start (the draw of `fleetctl mission` and `simulate`), else 0,0,0")
    ap.add_argument("--mavlink", action="append", default=[], metavar="CONN", help="udpin:HOST:PORT or udpout:HOST:PORT (repeatable)")
    ap.add_argument("--speedup", type=float, default=1.0, help="emulated time runs F times faster than the wall clock")
    ap.add_argument("--signing-key", help=argparse.SUPPRESS)  # refused: a key on a command line is visible to every user (ps)
    ap.add_argument("--signing-key-file", metavar="PATH",
                    help="file holding the MAVLink 2 signing key (hex text or 32 raw bytes), mode 0600 (`fleetctl keys boats`)")
    ap.add_argument("--tlog", metavar="PATH", help="record every message in and out to this .tlog")
    ap.add_argument("--truth", action="store_true",
                    help="with --tlog: the true position at every physics step beside it (PATH with .truth for .tlog; fleetctl counts collisions from it)")
    ap.add_argument("--mission", metavar="YAML", help="boat parameters, home and disturbances from a mission file")
    ap.add_argument("--gcs-failsafe", type=float, metavar="S", help="GCS failsafe: no GCS heartbeat for S emulated s → HOLD")
    ap.add_argument("--ready-file", metavar="PATH", help="write {pid, sysid, endpoints} as JSON here once listening")
    ap.add_argument("--stats-file", metavar="PATH", help="write counters as JSON here every few seconds and at exit")
    ap.add_argument("--duration", type=float, metavar="S", help="exit after S emulated seconds (default: run until signalled)")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="set a Rover parameter at start (repeatable)")
    ap.add_argument("--gps", choices=sorted(GPS_PRESETS), default="ideal", help="position sensor: ideal (truth), plain (≈1.5 m), rtk (≈2 cm)")
    ap.add_argument("--die-with-parent", action="store_true", help="exit (cleanly) when the process that started this one ends")
    ap.add_argument("--parent-pid", type=int, metavar="PID",
                    help="with --die-with-parent: the launcher's pid, so a launcher that died while this one started "
                         "(before it could read its parent) is noticed too")
    ap.add_argument("--lockstep-connect", metavar="ENDPOINT",
                    help="lockstep: emulated time advances only on the steps of the supervisor at this Zenoh endpoint "
                         "(fleetctl mission --lockstep; docs/emulator.md, \"Lockstep\"); --speedup is then ignored")
    ap.add_argument("--lockstep-fleet", default="default", metavar="NAME", help="lockstep: the fleet name in the step key expressions")
    ap.add_argument("--lockstep-mode", choices=("peer", "client"), default="peer", help="lockstep: the Zenoh mode towards the supervisor")
    ap.add_argument("--lockstep-epoch", type=float, metavar="S",
                    help="lockstep: the fleet clock's zero (Unix s): emulated time is fleet time, the tlog and truth stamps are S + t")
    return ap


def build(args: argparse.Namespace) -> tuple[MavlinkVehicle, Plant, list[Endpoint], Tlog | None, float]:
    if not 1 <= args.sysid <= 254:
        raise UsageError(f"--sysid must be in 1..254, got {args.sysid}")
    if not (math.isfinite(args.speedup) and 0 < args.speedup <= 10000):
        raise UsageError(f"--speedup must be in (0, 10000], got {args.speedup}")
    if args.gcs_failsafe is not None and not (math.isfinite(args.gcs_failsafe) and args.gcs_failsafe > 0):
        raise UsageError(f"--gcs-failsafe must be > 0 s, got {args.gcs_failsafe}")
    x, y, hdg = _floats(args.start, 3, "--start") if args.start is not None else (0.0, 0.0, 0.0)
    boat, home, dist, key = BoatParams(), Home(), Disturbance(), None
    if args.mission:
        mission = load_mission(args.mission)
        boat, home, dist = mission.boat(args.sysid), mission.home, mission.disturbance
        if args.start is None:
            # every boat's start from the mission file, on whichever computer it runs: the same
            # seeded draw as the supervisor's and the simulator's (missionfile.start)
            if args.sysid > mission.count:
                raise UsageError(f"--sysid {args.sysid}: not in the fleet of {args.mission} (fleet.count {mission.count}); "
                                 "give --start X,Y,HEADING_DEG")
            try:
                x, y, hdg = start_pose(mission, args.sysid)
            except ValueError as exc:  # a random start that cannot place the fleet
                raise UsageError(f"{args.mission}: fleet.start: {exc}") from None
        # boat i's key does not depend on the fleet size, so boats beyond fleet.count still work
        key = boat_keys(mission.seed, max(mission.count, args.sysid))[..., args.sysid - 1]
    if args.home:
        lat, lon = _floats(args.home, 2, "--home")
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise UsageError(f"--home: latitude must be in [-90, 90] and longitude in [-180, 180], got {args.home!r}")
        home = Home(lat=lat, lon=lon, alt_m=home.alt_m)
    signing = None
    if args.signing_key is not None:
        raise UsageError("--signing-key: a signing key on the command line is visible to every user (ps) and lands in logs; "
                         "put it in a file of mode 0600 and give --signing-key-file")
    try:
        if args.signing_key_file:
            signing = load_private_key_file(args.signing_key_file)  # owner-only, as every key file (docs/security.md)
    except SigningError as exc:
        raise UsageError(str(exc)) from None
    params = [_param(text) for text in args.param]
    conns = args.mavlink or [default_connection(args.sysid)]
    for c in conns:
        try:
            parse_connection(c)
        except ValueError as exc:
            raise UsageError(str(exc)) from None

    # the recordings' stamps are wall0 + emulated time: in lockstep emulated time is fleet time
    wall0 = args.lockstep_epoch if args.lockstep_connect and args.lockstep_epoch is not None else time.time()
    tlog = Tlog(args.tlog, wall0) if args.tlog else None
    counters = Counters()
    endpoints: list[Endpoint] = []
    try:
        for c in conns:
            endpoints.append(Endpoint(c, args.sysid, counters, tlog))
    except OSError as exc:
        for e in endpoints:
            e.close()
        why = "port in use" if exc.errno == errno.EADDRINUSE else (exc.strerror or str(exc))
        raise UsageError(f"cannot open MAVLink endpoint {c}: {why}") from None
    if signing is not None:
        for e in endpoints:
            setup_signing(e.conn, signing)
    plant = Plant(boat, x, y, math.radians(hdg), dist, None if key is None else np.uint64(key))
    noise, bias, fix = GPS_PRESETS[args.gps]
    table = ParamTable({
        "SYSID_THISMAV": args.sysid, "WP_SPEED": boat.max_speed_mps, "SIM_GPS_NOISE": noise, "SIM_GPS_BIAS": bias,
        "BATT_CAPACITY": boat.battery_capacity_mah,
    })
    if args.gcs_failsafe is not None:  # the old switch: FS_GCS_ENABLE 1 with FS_GCS_TIMEOUT S
        table.set("FS_GCS_ENABLE", 1)
        table.set("FS_GCS_TIMEOUT", args.gcs_failsafe)
    for name, value in params:
        table.set(name, value)
    limits = AutopilotParams(max_speed_mps=boat.max_speed_mps, guided_timeout_s=boat.setpoint_timeout_s,
                             max_yaw_rate_rps=boat.max_yaw_rate_rps)
    autopilot = Autopilot(limits, table, heading_rad=plant.heading_rad, t_s=0.0)
    autopilot.battery = Battery(BatteryPack(boat.battery_capacity_mah, boat.battery_cells, boat.battery_resistance_ohm,
                                            boat.battery_idle_current_a, boat.battery_full_throttle_current_a), table)
    gps = Gps(table, seed=int(key) if key is not None else args.sysid, fix_type=fix)
    vehicle = MavlinkVehicle(args.sysid, autopilot, plant, home, endpoints, counters, table, gps)
    if args.truth and tlog is not None:
        tlog.truth = vehicle.truth = TruthTrack(tlog.path.with_suffix(".truth"), wall0)
    return vehicle, plant, endpoints, tlog, wall0


def stats_extra(speedup: float, wall0: float, loop_stats: LoopStats, tlog: Tlog | None, boats_in_process: int = 1) -> dict:
    """The loop's part of the stats file (``cpu_s`` is the whole process's, shared by its boats)."""
    return {
        "speedup": speedup,
        "wall_s": round(time.time() - wall0, 3),
        "physics_steps": loop_stats.steps,
        "max_lag_s": round(loop_stats.max_lag_s, 4),
        "lockstep_setpoints_named": loop_stats.setpoints_named,
        "lockstep_setpoints_waited": loop_stats.setpoints_waited,
        "lockstep_setpoints_late": loop_stats.setpoints_late,
        "cpu_s": round(time.process_time(), 3),
        "boats_in_process": boats_in_process,
        "tlog_records": tlog.records if tlog else 0,
        "tlog_errors": tlog.errors if tlog else 0,
    }


def stop_on_signals() -> dict[str, bool]:
    """SIGINT, SIGTERM and SIGHUP set ``["flag"]``: the loop finishes its step, flushes and exits 0."""
    stop = {"flag": False}

    def on_signal(signum: int, frame: object) -> None:
        stop["flag"] = True

    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, on_signal)
    return stop


def parent_gone_check(enabled: bool, parent_pid: int | None = None) -> Callable[[], bool]:
    """With ``--die-with-parent``: a check that turns True once the process that started this
    one has ended (we are re-parented, so getppid() changes). Polled by the loop at each wake-up
    (a system call, ~1 µs); unlike PR_SET_PDEATHSIG it does not fire when merely the *thread*
    that spawned us ends, and the exit stays the clean one (tlog and stats flushed).
    ``parent_pid`` (``--parent-pid``, what the supervisor passes): the launcher's pid as it knew
    it. Without it the parent is whoever this process has when it gets here, so a launcher
    killed in the half second this one takes to start left it running for good (an orphan
    emulator, re-parented before it looked, never saw a change)."""
    if not enabled:
        return lambda: False
    ppid = os.getppid() if parent_pid is None else parent_pid
    return lambda: os.getppid() != ppid


def close_follower(follower: object | None, session: object | None) -> None:
    """The lockstep's step follower and Zenoh session, closed (either may be None)."""
    if follower is not None:
        follower.close()  # type: ignore[attr-defined]
    if session is not None:
        session.close()  # type: ignore[attr-defined]


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    configure_logging()
    try:
        vehicle, plant, endpoints, tlog, wall0 = build(args)
    except (UsageError, ConfigError) as exc:
        print(f"vehicle-sim: error: {exc}", file=sys.stderr, flush=True)
        return 2

    stop = stop_on_signals()
    parent_gone = parent_gone_check(args.die_with_parent, args.parent_pid)

    addresses = [e.address for e in endpoints]
    if args.ready_file:  # before the READY line, so whoever reads that line finds the file
        write_json_atomic(args.ready_file, {"pid": os.getpid(), "sysid": args.sysid, "endpoints": addresses}, sort_keys=True)
    print("READY " + " ".join(addresses), flush=True)

    loop_stats = LoopStats()
    by_fd = {e.fileno(): e for e in endpoints}
    last_stats = [time.monotonic()]

    def extra() -> dict:
        return stats_extra(args.speedup, wall0, loop_stats, tlog)

    def on_idle() -> None:
        if tlog is not None:
            tlog.maybe_flush()
        if args.stats_file and time.monotonic() - last_stats[0] >= STATS_EVERY_S:
            write_json_atomic(args.stats_file, vehicle.stats(plant.t_s, extra()), sort_keys=True)
            last_stats[0] = time.monotonic()

    session = follower = None
    try:
        if args.lockstep_connect:  # the supervisor's steps are the clock (vehicle_sim/lockstep.py)
            from .lockstep import connect_follower, run_lockstep

            session, follower = connect_follower(args.lockstep_connect, args.lockstep_fleet, args.lockstep_mode, args.sysid)
            run_lockstep(
                plant, follower, control=vehicle.control, after_step=vehicle.service_streams,
                on_readable=lambda fds: vehicle.handle_readable(plant.t_s, set(fds)), fds=lambda: list(by_fd),
                should_stop=lambda: stop["flag"] or parent_gone(), on_idle=on_idle, until_t_s=args.duration, stats=loop_stats,
                mark=lambda t: vehicle.step_mark(t, wall0),
                awaiting_setpoint=lambda named: [args.sysid] if vehicle.awaits_setpoint(named) else [],
            )
        else:
            run(
                plant,
                args.speedup,
                control=vehicle.control,
                after_step=vehicle.service_streams,
                on_readable=lambda fds: vehicle.handle_readable(plant.t_s, set(fds)),
                fds=lambda: list(by_fd),
                should_stop=lambda: stop["flag"] or parent_gone(),
                on_idle=on_idle,
                next_due=vehicle.next_due,
                until_t_s=args.duration,
                stats=loop_stats,
            )
    finally:
        close_follower(follower, session)
        if parent_gone():  # ending with the launcher: the boat stops in HOLD, recorded in the tlog
            vehicle.hold_before_exit(plant.t_s)
        if args.stats_file:
            write_json_atomic(args.stats_file, vehicle.stats(plant.t_s, extra()), sort_keys=True)
        if tlog is not None:
            tlog.close()
        for e in endpoints:
            e.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
