"""Swarm aggregation (eqs 9, 14, 33, 34): properties that must hold for any positions."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fleetctl.guidance.swarm import (
    algebraic_connectivity,
    interaction_gain,
    interaction_sum,
    neighbour_mask,
    pairwise,
    swarm_velocity,
)
from missionfile import SwarmParams

PAPER = SwarmParams(law="paper", inner="paper")
BARRIER = SwarmParams(law="paper", inner="barrier")
coords = arrays(np.float64, (5, 2), elements=st.floats(-40, 40, allow_nan=False))


def g(y: np.ndarray, p: SwarmParams) -> np.ndarray:
    d = np.linalg.norm(y, axis=-1)
    return -y * interaction_gain(d, p)[..., None]


@pytest.mark.parametrize("p", [PAPER, BARRIER])
@given(y=arrays(np.float64, (20, 2), elements=st.floats(-30, 30, allow_nan=False)))
@settings(max_examples=50, deadline=None)
def test_g_is_odd(p: SwarmParams, y: np.ndarray) -> None:
    np.testing.assert_allclose(g(y, p), -g(-y, p), rtol=0, atol=1e-12)


@pytest.mark.parametrize("p", [PAPER, BARRIER])
@given(x=coords)
@settings(max_examples=80, deadline=None)
def test_saturated_term_is_below_k_and_finite(p: SwarmParams, x: np.ndarray) -> None:
    x[1] = x[0]  # a coincident pair must not make NaN
    us = swarm_velocity(x, p)
    assert np.all(np.isfinite(us))
    assert np.all(np.linalg.norm(us, axis=-1) < p.k_mps)


def test_coincident_boats_give_zero_not_nan() -> None:
    x = np.zeros((3, 2))
    assert np.all(interaction_sum(x, BARRIER) == 0.0)


def test_gain_values_match_eqs_33_34() -> None:
    # outside 2η: α − β/(d − 2η); inside (paper): α − (2η − d)/d²
    d = np.array([8.0, 10.0, 4.0, 2.0])
    got = interaction_gain(d, PAPER)
    want = [1 - 2 / 2, 1 - 2 / 4, 1 - (6 - 4) / 16, 1 - (6 - 2) / 4]
    np.testing.assert_allclose(got, want, atol=1e-12)
    # barrier: gr = β / max(d − 2η, ε_r) inside too, always repulsive inside 2η
    inside = interaction_gain(np.linspace(0.1, 6.0, 50), BARRIER)
    assert np.all(inside < 0)


def _settle(x: np.ndarray, p: SwarmParams, seconds: float = 300.0, dt: float = 0.01) -> np.ndarray:
    for _ in range(int(seconds / dt)):
        x = x + swarm_velocity(x, p) * dt  # single-integrator swarm, eq. 14
    return x


@pytest.mark.parametrize("p,start", [(PAPER, 6.5), (PAPER, 15.0), (BARRIER, 3.5), (BARRIER, 7.0), (BARRIER, 15.0)])
def test_two_boats_settle_at_d_eq(p: SwarmParams, start: float) -> None:
    x = _settle(np.array([[0.0, 0.0], [start, 1.0]]), p)
    assert math.dist(x[0], x[1]) == pytest.approx(p.d_eq_m, abs=0.01)
    assert p.d_eq_m == 8.0


def test_paper_inner_model_pulls_a_pair_inside_2eta_further_in() -> None:
    # docs/conventions.md: inside 2η only ga and gca act, net attractive down to α = (2η − d)/d², i.e. d = 2 m
    x = _settle(np.array([[0.0, 0.0], [4.0, 0.0]]), PAPER, seconds=200)
    assert math.dist(x[0], x[1]) == pytest.approx(2.0, abs=0.01)


def test_four_boats_settle_in_a_square() -> None:
    rng = np.random.default_rng(1)
    x = _settle(rng.uniform(-10, 10, (4, 2)), BARRIER, seconds=400)
    _, d = pairwise(x)
    pairs = np.sort(d[np.triu_indices(4, 1)])
    side, diag = pairs[:4].mean(), pairs[4:].mean()
    assert side == pytest.approx(7.3, abs=0.1)
    assert diag == pytest.approx(side * math.sqrt(2), rel=0.01)


def test_range_and_adjacency_masks() -> None:
    x = np.array([[0.0, 0.0], [5.0, 0.0], [50.0, 0.0]])
    _, d = pairwise(x)
    m = neighbour_mask(d, 10.0)
    assert m.tolist() == [[False, True, False], [True, False, False], [False, False, False]]
    adj = np.ones((3, 3), bool)
    adj[0, 1] = False  # boat 0 does not hear boat 1 (dropout)
    m2 = neighbour_mask(d, None, adj)
    assert not m2[0, 1] and m2[1, 0] and m2[0, 2]
    p = SwarmParams(law="paper", range_m=10.0)
    s = interaction_sum(x, p)
    assert np.all(s[2] == 0.0)  # out of range: no interaction


def test_batched_equals_unbatched() -> None:
    rng = np.random.default_rng(2)
    x = rng.uniform(-20, 20, (7, 5, 2))
    batch = swarm_velocity(x, BARRIER)
    for b in range(7):
        np.testing.assert_allclose(batch[b], swarm_velocity(x[b], BARRIER), atol=1e-15)


def test_algebraic_connectivity() -> None:
    full = ~np.eye(4, dtype=bool)
    assert algebraic_connectivity(full) == pytest.approx(4.0)
    split = np.zeros((4, 4), bool)
    split[0, 1] = split[1, 0] = split[2, 3] = split[3, 2] = True
    assert algebraic_connectivity(split) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("range_m", [None, 12.0])
def test_rows_are_the_same_law_as_the_whole_fleet(range_m: float | None) -> None:
    """An agent computes only its own row (rows=[k]); it must be that row of the fleet's sum,
    with range and an adjacency mask, batched or not."""
    rng = np.random.default_rng(5)
    x = rng.uniform(-15, 15, (3, 9, 2))
    adj = rng.random((3, 9, 9)) > 0.2
    p = SwarmParams(law="paper", inner="barrier", range_m=range_m)
    full = interaction_sum(x, p, adj)
    for k in (0, 4, 8):
        np.testing.assert_allclose(interaction_sum(x, p, adj, rows=np.array([k]))[..., 0, :], full[..., k, :], atol=1e-12)
    rows = np.array([2, 7])
    np.testing.assert_allclose(swarm_velocity(x, p, adj, rows), swarm_velocity(x, p, adj)[..., rows, :], atol=1e-12)


@pytest.mark.parametrize("p", [PAPER, BARRIER, SwarmParams(), SwarmParams(law="paper", inner="barrier", range_m=12.0)], ids=["paper", "barrier", "lattice", "range"])
@pytest.mark.parametrize("n", [2, 4, 8, 16])
def test_batched_pair_sum_is_the_offsets_form_bit_for_bit(p: SwarmParams, n: int) -> None:
    """interaction_sum runs batch-last ((n, n, B) per coordinate) for speed; it must give the
    (..., n, n, 2) offsets form, exactly below 8 boats: Σ_j −y_ij gain(d_ij) over the
    mask of neighbour_mask (eqs 9, 12), with masks and with an agent's rows."""
    rng = np.random.default_rng(n)
    x = rng.normal(size=(300, n, 2)) * 6.0
    adj = rng.random((300, n, n)) < 0.7
    y, d = pairwise(x)
    want = -np.einsum("...ijk,...ij->...ik", y, np.where(neighbour_mask(d, p.range_m, adj), interaction_gain(d, p), 0.0))
    def same(a: np.ndarray, b: np.ndarray) -> bool:
        # bit for bit below 8 boats (Table I's 4); from 8 einsum sums j in blocks of 8: 1e-16
        if n < 8:
            return np.array_equal(a, b)
        return bool(np.abs(a - b).max() <= 1e-15 * np.abs(b).max())

    assert same(interaction_sum(x, p, adj), want)
    rows = np.array([n - 1, 0] if n > 2 else [n - 1])  # (m = n would make a given mask ambiguous: neighbour_mask's rule)
    assert same(interaction_sum(x, p, adj, rows), want[:, rows])
    assert same(interaction_sum(x, p, adj[:, rows], rows), want[:, rows])  # the rows' mask given as (..., m, n)
    one = np.stack([interaction_sum(x[b], p, adj[b]) for b in range(5)])  # a single fleet: rounding only
    np.testing.assert_allclose(one, want[:5], rtol=1e-12, atol=1e-9)
