"""HIL flights against the decentralised batch, condition by condition (docs/link-degradation.md).

    .venv/bin/python bench/hil_vs_batch.py [--flights 10] [--speedup 2] [--runs 1000] [--conditions clean dropout30 latency200 burst]
                                           [--out runs/hil-vs-batch]

For each condition: ``--runs`` batch runs of experiment 2 on own views (the seeds of runs
0..N−1 of the mission) and ``--flights`` HIL flights (`fleetctl mission --speedup F --seed S`,
S the seeds of the first batch runs, so each flight starts where its batch run starts). Then
per flight: its centroid cross-track RMS, collisions and closest approach, and whether they fall
inside the batch's 5–95 % band. CPU-heavy (every flight is 4 emulators and 4 agents): run it on
a quiet machine. Writes ``--out``/hil_vs_batch.json and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from fleetctl.sim.batch import run_seeds_for  # noqa: E402
from fleetctl.sim.sweep import Cell, run_sweep  # noqa: E402
from missionfile import parse_mission  # noqa: E402

BASE = REPO / "configs/paper/exp2_path_following.yaml"
CONDITIONS = {
    "clean": {},
    "dropout30": {"dropout": 0.3},
    "latency200": {"latency_ms": 200, "jitter_ms": 50},
    "burst": {"burst": {"p_good_to_bad": 0.05, "p_bad_to_good": 0.3}},
}


def batch_band(network: dict, runs: int) -> dict:
    raw = yaml.safe_load(BASE.read_text())
    raw["network"] = network
    cell = Cell({}, parse_mission(raw, str(BASE)))  # one cell, no swept key
    sw = run_sweep([cell], runs, information="own")
    m = sw.per_run[0]
    band = {k: [float(np.nanpercentile(m[k], 5)), float(np.nanpercentile(m[k], 95))] for k in ("cross_track_rms_m", "min_pair_distance_m")}
    band["collisions_p95"] = float(np.percentile(m["collisions"], 95))
    band["p_collision"] = float(np.mean(m["collisions"] > 0))
    band["seeds"] = run_seeds_for(cell.mission, runs).tolist()
    band["wall_s"] = sw.wall_time_s
    return band


def fly(network: dict, seed: int, speedup: float, out: Path) -> dict:
    raw = yaml.safe_load(BASE.read_text())
    raw["network"] = network
    cfg = out / f"mission_{seed}.yaml"
    cfg.write_text(yaml.safe_dump(raw, sort_keys=False))
    run_dir = out / f"flight_{seed}"
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "fleetctl", "mission", str(cfg), "--speedup", str(speedup), "--seed", str(seed), "--out", str(run_dir)],
                       capture_output=True, text=True, cwd=REPO, timeout=900)
    s = json.loads((run_dir / "summary.json").read_text())
    return {"seed": seed, "exit": r.returncode, "wall_s": round(time.perf_counter() - t0, 1),
            "cross_track_rms_m": s["centroid_cross_track_rms_m"], "collisions": s["collisions"], "min_pair_distance_m": s["min_pair_distance_m"]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=10)
    ap.add_argument("--speedup", type=float, default=2.0)
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--conditions", nargs="*", default=list(CONDITIONS), choices=list(CONDITIONS))
    ap.add_argument("--out", default=str(REPO / "runs" / "hil-vs-batch"))
    args = ap.parse_args()
    root = Path(args.out)
    res: dict = {"speedup": args.speedup, "flights": args.flights, "runs": args.runs, "conditions": {}}
    lines = ["| condition | batch RMS 5–95 % [m] | HIL RMS [m] (flights) | inside | batch P(entry) | HIL flights with an entry |", "|---|---|---|---|---|---|"]
    for name in args.conditions:
        net = CONDITIONS[name]
        out = root / name
        out.mkdir(parents=True, exist_ok=True)
        band = batch_band(net, args.runs)
        flights = [fly(net, int(s), args.speedup, out) for s in band["seeds"][: args.flights]]
        lo, hi = band["cross_track_rms_m"]
        inside = sum(lo <= f["cross_track_rms_m"] <= hi for f in flights if f["cross_track_rms_m"] is not None)
        res["conditions"][name] = {"network": net, "batch": {k: v for k, v in band.items() if k != "seeds"}, "hil": flights, "inside_rms_band": inside}
        rms = ", ".join(f"{f['cross_track_rms_m']:.3f}" for f in flights if f["cross_track_rms_m"] is not None)
        lines.append(f"| {name} | {lo:.3f}–{hi:.3f} | {rms} | {inside} / {len(flights)} | {band['p_collision']:.3f} | {sum(f['collisions'] > 0 for f in flights)} / {len(flights)} |")
        print(lines[-1], file=sys.stderr)
    (root / "hil_vs_batch.json").write_text(json.dumps(res, indent=1) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
