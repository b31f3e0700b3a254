"""The link-degradation model: what the fleet network does to a boat's state messages.

One model, two users:

- :class:`LinkModel` — per message, on the receive side of the HIL fleet link
  (:mod:`comms.link`): "does this message from boat ``src`` reach boat ``dst``, and how late?"
- :class:`BatchLinkModel` — vectorised, for the in-process batch simulator: every guidance step
  it turns all boats' positions of many independent runs into neighbour masks.

Both draw from the same decision function (:func:`_decide`), in the same order of causes, from
the mission's ``network:`` section (:class:`missionfile.schema.NetworkParams`). Pure numpy and
Python: no sockets, no clocks — time is always passed in (emulated seconds).

Per directed link src → dst, per message, causes are checked in this order and the first that
applies is the one counted (docs/network.md, "Degradation model"):

1. ``partition`` — an active partition puts src and dst in different groups. Boats not listed
   in any group of a partition are not affected by it. Active for ``from_s <= t < to_s``.
2. ``range`` — distance d beyond ``range_m``; with ``range_loss_start_m`` = r0 the loss
   probability rises linearly from 0 at r0 to 1 at ``range_m`` (a radio's fading edge).
3. ``burst`` — Gilbert–Elliott: a two-state (good/bad) Markov chain per link, one transition
   per message (the channel evolves even for messages lost to another cause), then loss with
   ``loss_in_good`` / ``loss_in_bad``. Every link starts good.
4. ``dropout`` — Bernoulli loss.

A delivered message is delayed by ``max(0, latency_ms + jitter_ms * N(0, 1))`` emulated
milliseconds (reordering follows from jitter; the receiver discards the older ones).
Per-link overrides (``network.links``) replace dropout, latency, jitter or burst for matching
(src, dst); ``'*'`` (None) matches any boat; later entries win.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from enum import IntEnum

import numpy as np

from missionfile.schema import BurstLoss, NetworkParams

__all__ = [
    "BatchLinkModel",
    "Cause",
    "Decision",
    "LatencyHistogram",
    "LinkModel",
    "LinkParams",
    "LinkStats",
    "LinkStep",
    "link_params",
    "network_summary",
    "partition_cut",
    "range_loss_probability",
]


def degrades(net: NetworkParams) -> bool:
    """Whether a mission's ``network:`` section can keep a state from a neighbour (latency and
    jitter only delay it: the batch simulator does not model them)."""
    return bool(net.dropout or net.burst or net.range_m is not None or net.partitions or any(
        link.dropout or link.burst for link in net.links))


def passes_all(net: NetworkParams) -> bool:
    """Whether the model delivers every message at once (no loss, no delay on any link): then a
    receiver skips it, a fleet of 64 boats hands ≈ 40,000 states a second to its links."""
    return not degrades(net) and not (net.latency_ms or net.jitter_ms or any(
        link.latency_ms or link.jitter_ms for link in net.links))


class Cause(IntEnum):
    """Why a message was not delivered (``DELIVERED`` = it was). ``SELF``: a mask's diagonal."""

    DELIVERED = 0
    PARTITION = 1
    RANGE = 2
    BURST = 3
    DROPOUT = 4
    SELF = 5

    @property
    def label(self) -> str:
        return self.name.lower()


@dataclass(frozen=True)
class LinkParams:
    """The impairments of one directed link after overrides are applied."""

    dropout: float = 0.0
    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    burst: BurstLoss | None = None


def link_params(net: NetworkParams, src: int, dst: int) -> LinkParams:
    """Impairments of link ``src`` → ``dst``: the network's, then each matching override in order."""
    p = LinkParams(net.dropout, net.latency_ms, net.jitter_ms, net.burst)
    for o in net.links:
        if (o.src is None or o.src == src) and (o.dst is None or o.dst == dst):
            given = {k: getattr(o, k) for k in ("dropout", "latency_ms", "jitter_ms", "burst") if getattr(o, k) is not None}
            p = replace(p, **given)
    return p


