"""One boat's link to the fleet over Zenoh: state out, neighbours' states in, who is alive.

    from comms.link import FleetLink, EmulatedClock
    link = FleetLink(3, fleet="demo", network=mission.network, seed=mission.seed,
                     clock=EmulatedClock(epoch_wall_s, speedup), listen=[...], connect=[...])
    try:
        while running:
            link.publish_if_due(x_m=..., y_m=..., vn_mps=..., ve_mps=..., heading_rad=...,
                                s_m=..., s_dot_mps=..., flags=FLAG_ARMED | FLAG_GUIDED)
            for event in link.poll():          # joined / left / stale / fresh, never blocks
                ...
            states = link.neighbours()          # fresh neighbours' latest states
    finally:
        link.close()

Key expressions (``<fleet>`` a name without ``/``, ``<id>`` the boat's decimal id):

- ``usvfleet/<fleet>/state/<id>`` — the boat's :class:`comms.payload.StateMsg`;
- ``usvfleet/<fleet>/alive/<id>`` — its liveliness token, held for the session's life.

Receive path: Zenoh's callback thread validates the payload (bad ones are counted by reason and
dropped), applies the degradation model of the receiving link (:class:`comms.degradation.
LinkModel`), and either delivers at once or queues the message until its (wall) release time;
a small worker thread releases the queue. Delivery discards a message older than the last one
delivered from that boat (reordering by jitter). A network section that neither drops nor
delays anything runs no model at all. Several boats in one process: one
:class:`SharedReceiver` decodes and authenticates each message once for all of them. Nothing in
this module blocks the caller.

Times: ``t_s`` and every timeout of the mission file are emulated (mission) time, given by an
:class:`EmulatedClock` shared by the fleet (the same epoch and speedup in every process); the
model's latency is emulated too and is waited for as ``latency / speedup`` of wall time. The
Zenoh lease is wall-clock, Zenoh's own.

Why this module is long: :class:`FleetLink` is one object around one lock (its peers' records,
the release queue, the statistics), and :class:`SharedReceiver` writes into those same records;
split across modules, each would reach into the other's privates.
"""

from __future__ import annotations

import heapq
import itertools
import math
import threading
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import zenoh

from missionfile.schema import NetworkParams

from . import timebase
from .auth import DEFAULT_WINDOW_S, StateAuthenticator
from .degradation import LatencyHistogram, LinkModel, LinkStats, network_summary, passes_all
from .payload import PayloadError, StateMsg, decode, encode
from .zenoh_config import fleet_config

__all__ = [
    "KEY_ROOT",
    "EmulatedClock",
    "FleetLink",
    "LinkEvent",
    "Neighbour",
    "NeighbourView",
    "SharedReceiver",
    "alive_key",
    "decode_state",
    "state_key",
]

KEY_ROOT = "usvfleet"


PUBLISH_SLACK = 0.25  # of a period: how early a tick may be and still publish in its slot


def state_key(fleet: str, vehicle_id: int | str) -> str:
    """``usvfleet/<fleet>/state/<id>`` (``"*"`` as id for a subscription to all)."""
    return f"{KEY_ROOT}/{fleet}/state/{vehicle_id}"


def decode_state(buf: bytes, key_expr: str) -> StateMsg:
    """The state in ``buf``, published on ``key_expr``; raises :class:`PayloadError` (with its
    reason) for a malformed payload or one whose id is not the key expression's."""
    msg, _trailer = decode(buf)
    if key_expr.rsplit("/", 1)[-1] != str(msg.vehicle_id):
        raise PayloadError("id_mismatch", "payload id differs from the key expression's")
    return msg


def alive_key(fleet: str, vehicle_id: int | str) -> str:
    """``usvfleet/<fleet>/alive/<id>`` (``"*"`` as id for a subscription to all)."""
    return f"{KEY_ROOT}/{fleet}/alive/{vehicle_id}"


@dataclass(frozen=True)
class EmulatedClock:
    """Mission time: ``(time.time() - epoch_wall_s) * speedup`` [emulated s].

    Every process of a fleet gets the same epoch and speedup, so their ``t_s`` agree (on one
    machine exactly; across boats as well as their clocks are synchronised, e.g. by GPS/NTP).
    In lockstep it is the supervisor's step (comms.timebase).
    """

    epoch_wall_s: float = field(default_factory=time.time)
    speedup: float = 1.0

    def now_s(self) -> float:
        return timebase.fleet_s(self.epoch_wall_s, self.speedup)


