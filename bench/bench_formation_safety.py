"""Formation safety by Monte Carlo (docs/formation-safety.md): the paper's law against the lattice
law, by fleet size × path × disturbance × link condition, on the default (Otter-class) boat.

    .venv/bin/python bench/bench_formation_safety.py --runs 200 --json runs/formation-safety.json --md runs/formation-safety.md

Each cell is one batch of seeded random starts (a disc of radius 7.5 √n m: exp2's density),
the batch simulator at its defaults (full information on clean links, each boat's own view
when the network degrades). Figures per cell:

- entries into d ≤ 2η (every physics step, Table I's definition), the share of runs with any,
  the least distance of any pair in any run;
- steady state, the last 20 s before the path is done (or the end): per boat the std over time
  of its heading less the fleet's mean heading at that instant (on a curved path everyone turns
  with the path; the formation's own swinging is the rest), and of its surge speed;
- centroid cross-track RMS over the second half, and the convergence time (|ν| < 1 m from then
  on; fleetctl.evaluation.metrics);
- the share of runs that finished the path.
"""

from __future__ import annotations

import argparse
import copy
import math
import sys
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _rows import parse_swarm, save_rows  # noqa: E402

from fleetctl.evaluation.metrics import convergence_time  # noqa: E402
from fleetctl.sim.batch import simulate  # noqa: E402
from missionfile import parse_mission  # noqa: E402

BASE = ROOT / "configs" / "otter" / "exp2_path_following.yaml"
LINE = {"kind": "line", "start_m": [0, 0], "end_m": [0, 120]}
EXP4 = {"speed_sigma_mps": 0.05, "heading_sigma_rad": 0.01, "noise_period_s": 0.1, "current": {"speed_mps": 0.25, "direction_deg": 0}}
LINKS = {
    "clean": None,
    "30% dropout, 200±50 ms": {"dropout": 0.3, "latency_ms": 200, "jitter_ms": 50},
    "Gilbert–Elliott bursts": {"burst": {"p_good_to_bad": 0.05, "p_bad_to_good": 0.1}},
    "20 s partition": "partition",
}


def mission(count: int, law: str, path: str, disturbance: bool, link: str, swarm: dict | None = None) -> object:
    """The cell's mission; ``swarm``: more `swarm:` keys for the lattice law's cells (``--swarm``)."""
    raw = copy.deepcopy(yaml.safe_load(BASE.read_text()))
    raw["name"] = f"fs-{law}-{count}-{path}"
    raw["fleet"]["count"] = count
    raw["fleet"]["start"]["radius_m"] = 7.5 * math.sqrt(count)
    raw["swarm"]["law"] = law
    if law == "lattice":
        raw["swarm"].update(swarm or {})
    # the mission defaults of each law: the paper configs steer the heading, the default steers the course
    raw["guidance"]["course_control"] = law != "paper"
    if path == "line":
        raw["path"] = dict(LINE)
        raw["duration_s"] = 150
    if disturbance:
        raw["disturbance"] = dict(EXP4)
    net = LINKS[link]
    if net == "partition":
        half = count // 2
        net = {"partitions": [{"from_s": 20, "to_s": 40, "groups": [list(range(1, half + 1)), list(range(half + 1, count + 1))]}]}
    if net:
        raw["network"] = net
    return parse_mission(raw, raw["name"])


