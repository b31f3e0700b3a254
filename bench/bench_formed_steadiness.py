"""How steady a big fleet is once formed (docs/formation-safety.md, "Eq. L2'' far out"): n boats
from a 60 m disc on a course, flown long enough to form (bench_gathering's course run times
``--duration-factor``), then in the last 20 s the worst boat's heading std (relative to the
fleet's mean heading) and speed std; the radius over the compact equilibrium's along the way.

    .venv/bin/python bench/bench_formed_steadiness.py --count 64 --runs 6                                # the default law
    .venv/bin/python bench/bench_formed_steadiness.py --count 64 --runs 6 --swarm "cohesion_slide_far_m=1"
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _rows import parse_swarm  # noqa: E402
from bench_gathering import mission  # noqa: E402

from fleetctl.guidance.gathering import compact_radius_m, gathered  # noqa: E402
from fleetctl.sim.batch import simulate  # noqa: E402

WINDOW_S = 20.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=64)
    ap.add_argument("--runs", type=int, default=6)
    ap.add_argument("--duration-factor", type=float, default=2.5, help="times bench_gathering's course run (700 s for a 60 m disc)")
    ap.add_argument("--swarm", default="", help="swarm: keys, e.g. \"cohesion_slide_far_m=1\"")
    args = ap.parse_args()
    m = mission(args.count, "disc 60", "course", "compact", parse_swarm(args.swarm), args.duration_factor)
    r = simulate(m, args.runs, stop_when_done=False)
    g = gathered(r.positions_m[:: max(1, round(m.guidance.rate_hz))], m.swarm)  # 1 Hz
    ratio = g.radius_m / compact_radius_m(args.count, m.swarm)  # (T1, runs)
    print(f"n {args.count}, {m.duration_s:.0f} s, {args.runs} runs, swarm {args.swarm or 'default'}: "
          f"entries {int(r.collisions.sum())}, least distance {r.min_pair_distance_m.min():.2f} m")
    for t in np.linspace(0, len(ratio) - 1, 8).astype(int):
        print(f"  t {t:4d} s  R/R_c mean {ratio[t].mean():.3f} max {ratio[t].max():.3f}  gathered {g.ok[t].mean():.2f}")
    win = r.t_s >= r.t_s[-1] - WINDOW_S
    psi = r.heading_rad[win]  # (T, runs, n)
    mean = np.angle(np.exp(1j * psi).mean(axis=2, keepdims=True))
    heading_std = np.degrees(np.std(np.angle(np.exp(1j * (psi - mean))), axis=0))
    speed_std = np.std(r.speed_mps[win], axis=0)
    print(f"  last {WINDOW_S:g} s: heading std max {heading_std.max():.2f}° median {np.median(heading_std):.2f}°, "
          f"speed std max {speed_std.max():.3f} m/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
