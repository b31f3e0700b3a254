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
    line_start,
)
from fleetctl.guidance.swarm import cohesion_radius_m, cohesion_velocity, compact_lattice_radius, nearest_and_slide_stop_m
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


# --- the open part of issue 28: lines of boats, and sparse fleets fast (eqs L2'' and L2''') ---

ONLY_L2P = SwarmParams(cohesion_slide="none", cohesion_share="none")  # eq. L2' alone: the law before eq. L2'''
NO_SLIDE = SwarmParams(cohesion_slide="none")  # eq. L2''' without L2'': the default before `chains`
SLIDE_ALL = SwarmParams(cohesion_slide="all", cohesion_share="none")


def test_slide_turns_the_blocked_pull_across_the_nearest_boat() -> None:
    # boat i 20 m south of the centroid of 3, its nearest boat 7.4 m north of it (inside L2''s ramp)
    x = np.array([[[-20.0, 0.0]], [[20.0, 0.0]]])  # the two ends of a straight North-South line
    near = np.array([[[7.4, 0.0]], [[-7.4, 0.0]]])
    count = np.array([3, 3])
    # c only (no share): nearest within r
    full = cohesion_velocity(x, np.zeros((2, 2)), count, SLIDE_ALL)
    gated = cohesion_velocity(x, np.zeros((2, 2)), count, ONLY_L2P, near)
    slid = cohesion_velocity(x, np.zeros((2, 2)), count, SLIDE_ALL, near)
    # L2' takes most of the pull away (only its part towards j yields; nothing is across: a line)
    assert np.linalg.norm(gated, axis=-1).max() < 0.2 * np.linalg.norm(full, axis=-1).min()
    # L2'': the same part towards j as L2', the part it took away (β) turned across, no longer than the pull
    np.testing.assert_allclose(slid[..., 0], gated[..., 0], atol=1e-12)
    np.testing.assert_allclose(np.abs(slid[..., 1]), np.abs(full[..., 0] - gated[..., 0]), rtol=1e-9)
    assert (np.linalg.norm(slid, axis=-1) <= np.linalg.norm(full, axis=-1)).all()
    assert np.abs(slid[..., 1]).min() > 0.8 * np.linalg.norm(full, axis=-1).min()  # 0.84 of it at 7.4 m
    # both ends of the line go to the same side (60°: East), so the line folds instead of turning
    assert (slid[..., 1] > 0).all()
    # a boat whose centroid lies off the line goes round on the centroid's side (West here)
    off = cohesion_velocity(x[:1], np.array([[0.0, -3.0]]), count[:1], SLIDE_ALL, near[:1])
    assert off[0, 0, 1] < 0


def test_chains_slide_a_chain_and_leave_a_formed_fleets_rim_to_l2_prime() -> None:
    """`cohesion_slide: chains` (the default): a boat slides only while at most two boats are
    within r (the third nearest's distance, nearest_and_slide_stop_m). A line of three slides as
    with `all`; the rim of a formed fleet (three rows of seven on the lattice, squeezed to 0.95
    d_eq so the rim is blocked) gets
    exactly L2' alone, where `all` turns its blocked pull across: the churn that raised the worst
    boat's steady speed std of 64 boats from 0.051 to 0.095 m/s (docs/formation-safety.md)."""
    d = DEFAULT.d_eq_m

    def pulls(x: np.ndarray, slide: str) -> np.ndarray:
        p = SwarmParams(cohesion_slide=slide)
        nearest, stop = nearest_and_slide_stop_m(x, p)
        return cohesion_velocity(x, x.mean(0), np.array(len(x)), p, nearest, None, stop)

    # a line of three 0.95 d_eq apart, and a fourth boat far south that pulls the centroid off the line's middle
    line = np.array([[0.0, 40.0 - 0.95 * d], [0.0, 40.0], [0.0, 40.0 + 0.95 * d], [0.0, -60.0]])
    np.testing.assert_array_equal(pulls(line, "chains"), pulls(line, "all"))
    assert np.abs(pulls(line, "all") - pulls(line, "none")).max() > 0.06  # measured 0.075 m/s: the slide
    strip = 0.95 * np.array([[d * (i + (row % 2) / 2), d * math.sqrt(3) / 2 * row] for row in (-1, 0, 1) for i in range(-3, 4)])
    # every boat with three neighbours within r (all but the strip's two acute corners, which have two
    # and may go round)
    third_m = nearest_and_slide_stop_m(strip, DEFAULT)[1]  # the default, `chains`: the third nearest
    assert third_m is not None
    held = third_m <= DEFAULT.lattice_range_factor * d
    assert held.sum() == 19
    np.testing.assert_array_equal(pulls(strip, "chains")[held], pulls(strip, "none")[held])
    assert np.abs(pulls(strip, "all")[held] - pulls(strip, "none")[held]).max() > 0.01  # measured 0.012 m/s


