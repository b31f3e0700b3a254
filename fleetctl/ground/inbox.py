"""The supervisor's inbox: every agent's telemetry and acks as they arrive over Zenoh (its
subscribers' callbacks), each checked against the key it came on; the run log and the recorder
fed as items arrive. Readiness (fleetctl.ground.readiness) judges from its snapshots."""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import zenoh

from comms import timebase
from comms.link import EmulatedClock
from fleetctl.fleet_protocol import Ack, ProtocolAuth, Telemetry, group_range, key_id
from fleetctl.recording.run_log import RunLog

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

    def on_telemetry(self, sample: zenoh.Sample) -> None:
        t = Telemetry.decode(sample.payload.to_bytes())
        vid = key_id(str(sample.key_expr))
        if t is None or vid is None or t.vehicle_id != vid or not 1 <= vid <= self.n:
            with self.lock:
                self.invalid += 1
            return
        self._record(t, timebase.wall_s())

    def on_telemetry_group(self, sample: zenoh.Sample) -> None:
        """A process's telemetry of boats first..last in one message: each item must be one of them."""
        span = group_range(str(sample.key_expr))
        items = Telemetry.decode_group(sample.payload.to_bytes())
        if span is None or items is None:
            with self.lock:
                self.invalid += 1
            return
        wall = timebase.wall_s()
        for t in items:
            if t is None or not span[0] <= t.vehicle_id <= span[1] or not 1 <= t.vehicle_id <= self.n:
                with self.lock:
                    self.invalid += 1
                continue
            self._record(t, wall)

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
