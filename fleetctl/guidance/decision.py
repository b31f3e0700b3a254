"""One boat's guidance tick on its own view of the fleet: the decision the agent makes and the
decentralised batch simulator makes for every boat (docs/agent.md, docs/link-degradation.md).

Pure numpy, no clocks, no sockets: everything a tick needs comes in as arrays with a leading
batch shape ``(...)`` of independent decisions (the agent: ``()``, one boat; the batch
simulator: ``(M,)``, the boats that tick at this physics step across all runs). Each decision
sees itself and ``k`` neighbour slots; a slot not heard (never delivered, or older than the
stale timeout) is masked out, so a batch can give every boat the same ``k = n − 1`` slots.

The tick (docs/agent.md "One agent", steps 3–5):

1. dead reckoning: each reported position advanced by its velocity over its age, the age
   bounded to [0, :data:`MAX_EXTRAPOLATION_S`];
2. the shared virtual target: mean of the own s and the flying neighbours' s, each advanced by
   its ṡ over its age (capped at the path's end); without an own value the median of theirs;
   with neither, 0 (:func:`reconcile_target`);
3. the one law, ``fleetctl.guidance.combined.command``, on the view: the swarm term of this boat
   over the neighbours it hears (eq. 14), the centroid of itself and them, eqs 24, 27, 28–29;
4. the target advanced by ṡ over one guidance period (explicit Euler, clamped to the path).

Between ticks a boat's own s moves on with its last ṡ: at its next tick it is that tick's s
advanced over the *measured* time since (:func:`own_target`), not over the nominal period, so a
late or skipped tick does not lose ṡ·T (docs/agent.md, "Time on real boats"). The batch
simulator ticks exactly on its period, where the two are the same number (``s_next_m``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from missionfile import GuidanceParams, SwarmParams

from .combined import command
from .path_following import advance_target
from .paths import Path
from .swarm import Obstacles

MAX_EXTRAPOLATION_S = 2.0  # emulated: a state is never dead-reckoned further than this
OWN_ROW = np.array([0])  # the boat's own index in its view (itself first, then the neighbours)


@dataclass(frozen=True)
class View:
    """What one boat knows at a tick, for a batch ``(...)`` of boats with ``k`` neighbour slots.

    Positions North, East in the mission's local frame [m] as reported (not advanced); ages in
    emulated s (now − the state's sample time)."""

    own_position_m: np.ndarray  # (..., 2) its own latest position (GLOBAL_POSITION_INT)
    own_velocity_mps: np.ndarray  # (..., 2)
    own_age_s: np.ndarray  # (...)
    position_m: np.ndarray  # (..., k, 2) each neighbour's latest received state
    velocity_mps: np.ndarray  # (..., k, 2)
    age_s: np.ndarray  # (..., k)
    s_m: np.ndarray  # (..., k) their virtual target
    s_dot_mps: np.ndarray  # (..., k)
    heard: np.ndarray  # (..., k) bool: a fresh state is there (delivered, not stale)
    guided: np.ndarray  # (..., k) bool: that neighbour is flying (its s counts)
    # (..., k) bool: a state is there though perhaps no longer fresh (None: only the heard ones);
    # a known slot not heard is a remembered obstacle (eq. L3) while its age ≤ swarm.memory_s
    known: np.ndarray | None = None
    own_heading_rad: np.ndarray | float | None = None  # (...) its compass heading (course control; None: off)
    # (..., k) bool: a heard neighbour out of the formation (yielded to its pilot or autopilot,
    # aborted, fell behind, or without a fix): a repulsive obstacle where it is, out of the
    # centroid and the shared target (docs/agent.md, "Who commands a boat"). None: none
    out_of_formation: np.ndarray | None = None
    # (..., k) the radius of the disc such a neighbour may be in [m] (no fix: comms.payload
    # uncertainty_m), avoided as a whole; 0 for a boat with a fix. None: 0
    uncertainty_m: np.ndarray | None = None


@dataclass(frozen=True)
class Decision:
    """The tick's outputs, each ``(...)``."""

    speed_mps: np.ndarray  # the speed setpoint ‖ẋ_i‖
    heading_rad: np.ndarray  # the heading setpoint
    s_m: np.ndarray  # the reconciled target s the law ran on
    s_dot_mps: np.ndarray  # ṡ of eq. 24 at this tick (published with the next state)
    s_next_m: np.ndarray  # s advanced by ṡ over one period: the boat's s at a next tick on time


def extrapolate(positions_m: np.ndarray, velocities_mps: np.ndarray, age_s: np.ndarray) -> np.ndarray:
    """Dead-reckon positions ``(..., k, 2)`` by their velocities ``(..., k, 2)`` over their ages
    ``(..., k)`` [emulated s], each age bounded to [0, :data:`MAX_EXTRAPOLATION_S`]."""
    return positions_m + velocities_mps * np.clip(age_s, 0.0, MAX_EXTRAPOLATION_S)[..., None]


def own_target(s_m: np.ndarray, s_dot_mps: np.ndarray, since_s: np.ndarray | float, length_m: float) -> np.ndarray:
    """A boat's own s now: the s of its last tick advanced by that tick's ṡ over ``since_s``, the
    measured fleet time since that tick [emulated s] (bounded to [0, :data:`MAX_EXTRAPOLATION_S`]
    as dead reckoning is: a boat that stopped ticking for longer does not run its target away),
    clamped to the path. NaN (no value yet) stays NaN. The batch's tick on its period and the
    agent's tick whenever it comes both take their s from here."""
    return advance_target(s_m, s_dot_mps, np.clip(since_s, 0.0, MAX_EXTRAPOLATION_S), length_m)


def reconcile_target(own_s_m: np.ndarray, neighbour_s_m: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """The shared-target rule: ``own_s (...)`` (NaN: the boat has no value yet) against the
    neighbours' age-advanced values ``(..., k)`` (NaN where a slot does not count).

    With an own value: the mean of it and the counted values. Without: the median of the
    counted values (adopt the fleet's target on (re)joining), or 0 with none. ``(...)``."""
    own = np.asarray(own_s_m, float)
    vals = np.asarray(neighbour_s_m, float)
    counts = np.asarray(counts)
    total = np.where(counts, vals, 0.0).sum(-1)
    n_heard = counts.sum(-1)
    mean = (np.where(np.isnan(own), 0.0, own) + total) / (1 + n_heard)
    if not np.isnan(own).any():  # the usual tick: every boat has its value
        return mean
    # median of the counted values: sort with the uncounted ones last (+inf), take the middle
    srt = np.sort(np.where(counts, vals, np.inf), axis=-1)
    k = srt.shape[-1]
    lo = np.clip((n_heard - 1) // 2, 0, max(k - 1, 0))
    hi = np.clip(n_heard // 2, 0, max(k - 1, 0))
    if k:
        median = 0.5 * (np.take_along_axis(srt, lo[..., None], -1)[..., 0] + np.take_along_axis(srt, hi[..., None], -1)[..., 0])
    else:
        median = np.zeros(own.shape)
    adopt = np.where(n_heard > 0, median, 0.0)
    return np.where(np.isnan(own), adopt, mean)


def remembered(view: View, swarm: SwarmParams) -> Obstacles | None:
    """The boats ``view`` knows but does not hear, as obstacles (eq. L3): each dead-reckoned by
    its velocity over its whole age (at most ``swarm.memory_s``: a boat not heard keeps moving;
    the paper's law forgets it), its distance shortened by ``memory_growth_mps`` × age. None
    when there are none (the law then runs exactly as without memory)."""
    if view.known is None or swarm.memory_s <= 0:
        return None
    age = np.asarray(view.age_s, float)
    obs = np.asarray(view.known, bool) & ~np.asarray(view.heard, bool) & (age <= swarm.memory_s)
    if not obs.any():
        return None
    age = np.where(obs, np.clip(age, 0.0, swarm.memory_s), 0.0)
    # its own last velocity for the dead-reckoning horizon, then the velocity of the boats this
    # one hears now (itself included): a fleet boat keeps moving with the fleet, which turns with
    # the path, where its own last velocity would carry it straight on
    heard = np.asarray(view.heard, bool)
    w = heard.astype(float)
    v_fleet = (np.asarray(view.own_velocity_mps, float) + (np.asarray(view.velocity_mps, float) * w[..., None]).sum(-2)) / (
        1.0 + w.sum(-1)
    )[..., None]
    first = np.minimum(age, MAX_EXTRAPOLATION_S)[..., None]
    pos = (
        np.asarray(view.position_m, float)
        + np.asarray(view.velocity_mps, float) * first
        + v_fleet[..., None, :] * (age[..., None] - first)
    )
    return Obstacles(position_m=pos, shrink_m=swarm.memory_growth_mps * age, mask=obs)


def out_of_formation(view: View) -> tuple[View, Obstacles | None]:
    """``view`` without its heard out-of-formation neighbours (they leave the pair sum, the
    centroid and the target), and those neighbours as exact obstacles: each dead-reckoned
    over its age like a heard boat (a no-fix one stays where it was: it reports no velocity),
    its distance shortened by its uncertainty disc. ``(view, None)`` when there are none."""
    if view.out_of_formation is None:
        return view, None
    oof = np.asarray(view.out_of_formation, bool) & np.asarray(view.heard, bool)
    if not oof.any():
        return view, None
    unc = np.zeros(oof.shape) if view.uncertainty_m is None else np.asarray(view.uncertainty_m, float)
    pos = extrapolate(np.asarray(view.position_m, float), np.asarray(view.velocity_mps, float), np.asarray(view.age_s, float))
    rest = replace(view, heard=np.asarray(view.heard, bool) & ~oof,
                   known=None if view.known is None else np.asarray(view.known, bool) & ~oof, out_of_formation=None)
    # each repels as a boat at its disc's edge would, down to the barrier (swarm.obstacle_sum)
    return rest, Obstacles(position_m=pos, shrink_m=np.where(oof, unc, 0.0), mask=oof, exact=oof)


def _merge(remembered_obs: Obstacles | None, oof: Obstacles | None) -> Obstacles | None:
    """One obstacle set of the remembered slots and the out-of-formation ones (disjoint)."""
    if remembered_obs is None or oof is None:
        return remembered_obs or oof
    m = oof.mask
    return Obstacles(
        position_m=np.where(m[..., None], oof.position_m, remembered_obs.position_m),
        shrink_m=np.where(m, oof.shrink_m, remembered_obs.shrink_m), mask=m | remembered_obs.mask, exact=m,
    )


def decide(
    view: View,
    own_s_m: np.ndarray,
    path: Path,
    swarm: SwarmParams,
    guidance: GuidanceParams,
    *,
    period_s: float,
    follow: bool = True,
) -> Decision:
    """One guidance tick for a batch ``(...)`` of boats, each on its own view (module doc).

    ``own_s_m (...)``: each boat's s before the tick (NaN: none yet). ``period_s``: the guidance
    period over which the target is advanced."""
    view, oof = out_of_formation(view)
    heard = np.asarray(view.heard, bool)
    own_p = np.asarray(view.own_position_m, float)
    own_v = np.asarray(view.own_velocity_mps, float)
    memory = remembered(view, swarm)
    obstacles = _merge(memory, oof)
    # the view: itself first, then the neighbour slots; a slot not heard takes the boat's own
    # reported state and weight 0, so it adds exactly nothing (zero offset, zero gain)
    pos = np.concatenate([own_p[..., None, :], np.where(heard[..., None], view.position_m, own_p[..., None, :])], axis=-2)
    vel = np.concatenate([own_v[..., None, :], np.where(heard[..., None], view.velocity_mps, 0.0)], axis=-2)
    age = np.concatenate([np.asarray(view.own_age_s, float)[..., None], np.where(heard, view.age_s, 0.0)], axis=-1)
    pos = extrapolate(pos, vel, age)
    present = np.concatenate([np.ones(heard.shape[:-1] + (1,), bool), heard], axis=-1)
    counts = heard & np.asarray(view.guided, bool)
    s_est = np.minimum(view.s_m + view.s_dot_mps * np.maximum(view.age_s, 0.0), path.length_m)
    s = reconcile_target(own_s_m, np.where(counts, s_est, np.nan), counts)
    # who hears whom in the view (None: everyone, the law's default): every boat present hears
    # every other. The law reads only this boat's row of it (rows=OWN_ROW), which is
    # ``present`` itself; the commanded centroid velocity needs everyone's swarm term: all rows
    mask = centre = None
    if obstacles is not None or not present.all():  # (out-of-formation slots are not present)
        whole = guidance.centroid_velocity != "measured"
        mask = present[..., :, None] & present[..., None, :] if whole else present[..., None, :]
        centre = present
    if memory is not None:
        # eq. L3: the remembered boats stay in the centroid at their dead-reckoned positions,
        # so that losing a boat's messages does not jump the centroid (a burst) or split the
        # fleet into groups each steering its own centroid onto the path (a partition); they
        # take no part in the pair sum (the obstacle term gives their repulsion)
        pos = np.concatenate([pos[..., :1, :], np.where(memory.mask[..., None], memory.position_m, pos[..., 1:, :])], axis=-2)
        centre = present | np.concatenate([np.zeros(heard.shape[:-1] + (1,), bool), memory.mask], axis=-1)
    cmd = command(
        pos, vel, s, path, swarm, guidance, mask=mask, present=centre, follow=follow,
        rows=OWN_ROW,  # the swarm term of this boat only: O(k), not the O(k²) of everyone's
        obstacles=obstacles,
        headings_rad=None if view.own_heading_rad is None else np.broadcast_to(
            np.asarray(view.own_heading_rad, float)[..., None], pos.shape[:-1]
        ),  # only the own row (OWN_ROW) is read
    )
    s_dot = np.asarray(cmd.target.s_dot_mps)
    return Decision(
        speed_mps=cmd.speed_mps[..., 0],
        heading_rad=cmd.heading_rad[..., 0],
        s_m=s,
        s_dot_mps=s_dot,
        s_next_m=own_target(s, s_dot, period_s, path.length_m),
    )
