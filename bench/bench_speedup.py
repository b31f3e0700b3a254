"""The highest --speedup at n = 4 whose mission still matches `fleetctl simulate`.

    .venv/bin/python bench/bench_speedup.py [--json OUT.json] [--speedups 5,10,20,30,50]

Flies configs/paper/exp2_path_following.yaml with `fleetctl mission --speedup F` for each F
(ascending) and once with `fleetctl simulate`; a speedup matches when the centroid cross-track
RMS is within 10 % of the simulator's and the run has no failure. Also reported: the RMS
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
    ap.add_argument("--speedups", default="5,10,20,30,50")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_speedup_"))
    subprocess.run([sys.executable, "-m", "fleetctl", "simulate", args.mission, "--out", str(tmp / "sim")], cwd=REPO, check=True, capture_output=True)
    sim = json.loads((tmp / "sim/summary.json").read_text())
    ref = sim["centroid_cross_track_rms_m"]
    rows, best = [], None
    for f in [float(v) for v in args.speedups.split(",")]:
        out = tmp / f"x{f:g}"
        s, _sampler, wall = fly(Path(args.mission), out, "--speedup", f"{f:g}")
        rms = s["centroid_cross_track_rms_m"]
        ok = rms is not None and abs(rms - ref) <= TOLERANCE * ref and not s["failures"]
        rows.append({"speedup": f, "cross_track_rms_m": rms, "relative_to_simulate": None if rms is None else round(rms / ref - 1, 4),
                     "track_rms_vs_simulate_m": round(track_rms(out, tmp / "sim"), 3), "failures": s["failures"], "matches": ok,
                     "wall_s": round(wall, 1), "loadavg": loadavg()})
        print(json.dumps(rows[-1]), flush=True)
        if ok:
            best = f
    doc = {"simulate_cross_track_rms_m": ref, "runs": rows, "highest_matching_speedup": best}
    print(json.dumps({"highest_matching_speedup": best, "simulate_rms_m": ref}))
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=1))


if __name__ == "__main__":
    main()
