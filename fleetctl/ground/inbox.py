"""The supervisor's inbox: every agent's telemetry and acks as they arrive over Zenoh (its
subscribers' callbacks), each checked against the key it came on; the run log and the recorder
fed as items arrive. Readiness (fleetctl.ground.readiness) judges from its snapshots.

Telemetry is recorded only once its MAC verified (sealed with the boat's command key, fresh and
newer than the boat's last: fleetctl.fleet_protocol.ProtocolAuth.open_telemetry), its size,
rate and content are a real boat's (fleetctl/ground/plausible.py); anything else is counted in
:attr:`Inbox.telemetry_rejected` (summary.json's ``security.telemetry_rejected``) and dropped, so
a stranger's forgery can neither end a mission, lose a boat nor grow the recorder."""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import zenoh

from comms import timebase
from comms.link import EmulatedClock
from fleetctl.fleet_protocol import PROTOCOL_REJECT_REASONS, Ack, ProtocolAuth, Telemetry, group_range, key_id
from fleetctl.ground.plausible import MAX_TELEMETRY_BYTES, TelemetryBounds
from fleetctl.recording.run_log import RunLog

# why the supervisor refused a telemetry message: the MAC's reasons, and the inbox's own
TELEMETRY_REJECT_REASONS = PROTOCOL_REJECT_REASONS + ("wrong_key", "oversize", "implausible", "over_rate")
BURST = 20.0  # telemetry messages a boat may send back to back (ticks that ran late catching up)

__all__ = ["Inbox", "InboxSnapshot"]


