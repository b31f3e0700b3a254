"""The operating area's Monte Carlo (docs/operating-area.md): N seeded batch runs of a path along
the area's edge with current and noise; breaches (a boat off the allowed water), entries into 2η,
each run's closest approach to the edge, and the figure.

    nice -n 10 .venv/bin/python bench/area_montecarlo.py configs/area/edge_current.yaml --runs 200 --png docs/operating-area.png
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from fleetctl.guidance.area import area_shape, signed_distance
from fleetctl.sim.batch import simulate
from missionfile import load_mission


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("mission")
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--png")
    a = ap.parse_args()
    m = load_mission(a.mission)
    t0 = time.time()
    r = simulate(m, a.runs, record=True)
    # every boat at every guidance tick (10 Hz) against the allowed water (keep_in − keep_out)
    h, _ = signed_distance(r.positions_m, area_shape(m.area))  # (T, B, n)
    h = np.where(np.isnan(h), np.inf, h)
    per_run = h.min(axis=(0, 2))
    breaches = int((per_run < 0).sum())
    print(f"{a.runs} runs, {m.count} boats, wall {time.time() - t0:.1f} s: runs with a breach {breaches}, "
          f"entries into 2η {int(r.collisions.sum())}, closest approach to the edge {per_run.min():.2f} m "
          f"(median of the runs {np.median(per_run):.2f} m; margin {m.area.margin_m:g} m), "
          f"min pair distance {r.min_pair_distance_m.min():.2f} m, done {int(np.isfinite(r.done_s).sum())}/{a.runs}")
    if a.png:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from fleetctl.recording.plots import draw_area

        fig, (ax, hx) = plt.subplots(1, 2, figsize=(12, 4.5), gridspec_kw={"width_ratios": [2.2, 1]})
        draw_area(ax, m.area)
        for b in range(min(a.runs, 40)):
            for i in range(m.count):
                ax.plot(r.positions_m[:, b, i, 1], r.positions_m[:, b, i, 0], lw=0.3, color="#335", alpha=0.5)
        s = np.linspace(0, r.path.length_m, 200)
        p = np.asarray(r.path.position(s))
        ax.plot(p[:, 1], p[:, 0], "k--", lw=1, label="path")
        ax.set_aspect("equal")
        ax.set_xlabel("East [m]")
        ax.set_ylabel("North [m]")
        ax.set_title(f"{min(a.runs, 40)} of {a.runs} runs: current {m.disturbance.current.speed_mps:g} m/s towards North")
        ax.legend(loc="lower right", fontsize=8)
        hx.hist(per_run, bins=30, color="#335")
        hx.axvline(m.area.margin_m, color="r", ls=":", label=f"margin {m.area.margin_m:g} m")
        hx.axvline(0, color="r", label="edge (breach)")
        hx.set_xlabel("closest approach of a run's boats to the edge [m]")
        hx.set_ylabel("runs")
        hx.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(a.png, dpi=110)
        print(f"figure: {a.png}")


if __name__ == "__main__":
    main()
