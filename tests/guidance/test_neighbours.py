"""The cell list (fleetctl.guidance.neighbours) and the sparse swarm sum built on it: the same
pairs as the brute force, the same S_i as the dense n × n path, the same simulated fleet."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from _support import CONFIGS
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fleetctl.guidance import swarm
from fleetctl.guidance.neighbours import pairs_within
from fleetctl.guidance.swarm import interaction_sum, interaction_sum_pairs, pairwise
from fleetctl.sim.batch import simulate
from missionfile import SwarmParams, load_mission

PAPER = SwarmParams(law="paper", inner="paper", range_m=10.0)
BARRIER = SwarmParams(law="paper", inner="barrier", range_m=10.0)
DENSE = 10**9  # swarm.CELL_LIST_MIN_N that keeps every call on the dense path


def brute(positions: np.ndarray, range_m: float) -> set[tuple[int, int, int]]:
    """(batch, i, j) of every ordered pair in range, from the dense path's own distances."""
    n = positions.shape[-2]
    _, d = pairwise(positions.reshape(-1, n, 2))
    within = (d <= range_m) & ~np.eye(n, dtype=bool)
    return set(zip(*(a.tolist() for a in np.nonzero(within))))


def as_set(pairs: tuple[np.ndarray, np.ndarray, np.ndarray]) -> set[tuple[int, int, int]]:
    b, i, j = pairs
    got = set(zip(b.tolist(), i.tolist(), j.tolist()))
    assert len(got) == len(b), "a pair was reported twice"
    return got


def dense_sum(monkeypatch: pytest.MonkeyPatch, x: np.ndarray, p: SwarmParams, mask=None) -> np.ndarray:
    monkeypatch.setattr(swarm, "CELL_LIST_MIN_N", DENSE)
    return interaction_sum(x, p, mask)


def assert_same_sum(sparse: np.ndarray, dense: np.ndarray) -> None:
    assert sparse.shape == dense.shape
    # the same terms added in another order: equal to rounding of the largest term
    scale = max(1.0, float(np.abs(dense).max())) if dense.size else 1.0
    np.testing.assert_allclose(sparse, dense, rtol=1e-12, atol=1e-12 * scale)


# --- pairs_within ------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 2, 7, 40, 150])
@pytest.mark.parametrize("shape", [(), (3,), (2, 2)])
@pytest.mark.parametrize("range_m", [0.7, 5.0, 30.0])
def test_pairs_equal_brute_force(n: int, shape: tuple[int, ...], range_m: float) -> None:
    rng = np.random.default_rng(n * 100 + len(shape))
    x = rng.uniform(-20, 20, shape + (n, 2))
    b, i, j = got = pairs_within(x, range_m)
    assert as_set(got) == brute(x, range_m)
    assert b.dtype == i.dtype == j.dtype == np.int64
    # grouped by (batch, i), both ascending
    flat = b * n + i
    assert np.all(np.diff(flat) >= 0)


@given(
    x=arrays(np.float64, (2, 12, 2), elements=st.sampled_from([-10.0, -5.0, -2.5, 0.0, 2.5, 5.0, 7.5, 10.0, 12.5])),
    range_m=st.sampled_from([2.5, 5.0, 7.5]),
)
@settings(max_examples=100, deadline=None)
def test_pairs_on_a_lattice_at_exactly_range(x: np.ndarray, range_m: float) -> None:
    # boats on a grid of the range's own step: many pairs exactly at R and many coincident boats
    assert as_set(pairs_within(x, range_m)) == brute(x, range_m)


def test_pairs_exactly_at_range_far_from_the_origin() -> None:
    # 1e6 m away, 0.1 m apart with R = 0.1: the cell arithmetic rounds, the pairs must not be lost
    k = np.arange(30, dtype=float)
    x = np.stack([1e6 + 0.1 * k, np.full_like(k, -3e5)], axis=-1)
    want = brute(x, 0.1)
    assert len(want) > 30  # most neighbours on the line are at (rounded) exactly R
    assert as_set(pairs_within(x, 0.1)) == want


def test_pair_at_range_across_a_rounded_cell_boundary() -> None:
    # found by search: with cells of side exactly R, the rounding of (x − min) / R puts these two
    # boats, R apart to the last bit, two cells apart, and the 3 × 3 block would miss them; the
    # cell list's cells are a hair larger than R for this
    r = 2.9
    x = np.array([[-93721.55423810506, 0.0], [10579.84576189492, 0.0], [10582.74576189492, 0.0]])
    assert np.floor((x[2, 0] - x[0, 0]) / r) - np.floor((x[1, 0] - x[0, 0]) / r) == 2
    assert as_set(pairs_within(x, r)) == brute(x, r) == {(0, 1, 2), (0, 2, 1)}


def test_edge_cases() -> None:
    for x in (np.zeros((0, 2)), np.zeros((3, 0, 2)), np.zeros((1, 2)), np.zeros((4, 1, 2)), np.zeros((0, 5, 2))):
        assert all(len(a) == 0 for a in pairs_within(x, 10.0)), x.shape
    # every boat in one cell: all n(n−1) ordered pairs, coincident boats included
    x = np.random.default_rng(0).uniform(0, 1, (20, 2))
    x[3] = x[4] = x[5]
    assert as_set(pairs_within(x, 1e6)) == {(0, i, j) for i in range(20) for j in range(20) if i != j}
    # boats far apart: nobody in range, and the cell keys do not overflow
    x = np.array([[0.0, 0.0], [1e12, 0.0], [0.0, -1e12], [1e12 + 10.0, 0.0], [1e12 + 10.0, 10.0]])
    assert as_set(pairs_within(x, 10.0)) == {(0, 1, 3), (0, 3, 1), (0, 3, 4), (0, 4, 3)}
    spread = np.array([[0.0, 0.0], [25.0, 0.0], [0.0, 25.0], [25.0, 25.0]])
    assert all(len(a) == 0 for a in pairs_within(spread, 10.0))
    # boats of different runs never pair, even at the same place
    same = np.zeros((3, 2, 2))
    assert as_set(pairs_within(same, 1.0)) == {(b, 0, 1) for b in range(3)} | {(b, 1, 0) for b in range(3)}


