"""`fleetctl`: thin command line over the package. Parse, call, map errors to exit codes.

Exit codes (docs/conventions.md): 0 done, 1 the mission ran but failed (each reason named), 2 bad input.
Every error is one line on stderr, never a traceback (``USVFLEET_TRACEBACK=1`` prints it too).

Why this module is long: it is the one parser of every ground subcommand (each a few lines of
arguments and a call into the package); the commands' work lives in their modules.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path as FsPath
from typing import Any

from fleetctl.exits import run_guarded
from fleetctl.validate import feasibility, load_checked
from missionfile import ConfigError, Mission
from missionfile.errors import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, BadInput, RunFailed


def _out_dir(arg: str | None, mission: Mission) -> FsPath:
    """The run folder, created and proven writable before anything runs (exit 2 otherwise)."""
    from fleetctl.recording.run_folder import default_out_dir

    out = FsPath(arg) if arg else default_out_dir(mission)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".fleetctl-write-test-{os.getpid()}"
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        try:
            os.write(fd, b"x" * 4096)
        finally:
            os.close(fd)
            probe.unlink()
        st = os.statvfs(out)
    except OSError as exc:
        raise BadInput(f"--out {out}: cannot write there: {exc.strerror or exc}") from None
    if st.f_bavail * st.f_frsize < 16 << 20:
        raise BadInput(f"--out {out}: only {st.f_bavail * st.f_frsize // 1024} KiB free on that disk (16 MiB needed)")
    return out


def cmd_export(args: argparse.Namespace) -> int:
    """`fleetctl export RUN_DIR --mcap`: fleet.mcap (and report.html) rebuilt from an older run's telemetry.csv."""
    from fleetctl.recording.views import export_run

    if not args.mcap:
        raise BadInput("export: say what to export (--mcap)")
    if not FsPath(args.run_dir).is_dir():
        raise BadInput(f"{args.run_dir}: not a folder")
    mcap, page = export_run(FsPath(args.run_dir), args.mission)
    print(f"export: {mcap}, {page}")
    return EXIT_OK


def cmd_import(args: argparse.Namespace) -> int:
    """`fleetctl import FILE --out mission.yaml`: an editable mission from a QGC .plan, a
    .waypoints, a GeoJSON or a KML file (missionfile/planfiles.py; docs/operating-area.md)."""
    from missionfile.planfiles import PlanFileError, mission_yaml, read_plan_file
    from missionfile.schema import NAME_RE

    out = FsPath(args.out)
    name = args.name or out.stem
    if not NAME_RE.match(name):
        raise BadInput(f"--name: {name[:40]!r}: use 1-64 letters, digits, '_', '.', '-' starting with a letter or digit")
    if not 1 <= args.count <= 1000:
        raise BadInput(f"--count: must be in 1..1000, got {args.count}")
    try:
        plan = read_plan_file(args.file)
        text = mission_yaml(plan, name, args.count, FsPath(args.file).name)
    except PlanFileError as exc:
        raise BadInput(f"{args.file}: {exc}") from None
    try:
        out.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise BadInput(f"--out {out}: {exc.strerror or exc}") from None
    load_checked(str(out))  # what was written reads back as a mission
    for note in plan.notes:
        print(f"note: {note}")
    print(f"import: {out}: {len(plan.points_deg)} waypoints, keep_in {'yes' if plan.keep_in_deg else 'no'}, "
          f"{len(plan.keep_out_deg)} keep_out; check it with `fleetctl check {out}`")
    return EXIT_OK


def cmd_export_plan(args: argparse.Namespace) -> int:
    """`fleetctl export-plan M.yaml --out M.plan`: the mission's path and area for QGroundControl."""
    import json

    from missionfile.geo import to_deg
    from missionfile.planfiles import plan_json

    mission = load_checked(args.mission)
    path = feasibility(mission, allow_infeasible=True, area=False)[0]
    if mission.path.kind == "waypoints":
        pts: Any = mission.path.points_m
    elif mission.path.kind == "course":
        raise BadInput(f"{args.mission}: path: a course has no waypoints to export")
    else:  # a line, arc or polynomial as waypoints every EXPORT_STEP_M along it
        import numpy as np

        s = np.linspace(0.0, path.length_m, max(2, int(np.ceil(path.length_m / 5.0)) + 1))
        pts = np.asarray(path.position(s), float)
    h = mission.home
    a = mission.area
    doc = plan_json([tuple(p) for p in to_deg(pts, h.lat, h.lon, h.alt_m)], (h.lat, h.lon, h.alt_m),
                    a.keep_in_deg if a else (), a.keep_out_deg if a else (), mission.guidance.speed_mps)
    try:
        FsPath(args.out).write_text(json.dumps(doc, indent=4) + "\n", encoding="utf-8")
    except OSError as exc:
        raise BadInput(f"--out {args.out}: {exc.strerror or exc}") from None
    print(f"export-plan: {args.out}: {len(doc['mission']['items'])} waypoints, {len(doc['geoFence']['polygons'])} fence polygons")
    return EXIT_OK


