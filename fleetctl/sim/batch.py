"""The in-process batch simulator: many independent runs of a fleet stepped at once in numpy.

Two ways to steer (``information``):

- ``full``: full information, the paper's simulation: every boat sees every other within the
  swarm's range R (or whatever ``link_mask`` delivers), one centroid and one virtual target
  ``(B,)`` for the fleet, every boat ticks at the same instant (Table I uses it);
- ``own``: each boat steers on its own view, as its agent does: its own tick phase, its
  neighbours' states through the mission's link model and a delay line, dead reckoning, the
  stale timeout, its own centroid and s (:mod:`fleetctl.sim.decentralised`);
- ``auto`` (the default): ``own`` when the mission's ``network:`` section loses or delays
  anything (:func:`comms.degradation.passes_all` is false), else ``full``.

Both use exactly the laws of fleetctl.guidance and the boat of vehicle_sim. Arrays carry a
leading run dimension B: positions ``(B, n, 2)``.

Timing mirrors the HIL fleet: the boats' plant and loops at ``vehicle.physics_dt_s``, guidance
(setpoints, virtual target) at ``guidance.rate_hz`` held in between, disturbances drawn every
``disturbance.noise_period_s``. A single run is a batch of one.
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from comms.degradation import BatchLinkModel, degrades, passes_all
from fleetctl.guidance.combined import boat_sum, command
from fleetctl.guidance.path_following import advance_target
from fleetctl.guidance.paths import Path, path_for  # noqa: F401  (path_for lives with the paths; re-exported)
from fleetctl.guidance.swarm import pair_distances, pairs_entered
from missionfile import Mission
from missionfile.start import initial_poses
from vehicle_sim.disturbance import boat_keys, draw_disturbance
from vehicle_sim.fleet_boats import fleet_params, mission_boats
from vehicle_sim.model import BoatState, heading, step

from .decentralised import OwnViews, Probe

LinkMask = Callable[[float, np.ndarray], np.ndarray]  # (t_s, positions (B, n, 2)) → (B, n, n) bool
Progress = Callable[[int, int], None]
INFORMATION = ("auto", "full", "own")


@dataclass
class BatchResult:
    """What a batch produced. Recorded arrays (``record=True``) are sampled at the guidance rate."""

    path: Path
    t_s: np.ndarray  # (T,)
    positions_m: np.ndarray | None  # (T, B, n, 2)
    speed_mps: np.ndarray | None  # (T, B, n) surge speed
    heading_rad: np.ndarray | None  # (T, B, n)
    speed_ref_mps: np.ndarray | None  # (T, B, n)
    heading_ref_rad: np.ndarray | None  # (T, B, n)
    s_m: np.ndarray | None  # (T, B) the fleet's target (own views: the boats' mean)
    collisions: np.ndarray  # (B,) pair entries into d ≤ 2η
    min_pair_distance_m: np.ndarray  # (B,)
    done_s: np.ndarray  # (B,) time the path was done, nan if not
    final_s_m: np.ndarray  # (B,)
    final_positions_m: np.ndarray  # (B, n, 2) when the simulation stopped
    duration_s: float  # emulated time simulated
    information: str = "full"  # "full" or "own" (module doc)
    centroid_m: np.ndarray | None = None  # (T, B, 2) the fleet's true centroid at t_s (always recorded)
    sent: np.ndarray | None = None  # (B,) own views: state messages on links (one per receiver)
    delivered: np.ndarray | None = None  # (B,) own views: of them delivered


# glibc's M_TOP_PAD: the free memory malloc keeps at the top of the heap instead of handing it
# back to the kernel. A batch step makes and frees dozens of (B, n) temporaries; with the default
# pad (128 kB) the heap shrinks and grows again at every numpy call, and each regrowth is page
# faults (the counts with and without the pad in Table I's runs: docs/benchmarks.md, "Sweeps and
# the decentralised batch"). Linux/glibc only.
HEAP_TOP_PAD_BYTES = 64 << 20
_M_TOP_PAD = -2  # from glibc's malloc.h
_heap_pad_set: bool | None = None  # None: not asked yet in this process


def keep_heap_top(pad_bytes: int = HEAP_TOP_PAD_BYTES) -> bool:
    """Ask glibc's malloc to keep ``pad_bytes`` at the top of the heap, once per process (the
    process pool's forked workers inherit it). False where there is no glibc (musl, macOS)."""
    global _heap_pad_set
    if _heap_pad_set is None:
        try:
            _heap_pad_set = bool(ctypes.CDLL(None).mallopt(_M_TOP_PAD, int(pad_bytes)))
        except (OSError, AttributeError):  # no mallopt in this libc
            _heap_pad_set = False
    return _heap_pad_set


def run_seeds_for(mission: Mission, runs: int) -> np.ndarray:
    """Seeds of runs 0..runs−1 of a mission: run 0 uses the mission's seed itself."""
    return mission.seed + np.arange(runs, dtype=np.int64) * 1_000_003


