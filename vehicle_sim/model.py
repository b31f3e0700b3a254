"""The boat: surge/yaw dynamics of eq. 3 with the inner loops of eqs 4–7, or the paper's
simpler closed-loop transfer functions, and the planar kinematics with sea current and noise.

Pure numpy, vectorised over any leading shape (one boat, a fleet ``(n,)``, a batch of fleets
``(B, n)``): the emulator steps one boat, the batch simulator thousands, through this one
function. Frame: local NED plane (x North, y East), heading from North towards East.

Integrator: fixed-step semi-implicit (symplectic) Euler at ``physics_dt_s`` (default 0.02 s):
velocities first, then heading and position with the new velocities. The loops are discrete
at the same step, as on an autopilot. With the fastest designed pole at 1.5 rad/s, p·dt = 0.03,
so the discretisation moves the closed-loop poles by about 1.5 % (measured in
tests/vehicle_sim/test_boat.py); RK4 would cost four plant evaluations a step for accuracy the noise and
the controller's own sampling do not need.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from missionfile import BoatParams

from .control import surge_thrust, wrap_angle, yaw_moment
from .fleet_boats import BoatArrays


@dataclass
class BoatState:
    """State of one or many boats; every field has the same shape ``(...)``.

    ``psi_rad`` is continuous (not wrapped) inside the model; use :func:`heading` to report it.
    For ``model: dynamic`` ``i_u`` is the speed loop's integral and ``i_psi`` the heading loop's
    state w; for ``model: transfer_function`` they hold u̇ and ṙ of the closed-loop filters.
    ``vn_mps, ve_mps`` is the last step's ground velocity (what GLOBAL_POSITION_INT reports).
    """

    x_m: np.ndarray
    y_m: np.ndarray
    psi_rad: np.ndarray
    u_mps: np.ndarray
    r_rps: np.ndarray
    i_u: np.ndarray
    i_psi: np.ndarray
    vn_mps: np.ndarray
    ve_mps: np.ndarray

    @classmethod
    def at_rest(cls, x_m: np.ndarray | float, y_m: np.ndarray | float, psi_rad: np.ndarray | float) -> BoatState:
        x, y, psi = np.broadcast_arrays(*(np.asarray(v, float) for v in (x_m, y_m, psi_rad)))
        z = np.zeros_like(x)
        return cls(x.copy(), y.copy(), psi.copy(), z.copy(), z.copy(), z.copy(), z.copy(), z.copy(), z.copy())

    def copy(self) -> BoatState:
        return BoatState(*(np.array(getattr(self, f.name), copy=True) for f in fields(self)))

    @property
    def position_m(self) -> np.ndarray:
        """``(..., 2)`` North, East."""
        return np.stack([self.x_m, self.y_m], axis=-1)

    @property
    def velocity_mps(self) -> np.ndarray:
        """``(..., 2)`` ground velocity North, East."""
        return np.stack([self.vn_mps, self.ve_mps], axis=-1)


def heading(state: BoatState) -> np.ndarray:
    """Heading wrapped to (−π, π]."""
    return wrap_angle(state.psi_rad)


def surge_accel(u: np.ndarray, tau: np.ndarray, p: BoatParams | BoatArrays) -> np.ndarray:
    """u̇ from m u̇ = k_u u + k_u|u| u|u| + τ (eq. 3, surge)."""
    return (p.surge_linear_drag_nspm * u + p.surge_quadratic_drag_ns2pm2 * u * np.abs(u) + tau) / p.surge_mass_kg


def yaw_accel(r: np.ndarray, moment: np.ndarray, p: BoatParams | BoatArrays) -> np.ndarray:
    """ṙ from I ṙ = k_r r + k_r|r| r|r| + N (eq. 3, yaw)."""
    return (p.yaw_linear_drag_nmsprad * r + p.yaw_quadratic_drag_nms2prad2 * r * np.abs(r) + moment) / p.yaw_inertia_kgm2


def _dynamic_loops(s: BoatState, u_ref: np.ndarray, heading_ref_rad: np.ndarray | float, p: BoatParams | BoatArrays, dt_s: float):
    """u, r and the loops' states after one step of eq. 3 under the loops of eqs 4 and 6."""
    tau, i_u = surge_thrust(s.u_mps, u_ref, s.i_u, p, dt_s)  # eq. 4
    moment, i_psi = yaw_moment(s.psi_rad, s.r_rps, heading_ref_rad, s.i_psi, p, dt_s)  # eq. 6
    u = s.u_mps + surge_accel(s.u_mps, tau, p) * dt_s  # eq. 3
    r = s.r_rps + yaw_accel(s.r_rps, moment, p) * dt_s  # eq. 3
    return u, r, i_u, i_psi