@dataclass
class Inbox:
    """What the supervisor hears: every agent's telemetry and acks, thread-safe. Readers outside
    the supervisor take a :meth:`snapshot` (readiness) instead of holding the lock."""

    n: int
    lock: threading.Lock = field(default_factory=threading.Lock)
    samples: dict[int, list[Telemetry]] = field(default_factory=dict)
    latest: dict[int, Telemetry] = field(default_factory=dict)
    latest_wall: dict[int, float] = field(default_factory=dict)
    acks: dict[tuple[int, int], Ack] = field(default_factory=dict)
    link_stats: dict[int, dict] = field(default_factory=dict)
    invalid: int = 0
    run_log: RunLog | None = None  # every accepted sample on disk as it arrives (fleetctl/recording/run_log.py)
    sink: Callable[[Telemetry], None] | None = None  # each item, as it arrives (fleet.mcap, --live)
    # the supervisor protocol's MAC (docs/security.md): acks are opened with it; None: taken as they come
    protocol: ProtocolAuth | None = None
    # the fleet clock's readiness check (fleetctl/ground/readiness.py): per boat, its recent telemetry
    # stamps minus this clock at receipt, and the fleet time it last heard a neighbour
    clock: EmulatedClock | None = None
    offsets: dict[int, deque] = field(default_factory=dict)
    last_heard_t_s: dict[int, float] = field(default_factory=dict)
    bounds: TelemetryBounds | None = None  # a real boat's telemetry (fleetctl/ground/plausible.py); None: not checked
    telemetry_rejected: dict[str, int] = field(default_factory=lambda: dict.fromkeys(TELEMETRY_REJECT_REASONS, 0))
    rejected_per_boat: dict[int, dict[str, int]] = field(default_factory=dict)  # the same, by the key's boat
    _buckets: dict[int, tuple[float, float]] = field(default_factory=dict)  # per boat: (tokens, t_s of the last)

    def rejected_summary(self) -> dict:
        """What was refused, by reason, in total and per boat (summary.json ``security.telemetry_rejected``)."""
        with self.lock:
            return {**self.telemetry_rejected, "per_boat": {str(v): dict(c) for v, c in sorted(self.rejected_per_boat.items())}}

    def _reject(self, why: str, vid: int | None = None) -> None:
        with self.lock:
            self.invalid += 1
            self.telemetry_rejected[why] = self.telemetry_rejected.get(why, 0) + 1
            if vid is not None and 1 <= vid <= self.n:
                per = self.rejected_per_boat.setdefault(vid, {})
                per[why] = per.get(why, 0) + 1

    def on_telemetry(self, sample: zenoh.Sample) -> None:
        vid = key_id(str(sample.key_expr))
        if vid is None or not 1 <= vid <= self.n:
            self._reject("wrong_key")
            return
        self._open(vid, sample.payload.to_bytes(), timebase.wall_s())

    def on_telemetry_group(self, sample: zenoh.Sample) -> None:
        """A process's telemetry of boats first..last in one message: each item one of them,
        sealed with its own boat's key (fleetctl.fleet_protocol.Telemetry.encode_group)."""
        span = group_range(str(sample.key_expr))
        buf = sample.payload.to_bytes()
        items = Telemetry.decode_group(buf) if len(buf) <= MAX_TELEMETRY_BYTES else None
        if span is None or items is None:
            self._reject("wrong_key" if span is None else "oversize" if len(buf) > MAX_TELEMETRY_BYTES else "malformed")
            return
        wall = timebase.wall_s()
        for vid, item in items:  # the boat id its tag must bind (and its body claim)
            if not span[0] <= vid <= span[1] or not 1 <= vid <= self.n:
                self._reject("wrong_key")
                continue
            self._open(vid, item, wall)

    def _open(self, vid: int, buf: bytes, wall_s: float) -> None:
        """Check one boat's telemetry message and record it, or count why not."""
        if len(buf) > MAX_TELEMETRY_BYTES:
            self._reject("oversize", vid)
            return
        if self.protocol is not None:
            now = wall_s if self.clock is None else (wall_s - self.clock.epoch_wall_s) * self.clock.speedup
            t, why = self.protocol.open_telemetry(vid, buf, now)
        else:  # a bare Inbox (tests, a rebuilt run): the body as it comes
            t = Telemetry.decode(buf)
            why = None if t is not None and t.vehicle_id == vid else "malformed"
        if t is None:
            self._reject(why or "malformed", vid)
            return
        if self.bounds is not None:
            if self.bounds.implausible(t) is not None:
                self._reject("implausible", vid)
                return
            if not self._take_token(vid, t.t_s):
                self._reject("over_rate", vid)  # faster than any agent ticks: the recorder's memory stays bounded
                return
        self._record(t, wall_s)

    def _take_token(self, vid: int, t_s: float) -> bool:
        """A token bucket per boat on its own stamps (fleet time, increasing: the MAC's order):
        :attr:`TelemetryBounds.max_rate_hz` on average, bursts of :data:`BURST` (late ticks)."""
        assert self.bounds is not None
        with self.lock:
            tokens, last_t = self._buckets.get(vid, (BURST, t_s))
            tokens = min(BURST, tokens + max(0.0, t_s - last_t) * self.bounds.max_rate_hz)
            ok = tokens >= 1.0
            self._buckets[vid] = (tokens - 1.0 if ok else tokens, t_s)
        return ok

    def _record(self, t: Telemetry, wall_s: float) -> None:
        vid = t.vehicle_id
        with self.lock:
            self.samples.setdefault(vid, []).append(t)
            self.latest[vid] = t
            self.latest_wall[vid] = wall_s
            if t.link:
                self.link_stats[vid] = t.link
            if self.clock is not None:
                now = (wall_s - self.clock.epoch_wall_s) * self.clock.speedup
                self.offsets.setdefault(vid, deque(maxlen=50)).append(t.t_s - now)
            if t.heard:
                self.last_heard_t_s[vid] = t.t_s
        if self.run_log is not None:
            self.run_log.telemetry(t)
        if self.sink is not None:
            self.sink(t)

    def on_ack(self, sample: zenoh.Sample) -> None:
        vid = key_id(str(sample.key_expr))
        if vid is None or not 1 <= vid <= self.n:
            with self.lock:
                self.invalid += 1
            return
        if self.protocol is not None:  # a forged, replayed or stale ack never answers a command
            now = timebase.wall_s() if self.clock is None else self.clock.now_s()
            a, _ = self.protocol.open_ack(vid, sample.payload.to_bytes(), now)
        else:
            a = Ack.decode(sample.payload.to_bytes())
        if a is not None:
            with self.lock:
                self.acks[(vid, a.seq)] = a


    def snapshot(self, offsets: bool = True) -> InboxSnapshot:
        """A consistent copy of what readiness judges from (taken under the lock once);
        ``offsets=False``: without the clock offsets (the in-flight check, every loop, needs none)."""
        with self.lock:
            return InboxSnapshot(
                counts={v: len(s) for v, s in self.samples.items()},
                latest=dict(self.latest),
                offsets={v: tuple(d) for v, d in self.offsets.items()} if offsets else {},
                link_stats={v: dict(s) for v, s in self.link_stats.items()},
                last_heard_t_s=dict(self.last_heard_t_s),
            )

    def heard_since(self, counts: dict[int, int], boats: list[int]) -> dict[int, set[int]]:
        """Per boat, every neighbour it reported hearing in its samples after the first ``counts[v]``."""
        with self.lock:
            return {v: {j for t in self.samples.get(v, [])[counts.get(v, 0):] for j in t.heard} for v in boats}


@dataclass(frozen=True)
class InboxSnapshot:
    """The inbox at one instant: sample counts, the latest telemetry, clock offsets (agent stamp
    minus the fleet clock at receipt, s), link statistics and when each boat last heard another."""

    counts: dict[int, int]
    latest: dict[int, Telemetry]
    offsets: dict[int, tuple[float, ...]]
    link_stats: dict[int, dict]
    last_heard_t_s: dict[int, float]