def cmd_check_path(args: argparse.Namespace) -> int:
    mission = load_checked(args.mission)
    path, feas = feasibility(mission, allow_infeasible=True, area=False)
    print(f"mission:              {mission.name} ({mission.source})")
    for note in mission.path.notes:
        print(f"path file:            {note}")
    if path.kind == "course":  # no path: its "length" would be the horizon the simulator draws the course to
        print(f"path:                 course {math.degrees(mission.path.course_rad) % 360:.1f}° (no path to follow: "
              f"measured against the line from the start centre)")
    else:
        print(f"path:                 {path.kind}, length {path.length_m:.2f} m")
    print(f"max path curvature:   {feas.max_curvature_per_m:.4f} 1/m")
    print(f"boat max curvature:   {feas.boat_max_curvature_per_m:.4f} 1/m (r_max / u*, boat {feas.boat_id}: the least manoeuvrable)")
    print(f"formation radius L:   {feas.formation_radius_m:.2f} m ({mission.count} boats, d_eq {mission.swarm.d_eq_m:.2f} m)")
    print(f"fleet curvature limit: {feas.limit_per_m:.4f} 1/m")
    print(f"verdict:              {'feasible' if feas.feasible else 'INFEASIBLE'}")
    safe = True
    if not getattr(args, "path_only", False):
        safe = _print_formation(mission)
        safe = _print_area(mission, path) and safe
    return EXIT_OK if feas.feasible and safe else EXIT_BAD_INPUT


def _print_area(mission: Mission, path) -> bool:
    """The operating area's check (fleetctl/guidance/area_check.py), printed; False when it fails."""
    from fleetctl.guidance.area_check import check_area

    c = check_area(mission, path)
    if c is None:
        return True
    a = mission.area
    assert a is not None
    print(f"operating area:       keep_in {'yes' if a.keep_in_m else 'none'}, {len(a.keep_out_m)} keep_out, margin {a.margin_m:g} m")
    print(f"formation footprint:  {c.footprint_m:.2f} m ({c.footprint_source})")
    print(f"area clearance:       path {c.path_clearance_m:+.2f} m, starts {c.start_clearance_m:+.2f} m")
    if c.problem:
        print(f"{mission.source}: area: {c.problem}")
    return c.ok


def _print_formation(mission: Mission) -> bool:
    """The formation-safety analysis (fleetctl.guidance.formation, docs/formation-safety.md),
    printed; a linear limit cycle is then measured in a short batch of seeded runs. False when
    the combination cannot be safe."""
    from fleetctl.guidance.formation import check_formation
    from fleetctl.sim.batch import simulate

    c = check_formation(mission)
    two_eta = 2 * mission.swarm.eta_m
    models = sorted({mission.boat(i).model for i in range(1, mission.count + 1)})
    print(f"swarm law:            {c.law} ({mission.count} boats, boat model {', '.join(models)})")
    print(f"equilibrium spacing:  {c.spacing_min_m:.2f} m nearest pair, margin {c.spacing_margin_m:+.2f} m to 2η = {two_eta:.2f} m")
    print(f"formation stiffness:  λmax {c.stiffness_max_ps:.3f} 1/s against each boat's loops (slowest boat {c.slowest_boat}: "
          f"{c.boat_bandwidth_rps:.2f} rad/s bandwidth)")
    print(f"closed loop:          rightmost pole {c.growth_ps:+.3f} 1/s, least damping ζ {c.damping:.2f}")
    verdict, safe = c.verdict, c.safe
    if c.verdict == "limit cycle":
        # the linear analysis says the formation oscillates; how far is for the real boat to say
        r = simulate(mission, 8, record=False, information="full")
        entries = int(r.collisions.sum())
        d_min = float(r.min_pair_distance_m.min())
        safe = entries == 0
        verdict = f"limit cycle, {'bounded' if safe else 'ENTERS 2η'}: {entries} entries, min distance {d_min:.2f} m in 8 seeded runs"
    print(f"formation verdict:    {verdict} (slowest boat {c.slowest_boat})")
    _print_gathering(mission)
    if not safe:
        print(
            f"{mission.source}: swarm: the {c.law} law cannot keep {mission.count} boats of this model out of 2η "
            f"({c.verdict}); use swarm.law: lattice (docs/formation-safety.md)"
        )
    return safe


def _print_gathering(mission: Mission) -> None:
    """The compact equilibrium's radius and whether every start gathers (fleetctl.guidance.gathering)."""
    from fleetctl.guidance.gathering import DISC_RADII_M, LINE_GAPS_M, check_gathering

    g = check_gathering(mission)
    if g is None:
        return
    print(f"compact equilibrium:  radius {g.compact_radius_m:.2f} m ({g.count} boats); reached {g.radius_min_m:.2f}–{g.radius_max_m:.2f} m")
    tried = f"discs {'/'.join(f'{r:g}' for r in DISC_RADII_M)} m, lines {'/'.join(f'{d:g}' for d in LINE_GAPS_M)} m apart"
    if g.every_start:
        print(f"gathering:            every start gathers ({g.gathered}/{g.starts}: {tried})")
    else:
        print(f"gathering:            {g.gathered}/{g.starts} starts gather ({tried}); not: {'; '.join(g.failed)}")