def test_far_out_slides_a_strips_far_boats_and_nothing_inside_the_band() -> None:
    """Eq. L2'' far out (`cohesion_slide_far_m`, opt-in): a boat more than that beyond the dead
    band slides whatever its neighbours. A two-row strip of 12 boats (the rest lines of 12 reach,
    docs/formation-safety.md): its far boats, four neighbours within r and so held by `chains`,
    get `all`'s slide with it, boats inside the band nothing new; off (null, the default) it is
    `chains` exactly."""
    d = DEFAULT.d_eq_m

    def pulls(x: np.ndarray, **kw: object) -> np.ndarray:
        p = SwarmParams(**kw)  # type: ignore[arg-type]
        nearest, stop = nearest_and_slide_stop_m(x, p)
        return cohesion_velocity(x, x.mean(0), np.array(len(x)), p, nearest, None, stop)

    strip = 0.97 * np.array([[d * (i + row / 2), d * math.sqrt(3) / 2 * row] for row in (0, 1) for i in range(6)])
    excess = np.linalg.norm(strip - strip.mean(0), axis=1) - cohesion_radius_m(np.array(12), DEFAULT)
    far = excess >= 1.0 + 3.0  # the weight is 1 from cohesion_slide_far_m + its ramp
    inside = excess <= 1.0
    third_m = nearest_and_slide_stop_m(strip, DEFAULT)[1]
    assert third_m is not None
    held = third_m <= DEFAULT.lattice_range_factor * d
    assert (far & held).sum() == 2 and inside.sum() == 6  # boats 5 and 6 (5.6 m out) far and held; 2–4, 7–9 inside
    on = pulls(strip, cohesion_slide_far_m=1.0)
    np.testing.assert_array_equal(pulls(strip), pulls(strip, cohesion_slide_far_m=None))  # null is off
    np.testing.assert_allclose(on[far], pulls(strip, cohesion_slide="all")[far], atol=1e-12)
    assert np.abs(on[far & held] - pulls(strip)[far & held]).max() > 0.01  # 0.013 m/s: the slide `chains` holds back
    np.testing.assert_array_equal(on[inside], pulls(strip)[inside])


def test_shared_band_pulls_a_lone_boat_with_k_plus_c_and_a_near_one_with_c() -> None:
    p = DEFAULT
    r = p.lattice_range_factor * p.d_eq_m
    band = p.k_mps + p.cohesion_mps
    # 20 m south of the centroid of 8 (9.4 m beyond the dead band, less than r): the share is by the nearest boat
    x = np.array([[[-20.0, 0.0]]] * 4)
    near = np.array([[[np.inf, np.inf]], [[r + p.cohesion_share_ramp_m + 1.0, 0.0]], [[r - 0.5, 0.0]], [[0.0, 9.0]]])
    mag = np.linalg.norm(cohesion_velocity(x, np.zeros((4, 2)), np.full(4, 8), p, near), axis=-1)[:, 0]
    np.testing.assert_allclose(mag[:2], band, rtol=1e-3)  # nobody within r: the whole band
    np.testing.assert_allclose(mag[2:], p.cohesion_mps, rtol=1e-3)  # next to a boat: c, the law before
    assert mag[:2].min() > 3 * cohesion_velocity(x[:2], np.zeros((2, 2)), np.full(2, 8), ONLY_L2P, near[:2]).max()
    # 100 m south (far out, `far`): the whole band beside a boat, but at most c towards the boat ahead
    x = np.array([[[-100.0, 0.0]]] * 2)
    near = np.array([[[0.0, 9.0]], [[9.0, 0.0]]])
    uc = cohesion_velocity(x, np.zeros((2, 2)), np.full(2, 8), p, near)[:, 0]
    assert np.linalg.norm(uc[0]) == pytest.approx(band, rel=1e-3)
    assert uc[1, 0] <= p.cohesion_mps + 1e-12
    # the repulsion's own use of the band comes first: ‖us + uc‖ ≤ k + c (eq. 30) for any us
    rng = np.random.default_rng(3)
    us = rng.normal(size=(200, 1, 2))
    us *= (rng.uniform(0, p.k_mps, (200, 1)) / np.linalg.norm(us, axis=-1))[..., None]
    xs = rng.uniform(-80, 80, (200, 1, 2))
    nears = np.where(rng.uniform(size=(200, 1, 1)) < 0.5, np.inf, rng.uniform(-30, 30, (200, 1, 2)))
    total = us + cohesion_velocity(xs, np.zeros((200, 2)), np.full(200, 5), p, nears, us)
    assert np.linalg.norm(total, axis=-1).max() <= p.k_mps + p.cohesion_mps + 1e-12


