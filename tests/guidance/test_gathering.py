"""Gathering (issue 28, docs/formation-safety.md "Gathering"): the default law brings sparse
fleets into one compact formation; the former dead band R_f left them at rest in pieces. Each
sparse case is flown with both bands: the figure asserted for the default fails with ``packing``."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fleetctl.guidance.formation import equilibrium
from fleetctl.guidance.gathering import (
    check_gathering,
    compact_radius_m,
    connected,
    gathered,
)
from fleetctl.guidance.swarm import cohesion_radius_m, compact_lattice_radius
from fleetctl.sim.batch import simulate
from missionfile import SwarmParams, parse_mission
from missionfile.start import random_disc

DEFAULT = SwarmParams()
FORMER = SwarmParams(cohesion_band="packing")


def _course(count: int, positions: list[list[float]], duration_s: float, band: str = "compact") -> object:
    raw = {
        "name": "gather", "duration_s": duration_s, "seed": 1,
        "fleet": {"count": count, "start": {"kind": "explicit", "positions_m": positions}},
        "path": {"kind": "course", "course_deg": 0},
        "swarm": {"cohesion_band": band},
    }
    return parse_mission(raw, "gather")


def _nearest(x: np.ndarray) -> np.ndarray:
    d = np.linalg.norm(x[..., :, None, :] - x[..., None, :, :], axis=-1) + np.eye(x.shape[-2]) * 1e9
    return d.min(axis=-1)


def test_compact_radius_is_the_lattice_patch() -> None:
    assert compact_lattice_radius(2) == pytest.approx(0.5)
    assert compact_lattice_radius(3) == pytest.approx(1 / math.sqrt(3))
    assert compact_lattice_radius(4) == pytest.approx(math.sqrt(3) / 2)
    assert compact_lattice_radius(7) == pytest.approx(1.0)  # a hexagon and its centre
    # the dead band is that radius (the former R_f was 9.94 m for 2 boats, 11.27 m for 3)
    np.testing.assert_allclose(cohesion_radius_m(np.array([2, 3]), DEFAULT), [4.0, 8 / math.sqrt(3)])
    np.testing.assert_allclose(cohesion_radius_m(np.array([2, 3]), FORMER), [9.94, 11.27], atol=0.01)


def test_connected_graphs() -> None:
    a = np.zeros((2, 4, 4), bool)
    a[:, [0, 1, 2], [1, 2, 3]] = True  # a chain 0-1-2-3
    a[1, 2, 3] = False  # boat 3 cut off
    assert connected(a).tolist() == [True, False]


def test_two_boats_20_m_apart_gather_on_a_course() -> None:
    # the first row: 19.9 m apart for the whole 150 s with the former band
    for band, lo, hi in (("compact", 7.9, 8.1), ("packing", 19.5, 20.1)):
        r = simulate(_course(2, [[0, -10], [0, 10]], 150, band), 1, record=False, stop_when_done=False)
        d = float(np.linalg.norm(r.final_positions_m[0, 0] - r.final_positions_m[0, 1]))
        assert lo < d < hi, (band, d)  # measured 8.00 (compact), 19.88 (packing)
        assert r.collisions.sum() == 0


def test_three_boats_about_20_m_apart_gather_on_a_course() -> None:
    start = [[0, 0], [0, 20], [19, 9]]  # sides 20.0, 21.0, 19.0 m
    r = simulate(_course(3, start, 200), 1, stop_when_done=False)
    last = r.t_s >= r.t_s[-1] - 20
    g = gathered(r.positions_m[last, 0], DEFAULT)
    assert g.ok.all(), (g.nearest_min_m.min(), g.nearest_max_m.max(), g.radius_m.max())  # nearest 8.00 m, radius 4.62 m
    assert r.collisions.sum() == 0 and r.min_pair_distance_m.min() > 7.3  # measured 7.61 m; gathered from 26 s
    former = simulate(_course(3, start, 200, "packing"), 1, record=False, stop_when_done=False)
    assert _nearest(former.final_positions_m[0]).max() > 15.0  # measured 19.2-19.3 m: at rest at R_f


def test_eight_boats_from_a_60_m_disc_gather() -> None:
    # the law's relative motion (full information: every boat gets the same ug) from 4 seeded
    # 60 m discs for 500 s; the former band leaves islands and boats 13 m from their nearest
    rng = np.random.default_rng(28)
    starts = np.stack([random_disc(rng, 8, 60.0, 7.0) for _ in range(4)])
    g = gathered(equilibrium(starts, DEFAULT, max_steps=2500), DEFAULT)
    assert g.ok.all(), (g.nearest_min_m, g.nearest_max_m, g.radius_m)
    assert g.nearest_min_m.min() > 7.3  # measured 7.52 m (nearest neighbours 7.52-8.67 m)
    # the issue's target, within 15 % of the compact radius: measured 11.65 m (1.10×) with eq. 30's in-band gains
    # (k 0.35, c 0.15), 10.99 m with the former k 0.5, c 0.3; compact 10.58 m
    assert g.radius_m.max() < 1.15 * compact_radius_m(8, DEFAULT)
    former = gathered(equilibrium(starts[:2], FORMER, max_steps=2500), FORMER)
    assert not former.ok.any()


@pytest.mark.parametrize("count", [2, 5])
def test_check_says_whether_every_start_gathers(count: int) -> None:
    raw = {"name": "c", "fleet": {"count": count}, "path": {"kind": "course", "course_deg": 0}}
    m = parse_mission(raw, "c")
    ok = check_gathering(m, per_kind=2)
    assert ok is not None and ok.every_start and not ok.failed
    assert ok.compact_radius_m == pytest.approx(compact_radius_m(count, DEFAULT))
    bad = check_gathering(dataclasses.replace(m, swarm=FORMER), per_kind=2)
    assert bad is not None and not bad.every_start and any("islands" in f or "nearest" in f for f in bad.failed)
