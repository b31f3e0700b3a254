"""Path following (eqs 23–27), the combined law (28–30) and curvature feasibility (§VIII)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fleetctl.guidance import paths
from fleetctl.guidance.combined import command
from fleetctl.guidance.feasibility import boat_max_curvature, check, formation_radius_m, path_curvature_limit
from fleetctl.guidance.path_following import approach_angle, target_law
from fleetctl.sim.batch import simulate
from missionfile import GuidanceParams, SwarmParams, parse_mission

G = GuidanceParams()


def test_approach_angle_properties() -> None:
    nu = np.linspace(-50, 50, 1001)
    phi = approach_angle(nu, G)
    assert np.all(np.abs(phi) < math.pi / 2)
    assert np.all(nu * phi <= 0)
    assert approach_angle(np.array(0.0), G) == 0.0
    assert phi[-1] == pytest.approx(-G.approach_angle_rad, rel=1e-6)


def test_target_speed_is_eq_24_and_stops_at_the_end() -> None:
    p = paths.line((0.0, 0.0), (100.0, 0.0))
    law = target_law(p, np.array(50.0), np.array([52.0, 1.0]), np.array([1.0, 0.0]), G)
    assert float(law.rho_m) == pytest.approx(2.0)
    assert float(law.nu_m) == pytest.approx(1.0)
    assert float(law.s_dot_mps) == pytest.approx(G.k_rho * 2.0 + 1.0)  # Kρ ρ + U cos β
    end = target_law(p, np.array(100.0), np.array([105.0, 0.0]), np.array([1.0, 0.0]), G)
    assert float(end.s_dot_mps) == 0.0


def _single_boat_mission(offset_m: float, heading_deg: float) -> dict:
    return {
        "name": "one-boat",
        "duration_s": 150,
        "fleet": {"count": 1, "start": {"kind": "explicit", "positions_m": [[0.0, offset_m]], "headings_deg": [heading_deg]}},
        "path": {"kind": "line", "start_m": [0, 0], "end_m": [200, 0]},
        "vehicle": {"model": "dynamic"},
    }


@pytest.mark.parametrize("offset,heading", [(20.0, 0.0), (-20.0, 45.0), (20.0, 180.0)])
def test_single_boat_converges_to_a_line_from_20_m_off(offset: float, heading: float) -> None:
    m = parse_mission(_single_boat_mission(offset, heading))
    r = simulate(m, record=True, stop_when_done=False)
    pos, s = r.positions_m[:, 0, 0], r.s_m[:, 0]
    f = r.path.frenet(pos, s)
    last = r.t_s > 60.0
    assert np.max(np.abs(f.nu_m[last])) < 0.05  # ν → 0
    assert np.max(np.abs(f.rho_m[last])) < 0.05  # ρ → 0
    assert abs(f.nu_m[0]) == pytest.approx(20.0, abs=0.5)


@given(
    x=arrays(np.float64, (6, 2), elements=st.floats(-30, 30, allow_nan=False)),
    psi_f=st.floats(-math.pi, math.pi),
)
@settings(max_examples=60, deadline=None)
def test_forward_motion_constraint_eq_30(x: np.ndarray, psi_f: float) -> None:
    sw = SwarmParams(law="paper", k_mps=0.5)
    p = paths.line((0.0, 0.0), (500 * math.cos(psi_f), 500 * math.sin(psi_f)))
    c = command(x, np.zeros_like(x), np.array(10.0), p, sw, G)
    ug_dir = float(c.target.psi_star_rad)
    # every commanded velocity stays in ug's half-plane, with speed in (u* − k, u* + k)
    dev = np.abs(np.angle(np.exp(1j * (c.heading_rad - ug_dir))))
    assert np.all(dev < math.pi / 2)
    assert np.all((c.speed_mps > G.speed_mps - sw.k_mps) & (c.speed_mps < G.speed_mps + sw.k_mps))


def test_k_not_below_speed_is_refused() -> None:
    from missionfile import ConfigError

    with pytest.raises(ConfigError, match="eq. 30"):
        parse_mission({"fleet": {"count": 2}, "swarm": {"k_mps": 1.0}, "guidance": {"speed_mps": 1.0}}, "m.yaml")


def test_formation_radius_and_limit_hand_computed() -> None:
    assert formation_radius_m(4, 8.0) == pytest.approx(8.0 / (2 * math.sin(math.pi / 4)))  # 5.657 m
    assert formation_radius_m(2, 8.0) == pytest.approx(4.0)
    assert formation_radius_m(6, 8.0) == pytest.approx(8.0)
    assert formation_radius_m(1, 8.0) == 0.0
    assert path_curvature_limit(0.5, 4.0) == pytest.approx(0.5 / 3.0)
    assert path_curvature_limit(0.5, formation_radius_m(4, 8.0)) == pytest.approx(0.5 / (1 + 0.5 * 5.656854), rel=1e-6)


def test_feasibility_check_on_arcs() -> None:
    base = {"fleet": {"count": 4}, "path": {"kind": "arc", "center_m": [0, 0], "radius_m": 20.0, "sweep_deg": 90}}
    m = parse_mission(base)
    cc_boat = boat_max_curvature(m.vehicle, 1.0)
    limit = cc_boat / (1 + formation_radius_m(4, 8.0) * cc_boat)
    wide = check(m, paths.arc((0, 0), 1.01 / limit, 0, 1.0))
    tight = check(m, paths.arc((0, 0), 0.99 / limit, 0, 1.0))
    assert wide.feasible and not tight.feasible
    assert tight.limit_per_m == pytest.approx(limit)


@pytest.mark.parametrize("centroid_velocity", ["measured", "commanded"])
def test_command_rows_select_the_same_setpoints(centroid_velocity: str) -> None:
    """rows=[0] (what an agent asks for) gives row 0 of the whole fleet's command."""
    rng = np.random.default_rng(9)
    x = rng.uniform(-10, 10, (6, 2))
    v = rng.uniform(-1, 1, (6, 2))
    path = paths.line((0.0, 0.0), (0.0, 50.0))
    sw, gd = SwarmParams(law="paper", range_m=9.0), GuidanceParams(centroid_velocity=centroid_velocity)
    full = command(x, v, np.asarray(3.0), path, sw, gd)
    one = command(x, v, np.asarray(3.0), path, sw, gd, rows=np.array([0]))
    assert one.speed_mps.shape == (1,)
    np.testing.assert_allclose(one.speed_mps[0], full.speed_mps[0], atol=1e-12)
    np.testing.assert_allclose(one.heading_rad[0], full.heading_rad[0], atol=1e-12)
    np.testing.assert_allclose(one.target.s_dot_mps, full.target.s_dot_mps, atol=1e-12)
