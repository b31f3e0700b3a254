"""The highest --speedup at n = 4 whose mission still matches `fleetctl simulate`.

    .venv/bin/python bench/bench_speedup.py [--json OUT.json] [--speedups 1,2,3,5,7,10] [--repeats 3]

Flies configs/paper/exp2_path_following.yaml with `fleetctl mission --speedup F` for each F
(ascending, ``--repeats`` times each) and once with `fleetctl simulate`; a speedup matches when
the mean centroid cross-track RMS of its flights is within 10 % of the simulator's and no flight
failed. The highest matching speedup is the highest up to which every speedup tried matched. Also reported: the RMS
distance between the two centroid tracks (the HIL test's own criterion).
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from _fleetrun import REPO, fly, loadavg

TOLERANCE = 0.10


def centroid_track(run: Path) -> tuple[np.ndarray, np.ndarray]:
    """(t (T,), centroid (T, 2)) from a run folder's telemetry.csv."""
    by_t: dict[float, list[tuple[float, float]]] = {}
    with (run / "telemetry.csv").open() as fh:
        for r in csv.DictReader(fh):
            if r["x_m"] not in ("", "nan"):
                by_t.setdefault(round(float(r["t_s"]), 2), []).append((float(r["x_m"]), float(r["y_m"])))
    t = np.array(sorted(by_t))
    return t, np.array([np.mean(by_t[k], axis=0) for k in t])


def track_rms(a: Path, b: Path) -> float:
    ta, ca = centroid_track(a)
    tb, cb = centroid_track(b)
    t = ta[(ta >= tb[0]) & (ta <= min(ta[-1], tb[-1]))]
    ia = np.stack([np.interp(t, ta, ca[:, k]) for k in range(2)], 1)
    ib = np.stack([np.interp(t, tb, cb[:, k]) for k in range(2)], 1)
    return float(np.sqrt(np.mean(np.sum((ia - ib) ** 2, axis=1))))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--json")
    ap.add_argument("--mission", default=str(REPO / "configs/paper/exp2_path_following.yaml"))
    ap.add_argument("--speedups", default="1,2,3,5,7,10", help="ascending")
    ap.add_argument("--repeats", type=int, default=3, help="flights per speedup; the figure is their mean")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_speedup_"))
    subprocess.run([sys.executable, "-m", "fleetctl", "simulate", args.mission, "--out", str(tmp / "sim")], cwd=REPO, check=True, capture_output=True)
    sim = json.loads((tmp / "sim/summary.json").read_text())
    ref = sim["centroid_cross_track_rms_m"]
    rows = []
    for f in [float(v) for v in args.speedups.split(",")]:
        rms_runs, fails, tracks, walls = [], [], [], []
        for k in range(args.repeats):
            out = tmp / f"x{f:g}-{k}"
            s, _sampler, wall = fly(Path(args.mission), out, "--speedup", f"{f:g}")
            rms_runs.append(s["centroid_cross_track_rms_m"])
            fails += s["failures"]
            tracks.append(track_rms(out, tmp / "sim"))
            walls.append(wall)
        valid = [r for r in rms_runs if r is not None]
        rms = float(np.mean(valid)) if len(valid) == len(rms_runs) else None
        # the mean over the repeats: at 4 cm, one run's RMS moves by several mm with the machine's load
        ok = rms is not None and abs(rms - ref) <= TOLERANCE * ref and not fails
        rows.append({"speedup": f, "cross_track_rms_m": None if rms is None else round(rms, 6),
                     "runs_cross_track_rms_m": [None if r is None else round(r, 6) for r in rms_runs],
                     "relative_to_simulate": None if rms is None else round(rms / ref - 1, 4),
                     "track_rms_vs_simulate_m": round(float(np.mean(tracks)), 3), "failures": fails, "matches": ok,
                     "wall_s": round(float(np.mean(walls)), 1), "loadavg": loadavg()})
        print(json.dumps(rows[-1]), flush=True)
    # the highest speedup up to which every one tried matches (one lucky run above a failing one
    # does not count), and the highest that matched at all
    best = None
    for r in rows:
        if not r["matches"]:
            break
        best = r["speedup"]
    any_best = max((r["speedup"] for r in rows if r["matches"]), default=None)
    doc = {"simulate_cross_track_rms_m": ref, "repeats": args.repeats, "runs": rows, "highest_matching_speedup": best,
           "highest_matching_any": any_best}
    print(json.dumps({"highest_matching_speedup": best, "highest_matching_any": any_best, "simulate_rms_m": ref}))
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=1))


if __name__ == "__main__":
    main()