class Neighbour(NamedTuple):
    """The latest delivered state of another boat, as seen at ``now_s`` (emulated), from
    :meth:`FleetLink.neighbours` (a guidance tick reads :meth:`FleetLink.neighbour_view`)."""

    state: StateMsg
    age_s: float  # now_s − state.t_s [emulated s]
    fresh: bool  # age_s ≤ network.stale_after_s
    alive: bool  # its liveliness token is present
    delivered_wall_s: float  # when it was delivered (time.time())


@dataclass(frozen=True)
class NeighbourView:
    """The fresh neighbours at one instant, ``k`` of them, ids ascending (:meth:`FleetLink.
    neighbour_view`). Times emulated; positions North, East in the mission's local frame."""

    ids: np.ndarray  # (k,) int
    position_m: np.ndarray  # (k, 2) as reported, not advanced
    velocity_mps: np.ndarray  # (k, 2)
    s_m: np.ndarray  # (k,) their virtual target
    s_dot_mps: np.ndarray  # (k,)
    flags: np.ndarray  # (k,) int, comms.payload FLAG_*
    age_s: np.ndarray  # (k,) now − t_s
    seq: np.ndarray  # (k,) int
    wall_s: np.ndarray  # (k,) when each was sent (time.time())


@dataclass(frozen=True)
class LinkEvent:
    """Something changed about a neighbour. ``kind``: ``joined`` / ``left`` (liveliness token
    appeared / disappeared) or ``stale`` / ``fresh`` (its state aged past ``stale_after_s`` /
    a fresh one arrived again)."""

    kind: str
    vehicle_id: int
    t_s: float  # emulated time it was noticed
    wall_s: float


@dataclass
class _Peer:
    """Receive-side bookkeeping of one sender (guarded by FleetLink._lock). The links of one
    process whose models pass everything share it (:class:`SharedReceiver`)."""

    stats: LinkStats
    last: StateMsg | None = None
    delivered_wall_s: float = 0.0
    seg_first: int = -1  # current run of sequence numbers (a restart starts a new one)
    seg_last: int = -1
    sent_before: int = 0  # messages of earlier runs


def _copy_stats(s: LinkStats, dst: int) -> LinkStats:
    """A copy of ``s`` as the link into ``dst`` saw it (a shared peer's stats say its first link)."""
    latency = LatencyHistogram()
    latency.merge(s.latency)
    return replace(s, dst=dst, dropped=Counter(s.dropped), latency=latency)