def partition_cut(net: NetworkParams, t_s: float, ids: Sequence[int]) -> np.ndarray:
    """Links cut by partitions active at emulated time ``t_s``.

    ``ids``: the boats, shape (n,). Returns bool (n, n), ``[i, j]`` True when a message from
    ``ids[j]`` to ``ids[i]`` is cut (receiver on rows, sender on columns, as in the masks).
    """
    ids_a = np.asarray(ids)
    cut = np.zeros((ids_a.size, ids_a.size), dtype=bool)
    for part in net.partitions:
        if not part.from_s <= t_s < part.to_s:
            continue
        group = np.full(ids_a.size, -1)
        for g, members in enumerate(part.groups):
            group[np.isin(ids_a, members)] = g
        listed = group >= 0
        cut |= listed[:, None] & listed[None, :] & (group[:, None] != group[None, :])
    return cut


def range_loss_probability(net: NetworkParams, distance_m: np.ndarray | float) -> np.ndarray:
    """Probability that distance alone loses a message; same shape as ``distance_m`` [m]."""
    d = np.asarray(distance_m, dtype=float)
    if net.range_m is None:
        return np.zeros_like(d)
    if net.range_loss_start_m is None:
        return (d > net.range_m).astype(float)
    r0, r1 = net.range_loss_start_m, net.range_m
    return np.clip((d - r0) / (r1 - r0), 0.0, 1.0)


@dataclass(frozen=True)
class _LinkArrays:
    """LinkParams as broadcastable arrays (a link without burst never leaves the good state)."""

    dropout: np.ndarray
    latency_ms: np.ndarray
    jitter_ms: np.ndarray
    p_gb: np.ndarray
    p_bg: np.ndarray
    loss_good: np.ndarray
    loss_bad: np.ndarray

    @classmethod
    def build(cls, params: Sequence[LinkParams], shape: tuple[int, ...]) -> _LinkArrays:
        def col(get) -> np.ndarray:  # noqa: ANN001 - a small accessor
            return np.array([get(p) for p in params], dtype=float).reshape(shape)

        return cls(
            dropout=col(lambda p: p.dropout),
            latency_ms=col(lambda p: p.latency_ms),
            jitter_ms=col(lambda p: p.jitter_ms),
            p_gb=col(lambda p: p.burst.p_good_to_bad if p.burst else 0.0),
            p_bg=col(lambda p: p.burst.p_bad_to_good if p.burst else 1.0),
            loss_good=col(lambda p: p.burst.loss_in_good if p.burst else 0.0),
            loss_bad=col(lambda p: p.burst.loss_in_bad if p.burst else 0.0),
        )


# Uniform draws per message, in this order (every message consumes all of them, so a link's
# random stream never depends on which cause happened to fire).
_U_GE_TRANSITION, _U_GE_LOSS, _U_RANGE, _U_DROPOUT, _N_UNIFORM = 0, 1, 2, 3, 4


