"""Benchmark of the Table I Monte Carlo (paper §IX-A): one batch against a plain per-run loop.

    .venv/bin/python bench/bench_montecarlo.py [--runs 1000] [--loop-runs 50] [--out runs/bench-montecarlo.json]

Measures, in one process and one sitting (so that ratios share the machine's load):
1. the full table: 5 sets × ``--runs`` runs of 4 boats over the whole path, through
   ``fleetctl.sim.montecarlo.run_table`` (sets × runs in one batch dimension);
2. the same runs through a plain per-run loop, ``batch.simulate(mission, 1, run_seeds=[seed_b], ...)``
   (the same function, a batch of one), on ``--loop-runs`` runs spread over the five sets and
   extrapolated per run; the loop's collisions are checked equal to the batch's;
3. runs/s against batch size B (the first B runs of the plan, whole path);
4. runs/s against fleet size n = 4, 8, 16, 32 (the same protocol, σd = 0.14, start disc scaled
   so the boats fit, one batch of the Monte Carlo's chunk size 4096/n runs);
5. peak memory: tracemalloc peak of one batch.simulate call against B (the per-step temporaries
   dominate; record=False keeps nothing per step), and the process's max RSS.
The load average (other engineers share this 2-core machine) is recorded with every figure.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import resource
import sys
import time
import tracemalloc
from pathlib import Path as FsPath

import numpy as np

REPO = FsPath(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from fleetctl.sim.batch import simulate  # noqa: E402
from fleetctl.sim.montecarlo import DEFAULT_SIGMAS, plan, protocol_mission, run_table  # noqa: E402
from missionfile import load_mission  # noqa: E402

CONFIG = REPO / "configs" / "paper" / "table1_montecarlo.yaml"


def load() -> float:
    return round(os.getloadavg()[0], 2)


def run_plan(mission, p, lo: int, hi: int):
    return simulate(
        mission, hi - lo, run_seeds=p.run_seeds[lo:hi], current_ne_mps=p.current_ne_mps[lo:hi],
        position_sigma_m=p.sigma_d[lo:hi], record=False,
    )


def bench_full_table(mission, runs: int) -> dict:
    l0 = load()
    t0 = time.perf_counter()
    table = run_table(mission, DEFAULT_SIGMAS, runs)
    wall = time.perf_counter() - t0
    return {
        "runs": runs * len(DEFAULT_SIGMAS), "wall_s": round(wall, 2), "runs_per_s": round(runs * len(DEFAULT_SIGMAS) / wall, 1),
        "chunk_runs": table.chunk_runs, "load_before": l0, "load_after": load(),
        "rows": [dataclasses.asdict(r) for r in table.rows], "collisions": table.collisions,
    }


def bench_loop(mission, runs: int, loop_runs: int, full: dict) -> dict:
    """Per-run loop on ``loop_runs`` runs spread evenly over the sets (the first runs of each)."""
    m = protocol_mission(mission)
    p = plan(m, DEFAULT_SIGMAS, runs)
    per_set = max(1, loop_runs // len(DEFAULT_SIGMAS))
    idx = np.concatenate([k * runs + np.arange(min(per_set, runs)) for k in range(len(DEFAULT_SIGMAS))])
    l0 = load()
    t0 = time.perf_counter()
    got = [int(run_plan(m, p, b, b + 1).collisions[0]) for b in idx]
    wall = time.perf_counter() - t0
    expected = full["collisions"].reshape(-1)[idx]
    per_run_loop = wall / len(idx)
    per_run_batch = full["wall_s"] / full["runs"]
    return {
        "loop_runs": int(len(idx)), "loop_wall_s": round(wall, 2), "loop_s_per_run": round(per_run_loop, 4),
        "loop_extrapolated_full_table_s": round(per_run_loop * full["runs"], 1),
        "batch_s_per_run": round(per_run_batch, 5), "speedup": round(per_run_loop / per_run_batch, 1),
        "loop_equals_batch": bool(np.array_equal(np.array(got), expected)), "load_before": l0, "load_after": load(),
    }


def bench_batch_sizes(mission, sizes: list[int]) -> list[dict]:
    m = protocol_mission(mission)
    p = plan(m, DEFAULT_SIGMAS, max(sizes) // len(DEFAULT_SIGMAS) + 1)
    # interleave the sets so that every batch size mixes calm and rough seas like the table
    order = np.argsort(np.arange(len(p.run_seeds)) % (len(p.run_seeds) // len(DEFAULT_SIGMAS)), kind="stable")
    p = dataclasses.replace(p, run_seeds=p.run_seeds[order], current_ne_mps=p.current_ne_mps[order], sigma_d=p.sigma_d[order])
    out = []
    for B in sizes:
        l0 = load()
        t0 = time.perf_counter()
        r = run_plan(m, p, 0, B)
        wall = time.perf_counter() - t0
        # run_s_per_s: emulated run-seconds stepped per wall second (a batch steps every run until
        # its slowest is done, so this separates per-step throughput from straggler effects)
        out.append({
            "B": B, "wall_s": round(wall, 2), "runs_per_s": round(B / wall, 1), "sim_s": r.duration_s,
            "run_s_per_s": round(B * r.duration_s / wall), "load": l0,
        })
        print(f"  B={B:5d}: {wall:6.2f} s, {B / wall:7.1f} runs/s (load {l0})", file=sys.stderr)
    return out


def fleet_mission(mission, n: int):
    st = dataclasses.replace(mission.start, radius_m=15.0 * math.sqrt(n / 4))  # same density as 4 boats in 15 m
    return dataclasses.replace(mission, count=n, start=st)


def bench_fleet_sizes(mission, sizes: list[int], runs: int | None) -> list[dict]:
    """runs/s for n boats, σd = 0.14, one batch of the Monte Carlo's default chunk (or ``runs``)."""
    out = []
    for n in sizes:
        m = protocol_mission(fleet_mission(mission, n))
        runs_n = runs or max(1, 4096 // m.count)  # the chunk size these figures were first measured with
        p = plan(m, [0.14], runs_n)
        l0 = load()
        t0 = time.perf_counter()
        r = run_plan(m, p, 0, runs_n)
        wall = time.perf_counter() - t0
        out.append({
            "n": n, "B": runs_n, "wall_s": round(wall, 2), "runs_per_s": round(runs_n / wall, 2),
            "boat_steps_per_s": round(runs_n * n * r.duration_s / m.vehicle.physics_dt_s / wall), "sim_s": r.duration_s,
            "share_done": float(np.mean(np.isfinite(r.done_s))), "load": l0,
        })
        print(f"  n={n:3d}: {wall:6.2f} s for {runs_n} runs ({r.duration_s:.0f} s each), {runs_n / wall:6.2f} runs/s", file=sys.stderr)
    return out


def bench_memory(mission, sizes: list[int], fleet: list[int]) -> list[dict]:
    """tracemalloc peak of one simulate call (8 s of emulated time: the steady per-step peak)."""
    out = []
    for n in fleet:
        for B in sizes:
            m = protocol_mission(dataclasses.replace(fleet_mission(mission, n), duration_s=8.0))
            p = plan(m, [0.14], B)
            tracemalloc.start()
            run_plan(m, p, 0, B)
            _, peak = tracemalloc.get_traced_memory()
            tracemalloc.stop()
            out.append({"n": n, "B": B, "peak_MiB": round(peak / 2**20, 1), "bytes_per_run": int(peak / B)})
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000, help="runs per set for the full table")
    ap.add_argument("--loop-runs", type=int, default=50, help="runs of the per-run loop (extrapolated)")
    ap.add_argument("--fleet-runs", type=int, default=None, help="runs per fleet size (default: one Monte Carlo chunk, 4096/n)")
    ap.add_argument("--out", default=str(REPO / "runs" / "bench-montecarlo.json"))
    args = ap.parse_args()
    mission = load_mission(CONFIG)
    res: dict = {"config": str(CONFIG.relative_to(REPO)), "cpus": os.cpu_count(), "argv": sys.argv}
    print("full table ...", file=sys.stderr)
    full = bench_full_table(mission, args.runs)
    print(f"  {full['runs']} runs in {full['wall_s']} s ({full['runs_per_s']} runs/s, load {full['load_before']})", file=sys.stderr)
    print("per-run loop ...", file=sys.stderr)
    res["loop"] = bench_loop(mission, args.runs, args.loop_runs, full)
    print(f"  {res['loop']}", file=sys.stderr)
    full["collisions"] = None  # not for the JSON
    res["full_table"] = {k: v for k, v in full.items() if k != "collisions"}
    print("batch sizes ...", file=sys.stderr)
    total = args.runs * len(DEFAULT_SIGMAS)
    res["batch_sizes"] = bench_batch_sizes(mission, [B for B in (1, 10, 100, 500, 1000, 2000, 5000) if B <= total])
    print("fleet sizes ...", file=sys.stderr)
    res["fleet_sizes"] = bench_fleet_sizes(mission, [4, 8, 16, 32], args.fleet_runs)
    print("memory ...", file=sys.stderr)
    res["memory"] = bench_memory(mission, [100, 1000, 5000], [4]) + bench_memory(mission, [100], [8, 16, 32])
    res["max_rss_MiB"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    FsPath(args.out).parent.mkdir(parents=True, exist_ok=True)
    FsPath(args.out).write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