def cell(count: int, law: str, path: str, disturbance: bool, link: str, runs: int, swarm: dict | None = None) -> dict:
    m = mission(count, law, path, disturbance, link, swarm)
    t0 = time.perf_counter()
    r = simulate(m, runs, stop_when_done=False)
    wall = time.perf_counter() - t0
    T = r.t_s
    end = np.where(np.isfinite(r.done_s), r.done_s, T[-1])  # (B,)
    win = (T[:, None] >= end[None] - 20.0) & (T[:, None] <= end[None])  # (T, B)
    psi = r.heading_rad  # (T, B, n)
    mean = np.angle(np.exp(1j * psi).mean(axis=2, keepdims=True))
    rel = np.where(win[..., None], np.angle(np.exp(1j * (psi - mean))), np.nan)
    heading_std = np.degrees(np.nanstd(rel, axis=0))  # (B, n)
    speed_std = np.nanstd(np.where(win[..., None], r.speed_mps, np.nan), axis=0)
    centroid = r.positions_m.mean(axis=2)  # (T, B, 2)
    xt_rms, conv = [], []
    for b in range(r.positions_m.shape[1]):
        keep = T <= end[b]
        xt = r.path.cross_track(centroid[keep, b])
        half = T[keep] >= T[keep][-1] / 2
        xt_rms.append(float(np.sqrt(np.mean(xt[half] ** 2))))
        c = convergence_time(T[keep], xt)
        conv.append(math.nan if c is None else c)
    conv_a = np.array(conv)
    return {
        "n": count, "law": law, "path": path, "disturbance": "exp4 current+noise" if disturbance else "none", "link": link,
        "runs": runs,
        "entries": int(r.collisions.sum()),
        "p_any_entry": float(np.mean(r.collisions > 0)),
        "min_distance_m": float(r.min_pair_distance_m.min()),
        "heading_std_deg_max": float(np.nanmax(heading_std)),
        "heading_std_deg_median": float(np.nanmedian(heading_std)),
        "speed_std_mps_max": float(np.nanmax(speed_std)),
        "cross_track_rms_m_mean": float(np.mean(xt_rms)),
        "cross_track_rms_m_max": float(np.max(xt_rms)),
        "convergence_s_mean": float(np.nanmean(conv_a)) if np.isfinite(conv_a).any() else None,
        "converged_share": float(np.mean(np.isfinite(conv_a))),
        "done_share": float(np.mean(np.isfinite(r.done_s))),
        "wall_s": round(wall, 1),
    }


def plan(runs: int, paper_runs: int) -> list[tuple]:
    cells = []
    for path in ("exp2", "line"):
        for dist in (False, True):
            for n in (4, 6, 8, 12, 16):
                cells.append((n, "lattice", path, dist, "clean", runs))
                cells.append((n, "paper", path, dist, "clean", paper_runs))
    for n in (32, 64):
        cells.append((n, "lattice", "line", False, "clean", max(20, runs // 4)))
    for link in ("30% dropout, 200±50 ms", "Gilbert–Elliott bursts", "20 s partition"):
        for n in (6, 8):
            cells.append((n, "lattice", "exp2", False, link, runs))
        cells.append((8, "paper", "exp2", False, link, paper_runs))
    return cells


def markdown(rows: list[dict]) -> str:
    head = ("| law | n | path | disturbance | link | runs | entries | P(entry) | min d [m] | heading std max / median [°] "
            "| speed std max [m/s] | cross-track RMS mean / max [m] | convergence [s] | done |")
    out = [head, "|" + "---|" * 14]
    for r in rows:
        conv = "–" if r["convergence_s_mean"] is None else f"{r['convergence_s_mean']:.1f}"
        out.append(
            f"| {r['law']} | {r['n']} | {r['path']} | {r['disturbance']} | {r['link']} | {r['runs']} | {r['entries']} | "
            f"{r['p_any_entry']:.2f} | {r['min_distance_m']:.2f} | {r['heading_std_deg_max']:.1f} / {r['heading_std_deg_median']:.1f} | "
            f"{r['speed_std_mps_max']:.3f} | {r['cross_track_rms_m_mean']:.2f} / {r['cross_track_rms_m_max']:.2f} | {conv} | {r['done_share']:.2f} |"
        )
    return "\n".join(out) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200, help="runs a cell of the lattice law")
    ap.add_argument("--paper-runs", type=int, default=50, help="runs a cell of the paper's law (it fails in all of them)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--md", type=Path, default=None)
    ap.add_argument("--only", default=None, help="a substring of 'law n path link' to run a subset")
    ap.add_argument("--swarm", default="", help="swarm: keys for the lattice law's cells, e.g. \"cohesion_slide=all\"")
    args = ap.parse_args()
    swarm = parse_swarm(args.swarm)
    rows = []
    for c in plan(args.runs, args.paper_runs):
        label = f"{c[1]} {c[0]} {c[2]} {'exp4' if c[3] else 'calm'} {c[4]}"
        if args.only and args.only not in label:
            continue
        row = cell(*c, swarm=swarm)
        rows.append(row)
        print(f"{label:50s} entries {row['entries']:5d} P {row['p_any_entry']:.2f} min {row['min_distance_m']:5.2f} "
              f"hdg {row['heading_std_deg_max']:5.1f}/{row['heading_std_deg_median']:4.1f} spd {row['speed_std_mps_max']:.3f} "
              f"xt {row['cross_track_rms_m_mean']:.2f}/{row['cross_track_rms_m_max']:.2f} done {row['done_share']:.2f} ({row['wall_s']} s)",
              flush=True)
        save_rows(rows, args.json, args.md, markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
