"""Virtual-target path following of the formation's centroid (paper §VII, eqs 23–27, 29).

The target moves along the path at arc length s. Arc-length parametrisation is done once by
the path's tables, so ṡ is integrated directly; for a polynomial this is the same as
τ̇ = ṡ / ‖p'(τ)‖ on its own parameter. Vectorised over a leading batch ``(...)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from missionfile import GuidanceParams

from .paths import Path


@dataclass(frozen=True)
class TargetLaw:
    """What the path-following law decides from the centroid's state, each ``(...)``."""

    s_dot_mps: np.ndarray  # ṡ of eq. 24 (0 once the target sits at the path's end)
    psi_star_rad: np.ndarray  # ψ* = ψf + φ(ν), eq. 27
    psi_f_rad: np.ndarray  # tangent angle at the target
    rho_m: np.ndarray  # along-track error, eq. 23
    nu_m: np.ndarray  # cross-track error, eq. 23


def approach_angle(nu_m: np.ndarray, p: GuidanceParams) -> np.ndarray:
    """φ(ν) = −ψa tanh(Kν ν): |φ| < π/2, ν φ(ν) ≤ 0, φ(0) = 0 (eq. 27)."""
    return -p.approach_angle_rad * np.tanh(p.k_nu * nu_m)


def guidance_velocity(psi_star_rad: np.ndarray, speed_mps: float) -> np.ndarray:
    """ug = u* [cos ψ*, sin ψ*] (eq. 29), ``(..., 2)``."""
    return speed_mps * np.stack([np.cos(psi_star_rad), np.sin(psi_star_rad)], axis=-1)


def target_law(
    path: Path,
    s_m: np.ndarray,
    centroid_m: np.ndarray,
    centroid_velocity_mps: np.ndarray,
    p: GuidanceParams,
    follow: bool = True,
) -> TargetLaw:
    """Eqs 23, 24, 27 for a centroid ``(..., 2)`` with velocity ``(..., 2)`` and target s ``(...)``.

    ``follow=False`` (a ``course``: experiment 1) keeps ψ* = ψf, no approach angle.
    """
    pos, psi_f, _, _ = path.frame(s_m)
    e = centroid_m - pos
    c, sn = np.cos(psi_f), np.sin(psi_f)
    rho = e[..., 0] * c + e[..., 1] * sn  # eq. 23 frame: along-track
    nu = -e[..., 0] * sn + e[..., 1] * c  # cross-track, positive to the right of the tangent
    vel_u = np.hypot(centroid_velocity_mps[..., 0], centroid_velocity_mps[..., 1])  # U
    course = np.arctan2(centroid_velocity_mps[..., 1], centroid_velocity_mps[..., 0])
    beta = course - psi_f  # β = ψ − ψf
    s_dot = p.k_rho * rho + vel_u * np.cos(beta)  # eq. 24
    # the target never runs past either end of the path
    at_end = (s_m >= path.length_m) & (s_dot > 0)
    at_start = (s_m <= 0.0) & (s_dot < 0)
    s_dot = np.where(at_end | at_start, 0.0, s_dot)
    phi = approach_angle(nu, p) if follow else np.zeros_like(nu)
    return TargetLaw(s_dot_mps=s_dot, psi_star_rad=psi_f + phi, psi_f_rad=psi_f, rho_m=rho, nu_m=nu)


def advance_target(s_m: np.ndarray, s_dot_mps: np.ndarray, dt_s: np.ndarray | float, length_m: float) -> np.ndarray:
    """Integrate ṡ over ``dt_s`` (explicit Euler: the time since the target's last value, one
    guidance period on time; fleetctl.guidance.decision.own_target), clamped to [0, length]."""
    return np.clip(s_m + s_dot_mps * dt_s, 0.0, length_m)
