"""The boat (eqs 3–7): inner-loop step responses against the designed closed-loop poles."""

import math

import numpy as np
import pytest

from missionfile import BoatParams
from vehicle_sim.control import heading_gains, speed_gains, surge_drag_slope, wrap_angle
from vehicle_sim.model import BoatState, heading, step

OTTER = BoatParams()


def _run(p: BoatParams, u0: float, u_ref: float, psi_ref: float, seconds: float, settle_u: bool = True):
    s = BoatState.at_rest(0.0, 0.0, 0.0)
    dt = p.physics_dt_s
    if settle_u:  # reach steady state at u0 first
        for _ in range(int(60 / dt)):
            s = step(s, u0, 0.0, p, dt)
    t, u, psi = [], [], []
    for k in range(int(seconds / dt)):
        s = step(s, u_ref, psi_ref, p, dt)
        t.append((k + 1) * dt)
        u.append(float(s.u_mps))
        psi.append(float(s.psi_rad))
    return np.array(t), np.array(u), np.array(psi)


def _linear_response(a: np.ndarray, b: np.ndarray, c: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Step response of ẋ = A x + B, y = C x from rest, by a fine RK4 (the reference solution)."""
    x = np.zeros(len(b))
    out, h, k = [], 1e-3, 0
    f = lambda x: a @ x + b  # noqa: E731
    for tk in t:
        while k * h < tk - 1e-12:
            k1 = f(x); k2 = f(x + h / 2 * k1); k3 = f(x + h / 2 * k2); k4 = f(x + h * k3)  # noqa: E702
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            k += 1
        out.append(c @ x)
    return np.array(out)


def test_speed_loop_step_matches_designed_poles() -> None:
    # small step around 1 m/s: the linearised loop is s² + 2σs + σ² + ωn² (eq. 5) with the PI's zero
    u0, du = 1.0, 0.05
    t, u, _ = _run(OTTER, u0, u0 + du, 0.0, 12.0)
    kp, ki = speed_gains(np.array(u0 + du), OTTER)
    m, fprime = OTTER.surge_mass_kg, float(surge_drag_slope(np.array(u0), OTTER))
    # states: δu, ∫e; m δu̇ = f' δu + kp (du − δu) + ki z, ż = du − δu
    a = np.array([[(fprime - kp) / m, ki / m], [-1.0, 0.0]])
    b = np.array([kp * du / m, du])
    # the integrator starts holding the drag at u0, so z starts at 0 in these deviation states
    want = _linear_response(a, b, np.array([1.0, 0.0]), t)
    assert np.max(np.abs((u - u0) - want)) < 0.03 * du
    # and the designed characteristic polynomial is what the gains give
    sig, wn = OTTER.speed_loop_sigma_ps, OTTER.speed_loop_omega_n_rps
    np.testing.assert_allclose(np.poly(a) * 1.0, [1.0, 2 * sig, sig**2 + wn**2], rtol=0.05)


def test_heading_loop_step_matches_triple_pole() -> None:
    # small step so that the quadratic yaw drag stays negligible: ψ/ψ* = 1/(s/p + 1)³ (eq. 7)
    p = OTTER.heading_loop_pole_rps
    step_rad = math.radians(0.5)
    t, _, psi = _run(OTTER, 1.0, 1.0, step_rad, 10.0)
    want = step_rad * (1 - np.exp(-p * t) * (1 + p * t + (p * t) ** 2 / 2))
    assert np.max(np.abs(psi - want)) < 0.05 * step_rad


def test_heading_gains_give_a3_a2_a1() -> None:
    ki, kp, kd = heading_gains(OTTER)
    p, inertia, kr = OTTER.heading_loop_pole_rps, OTTER.yaw_inertia_kgm2, OTTER.yaw_linear_drag_nmsprad
    # closed loop I s³ + (K_D − k_r) s² + K_P s + K_I, normalised by K_I
    assert inertia / ki == pytest.approx(1 / p**3)
    assert (kd - kr) / ki == pytest.approx(3 / p**2)
    assert kp / ki == pytest.approx(3 / p)


@pytest.mark.parametrize("model", ["dynamic", "transfer_function"])
def test_large_turn_takes_the_short_way_and_saturates_cleanly(model: str) -> None:
    p = BoatParams(model=model)
    s = BoatState.at_rest(0.0, 0.0, math.radians(170))
    for _ in range(int(30 / p.physics_dt_s)):
        s = step(s, 1.0, math.radians(-170), p, p.physics_dt_s)
        assert abs(float(s.r_rps)) <= p.max_yaw_rate_rps * 1.05 + 1e-9
    assert float(wrap_angle(heading(s) - math.radians(-170))) == pytest.approx(0.0, abs=math.radians(1))
    assert float(s.psi_rad) > math.radians(170)  # turned through 180°, not the long way


@pytest.mark.parametrize("model", ["dynamic", "transfer_function"])
def test_speed_is_clamped_and_current_adds_to_ground_velocity(model: str) -> None:
    p = BoatParams(model=model)
    s = BoatState.at_rest(0.0, 0.0, math.pi / 2)
    for _ in range(int(60 / p.physics_dt_s)):
        s = step(s, 5.0, math.pi / 2, p, p.physics_dt_s, current_ne_mps=(0.25, 0.0))
    assert float(s.u_mps) == pytest.approx(p.max_speed_mps, abs=0.02)
    assert float(s.vn_mps) == pytest.approx(0.25, abs=1e-6)
    assert float(s.ve_mps) == pytest.approx(p.max_speed_mps, abs=0.02)


def test_thrust_saturation_with_anti_windup_has_no_big_overshoot() -> None:
    t, u, _ = _run(OTTER, 0.0, 1.5, 0.0, 40.0, settle_u=False)
    assert u.max() < 1.5 * 1.05
    assert u[-1] == pytest.approx(1.5, abs=0.01)


def test_vectorised_step_equals_single_boats() -> None:
    rng = np.random.default_rng(0)
    x, y, psi = rng.uniform(-5, 5, (3, 4)), rng.uniform(-5, 5, (3, 4)), rng.uniform(-3, 3, (3, 4))
    ref_u, ref_psi = rng.uniform(0, 1.5, (3, 4)), rng.uniform(-3, 3, (3, 4))
    s = BoatState.at_rest(x, y, psi)
    for _ in range(100):
        s = step(s, ref_u, ref_psi, OTTER, 0.02)
    one = BoatState.at_rest(x[1, 2], y[1, 2], psi[1, 2])
    for _ in range(100):
        one = step(one, ref_u[1, 2], ref_psi[1, 2], OTTER, 0.02)
    assert float(one.x_m) == s.x_m[1, 2] and float(one.psi_rad) == s.psi_rad[1, 2]


def test_wrap_angle_is_the_mod_formula_bit_for_bit():
    """wrap_angle mods only the angles outside one turn (vehicle_sim/control.py): its results
    must be exactly π − mod(π − a, 2π) everywhere, inside a turn, outside it, at ±π, NaN."""
    rng = np.random.default_rng(5)
    for scale in (0.5, 3.0, 40.0, 1e6):
        a = rng.normal(size=5000) * scale
        a[:6] = [math.pi, -math.pi, 0.0, 3 * math.pi, -3 * math.pi, math.nan]
        want = np.pi - np.mod(np.pi - a, 2.0 * np.pi)
        got = wrap_angle(a)
        assert np.array_equal(got, want, equal_nan=True)
        assert got is not a and np.all((got[~np.isnan(got)] > -math.pi) & (got[~np.isnan(got)] <= math.pi))
    x = np.array([7.0, 1.0])
    wrap_angle(x)
    assert x.tolist() == [7.0, 1.0]  # the caller's array is never written
    assert float(wrap_angle(7.0)) == float(np.pi - np.mod(np.pi - 7.0, 2.0 * np.pi)) and np.ndim(wrap_angle(7.0)) == 0
