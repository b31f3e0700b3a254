"""The run figures of summary.json (docs/conventions.md), from a recorded fleet track (one run).

Input arrays are sampled at the guidance rate: ``t (T,)``, positions ``(T, n, 2)``, target
``s (T,)``. Metres and seconds throughout.

A ``course`` (experiment 1: the fleet gathers and holds a heading) has no path: its line is only
a carrier for the target law, so it gets no path length, progress, cross-track or convergence.
What a course means is reported instead (:func:`course_figures`): how well the boats agree on
the course and the speed, and how they are spaced.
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
    course: bool = False,
    velocities_mps: np.ndarray | None = None,
) -> dict[str, Any]:
    """summary.json's figures for one run. ``alive (T, n)`` masks boats not in the fleet at a
    sample (a killed boat); ``collisions`` and ``min_pair_distance_m`` may come from the
    simulator's finer physics-step check instead of these samples. ``course``: the mission is a
    course (module doc): no path figures, the course's instead, from ``velocities_mps (T, n, 2)``
    where given (a mission's reported velocities), else from the positions differenced."""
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
    if course:
        return {
            "min_pair_distance_m": _f(min_pair_distance_m),
            "collisions": int(collisions),
            "final_mean_neighbour_distance_m": _f(np.mean(nearest[np.isfinite(nearest)])) if np.isfinite(nearest).any() else None,
            **course_figures(t_s, positions_m, live, float(path.tangent_angle(0.0)), velocities_mps),
            "duration_s": _f(float(t_s[-1])) if T else 0.0,
        }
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


def course_figures(t_s: np.ndarray, positions_m: np.ndarray, live: np.ndarray, course_rad: float,
                   velocities_mps: np.ndarray | None = None) -> dict[str, Any]:
    """A course's figures over the run's second half (as the path's cross-track is), from the
    boats' velocities over ground: ``velocities_mps (T, n, 2)`` (a mission's telemetry: a
    difference of its resampled, quantised positions would be noise), else the positions
    differenced between samples (a simulation's exact track):

    - ``course_error_rms_deg``: the fleet's (centroid's) course over ground against the commanded one;
    - ``heading_spread_deg``: the boats' courses about their mean (circular standard deviation,
      mean over the samples): do they agree on where to go;
    - ``centroid_speed_mps`` and ``speed_spread_mps``: the centroid's mean speed, and the boats'
      speeds' standard deviation about their mean (mean over the samples).
    Spacing is ``min_pair_distance_m`` and ``final_mean_neighbour_distance_m`` beside them."""
    T = len(t_s)
    none = {"course_error_rms_deg": None, "heading_spread_deg": None, "centroid_speed_mps": None, "speed_spread_mps": None}
    if T < 3:
        return none
    if velocities_mps is not None:
        v = np.asarray(velocities_mps, float)[1:]  # at the later sample, as the differences are
    else:
        dt = np.diff(t_s)[:, None, None]
        v = np.diff(positions_m, axis=0) / np.where(dt > 0, dt, np.nan)  # (T-1, n, 2), at the later sample
    ok = live[1:] & live[:-1] & np.isfinite(v).all(-1)
    half = (t_s[1:] >= t_s[0] + (t_s[-1] - t_s[0]) / 2) & ok.any(1)
    if not half.any():
        return none
    v, ok = v[half], ok[half]
    w = ok.astype(float)
    vc = np.nansum(np.where(ok[..., None], v, 0.0), axis=1) / np.maximum(w.sum(1), 1)[:, None]
    err = np.angle(np.exp(1j * (np.arctan2(vc[:, 1], vc[:, 0]) - course_rad)))
    ang = np.arctan2(v[..., 1], v[..., 0])
    r = np.abs((np.exp(1j * np.where(ok, ang, 0.0)) * w).sum(1)) / np.maximum(w.sum(1), 1)
    spread = np.sqrt(-2.0 * np.log(np.clip(r, 1e-12, 1.0)))
    speed = np.hypot(v[..., 0], v[..., 1])
    mean_speed = (np.where(ok, speed, 0.0)).sum(1) / np.maximum(w.sum(1), 1)
    speed_sd = np.sqrt((np.where(ok, (speed - mean_speed[:, None]) ** 2, 0.0)).sum(1) / np.maximum(w.sum(1), 1))
    return {
        "course_error_rms_deg": _f(np.degrees(np.sqrt(np.mean(err**2)))),
        "heading_spread_deg": _f(np.degrees(np.mean(spread))),
        "centroid_speed_mps": _f(np.mean(np.hypot(vc[:, 0], vc[:, 1]))),
        "speed_spread_mps": _f(np.mean(speed_sd)),
    }


def headline(s: dict[str, Any]) -> str:
    """The console's one line of a run's figures: a path's (cross-track, progress) or a course's
    (course error, heading and speed spread), then the spacing."""
    def f(key: str, fmt: str = ".3f") -> str:
        v = s.get(key)
        return "n/a" if v is None else format(v, fmt)

    if "course_error_rms_deg" in s:
        what = (f"course error RMS {f('course_error_rms_deg', '.2f')} deg, heading spread {f('heading_spread_deg', '.2f')} deg, "
                f"centroid speed {f('centroid_speed_mps')} m/s (spread {f('speed_spread_mps')})")
    else:
        what = (f"centroid cross-track RMS {f('centroid_cross_track_rms_m')} m (max {f('centroid_cross_track_max_m')}), "
                f"progress {f('path_progress')}")
    return (f"collisions {s.get('collisions', 0)}, {what}, min distance {f('min_pair_distance_m', '.2f')} m, "
            f"duration {f('duration_s', '.1f')} s")


def _f(v: Any) -> float | None:
    if v is None:
        return None
    v = float(v)
    return round(v, 6) if math.isfinite(v) else None
