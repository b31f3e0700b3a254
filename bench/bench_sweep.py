"""Benchmark of sweeps: Table I on a process pool, the decentralised batch against full information.

    .venv/bin/python bench/bench_sweep.py [--runs 1000] [--dec-runs 1000] [--out runs/bench-sweep.json] [--skip ...]

Measures, in one process and one sitting (ratios share the machine's load; other engineers share
this 2-core machine, so the load average and the CPU seconds are recorded beside every wall time):

1. ``table1``: the full-information Table I, 5 σd sets × ``--runs`` runs of 4 boats
   (fleetctl.sim.montecarlo.run_table), with 1 worker and with every core (the process pool);
2. ``own_vs_full``: one cell of ``--dec-runs`` runs of 8 boats, 30 % dropout, 150 ms latency
   (configs/paper/exp2_path_following.yaml's fleet scaled to 8 boats), each boat on its own
   view, against the same runs with full information (the network's masks): per-run CPU time
   and its ratio; and the same for the 4-boat mission;
3. ``sweep_pool``: a 4-cell sweep (network.dropout × network.latency_ms) with 1 worker and with
   every core: the pool's speedup on cells of own-view runs;
4. ``dask``: the same sweep on a Dask distributed local cluster of as many single-threaded
   worker processes (the optional extra): the cluster's start-up and its overhead per unit
   against the process pool.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import sys
import time
from pathlib import Path as FsPath

import numpy as np
import yaml

REPO = FsPath(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from fleetctl.sim.batch import simulate  # noqa: E402
from fleetctl.sim.montecarlo import DEFAULT_SIGMAS, run_table  # noqa: E402
from fleetctl.sim.sweep import default_workers, grid, parse_set, run_sweep  # noqa: E402
from missionfile import load_mission, parse_mission  # noqa: E402

TABLE1 = REPO / "configs" / "paper" / "table1_montecarlo.yaml"
EXP2 = REPO / "configs" / "paper" / "exp2_path_following.yaml"


def load() -> float:
    return round(os.getloadavg()[0], 2)


def children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def timed(fn):
    """(result, wall s, CPU s of this process and its reaped children, load before, load after)."""
    l0, c0, t0 = load(), time.process_time() + children_cpu(), time.perf_counter()
    out = fn()
    wall = time.perf_counter() - t0
    return out, round(wall, 2), round(time.process_time() + children_cpu() - c0, 2), l0, load()


def bench_table1(runs: int, workers: int) -> dict:
    m = load_mission(TABLE1)
    res = {}
    for w in (1, workers):
        table, wall, cpu, l0, l1 = timed(lambda w=w: run_table(m, DEFAULT_SIGMAS, runs, workers=w))
        res[f"workers_{w}"] = {
            "wall_s": wall, "cpu_s": cpu, "load_before": l0, "load_after": l1,
            "runs": runs * len(DEFAULT_SIGMAS), "means": [round(r.mean_collisions, 4) for r in table.rows],
        }
        print(f"  table1, {w} worker(s): {wall} s wall, {cpu} s CPU (load {l0} → {l1})", file=sys.stderr)
    a, b = res["workers_1"], res[f"workers_{workers}"]
    res["pool_speedup"] = round(a["wall_s"] / b["wall_s"], 2)
    res["same_table"] = a["means"] == b["means"]
    return res


def fleet(n: int, network: dict):
    raw = yaml.safe_load(EXP2.read_text())
    raw["fleet"]["count"] = n
    raw["fleet"]["start"]["radius_m"] = 15.0 * math.sqrt(n / 4)  # the density of 4 boats in 15 m
    raw["network"] = network
    return parse_mission(raw, str(EXP2))


def bench_own_vs_full(runs: int) -> list[dict]:
    out = []
    for n in (8, 4):
        m = fleet(n, {"dropout": 0.3, "latency_ms": 150})
        row: dict = {"n": n, "runs": runs, "network": "dropout 0.3, latency 150 ms"}
        for info in ("full", "own"):
            r, wall, cpu, l0, l1 = timed(lambda info=info: simulate(m, runs, record=False, information=info))
            row[info] = {
                "wall_s": wall, "cpu_s": cpu, "cpu_ms_per_run": round(cpu / runs * 1000, 2), "load_before": l0, "load_after": l1,
                "sim_s": r.duration_s, "mean_collisions": round(float(r.collisions.mean()), 4),
                "p_collision": round(float(np.mean(r.collisions > 0)), 4),
            }
            print(f"  n={n} {info}: {wall} s wall, {cpu} s CPU for {runs} runs (load {l0} → {l1})", file=sys.stderr)
        row["own_over_full_cpu"] = round(row["own"]["cpu_s"] / row["full"]["cpu_s"], 2)
        out.append(row)
    return out


def bench_sweep_pool(runs: int, workers: int) -> dict:
    raw = yaml.safe_load(EXP2.read_text())
    cells = grid(raw, str(EXP2), [parse_set("network.dropout=0.1,0.5"), parse_set("network.latency_ms=0,200")])
    res = {"cells": len(cells), "runs_per_cell": runs}
    for w in (1, workers):
        sw, wall, cpu, l0, l1 = timed(lambda w=w: run_sweep(cells, runs, workers=w))
        res[f"workers_{w}"] = {"wall_s": wall, "cpu_s": cpu, "load_before": l0, "load_after": l1, "units": sw.units,
                               "p_collision": [s["p_collision"]["mean"] for s in sw.summary]}
        print(f"  sweep, {w} worker(s): {wall} s wall, {cpu} s CPU (load {l0} → {l1})", file=sys.stderr)
    res["pool_speedup"] = round(res["workers_1"]["wall_s"] / res[f"workers_{workers}"]["wall_s"], 2)
    res["same_numbers"] = res["workers_1"]["p_collision"] == res[f"workers_{workers}"]["p_collision"]
    return res


def bench_dask(runs: int, workers: int) -> dict:
    from distributed import LocalCluster

    raw = yaml.safe_load(EXP2.read_text())
    cells = grid(raw, str(EXP2), [parse_set("network.dropout=0.1,0.5"), parse_set("network.latency_ms=0,200")])
    pool, wall_pool, cpu_pool, l0, l1 = timed(lambda: run_sweep(cells, runs, workers=workers))
    t0 = time.perf_counter()
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None) as cluster:
        start_s = time.perf_counter() - t0
        dask, wall_dask, _cpu, l2, l3 = timed(lambda: run_sweep(cells, runs, scheduler=cluster.scheduler_address))
    same = all(np.array_equal(a[k], b[k], equal_nan=True) for a, b in zip(pool.per_run, dask.per_run) for k in a)
    res = {
        "cells": len(cells), "runs_per_cell": runs, "units": pool.units, "workers": workers,
        "pool_wall_s": wall_pool, "dask_wall_s": wall_dask, "cluster_start_s": round(start_s, 2),
        "overhead_per_unit_s": round((wall_dask - wall_pool) / pool.units, 3),
        "overhead_per_cell_s": round((wall_dask - wall_pool) / len(cells), 3),
        "same_numbers": same, "load": [l0, l1, l2, l3],
    }
    print(f"  dask: {wall_dask} s against the pool's {wall_pool} s, cluster start {start_s:.1f} s (load {l0} → {l3})", file=sys.stderr)
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000, help="Table I runs per σd set")
    ap.add_argument("--dec-runs", type=int, default=1000, help="runs of the own-view against full-information cell")
    ap.add_argument("--sweep-runs", type=int, default=200, help="runs per cell of the pool's sweep")
    ap.add_argument("--workers", type=int, default=default_workers())
    ap.add_argument("--skip", nargs="*", default=[], choices=("table1", "own_vs_full", "sweep_pool", "dask"))
    ap.add_argument("--out", default=str(REPO / "runs" / "bench-sweep.json"))
    args = ap.parse_args()
    res: dict = {"cpus": os.cpu_count(), "workers": args.workers, "argv": sys.argv, "started": time.strftime("%Y-%m-%d %H:%M:%S")}
    if "table1" not in args.skip:
        print("table1 ...", file=sys.stderr)
        res["table1"] = bench_table1(args.runs, args.workers)
    if "own_vs_full" not in args.skip:
        print("own views against full information ...", file=sys.stderr)
        res["own_vs_full"] = bench_own_vs_full(args.dec_runs)
    if "sweep_pool" not in args.skip:
        print("sweep on the pool ...", file=sys.stderr)
        res["sweep_pool"] = bench_sweep_pool(args.sweep_runs, args.workers)
    if "dask" not in args.skip:
        print("sweep on a Dask local cluster ...", file=sys.stderr)
        try:
            res["dask"] = bench_dask(args.sweep_runs, args.workers)
        except ImportError:
            res["dask"] = "not installed (pip install 'usvfleet[distributed]')"
    FsPath(args.out).parent.mkdir(parents=True, exist_ok=True)
    FsPath(args.out).write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
