"""The link model without sockets: rates, order of causes, determinism, the vectorised masks."""

from __future__ import annotations

import numpy as np
import pytest

from comms.degradation import (
    BatchLinkModel,
    Cause,
    LatencyHistogram,
    LinkModel,
    LinkStats,
    link_params,
    network_summary,
    partition_cut,
    range_loss_probability,
)
from missionfile.schema import BurstLoss, LinkOverride, NetworkParams, Partition


def fates(model: LinkModel, k: int, src=2, dst=1, t_s=0.0, d=0.0) -> np.ndarray:
    return np.array([model.decide(src, dst, t_s, d).cause for _ in range(k)])


def test_bernoulli_dropout_rate_and_determinism():
    net = NetworkParams(dropout=0.3)
    a, b = fates(LinkModel(net, 5), 20000), fates(LinkModel(net, 5), 20000)
    assert np.array_equal(a, b)
    assert np.mean(a == Cause.DROPOUT) == pytest.approx(0.3, abs=0.01)
    assert not np.array_equal(a, fates(LinkModel(net, 6), 20000))


def test_links_have_independent_streams():
    # the fate of link 2→1's messages does not depend on traffic on 3→1 in between
    net = NetworkParams(dropout=0.5)
    m1, m2 = LinkModel(net, 1), LinkModel(net, 1)
    seq1 = [m1.decide(2, 1, 0.0, 0.0).cause for _ in range(100)]
    seq2 = []
    for _ in range(100):
        m2.decide(3, 1, 0.0, 0.0)
        seq2.append(m2.decide(2, 1, 0.0, 0.0).cause)
    assert seq1 == seq2


def test_gilbert_elliott_mean_loss_and_bursts():
    b = BurstLoss(p_good_to_bad=0.05, p_bad_to_good=0.25, loss_in_bad=1.0)
    lost = fates(LinkModel(NetworkParams(burst=b), 3), 40000) == Cause.BURST
    assert lost.mean() == pytest.approx(0.05 / 0.30, abs=0.02)  # stationary P(bad)
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, lost.astype(int), 0])))[::2]
    assert runs.mean() == pytest.approx(1 / 0.25, rel=0.15)  # mean burst length 1/p_bg


def test_latency_jitter_truncated_at_zero():
    m = LinkModel(NetworkParams(latency_ms=10.0, jitter_ms=20.0), 0)
    delays = np.array([m.decide(2, 1, 0.0, 0.0).delay_ms for _ in range(5000)])
    assert delays.min() == 0.0 and np.median(delays) == pytest.approx(10.0, abs=1.5)


def test_range_step_and_radio_edge():
    hard = NetworkParams(range_m=50.0)
    assert list(range_loss_probability(hard, [10.0, 50.0, 50.1])) == [0.0, 0.0, 1.0]
    radio = NetworkParams(range_m=100.0, range_loss_start_m=50.0)
    assert list(range_loss_probability(radio, [40.0, 75.0, 100.0, 150.0])) == [0.0, 0.5, 1.0, 1.0]
    lost = fates(LinkModel(radio, 1), 10000, d=75.0) == Cause.RANGE
    assert lost.mean() == pytest.approx(0.5, abs=0.02)


def test_partition_groups_and_unlisted_boats():
    net = NetworkParams(partitions=(Partition(10.0, 20.0, ((1, 2), (3,))),))
    cut = partition_cut(net, 15.0, [1, 2, 3, 4])
    expected = np.zeros((4, 4), bool)
    expected[2, :2] = expected[:2, 2] = True  # 3 cut from 1 and 2; 4 (unlisted) hears everyone
    assert np.array_equal(cut, expected)
    assert not partition_cut(net, 20.0, [1, 2, 3, 4]).any()  # to_s is exclusive
    assert LinkModel(net, 0).decide(3, 1, 12.0, 0.0).cause is Cause.PARTITION


