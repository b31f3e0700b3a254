"""The run figures of summary.json (docs/conventions.md), from a recorded fleet track (one run).

Input arrays are sampled at the guidance rate: ``t (T,)``, positions ``(T, n, 2)``, target
``s (T,)``. Metres and seconds throughout.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fleetctl.guidance.paths import Path
from fleetctl.guidance.swarm import pairs_entered, pairwise

CONVERGED_M = 1.0  # |cross-track| below this counts as on the path (docs/conventions.md)


def convergence_time(t_s: np.ndarray, cross_track_m: np.ndarray, tol_m: float = CONVERGED_M) -> float | None:
    """Earliest time from which |ν| < tol holds to the end; None if it never does."""
    ok = np.abs(cross_track_m) < tol_m
    if len(ok) == 0 or not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return float(t_s[0] if len(bad) == 0 else t_s[min(bad[-1] + 1, len(t_s) - 1)])


def count_collisions(d_pairs: np.ndarray, eta_m: float) -> int:
    """Entries of any pair into d ≤ 2η over a ``(T, P)`` series of pair distances (a pair already
    inside at the first sample counts once)."""
    if len(d_pairs) == 0:
        return 0
    # the simulator's own definition, applied between consecutive samples
    return int(pairs_entered(d_pairs[:-1], d_pairs[1:], eta_m).sum() + (d_pairs[0] <= 2 * eta_m).sum())


def fleet_metrics(
    t_s: np.ndarray,
    positions_m: np.ndarray,
    s_m: np.ndarray,
    path: Path,
    eta_m: float,
    *,
    collisions: int | None = None,
    min_pair_distance_m: float | None = None,
    alive: np.ndarray | None = None,
) -> dict[str, Any]:
    """summary.json's figures for one run. ``alive (T, n)`` masks boats not in the fleet at a
    sample (a killed boat); ``collisions`` and ``min_pair_distance_m`` may come from the
    simulator's finer physics-step check instead of these samples."""
    T, n = positions_m.shape[:2]
    live = np.ones((T, n), bool) if alive is None else alive.astype(bool)
    w = live.astype(float)
    centroid = (positions_m * w[..., None]).sum(1) / np.maximum(w.sum(1), 1)[:, None]
    xt = path.cross_track(centroid)
    half = t_s >= t_s[0] + (t_s[-1] - t_s[0]) / 2 if T else np.zeros(0, bool)
    _, d = pairwise(positions_m)
    iu = np.triu_indices(n, 1)
    pair_live = live[:, iu[0]] & live[:, iu[1]]
    dp = np.where(pair_live, d[:, iu[0], iu[1]], np.inf)
    if collisions is None:
        collisions = count_collisions(dp, eta_m) if n > 1 else 0
    if min_pair_distance_m is None:
        min_pair_distance_m = float(dp.min()) if n > 1 and np.isfinite(dp).any() else None
    final = d[-1] + np.where(np.eye(n, dtype=bool) | ~(live[-1][:, None] & live[-1][None, :]), np.inf, 0.0)
    nearest = final.min(axis=1)[live[-1]]
    return {
        "centroid_cross_track_rms_m": _f(np.sqrt(np.mean(xt[half] ** 2))) if half.any() else None,
        "centroid_cross_track_max_m": _f(np.max(np.abs(xt[half]))) if half.any() else None,
        "convergence_time_s": convergence_time(t_s, xt),
        "min_pair_distance_m": _f(min_pair_distance_m),
        "collisions": int(collisions),
        "final_mean_neighbour_distance_m": _f(np.mean(nearest[np.isfinite(nearest)])) if np.isfinite(nearest).any() else None,
        "path_progress": _f(float(s_m[-1]) / path.length_m) if len(s_m) else 0.0,
        "duration_s": _f(float(t_s[-1])) if T else 0.0,
    }


def _f(v: Any) -> float | None:
    if v is None:
        return None
    v = float(v)
    return round(v, 6) if math.isfinite(v) else None
