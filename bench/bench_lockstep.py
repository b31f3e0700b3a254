"""`fleetctl mission --lockstep`: steps per second and speedup by fleet size.

    .venv/bin/python bench/bench_lockstep.py [--sizes 4,8,16] [--layout auto] [--json OUT.json]

Flies configs/paper/exp2_path_following.yaml in lockstep with ``fleet.count`` = n (the start disc
grown as √(n/4) so the random start still places the boats apart; ``--allow-infeasible``: the
bigger formation's curvature limit is below the path's) and reports, per n: the
steps per wall second and the speedup (fleet time over the wall time of the steps: the
supervisor's own figures, summary.json ``lockstep``), the CPU the fleet's processes used per
step of the flight (from the go to the end, the supervisor's included: what the machine had to
do, however busy it was) and to start (imports, Zenoh, readiness), the wall time of the command, the
flight's figures, and the load average before the flight (other programs share the cores: the
speedup falls with it, the flight does not change).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml
from _fleetrun import REPO, ProcSampler, loadavg

EXP2 = REPO / "configs/paper/exp2_path_following.yaml"


def mission(tmp: Path, n: int) -> Path:
    raw = yaml.safe_load(EXP2.read_text())
    raw["name"] = f"lockstep-exp2-{n}"
    raw["fleet"]["count"] = n
    raw["fleet"]["start"]["radius_m"] = round(raw["fleet"]["start"]["radius_m"] * math.sqrt(n / 4), 1)
    f = tmp / f"exp2_{n}.yaml"
    f.write_text(yaml.safe_dump(raw, sort_keys=False))
    return f


def fly_lockstep(f: Path, out: Path, layout: str) -> tuple[dict, float, float]:
    """Fly ``f`` in lockstep; (summary, CPU s of every process from the go to the end, the same
    before the go: start-up, imports, readiness), sampled every 0.2 s."""
    p = subprocess.Popen([sys.executable, "-m", "fleetctl", "mission", str(f), "--out", str(out), "--lockstep",
                          "--boats-per-process", layout, "--allow-infeasible"],
                         cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    sampler = ProcSampler(p.pid)
    at_go = None
    while p.poll() is None:
        sampler.sample()
        if at_go is None and (out / "events.jsonl").exists() and '"go"' in (out / "events.jsonl").read_text():
            at_go = sampler.children_cpu_s + sampler.root_cpu_s
        time.sleep(0.2)
    tail = p.communicate()[0][-1500:]
    if not (out / "summary.json").exists():
        raise RuntimeError(f"no summary from {f}: {tail}")
    total = sampler.children_cpu_s + sampler.root_cpu_s
    return json.loads((out / "summary.json").read_text()), total - (at_go or 0.0), at_go or 0.0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="4,8,16")
    ap.add_argument("--layout", default="auto", help="--boats-per-process of the flights")
    ap.add_argument("--json")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        for n in (int(v) for v in args.sizes.split(",")):
            load = loadavg()
            t0 = time.perf_counter()
            s, cpu_flight, cpu_start = fly_lockstep(mission(tmp, n), tmp / f"run{n}", args.layout)
            wall = time.perf_counter() - t0
            ls = s["lockstep"]
            flight_steps = round(s["duration_s"] / ls["step_s"])
            rows.append({
                "n": n, "steps": ls["steps"], "steps_per_s": ls["steps_per_wall_s"], "speedup": ls["speedup"],
                "cpu_ms_per_step": round(1000 * cpu_flight / max(flight_steps, 1), 1), "start_cpu_s": round(cpu_start, 1),
                "wall_s": round(wall, 1), "load_before": load,
                "collisions": s["collisions"], "cross_track_rms_m": s["centroid_cross_track_rms_m"],
                "min_distance_m": s["min_pair_distance_m"], "failures": s["failures"],
            })
            r = rows[-1]
            print(f"| {n} | {r['steps_per_s']} | {r['speedup']}× | {r['cpu_ms_per_step']} | {r['start_cpu_s']} | {r['wall_s']} | "
                  f"{r['cross_track_rms_m']} | {r['min_distance_m']} | {r['collisions']} | {load:.1f} |", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
