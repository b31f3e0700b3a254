"""Paths: arc length by numeric tables against analytic values, curvature, Frenet errors."""

import math

import numpy as np
import pytest

from fleetctl.guidance import paths
from missionfile import PathSpec


def test_line_length_position_and_frenet() -> None:
    p = paths.line((0.0, 0.0), (30.0, 40.0))
    assert p.length_m == pytest.approx(50.0, rel=1e-12)
    np.testing.assert_allclose(p.position(25.0), [15.0, 20.0], atol=1e-9)
    assert p.tangent_angle(10.0) == pytest.approx(math.atan2(40, 30))
    assert p.curvature(10.0) == pytest.approx(0.0, abs=1e-12)
    # a point 3 m to the right of the line's midpoint, 2 m ahead
    t = np.array([0.6, 0.8])
    n = np.array([-0.8, 0.6])
    f = p.frenet(p.position(25.0) + 2 * t + 3 * n, 25.0)
    assert float(f.rho_m) == pytest.approx(2.0, abs=1e-9)
    assert float(f.nu_m) == pytest.approx(3.0, abs=1e-9)


@pytest.mark.parametrize("sweep_deg", [90.0, -135.0, 360.0])
def test_arc_length_and_curvature(sweep_deg: float) -> None:
    r = 25.0
    p = paths.arc((5.0, -5.0), r, math.radians(30), math.radians(sweep_deg))
    assert p.length_m == pytest.approx(r * math.radians(abs(sweep_deg)), rel=1e-9)
    k = p.curvature(np.linspace(0, p.length_m, 11))
    np.testing.assert_allclose(k, math.copysign(1 / r, sweep_deg), rtol=1e-9)
    # every point is on the circle, and positions are uniform in arc length
    pts = p.position(np.linspace(0, p.length_m, 50))
    np.testing.assert_allclose(np.hypot(pts[:, 0] - 5, pts[:, 1] + 5), r, rtol=1e-9)
    chord = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    np.testing.assert_allclose(chord, chord[0], rtol=1e-6)


def test_arc_sweep_positive_is_clockwise_from_above() -> None:
    # start North of the centre, sweep +90°: the boat ends East of the centre, heading South
    p = paths.arc((0.0, 0.0), 10.0, 0.0, math.radians(90))
    np.testing.assert_allclose(p.position(p.length_m), [0.0, 10.0], atol=1e-9)
    assert p.tangent_angle(0.0) == pytest.approx(math.pi / 2)  # heading East at the start
    assert p.curvature(1.0) > 0


def test_waypoints_rounded_corner_length_and_tangency() -> None:
    r = 10.0
    p = paths.waypoints(((0.0, 0.0), (50.0, 0.0), (50.0, 50.0)), r)
    # a 90° corner: each leg loses r, the arc adds r·π/2
    assert p.length_m == pytest.approx(100 - 2 * r + r * math.pi / 2, rel=1e-6)
    s = np.linspace(0, p.length_m, 2001)
    psi = np.unwrap(p.tangent_angle(s))
    assert np.max(np.abs(np.diff(psi))) < 0.01  # the tangent never jumps
    assert p.max_curvature_per_m == pytest.approx(1 / r, rel=1e-6)
    np.testing.assert_allclose(p.position(p.length_m), [50.0, 50.0], atol=1e-6)


def test_waypoints_radius_that_does_not_fit_is_refused() -> None:
    with pytest.raises(ValueError, match="does not fit"):
        paths.waypoints(((0.0, 0.0), (10.0, 0.0), (10.0, 10.0)), 30.0)


def test_polynomial_arc_length_against_dense_polyline_and_curvature() -> None:
    cx = (0.0, 45.839, 75.09, -758.753, 1063.039, -425.216, 0.001)
    p = paths.polynomial(cx, (0.0, 60.0))
    tau = np.linspace(0, 1, 400001)
    pts = np.stack([np.polynomial.polynomial.polyval(tau, cx), 60 * tau], axis=-1)
    assert p.length_m == pytest.approx(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum(), rel=1e-7)
    # curvature from the tangent's rate of change along s
    s = np.linspace(1, p.length_m - 1, 500)
    h = 1e-4
    num = (np.unwrap(p.tangent_angle(s + h)) - np.unwrap(p.tangent_angle(s - h))) / (2 * h)
    np.testing.assert_allclose(p.curvature(s), num, atol=1e-4)


def test_closest_point_and_cross_track() -> None:
    p = paths.arc((0.0, 0.0), 20.0, 0.0, math.radians(180))
    q = np.array([[0.0, 23.0], [-21.0, 0.5]])  # 3 m outside the circle at East; ~1 m outside at South
    xt = p.cross_track(q)
    assert xt[0] == pytest.approx(-3.0, abs=1e-6)  # clockwise arc: outside is to the left
    assert abs(xt[1]) == pytest.approx(math.hypot(-21, 0.5) - 20, abs=1e-6)


def test_course_becomes_a_line_from_the_origin() -> None:
    p = paths.from_spec(PathSpec(kind="course", course_rad=math.pi / 2), origin_m=(1.0, 2.0), course_length_m=100)
    np.testing.assert_allclose(p.position(10.0), [1.0, 12.0], atol=1e-9)
    assert p.kind == "course"