def test_refuses_what_it_cannot_bin() -> None:
    x = np.zeros((3, 2))
    with pytest.raises(ValueError):
        pairs_within(x, 0.0)
    x[1, 0] = np.nan
    with pytest.raises(ValueError):
        pairs_within(x, 10.0)
    with pytest.raises(ValueError):
        pairs_within(np.zeros((3, 3)), 10.0)


# --- interaction_sum: sparse == dense ------------------------------------------------------------


def _fleet(rng: np.random.Generator, shape: tuple[int, ...], n: int) -> np.ndarray:
    # ≈ 6 neighbours within 10 m, plus a coincident pair (g = 0), a pair exactly at R and one
    # inside 2η (the collision term and the barrier)
    x = rng.uniform(-1, 1, shape + (n, 2)) * 10.0 * np.sqrt(n / 6)
    x[..., 1, :] = x[..., 0, :]
    x[..., 2, :] = x[..., 0, :] + [10.0, 0.0]
    x[..., 3, :] = x[..., 0, :] + [0.0, -2.0]
    return x


@pytest.mark.parametrize("p", [PAPER, BARRIER])
@pytest.mark.parametrize("shape", [(), (4,), (2, 3)])
def test_sparse_sum_equals_dense(monkeypatch: pytest.MonkeyPatch, p: SwarmParams, shape: tuple[int, ...]) -> None:
    rng = np.random.default_rng(len(shape))
    x = _fleet(rng, shape, 60)
    assert_same_sum(interaction_sum_pairs(x, p), dense_sum(monkeypatch, x, p))
    # with an adjacency (a network's delivery mask): same shape, one per run, or broadcast over runs
    for mshape in (shape, (), (5,) + shape):
        mask = rng.uniform(size=mshape + (60, 60)) < 0.7
        assert_same_sum(interaction_sum_pairs(x, p, mask), dense_sum(monkeypatch, x, p, mask))


def test_sparse_sum_small_and_empty_fleets(monkeypatch: pytest.MonkeyPatch) -> None:
    apart = np.array([[0.0, 0.0], [50.0, 0.0]])
    for x in (np.zeros((0, 2)), np.zeros((1, 2)), np.zeros((3, 1, 2)), np.zeros((0, 4, 2)), apart):
        got = interaction_sum_pairs(x, BARRIER)
        assert got.dtype == np.float64
        assert_same_sum(got, dense_sum(monkeypatch, x, BARRIER))
    coincident = np.zeros((5, 2))
    assert np.all(interaction_sum_pairs(coincident, BARRIER) == 0.0)
    with pytest.raises(ValueError):
        interaction_sum_pairs(coincident, SwarmParams(law="paper"))  # no range: nothing to prune


def test_dispatch(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []
    real = swarm.interaction_sum_pairs
    monkeypatch.setattr(swarm, "interaction_sum_pairs", lambda *a: calls.append(1) or real(*a))
    n = swarm.CELL_LIST_MIN_N
    x = _fleet(np.random.default_rng(3), (), n)
    want = real(x, BARRIER)
    assert_same_sum(interaction_sum(x, BARRIER), want)
    assert len(calls) == 1  # a fleet of CELL_LIST_MIN_N boats with a range: the cell list
    interaction_sum(x[:-1], BARRIER)  # one boat fewer
    interaction_sum(x, SwarmParams(law="paper", inner="barrier"))  # no range
    row = interaction_sum(x, BARRIER, rows=np.array([5]))  # an agent's own row
    assert len(calls) == 1
    assert_same_sum(row, want[5:6])
    bad = x.copy()
    bad[7] = np.nan
    assert np.isnan(interaction_sum(bad, BARRIER)).any()  # NaN keeps the dense path's NaN
    assert len(calls) == 1


# --- the batch simulator -------------------------------------------------------------------------


@pytest.mark.parametrize("network", [None, {"dropout": 0.3}])
def test_simulator_gives_the_same_fleet_either_way(monkeypatch: pytest.MonkeyPatch, network) -> None:
    mission = dataclasses.replace(load_mission(CONFIGS / "scale_64.yaml"), duration_s=3.0)
    if network is not None:  # the network model's masks (B, n, n) go through the mask gather
        mission = dataclasses.replace(mission, network=dataclasses.replace(mission.network, **network))
    assert mission.swarm.range_m is not None and mission.count == 64
    calls = []
    real = swarm.interaction_sum_pairs
    monkeypatch.setattr(swarm, "interaction_sum_pairs", lambda *a: calls.append(1) or real(*a))
    finals = {}
    for threshold in (DENSE, 2):
        monkeypatch.setattr(swarm, "CELL_LIST_MIN_N", threshold)
        # full information: the network model's masks (B, n, n) on the whole-fleet sum (the own-view
        # mode computes each boat's own row, which never takes the cell list)
        finals[threshold] = simulate(mission, 2, record=False, stop_when_done=False, information="full").final_positions_m
    assert len(calls) == 30  # 3 s at 10 Hz, every call on the cell list when the threshold allows
    np.testing.assert_allclose(finals[2], finals[DENSE], rtol=0, atol=1e-9)