def _line_course(count: int, seed: int, duration_s: float, swarm: SwarmParams) -> object:
    start = line_start(np.random.default_rng([seed, 0x11E]), count, 20.0, 40.0)  # bench_gathering's lines
    m = _course(count, start.tolist(), duration_s)
    return dataclasses.replace(m, swarm=swarm)


def _time_to_gather(r: object, p: SwarmParams) -> float:
    """The first 1 Hz sample from which the three criteria hold to the end; inf if they do not at the end."""
    every = 10
    g = gathered(r.positions_m[::every, 0], p)
    if not g.ok[-1]:
        return math.inf
    bad = np.flatnonzero(~g.ok)
    return float(r.t_s[::every][bad[-1] + 1]) if len(bad) else 0.0


@pytest.mark.parametrize(("count", "duration_s", "bound_s"), [(3, 200.0, 150.0), (5, 300.0, 260.0)])
def test_lines_of_boats_20_to_40_m_apart_gather_on_a_course(count: int, duration_s: float, bound_s: float) -> None:
    # bench_gathering's lines (gaps uniform in 20-40 m): the default (eq. L2'' `chains`, with L2''') gathers each
    # within the bound (measured over seeds 0-7: 3 boats 115-127 s, 5 boats 183-228 s, the same as `all`; min
    # distance 7.40-7.56 m); with L2' alone it does not in the same time (a chain at 1.6-1.8 R_c, or still
    # apart), nor with L2''' alone (the default before `chains`: the chain)
    times = []
    for seed in (0, 1):
        r = simulate(_line_course(count, seed, duration_s, DEFAULT), 1, stop_when_done=False)
        assert r.collisions.sum() == 0 and r.min_pair_distance_m.min() > 7.0
        times.append(_time_to_gather(r, DEFAULT))
    assert max(times) < bound_s, times  # measured 125, 121 s (3 boats); 188, 187 s (5 boats)
    for law in (NO_SLIDE, ONLY_L2P):
        chain = simulate(_line_course(count, 0, duration_s, law), 1, record=False, stop_when_done=False)
        assert not gathered(chain.final_positions_m[0], law).ok


def test_eight_boats_from_a_60_m_disc_gather_in_time_with_the_shared_band() -> None:
    # issue 28's "8 boats from a 60 m disc" flown on a course for 280 s (bench_gathering's duration): the default
    # (eq. L2''') gathers both seeded starts (measured 197, 154 s; seeds 0-5: all 6, 112-234 s), L2' alone
    # (c = 0.15 everywhere) leaves them apart (seeds 0-5: 4 of 6 apart at the end)
    times, former = [], []
    for seed in (0, 3):
        start = random_disc(np.random.default_rng([seed, 0x60]), 8, 60.0, 7.0).tolist()
        r = simulate(dataclasses.replace(_course(8, start, 280.0), swarm=DEFAULT), 1, stop_when_done=False)
        assert r.collisions.sum() == 0 and r.min_pair_distance_m.min() > 7.0  # measured 7.49-7.60 m
        times.append(_time_to_gather(r, DEFAULT))
        f = simulate(dataclasses.replace(_course(8, start, 280.0), swarm=ONLY_L2P), 1, record=False, stop_when_done=False)
        former.append(bool(gathered(f.final_positions_m[0], ONLY_L2P).ok))
    assert max(times) < 240.0, times
    assert not any(former), former
