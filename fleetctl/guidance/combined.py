"""The combined law (paper §VIII, eqs 28–30): swarm term plus the common guidance velocity,
turned into the speed and heading setpoints an autopilot takes. Vectorised over ``(...)``."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from missionfile import GuidanceParams, SwarmParams

from .area import area_velocity
from .path_following import TargetLaw, guidance_velocity, target_law
from .paths import Path
from .swarm import Obstacles, cohesion_velocity, nearest_and_slide_stop_m, swarm_velocity


@dataclass(frozen=True)
class Command:
    """One guidance step for every boat of a batch of fleets."""

    speed_mps: np.ndarray  # (..., n)  ‖ẋ_i‖
    heading_rad: np.ndarray  # (..., n)  atan2 of ẋ_i, from North towards East
    velocity_mps: np.ndarray  # (..., n, 2)  ẋ_i = us_i + ug (eq. 28)
    swarm_mps: np.ndarray  # (..., n, 2)  us_i (eq. 14)
    target: TargetLaw  # fields (...)


def to_setpoints(velocity_mps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Speed ‖v‖ and heading atan2(v_E, v_N) of ``(..., 2)`` velocities."""
    return np.hypot(velocity_mps[..., 0], velocity_mps[..., 1]), np.arctan2(velocity_mps[..., 1], velocity_mps[..., 0])


def boat_sum(a: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """Σ_i w_i a_i over the boats: ``a (..., n, 2)`` weighted by ``w (..., n)`` (None: all 1),
    ``(..., 2)``.

    The same products and the same order of the sum as ``(a * w[..., None]).sum(-2)``, whose
    loops run along the 2 coordinates; einsum's run along the boats: 4× faster for a batch of
    thousands of fleets (docs/benchmarks.md, Table I)."""
    return np.einsum("...nk->...k", a) if w is None else np.einsum("...nk,...n->...k", a, w)


MAX_CRAB_RAD = math.radians(30.0)  # a larger measured crab is a turn or a stop, not a current
MIN_CRAB_SPEED_MPS = 0.3  # below this the ground course is GPS noise


def crab_angle(velocity_mps: np.ndarray, heading_rad: np.ndarray) -> np.ndarray:
    """β_c = χ − ψ: the ground course of ``velocity_mps (..., 2)`` less the compass heading
    ``(...)``, wrapped, clipped to ±:data:`MAX_CRAB_RAD`, 0 below :data:`MIN_CRAB_SPEED_MPS`.

    Steering ψ* − β_c holds the course χ = ψ* whatever drifts the boat (current, wind), the way a
    helmsman crabs across a tide; it needs no speed-through-water sensor."""
    chi = np.arctan2(velocity_mps[..., 1], velocity_mps[..., 0])
    beta = np.angle(np.exp(1j * (chi - heading_rad)))
    moving = np.hypot(velocity_mps[..., 0], velocity_mps[..., 1]) >= MIN_CRAB_SPEED_MPS
    return np.where(moving, np.clip(beta, -MAX_CRAB_RAD, MAX_CRAB_RAD), 0.0)


def command(
    positions_m: np.ndarray,
    velocities_mps: np.ndarray,
    s_m: np.ndarray,
    path: Path,
    swarm: SwarmParams,
    guidance: GuidanceParams,
    *,
    mask: np.ndarray | None = None,
    present: np.ndarray | None = None,
    follow: bool = True,
    rows: np.ndarray | None = None,
    obstacles: Obstacles | None = None,
    headings_rad: np.ndarray | None = None,
) -> Command:
    """The whole law for boats ``(..., n, 2)`` with velocities ``(..., n, 2)`` and target s ``(...)``.

    ``mask (..., n, n)``: who hears whom (network, range); ``present (..., n)``: which boats take
    part in the centroid (an agent's view: itself and the neighbours it hears; default all).
    The forward-motion constraint (eq. 30) holds because the mission parser enforces
    k < u* (the lattice law: k + c < u*), so ‖us_i‖ < ‖ug‖.

    ``swarm.law == "lattice"`` adds the cohesion term uc_i (eq. L2) to us_i; in the
    ``commanded`` centroid-velocity mode the centroid's velocity is formed before it (uc is
    zero for a formed fleet and small beside ug otherwise).

    ``rows (m,)``: compute the boats' setpoints only for these (an agent: ``[0]``, itself); the
    centroid still takes every present boat. Speeds, headings, velocities are then ``(..., m)``.
    ``obstacles``: boats remembered but not heard (eq. L3), for the boats ``rows`` (or all).
    ``headings_rad (..., n)``: the boats' compass headings; with ``guidance.course_control`` each
    heading setpoint is corrected by the boat's crab angle (:func:`crab_angle`).
    """
    if present is None:
        w = np.ones(positions_m.shape[:-1])
    else:
        w = present.astype(float)
    count = np.maximum(w.sum(-1), 1.0)[..., None]
    centroid = boat_sum(positions_m, w) / count  # x̄, the barycentre of §III
    if guidance.centroid_velocity == "measured":
        us = swarm_velocity(positions_m, swarm, mask, rows, obstacles)  # eq. 14 (+ L3)
        vbar = boat_sum(velocities_mps, w) / count
        law = target_law(path, s_m, centroid, vbar, guidance, follow)
    else:
        # commanded: ψ* does not depend on U or β, so the centroid's commanded velocity
        # mean(us) + ug can be formed first and fed back into eq. 24 without a loop; it needs
        # every boat's us, so here ``rows`` only selects the output
        us = swarm_velocity(positions_m, swarm, mask, None, obstacles)  # eq. 14 (+ L3)
        law0 = target_law(path, s_m, centroid, np.zeros_like(centroid), guidance, follow)
        ug0 = guidance_velocity(law0.psi_star_rad, guidance.speed_mps)
        vbar = boat_sum(us, w) / count + ug0
        law = target_law(path, s_m, centroid, vbar, guidance, follow)
        if rows is not None:
            us = us[..., rows, :]
    if swarm.law == "lattice":
        # eq. L2: boats outside the formation's radius are pulled towards the centroid they see
        own = positions_m if rows is None else positions_m[..., rows, :]
        # eq. L2': yield to the nearest boat; eq. L2'': the blocked pull slides round it (by default only in a
        # chain: at most two boats within r, the third's distance); eq. L2''': the band shared by need (us is
        # the repulsion's use of it)
        nearest, stop = nearest_and_slide_stop_m(positions_m, swarm, mask, rows, obstacles)
        us = us + cohesion_velocity(own, centroid, count[..., 0], swarm, nearest, us, stop)
    if guidance.area is not None:
        # eq. A1: the operating area's barrier inside its margin (fleetctl/guidance/area.py)
        us = us + area_velocity(positions_m if rows is None else positions_m[..., rows, :], guidance.area)
    ug = guidance_velocity(law.psi_star_rad, guidance.speed_mps)  # eq. 29
    v = us + ug[..., None, :]  # eq. 28
    speed, heading = to_setpoints(v)
    if guidance.course_control and headings_rad is not None:
        vel, hdg = velocities_mps, np.asarray(headings_rad)
        if rows is not None:
            vel, hdg = vel[..., rows, :], hdg[..., rows]
        # eq. 28 asks for a velocity over ground; the autopilot holds a heading through the water
        heading = heading - crab_angle(vel, hdg)
    return Command(speed_mps=speed, heading_rad=heading, velocity_mps=v, swarm_mps=us, target=law)