def _transfer_function_loops(s: BoatState, u_ref: np.ndarray, heading_ref_rad: np.ndarray | float, p: BoatParams | BoatArrays, dt_s: float):
    """u, r and the filters' states after one step of the closed loops as transfer functions
    (the paper's simulation, §IX): u/u* = ω0²/(s² + 2σs + ω0²), ω0² = σ² + ωn² (eq. 5); ψ/ψ* of
    eq. 7 with a triple pole."""
    sig, w0sq = p.speed_loop_sigma_ps, p.speed_loop_sigma_ps**2 + p.speed_loop_omega_n_rps**2
    i_u = s.i_u + (w0sq * (u_ref - s.u_mps) - 2.0 * sig * s.i_u) * dt_s
    u = s.u_mps + i_u * dt_s
    pole = p.heading_loop_pole_rps
    err = wrap_angle(heading_ref_rad - s.psi_rad)
    jerk = pole**3 * err - 3 * pole**2 * s.r_rps - 3 * pole * s.i_psi
    i_psi = s.i_psi + jerk * dt_s
    r_max = p.max_yaw_rate_rps
    r = np.clip(s.r_rps + i_psi * dt_s, -r_max, r_max)
    if p.speed_loop_lag_ps is not None:  # a first-order lag a/(s + a) instead (an identified boat)
        lag = np.asarray(p.speed_loop_lag_ps, float)  # (n,) in a mixed fleet, NaN: that boat's eq. 5
        u_lag = s.u_mps + lag * (u_ref - s.u_mps) * dt_s
        u, i_u = np.where(np.isnan(lag), u, u_lag), np.where(np.isnan(lag), i_u, 0.0)
    if p.heading_loop_lag_ps is not None:
        lag = np.asarray(p.heading_loop_lag_ps, float)
        r_lag = np.clip(lag * err, -r_max, r_max)
        r, i_psi = np.where(np.isnan(lag), r, r_lag), np.where(np.isnan(lag), i_psi, 0.0)
    return u, r, i_u, i_psi


def step(
    s: BoatState,
    speed_ref_mps: np.ndarray | float,
    heading_ref_rad: np.ndarray | float,
    p: BoatParams | BoatArrays,
    dt_s: float,
    current_ne_mps: np.ndarray | tuple[float, float] = (0.0, 0.0),
    speed_noise_mps: np.ndarray | float = 0.0,
    heading_noise_rad: np.ndarray | float = 0.0,
    speed_over_ground: np.ndarray | bool | None = None,
) -> BoatState:
    """Advance the boats by one fixed step with the given references held over it.

    ``current_ne_mps``: sea current ``(..., 2)`` or a pair; the noises add to the surge speed and
    the heading in the kinematics only (the paper's experiment 3), so the boat reports its true
    state and the loops never see the noise directly.

    ``speed_over_ground`` (default ``p.speed_over_ground``; a bool or a ``(...)`` mask): the
    speed loop holds the speed over ground along the heading, as Rover's AR_AttitudeControl
    does (its forward speed is the AHRS ground velocity projected on the heading), instead of
    the speed through the water of eq. 3. The ground velocity is the last step's, so it holds
    what the boat really does (current, and the noise that moved it); the through-water speed
    the loop then asks for is clamped to ±``max_speed_mps``. docs/emulator.md.
    """
    # signed: an autopilot told to drive astern (Rover's speed_dir = −1) does; the guidance
    # laws only ever ask for speeds ≥ 0, so the batch simulator is unaffected
    u_ref = np.clip(speed_ref_mps, -p.max_speed_mps, p.max_speed_mps)
    sog = p.speed_over_ground if speed_over_ground is None else speed_over_ground
    if sog is not False and (sog is True or np.any(sog)):  # (bools first: the emulator's one boat steps this 50×/s)
        # ground speed along the heading minus the speed through the water: what the current
        # (and the noise) add along the bow; the loop asks the water for u* minus that
        along = s.vn_mps * np.cos(s.psi_rad) + s.ve_mps * np.sin(s.psi_rad) - s.u_mps
        held = np.minimum(np.maximum(u_ref - along, -p.max_speed_mps), p.max_speed_mps)
        u_ref = held if sog is True else np.where(sog, held, u_ref)
    if isinstance(p.model, str):
        loops = _dynamic_loops if p.model == "dynamic" else _transfer_function_loops
        u, r, i_u, i_psi = loops(s, u_ref, heading_ref_rad, p, dt_s)
    else:
        # a mixed fleet (vehicle_sim.fleet_boats): both forms, each boat takes its own
        dyn = np.asarray(p.model) == "dynamic"
        a = _dynamic_loops(s, u_ref, heading_ref_rad, p, dt_s)
        b = _transfer_function_loops(s, u_ref, heading_ref_rad, p, dt_s)
        u, r, i_u, i_psi = (np.where(dyn, x, y) for x, y in zip(a, b))
    psi = s.psi_rad + r * dt_s
    cn, ce = np.asarray(current_ne_mps, float)[..., 0], np.asarray(current_ne_mps, float)[..., 1]
    u_k = u + speed_noise_mps
    psi_k = psi + heading_noise_rad
    vn = u_k * np.cos(psi_k) + cn  # ẋ = u cos ψ + c_N
    ve = u_k * np.sin(psi_k) + ce  # ẏ = u sin ψ + c_E
    return BoatState(s.x_m + vn * dt_s, s.y_m + ve * dt_s, psi, u, r, i_u, i_psi, vn, ve)