class FleetLink:
    """A boat's Zenoh session to its fleet. Always :meth:`close` it (``finally`` or ``with``).

    vehicle_id: this boat (1..65535). fleet: name in the key expressions. network: the
    mission's ``network:`` section (degradation, state rate, stale timeout, lease). seed: the
    mission seed (``network.seed`` wins when set). clock: the fleet's mission clock (default: a
    new one with ``speedup``). listen / connect / mode / zenoh_overrides: see
    :func:`comms.zenoh_config.fleet_config`; or a ready ``zenoh_config``. degrade: apply the
    degradation model (False on real boats, whose network degrades by itself: validation,
    ordering, staleness and statistics stay). fleet_key: the fleet's 32-byte key; with it every
    state sent carries a MAC (comms.auth) and every state received must carry a valid one, be
    within ``auth_window_s`` (emulated) of this clock and be newer than the sender's last:
    the rest is dropped and counted in :attr:`invalid` (``unauthenticated``, ``bad_mac``,
    ``time_window``, ``replayed``) before the degradation model. None: no MAC, as before.
    """

    def __init__(
        self,
        vehicle_id: int,
        *,
        fleet: str = "default",
        network: NetworkParams = NetworkParams(),
        seed: int = 0,
        speedup: float = 1.0,
        clock: EmulatedClock | None = None,
        listen: Sequence[str] = (),
        connect: Sequence[str] = (),
        mode: str = "peer",
        zenoh_overrides: Mapping[str, Any] | str | Path | None = None,
        zenoh_config: zenoh.Config | None = None,
        degrade: bool = True,
        fleet_key: bytes | None = None,
        auth_window_s: float = DEFAULT_WINDOW_S,
        session: zenoh.Session | None = None,
        subscribe_states: bool = True,
        lock: threading.Lock | None = None,
        lockstep: bool = False,
    ) -> None:
        if not 1 <= vehicle_id <= 0xFFFF:
            raise ValueError(f"vehicle_id must be in 1..65535, got {vehicle_id}")
        if "/" in fleet or "*" in fleet or not fleet:
            raise ValueError(f"fleet must be a non-empty name without '/' or '*', got {fleet!r}")
        self.vehicle_id = vehicle_id
        self.fleet = fleet
        self.network = network
        self.clock = clock if clock is not None else EmulatedClock(speedup=speedup)
        # a network section that neither drops nor delays anything: no model to run per message
        self.model = LinkModel(network, network.seed if network.seed is not None else seed) if degrade and not passes_all(network) else None
        self.invalid: Counter = Counter()  # dropped payloads by reason (short, version, ...)
        self._auth = StateAuthenticator(fleet_key, fleet, auth_window_s) if fleet_key is not None else None
        # lock: one for the links of a process that share a SharedReceiver (it updates their
        # common peers), else the link's own
        self._lock = lock if lock is not None else threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._peers: dict[int, _Peer] = {}
        self._fresh: dict[int, bool] = {}  # per sender: fresh at the last poll (this link's events)
        self._alive: dict[int, bool] = {}  # per boat: its liveliness token is present
        self._events: list[LinkEvent] = []
        self._pending: list[tuple[float, int, StateMsg]] = []  # (release wall s, tiebreak, msg)
        # lockstep (fleetctl mission --lockstep): arrivals wait for the tick, the model decides in
        # fleet time there (:meth:`settle`); (release fleet s, sender, seq, msg) once decided
        self.lockstep = lockstep
        self._inbound: list[StateMsg] = []
        self._held: list[tuple[float, int, int, StateMsg]] = []
        self._tiebreak = itertools.count()
        self._own_xy: tuple[float, float] | None = None
        self._seq = 0
        self._next_publish_t_s = -math.inf  # the cadence of publish_if_due (emulated s)
        self._closed = False
        self._entities: list[Any] = []
        # mission start on the fleet clock: partitions are scheduled in mission time (t − t0),
        # and the supervisor tells every agent t0 when the fleet starts
        self.t0_s = 0.0
        self._worker = threading.Thread(target=self._release_loop, name=f"fleetlink-{vehicle_id}", daemon=True)

        # session: a Zenoh session shared by several boats of one process (not ours to close);
        # then the states of boats in the same session arrive locally, and with
        # subscribe_states=False the owner's one subscriber hands each state to :meth:`receive`
        self._owns_session = session is None
        if session is None:
            if zenoh_config is None:
                zenoh_config = fleet_config(listen=listen, connect=connect, mode=mode, lease_s=network.lease_s, overrides=zenoh_overrides)
            session = zenoh.open(zenoh_config)
        self._session = session
        try:
            s = self._session
            self._publisher = s.declare_publisher(state_key(fleet, vehicle_id))
            self._entities.append(self._publisher)
            if subscribe_states:
                origin = zenoh.Locality.REMOTE if self._owns_session else zenoh.Locality.ANY
                self._entities.append(s.declare_subscriber(state_key(fleet, "*"), self._on_state, allowed_origin=origin))
            self._entities.append(s.liveliness().declare_subscriber(alive_key(fleet, "*"), self._on_alive, history=True))
            self._entities.append(s.liveliness().declare_token(alive_key(fleet, vehicle_id)))
            if not lockstep:
                # the worker releases delayed states on the wall clock; in lockstep the tick does
                # (settle), and a worker would only be woken by every arrival for nothing
                self._worker.start()
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ context manager
    def __enter__(self) -> FleetLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ sending
    def publish(
        self,
        *,
        x_m: float,
        y_m: float,
        vn_mps: float = 0.0,
        ve_mps: float = 0.0,
        heading_rad: float = 0.0,
        s_m: float = 0.0,
        s_dot_mps: float = 0.0,
        flags: int = 0,
        t_s: float | None = None,
    ) -> StateMsg:
        """Publish this boat's state now. ``t_s``: sample time (default: the clock's now).

        Stamps id, the next sequence number and the wall-clock send time; remembers the position
        for the range model of incoming messages. Returns the message sent.
        """
        msg = StateMsg(
            vehicle_id=self.vehicle_id,
            seq=self._seq,
            t_s=self.clock.now_s() if t_s is None else t_s,
            wall_s=timebase.wall_s(),
            x_m=x_m,
            y_m=y_m,
            vn_mps=vn_mps,
            ve_mps=ve_mps,
            heading_rad=heading_rad,
            s_m=s_m,
            s_dot_mps=s_dot_mps,
            flags=flags,
        )
        self._own_xy = (x_m, y_m)
        block = encode(msg)
        self._publisher.put(block + self._auth.trailer(block) if self._auth is not None else block)
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        return msg

    def publish_if_due(self, **state: float) -> StateMsg | None:
        """:meth:`publish` at ``network.state_rate_hz`` (emulated), on a fixed cadence.

        The agent calls this from ticks that follow its positions, so they come a period apart
        give or take the scheduling jitter. Comparing each tick with the last send skipped every
        tick that came a little early, and the state went out every other tick (the HIL agents
        published 66 % of their ticks: 6.6 Hz for 10). The cadence is kept instead: due from a
        quarter period before the slot, the next slot one period after this one (or after now,
        when the ticks stopped for longer than a period)."""
        now = state.get("t_s")
        now = self.clock.now_s() if now is None else now
        period = 1.0 / self.network.state_rate_hz
        if now < self._next_publish_t_s - PUBLISH_SLACK * period:
            return None
        slot = self._next_publish_t_s if now - self._next_publish_t_s < period else now
        self._next_publish_t_s = slot + period
        return self.publish(**{**state, "t_s": now})  # type: ignore[arg-type]

    # ------------------------------------------------------------------ receiving (Zenoh threads)
    def _peer(self, vid: int) -> _Peer:
        p = self._peers.get(vid)
        if p is None:
            p = self._peers[vid] = _Peer(LinkStats(src=vid, dst=self.vehicle_id))
        return p

    def _on_state(self, sample: zenoh.Sample) -> None:
        self.receive(sample.payload.to_bytes(), str(sample.key_expr), timebase.wall_s())

    def receive(self, buf: bytes, key_expr: str, arrival: float) -> None:
        """One state message ``buf`` as it came off the network on ``key_expr`` at wall time
        ``arrival``: validated, authenticated, degraded, delivered (Zenoh's thread)."""
        msg = self.validate(buf, key_expr)
        if msg is None:
            return
        with self._lock:
            if self._closed:
                return
            if self._auth is not None:
                # authenticity, freshness and order before anything else looks at the message
                why = self._auth.check(buf, msg.vehicle_id, msg.seq, msg.t_s, self.clock.now_s())
                if why is not None:
                    self.invalid[why] += 1
                    return
            self._accept_locked(msg, arrival)

    def validate(self, buf: bytes, key_expr: str) -> StateMsg | None:
        """The decoded state, or None (counted in :attr:`invalid` by reason)."""
        try:
            return decode_state(buf, key_expr)
        except PayloadError as exc:
            self.count_invalid(exc.reason)
            return None

    def count_invalid(self, reason: str) -> None:
        with self._lock:
            self.invalid[reason] += 1

    def accept(self, msg: StateMsg, arrival: float) -> None:
        """A state already validated and authenticated by the caller (:class:`SharedReceiver`,
        which does both once per session for all its boats): degraded and delivered."""
        with self._lock:
            if not self._closed:
                self._accept_locked(msg, arrival)

    def _accept_locked(self, msg: StateMsg, arrival: float) -> None:
        if msg.vehicle_id == self.vehicle_id:
            return
        peer = self._peer(msg.vehicle_id)
        self._arrived(peer, msg.seq)
        if self.lockstep:
            self._inbound.append(msg)
            self._wake.notify_all()
            return
        if self.model is None:
            self._deliver(peer, msg, arrival)
            return
        own = self._own_xy
        distance = 0.0 if own is None else math.hypot(msg.x_m - own[0], msg.y_m - own[1])
        verdict = self.model.decide(msg.vehicle_id, self.vehicle_id, msg.t_s - self.t0_s, distance)
        if not verdict.delivered:
            peer.stats.dropped[verdict.cause.label] += 1
        elif verdict.delay_ms <= 0.0:
            self._deliver(peer, msg, arrival)
        else:
            release = arrival + verdict.delay_ms / 1000.0 / self.clock.speedup
            heapq.heappush(self._pending, (release, next(self._tiebreak), msg))
            self._wake.notify()

    @staticmethod
    def _arrived(peer: _Peer, seq: int) -> None:
        """A message from ``peer`` with sequence number ``seq`` came off the network."""
        FleetLink._count_sent(peer, seq)
        peer.stats.arrived += 1

    @staticmethod
    def _count_sent(peer: _Peer, seq: int) -> None:
        """Infer how many the sender published from its sequence numbers (TCP keeps order, so a
        number not above the last one means the sender restarted)."""
        if peer.seg_first < 0 or seq <= peer.seg_last:
            if peer.seg_first >= 0:
                peer.sent_before += peer.seg_last - peer.seg_first + 1
            peer.seg_first = seq
        peer.seg_last = seq
        peer.stats.sent = peer.sent_before + peer.seg_last - peer.seg_first + 1

    def _deliver(self, peer: _Peer, msg: StateMsg, wall_s: float) -> None:
        """Make ``msg`` the neighbour's latest state unless it is older (caller holds the lock)."""
        last = peer.last
        # Older = lower sequence number *and* not later in time; a restarted sender counts from 0
        # again but its samples are later.
        if last is not None and msg.seq <= last.seq and msg.t_s <= last.t_s:
            peer.stats.dropped["reordered"] += 1
            return
        peer.last = msg
        peer.delivered_wall_s = wall_s
        peer.stats.delivered += 1
        peer.stats.latency.add(max(0.0, wall_s - msg.wall_s) * 1000.0 * self.clock.speedup)

    def _release_loop(self) -> None:
        """Worker: deliver queued (delayed) messages at their release time."""
        with self._lock:
            while not self._closed:
                now = time.time()
                while self._pending and self._pending[0][0] <= now:
                    _, _, msg = heapq.heappop(self._pending)
                    self._deliver(self._peer(msg.vehicle_id), msg, now)
                timeout = self._pending[0][0] - now if self._pending else None
                self._wake.wait(timeout)

    # ------------------------------------------------------------------ lockstep
    @property
    def last_seq(self) -> int:
        """The sequence number of the last state this link published (−1: none yet)."""
        return self._seq - 1

    def missing(self, seqs: Mapping[int, int]) -> list[int]:
        """The senders of ``seqs`` (boat → the last sequence number it published) whose last
        state has not arrived yet (a boat's own id is never missing)."""
        with self._lock:
            return self._missing_locked(seqs)

    def _missing_locked(self, seqs: Mapping[int, int]) -> list[int]:
        out = []
        for vid, seq in seqs.items():
            if vid == self.vehicle_id or seq < 0:
                continue
            p = self._peers.get(vid)
            if p is None or p.seg_last < seq:
                out.append(vid)
        return out

    def wait_arrived(self, seqs: Mapping[int, int], timeout_wall_s: float) -> list[int]:
        """Wait (bounded, wall clock) until every state ``seqs`` names has arrived; the senders
        still missing (empty: all there)."""
        end = time.monotonic() + timeout_wall_s
        with self._lock:
            while True:
                missing = self._missing_locked(seqs)
                left = end - time.monotonic()
                if not missing or left <= 0:
                    return missing
                self._wake.wait(min(left, 0.05))

    def settle(self) -> None:
        """Lockstep, at the tick: every state that arrived and was sent before now goes through
        the model in fleet time, in each sender's order — the fate of a message is the k-th
        draw of its link's stream (comms.degradation.LinkModel), its range from this boat's
        last published position, its release the send time plus the drawn delay — and every
        state whose release has come is delivered. Nothing depends on when it arrived."""
        now = self.clock.now_s()
        with self._lock:
            ready = [m for m in self._inbound if m.t_s < now - 1e-9]  # sent in this step: on the wire still
            self._inbound = [m for m in self._inbound if m.t_s >= now - 1e-9]
            ready.sort(key=lambda m: m.vehicle_id)  # stable: each sender's arrival (= publication) order kept
            own = self._own_xy
            for msg in ready:
                if self.model is None:
                    heapq.heappush(self._held, (msg.t_s, msg.vehicle_id, msg.seq, msg))
                    continue
                distance = 0.0 if own is None else math.hypot(msg.x_m - own[0], msg.y_m - own[1])
                verdict = self.model.decide(msg.vehicle_id, self.vehicle_id, msg.t_s - self.t0_s, distance)
                if not verdict.delivered:
                    self._peer(msg.vehicle_id).stats.dropped[verdict.cause.label] += 1
                else:
                    heapq.heappush(self._held, (msg.t_s + verdict.delay_ms / 1000.0, msg.vehicle_id, msg.seq, msg))
            wall = timebase.wall_s()
            while self._held and self._held[0][0] <= now + 1e-9:
                _, vid, _, msg = heapq.heappop(self._held)
                self._deliver(self._peer(vid), msg, wall)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        try:
            vid = int(str(sample.key_expr).rsplit("/", 1)[-1])
        except ValueError:
            return
        if vid == self.vehicle_id:
            return
        joined = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            if self._closed:
                return
            if self._alive.get(vid, False) != joined:
                self._alive[vid] = joined
                self._events.append(LinkEvent("joined" if joined else "left", vid, self.clock.now_s(), timebase.wall_s()))

    # ------------------------------------------------------------------ the caller's view
    def poll(self) -> list[LinkEvent]:
        """Events since the last poll (liveliness changes, staleness transitions). Never blocks.

        Staleness is evaluated here, against the clock: call it every guidance step.
        """
        now = self.clock.now_s()
        with self._lock:
            for vid, peer in self._peers.items():
                if peer.last is None:
                    continue
                fresh = now - peer.last.t_s <= self.network.stale_after_s
                if fresh != self._fresh.get(vid, False):
                    self._fresh[vid] = fresh
                    self._events.append(LinkEvent("fresh" if fresh else "stale", vid, now, timebase.wall_s()))
            events, self._events = self._events, []
        return events

    def neighbours(self, include_stale: bool = False) -> dict[int, Neighbour]:
        """Latest delivered state of each other boat, by id; only fresh ones unless asked."""
        now = self.clock.now_s()
        out = {}
        with self._lock:
            for vid, p in self._peers.items():
                if p.last is None:
                    continue
                age = now - p.last.t_s
                fresh = age <= self.network.stale_after_s
                if fresh or include_stale:
                    out[vid] = Neighbour(p.last, age, fresh, self._alive.get(vid, False), p.delivered_wall_s)
        return out

    def neighbour_view(self, max_age_s: float | None = None) -> NeighbourView:
        """The fresh neighbours' latest states as arrays, ids ascending: what a guidance tick
        reads, in one pass and without an object per neighbour (:meth:`neighbours` has them).

        ``max_age_s``: also the states up to this old (a law that remembers boats it no longer
        hears; the caller tells fresh from stale by ``age_s``)."""
        now = self.clock.now_s()
        stale = self.network.stale_after_s if max_age_s is None else max(self.network.stale_after_s, max_age_s)
        with self._lock:
            rows = [
                (vid, p.last.x_m, p.last.y_m, p.last.vn_mps, p.last.ve_mps, p.last.s_m, p.last.s_dot_mps, p.last.flags,
                 now - p.last.t_s, p.last.seq, p.last.wall_s)
                for vid, p in self._peers.items() if p.last is not None and now - p.last.t_s <= stale
            ]
        rows.sort()
        a = np.array(rows, dtype=np.float64).reshape(len(rows), 11)
        return NeighbourView(
            ids=a[:, 0].astype(np.int64), position_m=a[:, 1:3], velocity_mps=a[:, 3:5], s_m=a[:, 5], s_dot_mps=a[:, 6],
            flags=a[:, 7].astype(np.int64), age_s=a[:, 8], seq=a[:, 9].astype(np.int64), wall_s=a[:, 10],
        )

    def alive(self) -> frozenset[int]:
        """Ids of the other boats whose liveliness token is present."""
        with self._lock:
            return frozenset(v for v, a in self._alive.items() if a)

    def stats(self) -> dict[int, LinkStats]:
        """Per incoming link (by sender id) counters, copied."""
        with self._lock:
            return {v: _copy_stats(p.stats, self.vehicle_id) for v, p in self._peers.items()}

    def stats_dict(self) -> dict:
        """JSON-friendly: ``{"vehicle_id", "links": [LinkStats.to_dict()...], "invalid", "summary"}``."""
        links = list(self.stats().values())
        with self._lock:
            invalid = dict(self.invalid)
        return {
            "vehicle_id": self.vehicle_id,
            "authenticated": self._auth is not None,
            "links": [s.to_dict() for s in links],
            "invalid": invalid,
            "summary": network_summary(links),
        }

    # ------------------------------------------------------------------ closing
    def close(self) -> None:
        """Undeclare everything and close the session (idempotent). Always call it."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._wake.notify_all()
        if self._worker.is_alive():
            self._worker.join(timeout=2.0)
        # Undeclare first: a process still holding a callback subscriber can hang at exit.
        for entity in reversed(self._entities):
            try:
                entity.undeclare()
            except Exception:  # noqa: BLE001 - closing must go on whatever one entity says
                pass
        self._entities.clear()
        if self._owns_session:
            self._session.close()


class SharedReceiver:
    """One ``state/*`` subscriber for the links of several boats that share a Zenoh session
    (links made with ``session=..., subscribe_states=False``).

    Each message is decoded, and its MAC and freshness checked, once for all of them. Then,
    when every link runs a degradation model, each link applies its own (:meth:`FleetLink.
    accept`); when none does (the network section passes everything, or real radios) and the
    links share one lock, the message is delivered once into a peer record the links share:
    every boat of the process would see the same thing, and doing it once per link made the
    work per process grow with (boats in the process) × n × rate. A rejected message is
    counted on every link, as if each had received it alone.
    fleet_key / window_s: as the links' (None: unauthenticated fleet).
    """

    def __init__(
        self,
        session: zenoh.Session,
        fleet: str,
        links: Sequence[FleetLink],
        *,
        clock: EmulatedClock,
        fleet_key: bytes | None = None,
        window_s: float = DEFAULT_WINDOW_S,
    ) -> None:
        self.links = list(links)
        self.clock = clock
        self._auth = StateAuthenticator(fleet_key, fleet, window_s) if fleet_key is not None else None
        self._auth_lock = threading.Lock()
        lock = self.links[0]._lock if self.links else None
        # in lockstep each link holds its arrivals until its tick (FleetLink.settle): none shared
        self.shared = bool(self.links) and all(l.model is None and l._lock is lock and not l.lockstep for l in self.links)
        self._peers: dict[int, _Peer] = {}
        self._closed = False
        self._sub = session.declare_subscriber(state_key(fleet, "*"), self._on_state)

    def _reject(self, reason: str) -> None:
        for link in self.links:
            link.count_invalid(reason)

    def _on_state(self, sample: zenoh.Sample) -> None:
        arrival = timebase.wall_s()
        buf = sample.payload.to_bytes()
        try:
            msg = decode_state(buf, str(sample.key_expr))
        except PayloadError as exc:
            self._reject(exc.reason)
            return
        if self._auth is not None:
            with self._auth_lock:
                why = self._auth.check(buf, msg.vehicle_id, msg.seq, msg.t_s, self.clock.now_s())
            if why is not None:
                self._reject(why)
                return
        if self.shared:
            self._deliver_shared(msg, arrival)
            return
        for link in self.links:
            link.accept(msg, arrival)

    def _deliver_shared(self, msg: StateMsg, arrival: float) -> None:
        first = self.links[0]  # any of them: they share the lock and the clock
        with first._lock:
            if self._closed:
                return
            peer = self._peers.get(msg.vehicle_id)
            if peer is None:
                peer = self._peers[msg.vehicle_id] = _Peer(LinkStats(src=msg.vehicle_id, dst=first.vehicle_id))
                for link in self.links:
                    if link.vehicle_id != msg.vehicle_id:  # a boat is not its own neighbour
                        link._peers[msg.vehicle_id] = peer
            first._arrived(peer, msg.seq)
            first._deliver(peer, msg, arrival)

    def close(self) -> None:
        if self.links:
            with self.links[0]._lock:
                self._closed = True
        try:
            self._sub.undeclare()
        except Exception:  # noqa: BLE001 - closing goes on
            pass
