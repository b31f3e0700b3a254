"""The boat's inner loops (paper §V, eqs 4–7): a gain-scheduled PI on surge speed and an
I-PD on heading, each with saturation and anti-windup. Pure numpy over any array shape.

Both run as discrete loops at the plant's fixed step, the way an autopilot runs its rate
controllers; the integrators use conditional integration (frozen while the actuator is
saturated and the error would push it further), the simplest anti-windup that keeps the
designed poles away from saturation.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from missionfile import BoatParams

from .fleet_boats import BoatArrays


def surge_drag_slope(u_mps: np.ndarray, p: BoatParams | BoatArrays) -> np.ndarray:
    """∂f/∂u of f(u) = k_u u + k_u|u| u|u| (eq. 3)."""
    return p.surge_linear_drag_nspm + 2.0 * p.surge_quadratic_drag_ns2pm2 * np.abs(u_mps)


def speed_gains(u_ref_mps: np.ndarray, p: BoatParams | BoatArrays) -> tuple[np.ndarray, Any]:
    """K_P(u0) = 2σm + ∂f/∂u(u0), K_I = m(σ² + ωn²): the linearised closed loop is
    s² + 2σs + σ² + ωn² at every operating point u0 (eq. 5). Scheduled on the reference."""
    m, sig, wn = p.surge_mass_kg, p.speed_loop_sigma_ps, p.speed_loop_omega_n_rps
    kp = np.maximum(2.0 * sig * m + surge_drag_slope(u_ref_mps, p), 0.0)
    return kp, m * (sig * sig + wn * wn)


def heading_gains(p: BoatParams | BoatArrays) -> tuple[Any, Any, Any]:
    """K_I, K_P, K_D of the I-PD (eq. 6) giving ψ/ψ* = 1/(a3 s³ + a2 s² + a1 s + 1) (eq. 7) with a
    triple pole at p: a3 = 1/p³, a2 = 3/p², a1 = 3/p, on the plant I ṙ = k_r r + N linearised at r = 0."""
    pole, inertia = p.heading_loop_pole_rps, p.yaw_inertia_kgm2
    ki = inertia * pole**3
    kp = 3.0 * inertia * pole**2
    kd = np.maximum(3.0 * inertia * pole + p.yaw_linear_drag_nmsprad, 0.0)  # per boat in a mixed fleet
    return ki, kp, kd


_TWO_PI = 2.0 * np.pi


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap to (−π, π]: π − ((π − a) mod 2π), shape as ``a``.

    Why not ``np.mod`` on every element: float mod costs ≈ 15 ns an element, 35× a subtraction,
    and the plant and the guidance call this at every step of thousands of boats. For
    π − a in [0, 2π) (an angle already in (−π, π], nearly every call) the mod is π − a itself,
    so the mod runs only on the other elements: bit for bit the same result, ≈ 5× faster.
    """
    c = np.pi - np.asarray(a, dtype=float)
    out_of_turn = (c < 0.0) | (c >= _TWO_PI)  # NaN compares False: kept as NaN, like np.mod
    if np.ndim(c) == 0:
        return np.pi - (np.mod(c, _TWO_PI) if out_of_turn else c)
    if out_of_turn.any():
        c[out_of_turn] = np.mod(c[out_of_turn], _TWO_PI)  # (c is a new array: the caller's is never written)
    return np.pi - c


def surge_thrust(
    u_mps: np.ndarray, u_ref_mps: np.ndarray, i_u: np.ndarray, p: BoatParams | BoatArrays, dt_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """PI on speed (eq. 4): τ = K_P(u*) e + K_I ∫e, e = u* − u. Returns thrust [N] and the new integral."""
    kp, ki = speed_gains(u_ref_mps, p)
    e = u_ref_mps - u_mps
    raw = kp * e + ki * i_u
    tau = np.clip(raw, -p.max_reverse_thrust_n, p.max_thrust_n)
    saturated = (raw != tau) & (np.sign(e) == np.sign(raw))
    return tau, np.where(saturated, i_u, i_u + e * dt_s)


def yaw_moment(
    psi_rad: np.ndarray, r_rps: np.ndarray, psi_ref_rad: np.ndarray | float, w: np.ndarray, p: BoatParams | BoatArrays, dt_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """I-PD on heading (eq. 6): N = K_I ∫(ψ* − ψ) − K_P ψ − K_D r.

    Written with the single state w = ∫(ψ* − ψ)dt − (K_P/K_I) ψ, so N = K_I w − K_D r and
    ẇ = wrap(ψ* − ψ) − (K_P/K_I) r: the same loop, but w stays bounded however many turns the
    boat makes, and the heading error is wrapped to the short way round.
    """
    ki, kp, kd = heading_gains(p)
    raw = ki * w - kd * r_rps
    moment = np.clip(raw, -p.max_yaw_moment_nm, p.max_yaw_moment_nm)
    w_dot = wrap_angle(psi_ref_rad - psi_rad) - (kp / ki) * r_rps
    saturated = (raw != moment) & (np.sign(w_dot) == np.sign(raw))
    return moment, np.where(saturated, w, w + w_dot * dt_s)