def cmd_simulate(args: argparse.Namespace) -> int:
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from fleetctl.sim.run import run_simulation

    mission = load_checked(args.mission, args.seed)
    feasibility(mission, args.allow_infeasible)
    out = _out_dir(args.out, mission)
    with Progress(
        TextColumn("[bold]simulate[/] {task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"), TimeRemainingColumn(),
        transient=True, disable=not sys.stderr.isatty(),
    ) as bar:
        task = bar.add_task(mission.name, total=1.0)
        outcome = run_simulation(
            mission, out, command="simulate", progress=lambda k, total: bar.update(task, completed=k / max(total, 1)),
            information=args.information, plots=not args.no_plots,
        )
    s = outcome.summary
    from fleetctl.evaluation.metrics import headline

    print(f"{mission.name}: {headline(s)}")
    pngs = "" if args.no_plots else f" {out}/trajectory.png, {out}/profiles.png,"
    print(f"report: {out}/report.html, {out}/summary.json,{pngs} {out}/telemetry.csv, {out}/fleet.mcap")
    for why in outcome.failures:
        print(f"FAILED: {why}", file=sys.stderr)
    return EXIT_FAILED if outcome.failures else EXIT_OK


def cmd_montecarlo(args: argparse.Namespace) -> int:
    """Table I (§IX-A): sets of runs against σd, all in one numpy batch; writes table.json/md/png."""
    import time

    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from fleetctl.recording.table1 import write_table
    from fleetctl.sim.montecarlo import DEFAULT_SIGMAS, run_table

    if args.runs < 1:
        raise BadInput(f"--runs: must be >= 1, got {args.runs}")
    if args.workers is not None and args.workers < 1:
        raise BadInput(f"--workers: must be >= 1, got {args.workers}")
    if args.sigmas is None:
        sigmas = list(DEFAULT_SIGMAS)
    else:
        try:
            sigmas = [float(v) for v in args.sigmas.split(",")]
        except ValueError:
            raise BadInput(f"--sigmas: expected comma-separated numbers like 0.025,0.08, got {args.sigmas!r}") from None
        if not all(0 <= v <= 5 for v in sigmas):
            raise BadInput(f"--sigmas: each sigma_d must be in [0, 5], got {args.sigmas!r}")
        if len({round(v * 1e6) for v in sigmas}) != len(sigmas):
            raise BadInput(f"--sigmas: values must be distinct, got {args.sigmas!r}")
    if args.noise_period is not None and not 0 < args.noise_period <= 10:
        raise BadInput(f"--noise-period: must be in (0, 10] s, got {args.noise_period:g}")
    mission = load_checked(args.mission, args.seed)
    if args.noise_period is not None:
        mission = dataclasses.replace(mission, disturbance=dataclasses.replace(mission.disturbance, noise_period_s=args.noise_period))
    feasibility(mission, args.allow_infeasible)
    out = _out_dir(args.out, mission)
    total = len(sigmas) * args.runs
    t0 = time.perf_counter()
    with Progress(
        TextColumn("[bold]montecarlo[/] {task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
        TimeElapsedColumn(), TimeRemainingColumn(), console=Console(stderr=True), transient=True,
        auto_refresh=False,  # no refresh thread: the pool's workers fork from a single-threaded process
    ) as bar:
        task = bar.add_task(f"{mission.name}: {total} runs", total=1.0)
        table = run_table(
            mission, sigmas, args.runs, progress=lambda share: bar.update(task, completed=share, refresh=True), workers=args.workers
        )
    files = write_table(out, table, mission, command="montecarlo")
    print(f"{mission.name}: {total} runs ({len(sigmas)} sets x {args.runs}) in {time.perf_counter() - t0:.1f} s")
    for r in table.rows:
        print(
            f"  sigma_d {r.sigma_d:<6g} mean {r.mean_collisions:7.3f}  std {r.std_collisions:7.3f}  max {r.max_collisions:4d}  "
            f"share {r.share_with_collision:.3f}  path done {r.share_path_done:.3f}"
        )
    print(f"report: {files['json']}, {files['md']}, {files['png']}")
    return EXIT_OK


def cmd_sweep(args: argparse.Namespace) -> int:
    """`fleetctl sweep`: fleetctl/sim/sweep.py (bad --set or --runs: exit 2)."""
    from fleetctl.sim.sweep_command import SweepInput, run

    try:
        return run(args)
    except SweepInput as exc:
        raise BadInput(str(exc)) from None


def cmd_identify(args: argparse.Namespace) -> int:
    """`fleetctl identify`: fleetctl/identify/command.py (a log without enough in it: exit 2)."""
    from fleetctl.identify.command import IdentifyInput, run

    try:
        return run(args)
    except IdentifyInput as exc:
        raise BadInput(str(exc)) from None


def cmd_mission(args: argparse.Namespace) -> int:
    from fleetctl.validate import check_endpoint, check_name

    if not 0 < args.speedup <= 100:
        raise BadInput(f"--speedup: must be in (0, 100], got {args.speedup:g}")
    if args.epoch is not None and not 0 <= args.epoch < 1e10:
        raise BadInput(f"--epoch: must be a Unix time in [0, 1e10) s, got {args.epoch:g}")
    problems = [check_name(args.fleet, "--fleet") if args.fleet else None]
    problems += [check_endpoint(e, "--zenoh-connect") for e in args.zenoh_connect]
    problems += [check_endpoint(args.zenoh_listen, "--zenoh-listen") if args.zenoh_listen else None]
    for why in problems:
        if why:
            raise BadInput(why)
    from fleetctl.validate import check_transport

    check_transport(listen=[args.zenoh_listen] if args.zenoh_listen else [], connect=args.zenoh_connect,
                    mode="router" if args.zenoh_topology == "router" else "peer", zenoh_config=args.zenoh_config, insecure=args.insecure)
    if args.gcs:
        from comms.mavlink import parse_connection

        try:
            parse_connection(args.gcs)
        except ValueError as exc:
            raise BadInput(f"--gcs: {exc}") from None
    if args.live is not None:
        from fleetctl.recording.live import check_live

        try:
            check_live(args.live)
        except ValueError as exc:
            raise BadInput(f"--live: {exc}") from None
    mission = load_checked(args.mission, args.seed)
    feasibility(mission, args.allow_infeasible)
    _check_keys(mission)
    kind = None
    if args.lockstep:  # first: what lockstep cannot fly at all (--no-launch...) before what a deployment needs
        from fleetctl.ground.lockstep import LockstepSupervisor, check_lockstep

        check_lockstep(mission, args.speedup, launch=not args.no_launch)
        kind = LockstepSupervisor
    _check_command_keys(args, mission)
    layout = _layout(args, mission)
    out = _out_dir(args.out, mission)
    # imported once the input is known good: a bad file is refused before anything heavy loads
    from fleetctl.ground.progress import MissionProgress
    from fleetctl.ground.supervisor import run_mission

    with MissionProgress(mission) as live:
        outcome = run_mission(
            mission, out, speedup=args.speedup, gcs=args.gcs, launch=not args.no_launch, live=args.live,
            zenoh_connect=tuple(args.zenoh_connect), progress=live.update, log=live.log, layout=layout, supervisor=kind,
            plots=not args.no_plots,
        )
    from fleetctl.evaluation.metrics import headline

    s = outcome.summary
    net = s["network"]
    print(
        f"{mission.name}: {headline(s)}, "
        f"network delivered {net.get('delivered', 0)}/{net.get('sent', 0)}, setpoints {s['setpoints']['rate_hz']:.1f} Hz per boat"
        + (" (partial)" if s["partial"] else "")
    )
    pngs = "" if args.no_plots else f", {out}/trajectory.png, {out}/profiles.png, {out}/network.png"
    print(f"report: {out}/summary.json{pngs}, tlogs: {', '.join(s['tlogs'])}")
    for why in outcome.failures:
        print(f"FAILED: {why}", file=sys.stderr)
    if s["partial"]:
        return 130
    return EXIT_FAILED if outcome.failures else EXIT_OK


def _layout(args: argparse.Namespace, mission: Mission):
    """`fleetctl mission`'s process and network layout (fleetctl/ground/launch.py), checked."""
    from fleetctl.ground.launch import Layout, auto_boats_per_process

    if args.boats_per_process == "auto" and getattr(args, "lockstep", False):
        from fleetctl.ground.lockstep import lockstep_boats_per_process

        # faults kill and restart one boat's processes: one boat a process
        k = 1 if mission.faults else lockstep_boats_per_process(mission.count)
    elif args.boats_per_process == "auto":
        k = auto_boats_per_process(mission.count, bool(mission.faults))
    else:
        try:
            k = int(args.boats_per_process)
        except ValueError:
            raise BadInput(f"--boats-per-process: 'auto' or a whole number, got {args.boats_per_process!r}") from None
        if k < 1:
            raise BadInput(f"--boats-per-process: must be >= 1, got {k}")
        if k > 1 and mission.faults:
            raise BadInput("--boats-per-process > 1: faults kill and restart one boat's processes; fly faults with one boat per process")
    fleet = args.fleet or ("default" if args.no_launch else None)  # `fleetctl agent`'s default fleet
    return Layout(k, args.zenoh_topology, args.epoch, fleet, args.zenoh_listen, args.zenoh_config, args.command_keys)


def _fmt(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.3f}"


def _check_keys(mission: Mission) -> None:
    """Every key file the mission names exists, holds a key and is owner-only (exit 2 if not)."""
    from fleetctl.ground.security import check_keys
    from fleetctl.keys import KeyFileError

    try:
        check_keys(mission)
    except KeyFileError as exc:
        raise BadInput(f"{mission.source}: security: {exc}") from None


def _check_command_keys(args: argparse.Namespace, mission: Mission) -> None:
    """Agents started by hand (``--no-launch``) take commands only if the supervisor seals them:
    without `fleetctl pki`'s keyrings or the mission's fleet key, refuse to fly unless ``--insecure``."""
    from fleetctl.ground.security import command_keyrings
    from fleetctl.keys import KeyFileError

    if args.command_keys and not args.no_launch:
        raise BadInput("--command-keys: for --no-launch (agents started by hand, each with its bundle); a launched fleet gets keys of its own")
    if args.command_keys:
        try:
            command_keyrings(args.command_keys, range(1, mission.count + 1))
        except KeyFileError as exc:
            raise BadInput(f"--command-keys: {exc}") from None
    elif args.no_launch and mission.security.fleet_key_file is None and not args.insecure:
        raise BadInput("--no-launch without command keys: anyone on the fleet's network could command the boats; give "
                       "--command-keys DIR (fleetctl pki) or the mission's security.fleet_key_file, or --insecure (docs/security.md)")


def cmd_keys(args: argparse.Namespace) -> int:
    """`fleetctl keys fleet|boats`: new key files, mode 0600; prints their paths, never the keys."""
    from fleetctl.keys import KeyFileError, rotate_keyrings, write_boat_keys, write_fleet_key

    try:
        if args.which == "rotate":  # every boat's keyring in `fleetctl pki`'s folder (the supervisor's and the boat's copy)
            from fleetctl.ground.pki import keyring_copies

            copies = keyring_copies(args.out)
            if not copies:
                raise KeyFileError(f"{args.out}: no supervisor/keys/boat-<i>.keys (a folder of `fleetctl pki`)")
            if not (0 <= args.lead <= 86400 and 0 < args.window <= 86400):
                raise KeyFileError(f"--lead {args.lead:g} / --window {args.window:g}: must be in [0, 86400] / (0, 86400] s")
            rotate_keyrings(copies, lead_s=args.lead, window_s=args.window)
            paths = [p for c in copies for p in c]
        else:
            paths = [write_fleet_key(args.out, overwrite=args.force)] if args.which == "fleet" else write_boat_keys(args.count, args.out, overwrite=args.force)
    except KeyFileError as exc:
        raise BadInput(str(exc)) from None
    for p in paths:
        print(p)
    return EXIT_OK


def cmd_pki(args: argparse.Namespace) -> int:
    """`fleetctl pki DIR --boats N --router tls/HOST:PORT`: the fleet's CA, certificates and Zenoh configurations (fleetctl/ground/pki.py)."""
    from fleetctl.ground.pki import write_pki
    from fleetctl.keys import KeyFileError

    rates: dict[str, float] = {}
    if args.mission:
        m = load_checked(args.mission)
        if args.boats != m.count:
            raise BadInput(f"--boats {args.boats}: {args.mission} has fleet.count {m.count}")
        rates = {"state_rate_hz": m.network.state_rate_hz, "guidance_rate_hz": m.guidance.rate_hz,
                 "supervisor_timeout_s": m.failsafe.supervisor_timeout_s}
    if not 0 < args.speedup <= 100:
        raise BadInput(f"--speedup: must be in (0, 100], got {args.speedup:g}")
    try:
        pki = write_pki(args.dir, args.boats, args.router, fleet=args.fleet, days=args.days, overwrite=args.force, speedup=args.speedup, **rates)
    except (ValueError, KeyFileError) as exc:
        raise BadInput(str(exc)) from None
    print(f"pki: CA {pki.root}/ca.pem (its key {pki.root}/ca.key stays on this host); router {pki.endpoint}")
    for role, path in pki.configs.items():
        print(f"{role}: copy {path.parent}/ to its computer; --zenoh-config {path}")
    return EXIT_OK


def cmd_stop(args: argparse.Namespace) -> int:
    """`fleetctl stop RUN_DIR`: the processes of fleet.json still running, stopped (fleetctl/ground/processes.py)."""
    from fleetctl.ground.processes import stop_fleet

    run = FsPath(args.run)
    try:
        left = stop_fleet(run)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise BadInput(f"{run}: no readable fleet.json ({exc})") from None
    if left:
        raise RunFailed(f"still running: {', '.join(f'{e.role} pid {e.pid}' for e in left)}")
    return EXIT_OK


def cmd_abort(args: argparse.Namespace) -> int:
    """`fleetctl abort RUN_DIR`: every boat (or --boats) to RTL / LOITER / HOLD / disarmed (fleetctl/ground/abort.py)."""
    from fleetctl.ground.abort import OperatorError
    from fleetctl.ground.abort_client import abort_command

    try:
        return abort_command(FsPath(args.run), args.action, args.boats, straight=args.direct)
    except OperatorError as exc:
        raise BadInput(str(exc)) from None


def cmd_rejoin(args: argparse.Namespace) -> int:
    """`fleetctl rejoin RUN_DIR --boat N`: a yielded or aborted boat flies the formation again (fleetctl/ground/abort.py)."""
    from fleetctl.ground.abort import OperatorError
    from fleetctl.ground.abort_client import rejoin_command

    try:
        return rejoin_command(FsPath(args.run), args.boat)
    except OperatorError as exc:
        raise BadInput(str(exc)) from None


def cmd_report(args: argparse.Namespace) -> int:
    """`fleetctl report RUN_DIR`: summary.json and friends rebuilt from telemetry.jsonl / events.jsonl."""
    from fleetctl.ground.flight import rebuild_run_folder

    run = FsPath(args.run)
    if not (run / "telemetry.jsonl").exists():
        raise BadInput(f"{run}: no telemetry.jsonl: not a mission's run folder")
    try:
        outcome = rebuild_run_folder(run)
    except (ValueError, KeyError, TypeError) as exc:  # ConfigError (a ValueError) goes up as itself
        if isinstance(exc, ConfigError):
            raise
        raise BadInput(f"{run}: cannot rebuild from its files: {exc}") from None
    s = outcome.summary
    print(f"{run}: rebuilt from disk: {s['samples_on_disk']} telemetry samples, progress {_fmt(s.get('path_progress'))}, "
          f"collisions {s['collisions']}{' (partial)' if s['partial'] else ''}")
    print(f"report: {run}/summary.json, {run}/telemetry.csv")
    return EXIT_OK


def cmd_plan(args: argparse.Namespace) -> int:
    """`fleetctl plan M.yaml`: the commands of every host of a fleet across computers (fleetctl/ground/plan.py)."""
    from fleetctl.ground.plan import ROUTER_PORT, plan, render
    from fleetctl.validate import check_endpoint

    why = check_endpoint(f"tcp/{args.ground}:{ROUTER_PORT}", "--ground")
    if why:
        raise BadInput(why)
    mission = load_checked(args.mission)
    feasibility(mission, args.allow_infeasible)
    try:
        hosts = plan(mission, args.mission, args.ground, args.hosts, args.out, insecure=args.insecure)
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    print(render(hosts), end="")
    return EXIT_OK


def cmd_schema(args: argparse.Namespace) -> int:
    """`fleetctl schema`: every declared mission key (missionfile.fields), as a table, JSON, or into the doc."""
    import json

    from missionfile.fields import markdown, rows, sync_doc
    from missionfile.schema import KEY_SECTIONS

    if args.write_doc:
        doc = FsPath(args.write_doc)
        text = doc.read_text(encoding="utf-8")
        try:
            new = sync_doc(text, KEY_SECTIONS)
        except ValueError as exc:
            raise BadInput(f"{doc}: {exc}") from None
        if new != text:
            doc.write_text(new, encoding="utf-8")
        print(f"{doc}: {'updated' if new != text else 'already current'}")
        return EXIT_OK
    if args.json:
        print(json.dumps({name: rows(cls) for name, cls in KEY_SECTIONS}, indent=1, ensure_ascii=False))
        return EXIT_OK
    for name, cls in KEY_SECTIONS:
        print(f"## {name}\n\n{markdown(cls)}\n")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fleetctl", description="Swarm-based path following for cooperative USVs.")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="full-information in-process simulation of a mission")
    s.add_argument("mission", help="mission YAML file")
    s.add_argument("--out", help="run folder (default runs/<name>-<timestamp>/)")
    s.add_argument("--seed", type=int, help="override the mission's seed")
    s.add_argument("--allow-infeasible", action="store_true", help="fly a path above the fleet's curvature limit")
    s.add_argument("--no-plots", action="store_true",
                   help="no trajectory/profiles PNGs (seconds sooner); the same seed draws them when run again without it")
    s.add_argument("--information", choices=("auto", "full", "own"), default="auto",
                   help="full information, each boat's own view (as its agent), or auto: own views when network: loses or delays anything")
    s.set_defaults(func=cmd_simulate)

    m = sub.add_parser("mission", help="fly a mission over MAVLink and Zenoh: one emulator and one agent process per boat")
    m.add_argument("mission", help="mission YAML file")
    m.add_argument("--out", help="run folder (default runs/<name>-<timestamp>/)")
    m.add_argument("--speedup", type=float, default=1.0, help="emulated time runs F times faster than the wall clock")
    m.add_argument("--gcs", metavar="CONN", help="also push every boat's MAVLink to this ground-station endpoint (udpout:HOST:PORT)")
    m.add_argument("--live", nargs="?", const="127.0.0.1:8765", metavar="HOST:PORT",
                   help="serve the fleet live to Foxglove over its WebSocket protocol (default 127.0.0.1:8765; docs/visualisation.md)")
    m.add_argument("--no-launch", action="store_true", help="launch nothing: supervise agents and autopilots running elsewhere")
    m.add_argument("--zenoh-connect", action="append", default=[], metavar="ENDPOINT", help="Zenoh endpoint to connect to (repeatable)")
    m.add_argument("--zenoh-listen", metavar="ENDPOINT", help="the supervisor's Zenoh endpoint (default: a free loopback port)")
    m.add_argument("--zenoh-config", metavar="JSON5", help="the supervisor's Zenoh configuration (file): `fleetctl pki`'s "
                   "supervisor/supervisor.json5, mutual TLS to the fleet's router (docs/security.md)")
    m.add_argument("--insecure", action="store_true", help="allow plain tcp/ or udp/ beyond this machine, and --no-launch "
                   "without command keys (anyone on the network can then command the boats)")
    m.add_argument("--command-keys", metavar="DIR", help="every boat's keyring of the supervisor protocol, DIR/boat-<i>.keys "
                   "(`fleetctl pki`'s supervisor/keys/; each boat holds its own only; re-read when rotated)")
    m.add_argument("--boats-per-process", default="auto", metavar="K",
                   help="K boats' emulators in one process and their agents in another (default auto: 1 up to 16 boats "
                        "or with faults, else the fleet in 4 groups; in --lockstep the fleet in one group up to 4 boats, "
                        "else one group per core; docs/benchmarks.md)")
    m.add_argument("--zenoh-topology", choices=("auto", "mesh", "router"), default="auto",
                   help="agents as peers in a full mesh, or clients of the supervisor's router (auto: router above 16 agent processes)")
    m.add_argument("--fleet", help="fleet name in the key expressions (default: <mission>-<pid>; 'default' with --no-launch)")
    m.add_argument("--epoch", type=float, help="fleet clock zero, Unix s (default: now; 0 with --no-launch, as `fleetctl agent`)")
    m.add_argument("--seed", type=int, help="override the mission's seed")
    m.add_argument("--allow-infeasible", action="store_true", help="fly a path above the fleet's curvature limit")
    m.add_argument("--lockstep", action="store_true",
                   help="fleet time driven by the supervisor, one guidance period a step, as fast as the machine allows: "
                        "the same mission and seed fly the same flight whatever the load (docs/architecture.md, \"The clock\")")
    m.add_argument("--no-plots", action="store_true",
                   help="no trajectory/profiles/network PNGs at the end (seconds sooner); `fleetctl report RUN_DIR` draws them later")
    m.set_defaults(func=cmd_mission)

    from fleetctl.onboard.cli import add_agent_parser

    add_agent_parser(sub)

    pl = sub.add_parser("plan", help="print, host by host, the exact commands of a fleet across computers (docs/deployment.md)")
    pl.add_argument("mission", help="mission YAML file (the same file on every host)")
    pl.add_argument("--ground", default="127.0.0.1", metavar="ADDR",
                    help="the ground host's address on the boats' network: the router and the supervisor (default 127.0.0.1: one computer)")
    pl.add_argument("--hosts", nargs="+", metavar="NAME=ID,ID", help="boats sharing a computer (default: one computer per boat)")
    pl.add_argument("--out", help="the supervisor's run folder (default runs/<mission name>)")
    pl.add_argument("--allow-infeasible", action="store_true", help="plan a path above the fleet's curvature limit")
    pl.add_argument("--insecure", action="store_true", help="the plain tcp/, key-less plan of a bench nobody else can reach "
                    "(default: mutual TLS, access control and keys from `fleetctl pki`; docs/security.md)")
    pl.set_defaults(func=cmd_plan)

    k = sub.add_parser("keys", help="generate key files (mode 0600): the fleet state key, or per-boat MAVLink signing keys; "
                       "or rotate every boat's command keys in a folder of `fleetctl pki`")
    k.add_argument("which", choices=("fleet", "boats", "rotate"),
                   help="fleet: DIR/fleet.key; boats: DIR/boat_1.key .. boat_N.key; rotate: a new key id for every boat in DIR (fleetctl pki)")
    k.add_argument("--lead", type=float, default=60.0, metavar="S",
                   help="rotate: the new keys seal from S s from now (time to copy boat-<i>/command.keys to each boat; default 60)")
    k.add_argument("--window", type=float, default=30.0, metavar="S",
                   help="rotate: the old keys are accepted S s after the switch, then refused (default 30)")
    k.add_argument("--out", required=True, metavar="DIR", help="folder for the key files (created with mode 0700)")
    k.add_argument("--count", type=int, default=1, help="boats: how many (ids 1..N)")
    k.add_argument("--force", action="store_true", help="replace existing key files")
    k.set_defaults(func=cmd_keys)

    pk = sub.add_parser("pki", help="the fleet's certificate authority, a certificate and a Zenoh configuration per role "
                        "(router, supervisor, boat-<i>): mutual TLS and the router's access control (docs/security.md)")
    pk.add_argument("dir", metavar="DIR", help="folder for the CA (its key stays here) and one bundle folder per role")
    pk.add_argument("--boats", type=int, required=True, metavar="N", help="boats 1..N")
    pk.add_argument("--router", required=True, metavar="ENDPOINT", help="the router as the boats dial it: tls/HOST:PORT (HOST in its certificate)")
    pk.add_argument("--fleet", default="default", help="fleet name in the key expressions the router allows (default: default, as --no-launch)")
    pk.add_argument("--mission", metavar="FILE", help="size the router's rate limits from this mission (state and guidance rates, dead-man)")
    pk.add_argument("--days", type=int, default=365, help="certificates valid this many days (default 365)")
    pk.add_argument("--speedup", type=float, default=1.0, help="a bench flying F times real time: the router's rate limits × F")
    pk.add_argument("--force", action="store_true", help="replace existing files")
    pk.set_defaults(func=cmd_pki)

    x = sub.add_parser("export", help="rebuild a run folder's fleet.mcap and report.html from its telemetry.csv")
    x.add_argument("run_dir", metavar="RUN_DIR", help="a run folder (summary.json, telemetry.csv)")
    x.add_argument("--mcap", action="store_true", help="write RUN_DIR/fleet.mcap (Foxglove, docs/visualisation.md)")
    x.add_argument("--mission", metavar="FILE", help="the mission file (default: summary.json's mission_file)")
    x.set_defaults(func=cmd_export)

    st = sub.add_parser("stop", help="stop what is left of a fleet (its supervisor gone): every process named in RUN_DIR/fleet.json")
    st.add_argument("run", metavar="RUN_DIR", help="the mission's run folder")
    st.set_defaults(func=cmd_stop)

    ab = sub.add_parser("abort", help="stop a flying fleet: every boat (or --boats) to RTL, LOITER, HOLD or disarmed, "
                        "through its supervisor (or straight to the boats with the fleet key); the supervisor exits 1")
    ab.add_argument("run", metavar="RUN_DIR", help="the mission's run folder (fleet.json)")
    ab.add_argument("--action", choices=("rtl", "loiter", "hold", "disarm"), help="default: the mission's failsafe.action (loiter)")
    ab.add_argument("--boats", metavar="LIST", help="boat ids, e.g. 1,3-4 (default: every boat)")
    ab.add_argument("--direct", action="store_true", help="straight to the boats with the mission's security.fleet_key_file, "
                    "even if a supervisor answers (it is also the way when none does)")
    ab.set_defaults(func=cmd_abort)

    rj = sub.add_parser("rejoin", help="let a boat its agent yielded (pilot, autopilot failsafe) or an abort stopped fly the "
                        "formation again; refused while it is disarmed or in a mode its pilot chose")
    rj.add_argument("run", metavar="RUN_DIR", help="the mission's run folder (fleet.json)")
    rj.add_argument("--boat", type=int, required=True, metavar="N")
    rj.set_defaults(func=cmd_rejoin)

    rp = sub.add_parser("report", help="rebuild summary.json, telemetry.csv and the plots of a mission from what is on disk")
    rp.add_argument("run", metavar="RUN_DIR", help="the mission's run folder (telemetry.jsonl, events.jsonl, fleet.json)")
    rp.set_defaults(func=cmd_report)

    for name in ("check-path", "check"):
        c = sub.add_parser(
            name, help="before sailing: the path's curvature against the fleet's limit, and the formation's safety "
            "(equilibrium spacing, stiffness against the boat's loops, verdict); exit 2 when either cannot be met"
        )
        c.add_argument("mission", help="mission YAML file")
        c.add_argument("--path-only", action="store_true", help="only the curvature check of §VIII")
        c.set_defaults(func=cmd_check_path)

    sc = sub.add_parser("schema", help="every mission key: default, unit, bounds, meaning, source (docs/mission-file.md)")
    sc.add_argument("--json", action="store_true", help="as JSON, section by section")
    sc.add_argument("--write-doc", metavar="FILE", help="rewrite the generated key tables of FILE (docs/mission-file.md)")
    sc.set_defaults(func=cmd_schema)

    im = sub.add_parser("import", help="an editable mission from a QGC .plan, .waypoints (QGC WPL 110), GeoJSON or KML file")
    im.add_argument("file", metavar="FILE", help="the plan file")
    im.add_argument("--out", required=True, metavar="MISSION_YAML", help="the mission file to write")
    im.add_argument("--count", type=int, default=5, help="fleet.count of the mission (default 5)")
    im.add_argument("--name", help="the mission's name (default: the output file's stem)")
    im.set_defaults(func=cmd_import)

    ep = sub.add_parser("export-plan", help="the mission's path and operating area as a QGroundControl .plan")
    ep.add_argument("mission", help="mission YAML file")
    ep.add_argument("--out", required=True, metavar="PLAN", help="the .plan file to write")
    ep.set_defaults(func=cmd_export_plan)

    mc = sub.add_parser("montecarlo", help="the paper's Table I: collisions per run against sigma_d, many runs at once")
    mc.add_argument("mission", help="mission YAML file (e.g. configs/paper/table1_montecarlo.yaml)")
    mc.add_argument("--runs", type=int, default=1000, help="runs per sigma_d set (default 1000, as the paper)")
    mc.add_argument("--sigmas", help="comma-separated sigma_d sets (default 0.025,0.08,0.14,0.2,0.25)")
    mc.add_argument("--seed", type=int, help="override the mission's seed")
    mc.add_argument("--noise-period", type=float, help="override disturbance.noise_period_s (sensitivity studies)")
    mc.add_argument("--out", help="output folder (default runs/<name>-<timestamp>/)")
    mc.add_argument("--allow-infeasible", action="store_true", help="fly a path above the fleet's curvature limit")
    mc.add_argument("--workers", type=int, help="processes (default: every local core; 1: no pool)")
    mc.set_defaults(func=cmd_montecarlo)

    sw = sub.add_parser("sweep", help="Monte Carlo over a grid of mission keys: N seeded runs per cell, every local core")
    from fleetctl.sim.sweep_command import add_arguments as sweep_arguments

    sweep_arguments(sw)
    sw.set_defaults(func=cmd_sweep)

    idf = sub.add_parser("identify", help="your boat's speed and heading loops from its logs (tlog, DataFlash .bin), "
                         "or --plan: the manoeuvre to fly for it (docs/identification.md)")
    from fleetctl.identify.command import add_arguments as identify_arguments

    identify_arguments(idf)
    idf.set_defaults(func=cmd_identify)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["agent"]:  # the onboard room: nothing of the ground's is imported
        from fleetctl.onboard.cli import main as agent_main

        return agent_main(argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    return run_guarded(lambda: args.func(args))


if __name__ == "__main__":
    sys.exit(main())
