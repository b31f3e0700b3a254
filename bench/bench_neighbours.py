"""Range-limited neighbour search: the swarm law's interaction sum, dense n × n against the cell list.

    .venv/bin/python bench/bench_neighbours.py [--json OUT.json] [--quick] [--dense-max 1024]

Measures, in one process and one sitting (so that ratios share the machine's load):

1. wall time per ``fleetctl.guidance.swarm.interaction_sum`` call (eqs 9, 12) for one fleet of
   n = 16 … 2048 boats, with the dispatch forced either way (``swarm.CELL_LIST_MIN_N`` set
   above n: the dense n × n offsets; set to 0: the cell list, ``interaction_sum_pairs``). The
   fleet is uniform in a disc of radius R·√(n/7), so each boat has ≈ 4–8 neighbours within
   R = ``swarm.range_m`` = 10 m (configs/scale_64.yaml's swarm; the mean is measured and
   printed). Best of several repeats (timeit's autorange per repeat), in µs;
2. peak memory of one call (tracemalloc: numpy reports its buffers to it), in MiB;
3. one ``fleetctl.sim.batch.simulate`` of a 256-boat fleet (configs/scale_64.yaml with the
   count and start disc scaled up) for a few seconds, dense against cell list, and the largest
   difference of the final positions between the two.

The dense path is skipped above ``--dense-max`` boats (default 1024: at 2048 one call needs
≈ 270 MiB of n × n temporaries, 4× the 1024 figure, on a shared 2-core machine); the table says
"skipped". Ratio = dense / cell list. The load average is recorded beside the figures. The
simulation's time includes everything else the simulator does per step (the start placement,
the boats' physics, the collision check over all pairs at every physics step), so its ratio is
smaller than the interaction sum's.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import timeit
import tracemalloc
from collections.abc import Callable
from pathlib import Path

import numpy as np
import yaml
from rich.console import Console
from rich.table import Table

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from fleetctl.guidance import swarm  # noqa: E402
from fleetctl.guidance.neighbours import pairs_within  # noqa: E402
from fleetctl.sim.batch import simulate  # noqa: E402
from missionfile import Mission, SwarmParams, parse_mission  # noqa: E402

CONFIG = REPO / "configs" / "scale_64.yaml"
SIZES = (16, 32, 64, 128, 256, 512, 1024, 2048)
QUICK_SIZES = (16, 32, 64, 128, 256)
NEIGHBOURS = 7.0  # boats per disc of radius R at the fleet's density (fewer at the edge)
DENSE, CELL = sys.maxsize, 0  # swarm.CELL_LIST_MIN_N forcing each path


def fleet(n: int, range_m: float, rng: np.random.Generator) -> np.ndarray:
    """n boats uniform in a disc sized for ≈ NEIGHBOURS boats within ``range_m`` of each, ``(n, 2)``."""
    radius = range_m * np.sqrt(n / NEIGHBOURS)
    r = radius * np.sqrt(rng.uniform(0.0, 1.0, n))
    th = rng.uniform(0.0, 2.0 * np.pi, n)
    return np.stack([r * np.cos(th), r * np.sin(th)], axis=-1)


def forced(threshold: int, fn: Callable[[], object]) -> Callable[[], object]:
    """``fn`` run with ``swarm.CELL_LIST_MIN_N`` set to ``threshold`` (restored after)."""

    def run() -> object:
        saved = swarm.CELL_LIST_MIN_N
        swarm.CELL_LIST_MIN_N = threshold
        try:
            return fn()
        finally:
            swarm.CELL_LIST_MIN_N = saved

    return run


def per_call_us(fn: Callable[[], object], repeats: int, min_s: float) -> float:
    """Best wall time of one call over ``repeats`` batches of calls lasting ≥ ``min_s`` each, µs."""
    timer = timeit.Timer(fn)
    number = 1
    while True:  # timeit's autorange, with our own floor
        if timer.timeit(number) >= min_s:
            break
        number *= 2
    return min(timer.repeat(repeats, number)) / number * 1e6


def peak_mib(fn: Callable[[], object]) -> float:
    tracemalloc.start()
    try:
        fn()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak / 2**20


def bench_sizes(p: SwarmParams, sizes: tuple[int, ...], dense_max: int, repeats: int, min_s: float) -> list[dict]:
    rng = np.random.default_rng(64)
    rows = []
    for n in sizes:
        x = fleet(n, p.range_m, rng)
        row: dict = {"n": n, "neighbours_mean": round(len(pairs_within(x, p.range_m)[0]) / n, 2)}
        cell = forced(CELL, lambda: swarm.interaction_sum(x, p))
        row["cell_us"] = round(per_call_us(cell, repeats, min_s), 1)
        row["cell_peak_MiB"] = round(peak_mib(cell), 3)
        if n <= dense_max:
            dense = forced(DENSE, lambda: swarm.interaction_sum(x, p))
            row["dense_us"] = round(per_call_us(dense, repeats, min_s), 1)
            row["dense_peak_MiB"] = round(peak_mib(dense), 3)
            row["ratio"] = round(row["dense_us"] / row["cell_us"], 2)
            row["max_abs_diff"] = float(np.abs(np.asarray(cell()) - np.asarray(dense())).max())
        else:
            row.update(dense_us=None, dense_peak_MiB=None, ratio=None, max_abs_diff=None)
        rows.append(row)
        print(f"  n={n}: {row}", file=sys.stderr, flush=True)
    return rows


def big_mission(n: int, duration_s: float) -> Mission:
    """configs/scale_64.yaml with n boats, the start disc scaled by √(n/64) (the same density)."""
    raw = yaml.safe_load(CONFIG.read_text())
    raw["fleet"]["count"] = n
    raw["fleet"]["start"]["radius_m"] = float(raw["fleet"]["start"]["radius_m"]) * np.sqrt(n / 64)
    raw["duration_s"] = duration_s
    return parse_mission(raw, str(CONFIG))


def bench_simulate(n: int, duration_s: float, repeats: int) -> dict:
    m = big_mission(n, duration_s)
    out: dict = {"n": n, "duration_s": duration_s, "guidance_calls": int(round(duration_s * m.guidance.rate_hz))}
    finals = {}
    for name, threshold in (("dense", DENSE), ("cell", CELL)):
        run = forced(threshold, lambda: simulate(m, record=False, stop_when_done=False))
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            r = run()
            best = min(best, time.perf_counter() - t0)
        finals[name] = r.final_positions_m
        out[f"{name}_s"] = round(best, 3)
        print(f"  simulate {name}: {best:.3f} s", file=sys.stderr, flush=True)
    out["ratio"] = round(out["dense_s"] / out["cell_s"], 2)
    out["max_final_position_diff_m"] = float(np.abs(finals["dense"] - finals["cell"]).max())
    return out


def show(res: dict) -> None:
    console = Console()
    t = Table(title=f"interaction_sum per call (range_m {res['range_m']} m; load {res['load_before']})")
    # short headers: the table fits 80 columns (rich's width when the output is not a terminal)
    for col in ("n", "nbrs", "dense µs", "cell µs", "ratio", "dense MiB", "cell MiB", "max |Δ|"):
        t.add_column(col, justify="right")
    for r in res["sizes"]:
        skipped = r["dense_us"] is None
        t.add_row(
            str(r["n"]), f"{r['neighbours_mean']:.1f}",
            "skipped" if skipped else f"{r['dense_us']:,.0f}", f"{r['cell_us']:,.0f}",
            "" if skipped else f"{r['ratio']:.2f}",
            "skipped" if skipped else f"{r['dense_peak_MiB']:.2f}", f"{r['cell_peak_MiB']:.2f}",
            "" if skipped else f"{r['max_abs_diff']:.1e}",
        )
    console.print(t)
    s = res["simulate"]
    t2 = Table(title=f"batch.simulate, {s['n']} boats, {s['duration_s']} s ({s['guidance_calls']} guidance calls)")
    for col in ("dense s", "cell s", "ratio", "max |Δ final position| m"):
        t2.add_column(col, justify="right")
    diff = s["max_final_position_diff_m"]
    t2.add_row(f"{s['dense_s']:.3f}", f"{s['cell_s']:.3f}", f"{s['ratio']:.2f}", f"{diff:.1e}")
    console.print(t2)
    console.print(f"dispatch threshold swarm.CELL_LIST_MIN_N = {res['cell_list_min_n']}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="OUT", help="write the figures to this JSON file")
    ap.add_argument("--quick", action="store_true", help="n ≤ 256, fewer repeats, a 1 s simulation")
    ap.add_argument("--dense-max", type=int, default=1024, help="skip the dense path above this many boats")
    ap.add_argument("--sim-boats", type=int, default=256)
    args = ap.parse_args()
    mission = big_mission(64, 1.0)
    p = mission.swarm
    res: dict = {
        "argv": sys.argv, "cpus": os.cpu_count(), "load_before": round(os.getloadavg()[0], 2),
        "config": str(CONFIG.relative_to(REPO)), "range_m": p.range_m, "cell_list_min_n": swarm.CELL_LIST_MIN_N,
    }
    sizes = QUICK_SIZES if args.quick else SIZES
    repeats, min_s = (3, 0.02) if args.quick else (7, 0.1)
    print("interaction_sum ...", file=sys.stderr, flush=True)
    res["sizes"] = bench_sizes(p, sizes, args.dense_max, repeats, min_s)
    print("simulate ...", file=sys.stderr, flush=True)
    res["simulate"] = bench_simulate(args.sim_boats, 1.0 if args.quick else 4.0, 1 if args.quick else 3)
    res["load_after"] = round(os.getloadavg()[0], 2)
    show(res)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")
        print(f"wrote {args.json}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
