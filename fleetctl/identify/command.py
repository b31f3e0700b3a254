"""`fleetctl identify`: the command line over :mod:`fleetctl.identify` (docs/identification.md).

    fleetctl identify LOG... [--json OUT] [--out vehicle.yaml]
    fleetctl identify --plan DIR [--mission BASE --boat N] [--speeds 0.7,1.0,1.3] [--amplitude-deg 20]
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import asdict
from pathlib import Path

import yaml

__all__ = ["IdentifyInput", "add_arguments", "run"]


class IdentifyInput(ValueError):
    """Bad arguments or a log that cannot be identified from: one line, exit 2."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("logs", nargs="*", metavar="LOG", help="tlogs (both directions) or DataFlash .bin logs of one boat")
    p.add_argument("--json", metavar="OUT", help="write the fit as JSON (speed_bandwidth_rad_s, heading_bandwidth_rad_s, vehicle, ...)")
    p.add_argument("--out", metavar="VEHICLE_YAML", help="write the identified `vehicle:` block as YAML")
    p.add_argument("--sysid", type=int, help="the boat's MAVLink system id in a tlog (default: the one sending GLOBAL_POSITION_INT most)")
    p.add_argument("--plan", metavar="DIR", help="write the manoeuvre to fly (speed steps, heading zig-zag) as mission files in DIR")
    p.add_argument("--mission", metavar="BASE", help="--plan: keep this mission's home, vehicle, security and the boat's vehicles entry")
    p.add_argument("--boat", type=int, default=1, help="--plan: the boat of --mission to fly it (its vehicles[] entry; default 1)")
    p.add_argument("--speeds", help="--plan: speed levels in m/s, comma-separated (default 0.7,1.0,1.3)")
    p.add_argument("--amplitude-deg", type=float, default=20.0, help="--plan: the zig-zag's ± amplitude about the course (default 20)")
    p.add_argument("--course-deg", type=float, default=0.0, help="--plan: the zig-zag's mean course (default 0, North)")


def run(args: argparse.Namespace) -> int:
    if args.plan:
        return _plan(args)
    if not args.logs:
        raise IdentifyInput("identify: give the logs to fit (LOG...) or --plan DIR to write the manoeuvre")
    from .fit import IdentifyError, identify
    from .logs import LogError, read_logs

    try:
        result = identify(read_logs(args.logs, args.sysid))
    except (LogError, IdentifyError) as exc:
        raise IdentifyInput(str(exc)) from None
    vehicle = result.vehicle()
    _print(result, vehicle)
    if args.out:
        _write(Path(args.out), "# fleetctl identify " + " ".join(args.logs) + "\n" + yaml.safe_dump({"vehicle": vehicle}, sort_keys=False))
        print(f"vehicle block: {args.out}")
    if args.json:
        doc = {
            "speed_bandwidth_rad_s": result.speed.bandwidth_rad_s,
            "heading_bandwidth_rad_s": result.heading.bandwidth_rad_s,
            "vehicle": vehicle,
            "speed_loop": asdict(result.speed),
            "heading_loop": asdict(result.heading),
            "max_speed_mps": result.max_speed_mps,
            "max_speed_reached": result.max_speed_reached,
            "max_turn_rate_rps": result.max_turn_rate_rps,
            "max_turn_rate_reached": result.max_turn_rate_reached,
            "steered_s": result.steered_s,
            "segments": result.segments,
            "logs": list(result.sources),
            "notes": list(result.notes),
        }
        _write(Path(args.json), json.dumps(doc, indent=2) + "\n")
        print(f"fit: {args.json}")
    return 0


_UNITS = {"sigma_ps": ("sigma", "1/s"), "omega_n_rps": ("omega_n", "rad/s"), "pole_rps": ("pole", "rad/s"),
          "speed_lag_ps": ("lag a", "1/s"), "heading_lag_ps": ("lag a", "1/s")}


def _params(f) -> str:
    return ", ".join(f"{_UNITS[k][0]} {v:.3f} ± {f.stderr[k]:.3f} {_UNITS[k][1]}" for k, v in f.params.items())


def _print(r, vehicle: dict) -> None:
    print(f"identify: {len(r.sources)} log(s), {r.segments} steered segment(s), {r.steered_s:.1f} s steered")
    for name, f, scale, unit in (("speed", r.speed, 1.0, "m/s"), ("heading", r.heading, 180 / math.pi, "°")):
        print(f"{name + ' loop:':<22}{f.form}: {_params(f)}; -3 dB at {f.bandwidth_rad_s:.3f} rad/s")
        print(f"{'':<22}VAF held-out {100 * f.vaf_held_out:.1f} % (fit {100 * f.vaf_fit:.1f} %), residual RMS "
              f"{scale * f.rms_held_out:.4g} {unit} held-out ({scale * f.rms_fit:.4g} fit); {f.chunks_fit} fit, "
              f"{f.chunks_held_out} held-out chunks; rejected {f.rejected}")
    print(f"speed limit:          {r.max_speed_mps:.2f} m/s " + ("(reached: setpoints above it were not followed)" if r.max_speed_reached
                                                                  else "(not reached: every speed asked was followed; a lower bound)"))
    print(f"turn-rate limit:      {r.max_turn_rate_rps:.3f} rad/s " + ("(reached: the loop asked for faster turns)" if r.max_turn_rate_reached
                                                                         else "(the largest the manoeuvre needed; a lower bound)"))
    for note in r.notes:
        print(f"note: {note}")
    print("vehicle: {" + ", ".join(f"{k}: {v}" for k, v in vehicle.items()) + "}")


def _write(path: Path, text: str) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise IdentifyInput(f"{path}: cannot write: {exc.strerror or exc}") from None


def _plan(args: argparse.Namespace) -> int:
    from missionfile.reader import load_yaml

    from .plan import Manoeuvre, write_plan

    speeds = Manoeuvre.speeds_mps
    if args.speeds:
        try:
            speeds = tuple(float(v) for v in args.speeds.split(","))
        except ValueError:
            raise IdentifyInput(f"--speeds: expected comma-separated m/s like 0.7,1.0,1.3, got {args.speeds!r}") from None
        if not speeds or not all(0 < v <= 20 for v in speeds):
            raise IdentifyInput(f"--speeds: each speed must be in (0, 20] m/s, got {args.speeds!r}")
    if not 2 <= args.amplitude_deg <= 45:
        raise IdentifyInput(f"--amplitude-deg: must be in [2, 45], got {args.amplitude_deg:g}")
    base = None
    if args.mission:
        try:
            base = load_yaml(Path(args.mission).read_text(encoding="utf-8"), args.mission)
        except OSError as exc:
            raise IdentifyInput(f"--mission {args.mission}: cannot read: {exc.strerror or exc}") from None
        if not isinstance(base, dict):
            raise IdentifyInput(f"--mission {args.mission}: not a mission file (a mapping)")
    m = Manoeuvre(speeds_mps=speeds, amplitude_deg=args.amplitude_deg, course_deg=args.course_deg)
    files = write_plan(Path(args.plan), m, base, args.boat)
    print(f"identify --plan: {len(files)} missions, the zig-zag ±{m.amplitude_deg:g}° about {m.course_deg:g}° at "
          + ", ".join(f"{u:g}" for u in speeds) + " m/s; fly each on the boat, then identify from every tlog:")
    for f in files:
        print(f"  fleetctl mission {f}")
    print("  fleetctl identify RUN_1/vehicle_1.tlog RUN_2/vehicle_1.tlog ... --out vehicle.yaml")
    return 0