def test_cause_order_partition_before_range_before_loss():
    net = NetworkParams(dropout=1.0, range_m=10.0, partitions=(Partition(0.0, 1.0, ((1,), (2,))),))
    m = LinkModel(net, 0)
    assert m.decide(2, 1, 0.5, 100.0).cause is Cause.PARTITION
    assert m.decide(2, 1, 1.5, 100.0).cause is Cause.RANGE
    assert m.decide(2, 1, 1.5, 1.0).cause is Cause.DROPOUT


def test_overrides_later_entries_win():
    net = NetworkParams(
        dropout=0.1,
        links=(LinkOverride(src=None, dst=3, dropout=0.5, latency_ms=20.0), LinkOverride(src=2, dst=3, dropout=0.9)),
    )
    assert link_params(net, 1, 2).dropout == 0.1
    p = link_params(net, 2, 3)
    assert (p.dropout, p.latency_ms) == (0.9, 20.0)


def test_batch_mask_shapes_diagonal_and_rates():
    net = NetworkParams(dropout=0.25, range_m=30.0)
    model = BatchLinkModel(net, n=5, seed=1, batch_shape=(400,))
    pos = np.zeros((400, 5, 2))
    pos[:, 4] = [100.0, 0.0]  # boat 5 out of range of everyone
    mask = model.mask(0.0, pos)
    assert mask.shape == (400, 5, 5) and mask.dtype == bool
    assert not mask[:, np.arange(5), np.arange(5)].any()
    assert not mask[:, 4, :].any() and not mask[:, :, 4].any()
    inner = mask[:, :4, :4][:, ~np.eye(4, dtype=bool)]
    assert inner.mean() == pytest.approx(0.75, abs=0.02)


def test_batch_runs_have_their_own_gilbert_elliott_state():
    b = BurstLoss(p_good_to_bad=0.1, p_bad_to_good=0.1)
    model = BatchLinkModel(NetworkParams(burst=b), n=2, seed=3, batch_shape=(2000,))
    pos = np.zeros((2000, 2, 2))
    for _ in range(30):
        model.mask(0.0, pos)
    bad = model.bad[:, 0, 1]
    assert 0.3 < bad.mean() < 0.7  # runs disagree: independent chains, stationary P(bad) = 0.5


def test_batch_partition_follows_time_and_ids():
    net = NetworkParams(partitions=(Partition(1.0, 2.0, ((7,), (9,))),))
    model = BatchLinkModel(net, n=2, seed=0, ids=(7, 9))
    assert model.mask(0.5, np.zeros((2, 2))).tolist() == [[False, True], [True, False]]
    assert not model.mask(1.5, np.zeros((2, 2))).any()
    step = model.step(1.5, np.zeros((2, 2)))
    assert step.cause.tolist() == [[Cause.SELF, Cause.PARTITION], [Cause.PARTITION, Cause.SELF]]


def test_batch_seeded_and_wrong_shape_refused():
    net = NetworkParams(dropout=0.5)
    pos = np.zeros((3, 4, 2))
    m1, m2 = BatchLinkModel(net, 4, 9, (3,)), BatchLinkModel(net, 4, 9, (3,))
    assert np.array_equal(m1.mask(0.0, pos), m2.mask(0.0, pos))
    with pytest.raises(ValueError):
        m1.mask(0.0, np.zeros((4, 2)))


def test_histogram_percentiles_and_summary_merge():
    h = LatencyHistogram()
    for v in np.linspace(1.0, 200.0, 1000):
        h.add(float(v))
    assert h.percentile(50) == pytest.approx(100.5, rel=0.015)
    assert h.percentile(99) == pytest.approx(198.0, rel=0.015)
    a, b = LinkStats(2, 1, sent=10, arrived=9, delivered=8), LinkStats(1, 2, sent=5, arrived=5, delivered=5)
    a.dropped["dropout"] = 1
    a.latency.add(10.0)
    b.latency.add(30.0)
    s = network_summary([LinkStats.from_dict(a.to_dict()), b])
    assert (s["sent"], s["delivered"], s["dropped"]) == (15, 13, 2)
    assert s["dropped_by_cause"] == {"dropout": 1, "network": 1}
