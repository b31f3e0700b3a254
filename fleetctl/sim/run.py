"""`fleetctl simulate`: one in-process run of a mission (full information or own views), written as a run folder."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from fleetctl.evaluation.metrics import fleet_metrics
from fleetctl.recording.run_folder import write_summary, write_telemetry
from missionfile import Mission

from .batch import BatchResult, simulate


@dataclass(frozen=True)
class Outcome:
    summary: dict[str, Any]
    failures: list[str]  # why the run counts as failed (exit code 1); empty when it succeeded
    out: FsPath


def failures_of(figures: dict[str, Any], path_kind: str, progress_needed: float = 0.95) -> list[str]:
    """The reasons a finished run failed, each named (exit code 1: docs/conventions.md)."""
    why = []
    if figures["collisions"]:
        why.append(f"{figures['collisions']} collision(s): pairs entered d <= 2*eta (min distance {figures['min_pair_distance_m'] or 0:.2f} m)")
    if path_kind != "course":
        if figures["convergence_time_s"] is None:
            why.append("the centroid never converged to the path (|cross-track| < 1 m to the end)")
        progress = figures["path_progress"] or 0.0
        if progress < progress_needed:
            why.append(f"path not done: progress {progress:.2f}")
    return why


def summarise(mission: Mission, r: BatchResult, run: int = 0) -> dict[str, Any]:
    """summary figures of run ``run`` of a batch, with the simulator's physics-step collision count."""
    assert r.positions_m is not None and r.s_m is not None, "a batch recorded with record=True"
    fig = fleet_metrics(
        r.t_s,
        r.positions_m[:, run],
        r.s_m[:, run],
        r.path,
        mission.swarm.eta_m,
        collisions=int(r.collisions[run]),
        min_pair_distance_m=float(r.min_pair_distance_m[run]) if mission.count > 1 else None,
        course=mission.path.kind == "course",
    )
    if mission.path.kind != "course":  # a course has no path to be done
        fig["path_done"] = bool(np.isfinite(r.done_s[run]))
    if r.sent is not None and r.delivered is not None:
        fig["delivered_share"] = round(float(r.delivered[run] / max(r.sent[run], 1)), 4)
    assert r.speed_mps is not None and r.heading_rad is not None
    last = r.t_s >= r.t_s[-1] - 10.0
    fig["final_speed_mean_mps"] = [round(float(v), 4) for v in r.speed_mps[last, run].mean(axis=0)]
    fig["final_heading_swing_deg"] = [
        round(float(v), 2) for v in np.degrees(np.ptp(np.unwrap(r.heading_rad[last, run], axis=0), axis=0))
    ]
    return fig


def run_simulation(
    mission: Mission, out: FsPath, *, command: str, progress: Callable[[int, int], None] | None = None, information: str = "auto",
    plots: bool = True,
) -> Outcome:
    """One seeded run in process and its run folder (``plots=False``, `fleetctl simulate --no-plots`:
    without trajectory.png and profiles.png, the most of a short run's seconds after the physics)."""
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    r = simulate(mission, 1, progress=progress, information=information)
    assert r.positions_m is not None and r.speed_mps is not None and r.heading_rad is not None and r.s_m is not None
    assert r.speed_ref_mps is not None and r.heading_ref_rad is not None
    fig = summarise(mission, r)
    title = f"{mission.name} (simulate, seed {mission.seed})"
    write_telemetry(out, r.t_s, r.positions_m[:, 0], r.speed_mps[:, 0], r.heading_rad[:, 0], r.speed_ref_mps[:, 0], r.heading_ref_rad[:, 0])
    if plots:
        from fleetctl.recording.plots import plot_profiles, plot_trajectory  # matplotlib: only where a run draws

        plot_trajectory(out, r.positions_m[:, 0], r.path, title, area=mission.area)
        plot_profiles(out, r.t_s, r.speed_mps[:, 0], r.heading_rad[:, 0], r.speed_ref_mps[:, 0], r.heading_ref_rad[:, 0], title)
    fails = failures_of(fig, mission.path.kind)
    extra = {"mode": "simulate", "information": r.information, "partial": False, "failures": fails,
             "path_length_m": None if mission.path.kind == "course" else round(r.path.length_m, 3)}  # a course has none
    write_summary(out, fig, mission, command=command, wall_time_s=time.perf_counter() - t0, extra=extra)
    from fleetctl.recording.views import write_views  # fleet.mcap and report.html (docs/visualisation.md)

    write_views(out, mission, r.path, r.t_s, r.positions_m[:, 0], r.speed_mps[:, 0], r.heading_rad[:, 0], r.speed_ref_mps[:, 0],
                r.heading_ref_rad[:, 0], r.s_m[:, 0])
    return Outcome(summary={**fig, **extra}, failures=fails, out=out)