def resolve_information(mission: Mission, information: str = "auto") -> str:
    """``full`` or ``own`` for a mission (module doc: ``auto`` is ``own`` when the network loses
    or delays anything)."""
    if information not in INFORMATION:
        raise ValueError(f"information must be one of {', '.join(INFORMATION)}, got {information!r}")
    if information == "auto":
        return "full" if passes_all(mission.network) else "own"
    return information


def simulate(
    mission: Mission,
    runs: int = 1,
    *,
    run_seeds: np.ndarray | None = None,
    current_ne_mps: np.ndarray | None = None,
    position_sigma_m: np.ndarray | None = None,
    link_mask: LinkMask | None = None,
    record: bool = True,
    stop_when_done: bool = True,
    progress: Progress | None = None,
    information: str = "auto",
    probe: Probe | None = None,
) -> BatchResult:
    """Simulate ``runs`` independent runs of ``mission``.

    ``current_ne_mps (B, 2)`` and ``position_sigma_m (B,)`` override the mission's current and
    σd per run (Monte Carlo sets); ``run_seeds (B,)`` fix each run's start and noise.
    ``information``: ``full``, ``own`` or ``auto`` (module doc). ``probe``: called with every
    own-view tick's inputs and decision (tests).
    """
    keep_heap_top()
    information = "full" if link_mask is not None else resolve_information(mission, information)
    seeds = run_seeds_for(mission, runs) if run_seeds is None else np.asarray(run_seeds, dtype=np.int64)
    B, n = len(seeds), mission.count
    dist, gd = mission.disturbance, mission.guidance
    boat = fleet_params(mission_boats(mission))  # a mixed fleet: each parameter an array (n,) over the boats
    path = path_for(mission)
    follow = mission.path.kind != "course"
    dt = boat.physics_dt_s
    n_guid = max(1, round(1.0 / (gd.rate_hz * dt)))
    n_noise = max(1, round(dist.noise_period_s / dt))
    dt_guid = n_guid * dt
    steps = int(math.ceil(mission.duration_s / dt - 1e-9))

    if information == "full" and link_mask is None and degrades(mission.network):
        # the mission's network model, the same one the HIL agents apply on receipt, decides
        # who hears whom at each guidance step (the swarm term); the centroid and the target
        # stay full-information here, so this is the best a degraded fleet can do
        net = mission.network
        model = BatchLinkModel(net, n, seed=net.seed if net.seed is not None else mission.seed, batch_shape=(B,))
        link_mask = model.mask
    pos0, head0 = initial_poses(mission, seeds)
    state = BoatState.at_rest(pos0[..., 0], pos0[..., 1], head0)
    keys = boat_keys(seeds, n)
    current = np.broadcast_to(
        np.asarray(dist.current.velocity_ne if current_ne_mps is None else current_ne_mps, float), (B, 2)
    )[:, None, :]
    sigma_pos: Any = dist.position_sigma_m if position_sigma_m is None else np.asarray(position_sigma_m, float)[:, None]

    s = np.zeros(B)
    speed_ref = np.zeros((B, n))
    heading_ref = head0.copy()
    speed_noise = heading_noise = np.zeros((B, n))
    # pair distances (B, n(n−1)/2), checked at every physics step: a pair entering d ≤ 2η
    # between two guidance ticks still counts (Table I)
    d_prev = pair_distances(state.x_m, state.y_m)
    collisions = np.zeros(B, dtype=np.int64)
    min_pairs = d_prev.copy()  # (B, P) each pair's closest approach (reduced over pairs at the end)
    done_s = np.full(B, np.nan)
    end_point = path.position(path.length_m)
    rec: dict[str, list[Any]] = {k: [] for k in ("t", "pos", "u", "psi", "uref", "psiref", "s", "centroid")}
    views = OwnViews(mission, seeds, path, follow, dt, probe) if information == "own" else None
    if views is not None:
        views.start(state.position_m, state.velocity_mps)
        speed_ref = speed_ref.copy()
        heading_ref = heading_ref.copy()
    # Runs that are done are dropped from the arrays (their figures are final: nothing counts
    # after done), so a batch costs the run-steps its runs fly, not B × its slowest run. Only
    # without recording, on the full-information path with no link model (those hold (B, ...)
    # state of their own). Results go back by each row's run index.
    compact = not record and stop_when_done and views is None and link_mask is None
    live = np.arange(B)  # the run index of each row
    out_collisions, out_min_d, out_done = collisions.copy(), np.full(B, np.inf), done_s.copy()
    out_pos, out_s = np.zeros((B, n, 2)), np.zeros(B)

    def retire(rows: np.ndarray) -> None:
        """Write rows' figures into the outputs (by run index)."""
        r = live[rows]
        out_collisions[r], out_done[r] = collisions[rows], done_s[rows]
        if n > 1:
            out_min_d[r] = min_pairs[rows].min(axis=1)
        out_pos[r], out_s[r] = state.position_m[rows], (s if views is None else views.mean_s())[rows]

    k = 0
    for k in range(steps):
        t = k * dt
        if views is not None:
            ticked = views.tick(k, state.position_m, state.velocity_mps, heading(state) if gd.course_control else None)
            if ticked is not None:  # each boat's setpoint is held until its own next tick
                rb, ri, d = ticked
                speed_ref[rb, ri] = d.speed_mps
                heading_ref[rb, ri] = d.heading_rad
        if k % n_guid == 0:
            positions = state.position_m
            if views is None:
                mask = link_mask(t, positions) if link_mask is not None else None
                cmd = command(
                    positions, state.velocity_mps, s, path, mission.swarm, gd, mask=mask, follow=follow,
                    headings_rad=heading(state) if gd.course_control else None,  # read only by course control
                )
                speed_ref, heading_ref = cmd.speed_mps, cmd.heading_rad
                s_fleet = s
            else:
                s_fleet = views.fleet_s()  # the supervisor's rule: the furthest target any boat holds
            active = np.isnan(done_s)
            centroid = boat_sum(positions) / n  # the fleet's true centroid (positions.mean(axis=1), its bits)
            finished = active & (s_fleet >= path.length_m - 1e-9) & (
                np.hypot(*(centroid - end_point).T) <= gd.end_tolerance_m
            )
            done_s = np.where(finished, t, done_s)
            active = np.isnan(done_s)  # done_s changes only here: the physics steps reuse it
            rec["t"].append(np.float64(t))
            if compact:
                full = np.full((B, 2), np.nan)
                full[live] = centroid
                rec["centroid"].append(full)
            else:
                rec["centroid"].append(centroid)
            if record:
                rec["pos"].append(positions)
                rec["u"].append(state.u_mps.copy())
                rec["psi"].append(heading(state))
                rec["uref"].append(speed_ref)
                rec["psiref"].append(heading_ref)
                rec["s"].append(s.copy() if views is None else views.mean_s())
            if stop_when_done and not np.any(np.isnan(done_s)):
                break
            if views is None:
                s = advance_target(s, cmd.target.s_dot_mps, dt_guid, path.length_m)
            flying = np.isnan(done_s)
            if compact and flying.sum() <= 0.9 * len(live):
                retire(np.flatnonzero(~flying))
                rows = np.flatnonzero(flying)
                live = live[rows]
                state = BoatState(*(getattr(state, f.name)[rows] for f in fields(BoatState)))
                keys, current, s = keys[rows], current[rows], s[rows]
                speed_ref, heading_ref = speed_ref[rows], heading_ref[rows]
                speed_noise, heading_noise = speed_noise[rows], heading_noise[rows]
                if np.ndim(sigma_pos):
                    sigma_pos = sigma_pos[rows]
                d_prev, collisions, min_pairs, done_s = d_prev[rows], collisions[rows], min_pairs[rows], done_s[rows]
                active = active[rows]
        if k % n_noise == 0:
            speed_noise, heading_noise, kick = draw_disturbance(
                keys, k // n_noise, dist.speed_sigma_mps, dist.heading_sigma_rad, sigma_pos
            )
            if np.any(kick):
                state.x_m = state.x_m + kick[..., 0]  # Table I: positions perturbed by N(0, σd)
                state.y_m = state.y_m + kick[..., 1]
        state = step(state, speed_ref, heading_ref, boat, dt, current, speed_noise, heading_noise)
        d_now = pair_distances(state.x_m, state.y_m)
        if n > 1:  # nothing counts for a run once it is done
            np.add(collisions, pairs_entered(d_prev, d_now, mission.swarm.eta_m), out=collisions, where=active)
            np.minimum(min_pairs, d_now, out=min_pairs, where=active[:, None])
        d_prev = d_now
        if progress is not None and k % 50 == 0:
            progress(k, steps)
    if progress is not None:
        progress(steps, steps)
    retire(np.arange(len(live)))
    stacked = {key: np.stack(v) for key, v in rec.items() if v}
    duration = float(np.nanmax(out_done)) if not np.any(np.isnan(out_done)) else steps * dt
    return BatchResult(
        path=path,
        t_s=stacked.get("t", np.zeros(0)),
        positions_m=stacked.get("pos"),
        speed_mps=stacked.get("u"),
        heading_rad=stacked.get("psi"),
        speed_ref_mps=stacked.get("uref"),
        heading_ref_rad=stacked.get("psiref"),
        s_m=stacked.get("s"),
        collisions=out_collisions,
        min_pair_distance_m=out_min_d,
        done_s=out_done,
        final_s_m=out_s,
        final_positions_m=out_pos,
        duration_s=duration,
        information=information,
        centroid_m=stacked.get("centroid"),
        sent=None if views is None else views.sent,
        delivered=None if views is None else views.delivered,
    )
