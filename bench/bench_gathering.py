"""Gathering by Monte Carlo (docs/formation-safety.md, "Gathering"): does the default law bring
the fleet into one compact formation from sparse starts (issue 28)?

    nice -n 10 .venv/bin/python bench/bench_gathering.py --runs 200 --json runs/gathering.json --md runs/gathering.md

Cells: n = 2, 3, 4, 5, 6, 8, 12, 16 × start (random discs of radius 15, 30, 60 m, boats ≥ 2η + 1 m
apart; lines of random direction with gaps uniform in 20–40 m) × path (a course 0°, and exp2's
path). The default boat, law and gains (d_eq = 8 m), full information (the batch simulator at its
defaults). Per cell, from the positions at 1 Hz (fleetctl.guidance.gathering.gathered):

- gathered: the share of runs in which, at every sample of the last 20 s (before the path is
  done, on exp2's path), every boat's nearest neighbour is within ±10 % of d_eq, the graph of
  pairs within 1.3 d_eq is connected and the formation's radius is within 15 % of the compact
  equilibrium's; the nearest neighbours and the radius (over compact) seen in that window;
- entries into 2η at every physics step (Table I's definition) and the least distance;
- time to gather: the first sample from which the three criteria hold to the end (runs that
  gathered), mean and max.

``--runs`` is the runs a cell; ``--boat-seconds`` caps runs × n × duration for the large cells
(their runs are then fewer, written in the table). ``--band packing`` flies the former law (the
cohesion's dead band at R_f) for comparison. ``--candidates`` compares the candidate cohesions
of the doc by their gradient flow instead (no boat dynamics).

The line starts are drawn here, per run seed: the batch simulator takes its starts from
``missionfile.start.initial_poses``, which has no "line with random gaps"; this bench replaces
that function in ``fleetctl.sim.batch`` for its own runs only.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _rows import parse_swarm, save_rows  # noqa: E402

from fleetctl.guidance.gathering import compact_radius_m, gathered, line_start  # noqa: E402
from fleetctl.sim import batch  # noqa: E402
from missionfile import SwarmParams, parse_mission  # noqa: E402

EXP2 = yaml.safe_load((ROOT / "configs" / "otter" / "exp2_path_following.yaml").read_text())["path"]
COUNTS = (2, 3, 4, 5, 6, 8, 12, 16)
STARTS = ("disc 15", "disc 30", "disc 60", "line 20-40")
PATHS = ("course", "exp2")
WINDOW_S = 20.0
CHUNK_SAMPLES = 1_500_000  # recorded samples × runs × boats a chunk of runs (memory)


def duration_s(count: int, start: str, factor: float = 1.0) -> float:
    """A course run's length: the farthest boat's way in at 0.3 m/s, plus 60 s, times
    ``--duration-factor``. At 1 (the tables of 2026-12-21) it ends many runs of 8–16 boats while
    they still close at c = 0.15 m/s; 2.5 lets what does not gather be a rest, not the run's end
    (docs/formation-safety.md, "Runs long enough")."""
    reach = float(start.split()[1]) if start.startswith("disc") else 0.5 * 30.0 * (count - 1)
    return (60.0 + reach / 0.3 * 1.1) * factor


def mission(count: int, start: str, path: str, band: str, swarm: dict | None = None, duration_factor: float = 1.0) -> object:
    raw: dict = {"name": f"gather-{count}-{start.replace(' ', '')}-{path}", "seed": 11, "fleet": {"count": count}}
    if start.startswith("disc"):
        raw["fleet"]["start"] = {"kind": "random", "radius_m": float(start.split()[1])}
    else:
        raw["fleet"]["start"] = {"kind": "parallel", "spacing_m": 30.0}  # replaced per run (line_poses)
    if path == "course":
        raw["path"] = {"kind": "course", "course_deg": 0}
        raw["duration_s"] = duration_s(count, start, duration_factor)
    else:
        raw["path"] = copy.deepcopy(EXP2)
        raw["fleet"]["start"]["heading_deg"] = 90
        raw["duration_s"] = 200
    raw["swarm"] = {"cohesion_band": band, **(swarm or {})}
    return parse_mission(raw, raw["name"])


@contextlib.contextmanager
def line_poses(count: int):
    """batch.initial_poses replaced by lines with gaps uniform in 20–40 m, one per run seed."""
    original = batch.initial_poses

    def poses(m, seeds):
        seeds = np.atleast_1d(np.asarray(seeds))
        pos = np.stack([line_start(np.random.default_rng([int(s), 0x11E]), count, 20.0, 40.0) for s in seeds])
        return pos, np.full(pos.shape[:2], m.start.heading_rad)

    batch.initial_poses = poses
    try:
        yield
    finally:
        batch.initial_poses = original


def cell(count: int, start: str, path: str, runs: int, band: str, swarm: dict | None = None,
         duration_factor: float = 1.0) -> dict:
    m = mission(count, start, path, band, swarm, duration_factor)
    p = m.swarm
    seeds = batch.run_seeds_for(m, runs)
    samples = int(m.duration_s * m.guidance.rate_hz) + 1
    chunk = max(1, CHUNK_SAMPLES // (samples * count))
    ok_window, nn_lo, nn_hi, rad_lo, rad_hi, conn, gather_t = [], [], [], [], [], [], []
    entries, d_min, done = 0, math.inf, []
    t0 = time.perf_counter()
    ctx = line_poses(count) if start.startswith("line") else contextlib.nullcontext()
    with ctx:
        for lo in range(0, runs, chunk):
            r = batch.simulate(m, run_seeds=seeds[lo:lo + chunk], stop_when_done=path != "course")
            entries += int(r.collisions.sum())
            d_min = min(d_min, float(r.min_pair_distance_m.min()))
            every = max(1, round(m.guidance.rate_hz))  # 1 Hz
            t = r.t_s[::every]
            g = gathered(r.positions_m[::every], p)  # fields (T1, b)
            end = np.where(np.isfinite(r.done_s), r.done_s, r.t_s[-1])  # (b,)
            done.extend(np.isfinite(r.done_s).tolist())
            for b in range(len(end)):
                upto = t <= end[b] + 1e-9
                win = upto & (t >= end[b] - WINDOW_S)
                ok_window.append(bool(g.ok[win, b].all()))
                nn_lo.append(float(g.nearest_min_m[win, b].min()))
                nn_hi.append(float(g.nearest_max_m[win, b].max()))
                rad_lo.append(float(g.radius_m[win, b].min()))
                rad_hi.append(float(g.radius_m[win, b].max()))
                conn.append(bool(g.connected[win, b].all()))
                okb = g.ok[upto, b]
                if okb[-1]:
                    bad = np.flatnonzero(~okb)
                    gather_t.append(float(t[upto][bad[-1] + 1]) if len(bad) else 0.0)
    wall = time.perf_counter() - t0
    r_c = compact_radius_m(count, p)
    return {
        "n": count, "start": start, "path": path, "band": band, "swarm": swarm_label(swarm), "runs": runs, "duration_s": m.duration_s,
        "gathered_share": float(np.mean(ok_window)),
        "connected_share": float(np.mean(conn)),
        "nearest_min_m": float(np.min(nn_lo)), "nearest_max_m": float(np.max(nn_hi)),
        "compact_radius_m": r_c,
        "radius_ratio_min": float(np.min(rad_lo) / r_c), "radius_ratio_max": float(np.max(rad_hi) / r_c),
        "entries": entries, "min_distance_m": d_min,
        "gather_s_mean": float(np.mean(gather_t)) if gather_t else None,
        "gather_s_max": float(np.max(gather_t)) if gather_t else None,
        "done_share": float(np.mean(done)),
        "wall_s": round(wall, 1),
    }


def swarm_label(swarm: dict | None) -> str:
    return ",".join(f"{k}={v}" for k, v in sorted((swarm or {}).items()))


def runs_for(count: int, start: str, path: str, runs: int, budget: float, duration_factor: float = 1.0) -> int:
    dur = duration_s(count, start, duration_factor) if path == "course" else 200.0
    return max(min(runs, 20), min(runs, int(budget / (count * dur))))


def _fade_in(x: np.ndarray, p) -> np.ndarray:
    """Candidate C: a pull towards the centroid everywhere, fading in with distance,
    c ρ²/(1 + ρ²) with ρ = ‖x_i − x̄‖ / R_c: a quarter of c at R_c/√3, half at R_c."""
    e = x - x.mean(axis=-2, keepdims=True)
    dist = np.sqrt((e**2).sum(-1, keepdims=True))
    rho2 = (dist / compact_radius_m(x.shape[-2], p)) ** 2
    return -p.cohesion_mps * rho2 / (1.0 + rho2) * e / np.maximum(dist, 1e-9)


def _connectivity(x: np.ndarray, p) -> np.ndarray:
    """Candidate B: the former cohesion (dead band R_f) plus, for each boat, a pull of up to c
    towards the nearest boat outside its own component of the graph of pairs within r."""
    from fleetctl.guidance.swarm import cohesion_velocity, pairwise

    n = x.shape[-2]
    base = cohesion_velocity(x, x.mean(-2), np.full(x.shape[:-2], n), replace(p, cohesion_band="packing"))
    y, d = pairwise(x)  # (..., n, n)
    reach = (d <= p.lattice_range_factor * p.d_eq_m).astype(np.float32)
    for _ in range(max(1, math.ceil(math.log2(n)))):
        reach = np.minimum(reach @ reach, 1.0)
    other = np.where(reach > 0.5, np.inf, d)  # boats of another component
    j = other.argmin(-1)  # (..., n)
    dj = np.take_along_axis(other, j[..., None], -1)[..., 0]
    toward = -np.take_along_axis(y, j[..., None, None].repeat(2, -1), -2)[..., 0, :]  # x_j − x_i
    mag = np.where(np.isfinite(dj), p.cohesion_mps * np.tanh(np.maximum(dj - p.d_eq_m, 0) / p.cohesion_ramp_m), 0.0)
    return base + (mag / np.maximum(np.where(np.isfinite(dj), dj, 1.0), 1e-9))[..., None] * toward


def candidates(counts: list[int], per_kind: int) -> list[dict]:
    """The doc's candidate cohesions side by side, by the gradient flow of the relative motion
    (L1 + the candidate) from fleetctl.guidance.gathering.sparse_starts."""
    from fleetctl.guidance.formation import equilibrium
    from fleetctl.guidance.gathering import sparse_starts
    from fleetctl.guidance.swarm import swarm_velocity

    base = SwarmParams(cohesion_slide="none", cohesion_share="none")
    laws = {
        "P: dead band R_f (former default)": (replace(base, cohesion_band="packing"), None),
        "A: dead band R_c, compact, L2'": (base, None),
        "D: A + L2''' far (default until 2026-12-21)": (replace(base, cohesion_share="far"), None),
        "E: A + L2'' ends + L2''' far": (replace(base, cohesion_share="far", cohesion_slide="ends"), None),
        "E': A + L2'' all + L2''' far": (replace(base, cohesion_share="far", cohesion_slide="all"), None),
        "F: A + L2'' chains + L2''' far (default since 2026-12-21)": (replace(base, cohesion_share="far", cohesion_slide="chains"), None),
        "A + 1 m: dead band R_c + 1 m": (replace(base, cohesion_margin_m=1.0), None),
        "B: R_f + towards the nearest other component": (base, _connectivity),
        "C: fading in everywhere, c ρ²/(1 + ρ²)": (base, _fade_in),
    }
    rows = []
    for name, (p, extra) in laws.items():
        for n in counts:
            _, starts = sparse_starts(n, p, 5, per_kind)
            early = None
            if extra is None:
                x = equilibrium(starts, p, max_steps=20000)
                # the same flow stopped after 300 s (1500 steps of 0.2 s): how many have gathered by then
                early = float(gathered(equilibrium(starts, p, max_steps=1500), p).ok.mean())
            else:
                x = np.array(starts, float)
                for _ in range(20000):
                    u = swarm_velocity(x, p) + extra(x, p)
                    x = x + 0.2 * u
                    if np.abs(u).max() < 1e-4:
                        break
            g = gathered(x, p)
            rows.append({"law": name, "n": n, "starts": len(starts), "gathered_share": float(g.ok.mean()),
                         "connected_share": float(g.connected.mean()), "nearest_min_m": float(g.nearest_min_m.min()),
                         "nearest_max_m": float(g.nearest_max_m.max()),
                         "radius_ratio_max": float(g.radius_m.max() / compact_radius_m(n, p)), "gathered_300s": early})
            r = rows[-1]
            print(f"{name:48s} n {n:2d} gathered {r['gathered_share']:.2f} connected {r['connected_share']:.2f} "
                  f"nearest {r['nearest_min_m']:.2f}-{r['nearest_max_m']:.2f} radius/compact max {r['radius_ratio_max']:.2f} "
                  f"gathered by 300 s {early}", flush=True)
    return rows


def markdown(rows: list[dict]) -> str:
    head = ("| n | start | path | runs | gathered | connected | nearest [m] | radius / compact | entries | min d [m] "
            "| time to gather mean / max [s] | done |")
    out = [head, "|" + "---|" * 12]
    for r in rows:
        gt = "–" if r["gather_s_mean"] is None else f"{r['gather_s_mean']:.0f} / {r['gather_s_max']:.0f}"
        done = f"{r['done_share']:.2f}" if r["path"] != "course" else "–"
        band = "" if r["band"] == "compact" else f" ({r['band']})"
        band += f" [{r['swarm']}]" if r.get("swarm") else ""
        out.append(
            f"| {r['n']} | {r['start']}{band} | {r['path']} | {r['runs']} | {r['gathered_share']:.2f} | {r['connected_share']:.2f} | "
            f"{r['nearest_min_m']:.2f}–{r['nearest_max_m']:.2f} | {r['radius_ratio_min']:.2f}–{r['radius_ratio_max']:.2f} | "
            f"{r['entries']} | {r['min_distance_m']:.2f} | {gt} | {done} |"
        )
    return "\n".join(out) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200, help="runs a cell")
    ap.add_argument("--boat-seconds", type=float, default=2.0e6, help="cap on runs × n × duration a cell (fewer runs past it, ≥ 20)")
    ap.add_argument("--band", choices=("compact", "packing"), default="compact")
    ap.add_argument("--swarm", default="", help="swarm: keys for every cell, e.g. \"cohesion_slide=true,cohesion_share=true\"")
    ap.add_argument("--counts", default=",".join(map(str, COUNTS)))
    ap.add_argument("--starts", default=",".join(STARTS))
    ap.add_argument("--paths", default=",".join(PATHS))
    ap.add_argument("--duration-factor", type=float, default=1.0,
                    help="course runs this many times longer than the default (misses by time or by rest)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--md", type=Path, default=None)
    ap.add_argument("--candidates", action="store_true", help="compare the candidate cohesions by gradient flow instead")
    args = ap.parse_args()
    if args.candidates:
        save_rows(candidates([int(c) for c in args.counts.split(",")], per_kind=2), args.json, None, markdown)
        return 0
    rows = json.loads(args.json.read_text()) if args.json and args.json.exists() else []
    swarm = parse_swarm(args.swarm)
    label = swarm_label(swarm)
    have = {(r["n"], r["start"], r["path"], r["band"], r.get("swarm", "")) for r in rows}
    for path in args.paths.split(","):
        for start in args.starts.split(","):
            for count in map(int, args.counts.split(",")):
                if (count, start, path, args.band, label) in have:
                    continue
                runs = runs_for(count, start, path, args.runs, args.boat_seconds, args.duration_factor)
                try:
                    row = cell(count, start, path, runs, args.band, swarm, args.duration_factor)
                except Exception as exc:  # noqa: BLE001 - a disc that does not hold the fleet: say so, go on
                    print(f"{count:3d} {start:11s} {path:6s} skipped: {exc}", flush=True)
                    continue
                rows.append(row)
                print(f"{count:3d} {start:11s} {path:6s} {args.band:7s} {label} runs {runs:4d} gathered {row['gathered_share']:.2f} "
                      f"conn {row['connected_share']:.2f} nn {row['nearest_min_m']:.2f}-{row['nearest_max_m']:.2f} "
                      f"R/Rc {row['radius_ratio_min']:.2f}-{row['radius_ratio_max']:.2f} entries {row['entries']} "
                      f"min {row['min_distance_m']:.2f} t {row['gather_s_mean']} / {row['gather_s_max']} ({row['wall_s']} s)", flush=True)
                save_rows(rows, args.json, args.md, markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