def _decide(
    u: np.ndarray, z: np.ndarray | np.float64, bad: np.ndarray | np.bool_, p: _LinkArrays, p_range: np.ndarray, cut: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The model, for any shape S of links (broadcast).

    u: uniforms, S + (4,); z: standard normals, S; bad: Gilbert–Elliott state before, S (bool);
    p: link parameters broadcastable to S; p_range: range loss probability, S; cut: partition, S.
    Returns (cause int8 S, delay_ms float S, bad after S).
    """
    bad_next = np.where(bad, u[..., _U_GE_TRANSITION] >= p.p_bg, u[..., _U_GE_TRANSITION] < p.p_gb)
    burst_loss = u[..., _U_GE_LOSS] < np.where(bad_next, p.loss_bad, p.loss_good)
    range_loss = u[..., _U_RANGE] < p_range
    drop = u[..., _U_DROPOUT] < p.dropout
    # the first cause that holds, in this order (np.select's rule, without its copies)
    cause = np.where(drop, np.int8(Cause.DROPOUT), np.int8(Cause.DELIVERED))
    cause = np.where(burst_loss, np.int8(Cause.BURST), cause)
    cause = np.where(range_loss, np.int8(Cause.RANGE), cause)
    cause = np.where(cut, np.int8(Cause.PARTITION), cause).astype(np.int8, copy=False)
    delay_ms = np.maximum(0.0, p.latency_ms + p.jitter_ms * z)
    return cause, delay_ms, bad_next


@dataclass(frozen=True)
class Decision:
    """The fate of one message: ``cause`` (DELIVERED or why not) and its added delay [emulated ms]."""

    cause: Cause
    delay_ms: float

    @property
    def delivered(self) -> bool:
        return self.cause is Cause.DELIVERED


class LinkModel:
    """Per-message model, as a receiver applies it to what arrives.

    Each directed link has its own random stream, seeded from ``(seed, src, dst)``: the fate of
    link 2→1's k-th message does not depend on any other link's traffic, in any process.
    """

    def __init__(self, net: NetworkParams, seed: int) -> None:
        self.net = net
        self.seed = int(seed)
        self._links: dict[tuple[int, int], tuple[np.random.Generator, _LinkArrays, list[bool]]] = {}

    def _link(self, src: int, dst: int) -> tuple[np.random.Generator, _LinkArrays, list[bool]]:
        link = self._links.get((src, dst))
        if link is None:
            rng = np.random.default_rng([self.seed, src, dst])
            link = (rng, _LinkArrays.build([link_params(self.net, src, dst)], ()), [False])
            self._links[(src, dst)] = link
        return link

    def decide(self, src: int, dst: int, t_s: float, distance_m: float) -> Decision:
        """Fate of one message sent by ``src`` at emulated time ``t_s``, ``distance_m`` from ``dst``."""
        rng, p, bad = self._link(src, dst)
        u = rng.random(_N_UNIFORM)
        z = rng.standard_normal()
        cut = partition_cut(self.net, t_s, (dst, src))[0, 1]
        cause, delay, bad_next = _decide(u, np.float64(z), np.bool_(bad[0]), p, range_loss_probability(self.net, distance_m), cut)
        bad[0] = bool(bad_next)
        return Decision(Cause(int(cause)), float(delay))


@dataclass(frozen=True)
class LinkStep:
    """One step of :class:`BatchLinkModel`. Shapes (..., n, n): ``[..., i, j]`` is j → i."""

    cause: np.ndarray  # int8, a Cause per link; SELF on the diagonal
    delay_ms: np.ndarray  # float64, emulated delay a delivered message would have [ms]

    @property
    def mask(self) -> np.ndarray:
        """bool (..., n, n): True where j's state reaches i this step (diagonal False)."""
        return self.cause == Cause.DELIVERED


class BatchLinkModel:
    """Vectorised model for the batch simulator: many independent runs, all links at once.

    ``n`` boats with ids ``ids`` (default 1..n, index k ↔ ``ids[k]``); ``batch_shape`` the
    leading dimensions of independent runs (``()`` for one run, ``(B,)`` for B runs). Each run
    and each directed link has its own Gilbert–Elliott state, shape ``batch_shape + (n, n)``.
    Every call to :meth:`step` / :meth:`mask` is one message per link (one guidance step).
    """

    def __init__(
        self, net: NetworkParams, n: int, seed: int, batch_shape: tuple[int, ...] = (), ids: Sequence[int] | None = None
    ) -> None:
        self.net = net
        self.n = int(n)
        self.ids = tuple(range(1, n + 1)) if ids is None else tuple(int(i) for i in ids)
        if len(self.ids) != self.n:
            raise ValueError(f"ids has {len(self.ids)} entries for n = {n}")
        self.batch_shape = tuple(batch_shape)
        # [i, j] = link ids[j] → ids[i]: receiver on rows
        params = [link_params(net, src, dst) for dst in self.ids for src in self.ids]
        self._p = _LinkArrays.build(params, (self.n, self.n))
        # every link alike (no per-link overrides): scalars broadcast, nothing to gather per sender
        self._p_same = _LinkArrays.build(params[:1], ()) if len(set(params)) == 1 else None
        self._rng = np.random.default_rng([int(seed), 0x5EED])
        self._eye = np.eye(self.n, dtype=bool)
        self.bad = np.zeros(self.batch_shape + (self.n, self.n), dtype=bool)

    def reset(self) -> None:
        """Every link back to the good state (the random stream continues)."""
        self.bad[...] = False

    def step(self, t_s: float, positions_m: np.ndarray) -> LinkStep:
        """Fate of this step's message on every link.

        t_s: emulated time [s], the same for every run. positions_m: (North, East) [m], shape
        ``batch_shape + (n, 2)``. Returns a :class:`LinkStep` of shape ``batch_shape + (n, n)``.
        """
        pos = np.asarray(positions_m, dtype=float)
        if pos.shape != self.batch_shape + (self.n, 2):
            raise ValueError(f"positions_m has shape {pos.shape}, expected {self.batch_shape + (self.n, 2)}")
        shape = self.bad.shape
        dist = np.linalg.norm(pos[..., :, None, :] - pos[..., None, :, :], axis=-1)
        u = self._rng.random(shape + (_N_UNIFORM,))
        z = self._rng.standard_normal(shape) if np.any(self._p.jitter_ms) else np.zeros(shape)
        cut = partition_cut(self.net, t_s, self.ids)
        cause, delay, self.bad = _decide(u, z, self.bad, self._p, range_loss_probability(self.net, dist), cut)
        cause[..., self._eye] = Cause.SELF
        return LinkStep(cause, delay)

    def mask(self, t_s: float, positions_m: np.ndarray) -> np.ndarray:
        """bool ``batch_shape + (n, n)``: True where boat j's state reaches boat i this step.

        Diagonal False. Same arguments as :meth:`step` (this is ``step(...).mask``).
        """
        return self.step(t_s, positions_m).mask

    def send(self, t_s: float, run: np.ndarray, src: np.ndarray, distance_m: np.ndarray) -> LinkStep:
        """Fate of one message from each of ``M`` senders to every boat, for a batch of runs
        ``batch_shape = (B,)``: what a receiver's :class:`LinkModel` decides per message, with
        senders publishing on their own phases (only the links of a sender that sends draw and
        step their Gilbert–Elliott chain, one transition per message as on receipt).

        t_s: the send time [emulated s], the same for the M senders. run, src: ``(M,)`` int, the
        run and the sender's index (0..n−1); distance_m ``(M, n)``: sender to each receiver.
        Returns a :class:`LinkStep` of shape ``(M, n)``, ``[m, i]`` = src[m] → i (SELF at i = src).
        """
        if len(self.batch_shape) != 1:
            raise ValueError(f"send needs batch_shape (B,), got {self.batch_shape}")
        run, src = np.asarray(run, np.intp), np.asarray(src, np.intp)
        m = len(src)
        p = self._p_same or _LinkArrays(**{f: getattr(self._p, f)[:, src].T for f in _LinkArrays.__dataclass_fields__})  # (M, n)
        u = self._rng.random((m, self.n, _N_UNIFORM))
        z = self._rng.standard_normal((m, self.n)) if np.any(self._p.jitter_ms) else np.zeros((m, self.n))
        cut = partition_cut(self.net, t_s, self.ids)[:, src].T if self.net.partitions else np.zeros((m, self.n), bool)
        bad = self.bad[run, :, src]  # (M, n): the links src → every receiver
        cause, delay, bad_next = _decide(u, z, bad, p, range_loss_probability(self.net, distance_m), cut)
        self.bad[run, :, src] = bad_next
        cause[np.arange(m), src] = Cause.SELF
        return LinkStep(cause, delay)


# --------------------------------------------------------------------------------------------
# Statistics: per link, mergeable across processes (the mission summary's ``network`` block)
# --------------------------------------------------------------------------------------------
class LatencyHistogram:
    """Log-spaced histogram of latencies [emulated ms]: bounded memory, mergeable, ±1.2 %.

    Bin k holds latencies in [10**((k - 1 - 300) / 100), 10**((k - 300) / 100)) ms, i.e.
    100 bins per decade from 1 µs to 10⁶ ms; bin 0 catches everything below 1 µs.
    """

    BINS_PER_DECADE = 100
    OFFSET = 300  # 10**-3 ms = 1 µs
    N_BINS = 901

    PENDING_MAX = 4096  # latencies kept before they are binned

    def __init__(self) -> None:
        self._counts = np.zeros(self.N_BINS, dtype=np.int64)
        # add() only appends: a receiver calls it for every delivery (≈ 10,000 a second in a
        # process of 16 boats of a 64-boat fleet), and binning them in one numpy call when the
        # counts are read costs a fraction of binning each one
        self._pending: list[float] = []

    def add(self, latency_ms: float) -> None:
        self._pending.append(latency_ms)
        if len(self._pending) >= self.PENDING_MAX:
            self._flush()

    def _flush(self) -> None:
        if not self._pending:
            return
        v, self._pending = np.asarray(self._pending, dtype=np.float64), []
        with np.errstate(divide="ignore", invalid="ignore"):
            k = np.floor(np.log10(v) * self.BINS_PER_DECADE) + self.OFFSET + 1
        k = np.where(v <= 1e-3, 0, np.nan_to_num(k, nan=0.0))
        np.add.at(self._counts, np.clip(k, 0, self.N_BINS - 1).astype(np.intp), 1)

    @property
    def counts(self) -> np.ndarray:
        """Count per bin, ``(N_BINS,)`` int64 (everything added so far)."""
        self._flush()
        return self._counts

    @counts.setter
    def counts(self, value: np.ndarray) -> None:
        self._pending = []
        self._counts = value

    def merge(self, other: LatencyHistogram) -> None:
        self.counts += other.counts

    @property
    def total(self) -> int:
        return int(self.counts.sum())

    def percentile(self, q: float) -> float | None:
        """The q-th percentile (0..100) [ms], the geometric centre of its bin; None when empty."""
        total = self.total
        if total == 0:
            return None
        k = int(np.searchsorted(np.cumsum(self.counts), math.ceil(q / 100 * total) if q > 0 else 1))
        if k == 0:
            return 0.0
        return 10 ** ((k - self.OFFSET - 0.5) / self.BINS_PER_DECADE)

    def to_dict(self) -> dict[str, int]:
        """Sparse ``{bin: count}`` (JSON-friendly)."""
        nz = np.flatnonzero(self.counts)  # not a Python loop over all 901 bins: this rides along telemetry
        return dict(zip(map(str, nz.tolist()), self.counts[nz].tolist()))

    @classmethod
    def from_dict(cls, d: dict[str, int]) -> LatencyHistogram:
        h = cls()
        for k, c in d.items():
            h.counts[int(k)] = c
        return h


@dataclass
class LinkStats:
    """Counters of one directed link src → dst, as its receiver saw them.

    ``sent`` is inferred from the sender's sequence numbers (what it published, whether or not
    it arrived), ``arrived`` is what Zenoh handed over; ``dropped`` counts by cause: the model's
    (``partition``, ``range``, ``burst``, ``dropout``), ``reordered`` (older than the last
    delivered), and ``network`` (sent − arrived: lost or still in flight on the real network).
    Latency: one-way, send to delivery, in emulated ms (wall ms × speedup).
    """

    src: int
    dst: int
    sent: int = 0
    arrived: int = 0
    delivered: int = 0
    dropped: Counter = field(default_factory=Counter)
    latency: LatencyHistogram = field(default_factory=LatencyHistogram)

    @property
    def network_lost(self) -> int:
        return max(0, self.sent - self.arrived)

    def dropped_total(self) -> int:
        return sum(self.dropped.values()) + self.network_lost

    def to_dict(self) -> dict:
        return {
            "src": self.src,
            "dst": self.dst,
            "sent": self.sent,
            "arrived": self.arrived,
            "delivered": self.delivered,
            "dropped": dict(self.dropped, network=self.network_lost),
            "latency_p50_ms": self.latency.percentile(50),
            "latency_p99_ms": self.latency.percentile(99),
            "latency_hist": self.latency.to_dict(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> LinkStats:
        dropped = Counter({k: v for k, v in d["dropped"].items() if k != "network"})
        return cls(d["src"], d["dst"], d["sent"], d["arrived"], d["delivered"], dropped, LatencyHistogram.from_dict(d["latency_hist"]))


def network_summary(links: Iterable[LinkStats]) -> dict:
    """The mission summary's ``network`` block over all links.

    Keys: ``sent, delivered, dropped`` (counts), ``dropped_by_cause``, ``latency_p50_ms,
    latency_p99_ms`` (emulated ms, None without deliveries).
    """
    hist = LatencyHistogram()
    sent = delivered = 0
    causes: Counter = Counter()
    for s in links:
        sent += s.sent
        delivered += s.delivered
        causes.update(s.dropped)
        causes["network"] += s.network_lost
        hist.merge(s.latency)
    return {
        "sent": sent,
        "delivered": delivered,
        "dropped": sum(causes.values()),
        "dropped_by_cause": {k: v for k, v in sorted(causes.items()) if v},
        "latency_p50_ms": hist.percentile(50),
        "latency_p99_ms": hist.percentile(99),
    }
