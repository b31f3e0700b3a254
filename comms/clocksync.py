"""Each boat's clock against the fleet's, estimated from the exchange itself (NTP-style).

Every state a boat publishes is stamped with its fleet clock and aged by the receiver's
(comms.link): a computer whose clock is δ ahead makes its states look δ younger to the others
and theirs δ older to it. Real boats' clocks are synchronised by NTP or GPS, but not always well
(docs/deployment.md, "The fleet clock"). So each boat measures its clock against every peer's
and steers its own fleet clock onto the fleet's:

- **The exchange.** A boat publishes a small *clock message* on ``usvfleet/<fleet>/clocksync/<id>``
  every :data:`PERIOD_WALL_S`: its fleet time at the send (T3), and for every peer it heard
  the peer's last clock message: that message's number, its send time in the peer's clock (T1)
  and its arrival in its own clock (T2). The peer, receiving it at T4 (its clock), has NTP's
  four times: ``offset = ((T2 − T1) + (T3 − T4)) / 2`` (this boat's clock minus the peer's),
  ``delay = (T4 − T1) − (T3 − T2)`` (the round trip less the time held). Of the last
  :data:`SAMPLES` samples the one with the least delay gives the offset (NTP's clock filter:
  it waited least, its asymmetry is smallest). Clock messages go on their own key, not in the
  state: they carry one echo per peer (a table the fixed state block has no room for), at a
  tenth of the state rate, and outside the network model (the emulated latency is not a
  network's, the estimate measures the real one both ways).
- **The fleet's clock** is the median of the boats' clocks (as the supervisor's readiness check
  takes it, fleetctl/ground/readiness.py): from one boat's view, the median of 0 (itself) and
  its peers' offsets. When that is further than :data:`STEP_S` from its own, the boat steps its
  clock onto it (:class:`SyncedClock`), once it knows every peer's offset (a majority's after
  :data:`WHOLE_FLEET_WAIT_WALL_S`): one boat 2 s ahead steps back 2 s once, the others see
  it as the outlier it is and do not move. After a step the samples are dropped and only
  exchanges begun after it count (a round trip straddling the step would mix two clocks).
- **What it cannot correct.** An offset beyond ``limit_s`` (half the fleet's time window,
  ``security.fleet_time_window_s``), to the median of its peers or in all, is not stepped over: a clock that far off is a fault to
  repair (NTP, GPS), and the supervisor refuses ``go`` naming it; nor is a boat that hears no
  peer's clock (it has nothing to estimate from).

Sealed with the fleet key (comms.auth.MessageAuthenticator, domain :data:`DOMAIN`) when there is
one. No time window on them: the offset is what they measure; a replayed message echoes an old
T1, its delay is long and the filter passes it by.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import zenoh

from .auth import Keyring, MessageAuthenticator
from .link import KEY_ROOT, EmulatedClock

__all__ = ["DOMAIN", "PERIOD_WALL_S", "SAMPLES", "STEP_S", "ClockSync", "SyncedClock", "clock_key"]

DOMAIN = b"usvfleet-clock-v1"
PERIOD_WALL_S = 0.5  # a clock message this often (wall): a few samples per peer within seconds
SAMPLES = 8  # per peer, the newest samples the least-delay filter chooses from
MIN_SAMPLES = 3  # per peer before its offset counts
STEP_S = 0.02  # emulated: a median further than this from the own clock is stepped onto
WHOLE_FLEET_WAIT_WALL_S = 10.0  # how long a step waits for every peer's estimate, before a majority's will do


def clock_key(fleet: str, vehicle_id: int | str) -> str:
    """``usvfleet/<fleet>/clocksync/<id>`` (``"*"``: all; apart from lockstep's ``clock/...`` keys)."""
    return f"{KEY_ROOT}/{fleet}/clocksync/{vehicle_id}"


@dataclass(frozen=True)
class SyncedClock(EmulatedClock):
    """An :class:`EmulatedClock` plus the correction its boat's :class:`ClockSync` steps it by
    (emulated s, added). A one-element list: the clock is shared (link, agent) and frozen."""

    cell: list[float] = field(default_factory=lambda: [0.0])

    @property
    def correction_s(self) -> float:
        return self.cell[0]

    def now_s(self) -> float:
        return super().now_s() + self.cell[0]


@dataclass
class _Peer:
    samples: deque = field(default_factory=lambda: deque(maxlen=SAMPLES))  # (delay, offset) [emulated s]
    heard: tuple[int, float, float] | None = None  # its last clock message: (number, T1 its clock, T2 ours)
    steps: int = 0  # how many times it has stepped its clock (its samples before a step are void)


class ClockSync:
    """One boat's side of the exchange (module doc), on ``session``. :meth:`tick` from the
    agent's tick sends when due and steps the clock; the Zenoh thread receives."""

    def __init__(self, session: zenoh.Session, fleet: str, vehicle_id: int, clock: SyncedClock,
                 key: bytes | None, limit_s: float, fleet_size: int) -> None:
        self.fleet, self.vehicle_id, self.clock, self.limit_s, self.fleet_size = fleet, vehicle_id, clock, limit_s, fleet_size
        self._first_estimate_wall: float | None = None
        # boat to boat: the fleet key (one Keyring of one key) that seals the states; None: unsealed
        self._auth = MessageAuthenticator(None if key is None else Keyring.of(key), fleet, DOMAIN)
        self._lock = threading.Lock()
        self._peers: dict[int, _Peer] = {}
        self._seq = 0
        self._first_valid_seq = 0  # exchanges begun before the last step do not count
        self._next_wall = 0.0
        self.steps: list[tuple[float, float]] = []  # (fleet time after, step [emulated s])
        self.refused = 0  # messages refused (MAC, garbage)
        self.beyond_limit_s: float | None = None  # the median offset it would not step over
        self._pub = session.declare_publisher(clock_key(fleet, vehicle_id))
        self._sub = session.declare_subscriber(clock_key(fleet, "*"), self._on_clock)

    def close(self) -> None:
        for ent in (self._sub, self._pub):
            try:
                ent.undeclare()
            except Exception:  # noqa: BLE001 - closing goes on
                pass

    # ------------------------------------------------------------------ sending and stepping
    def tick(self) -> None:
        wall = time.monotonic()
        if wall < self._next_wall:
            return
        self._next_wall = wall + PERIOD_WALL_S
        self._step()
        with self._lock:
            echo = {str(v): list(p.heard) for v, p in self._peers.items() if p.heard is not None}
            body = json.dumps({"n": self._seq, "k": len(self.steps), "t3": self.clock.now_s(), "echo": echo}, separators=(",", ":")).encode()
            self._seq += 1
        self._pub.put(self._auth.seal(self.vehicle_id, body))

    def _step(self) -> None:
        # only on the whole fleet's clocks (a synchronised boat that has heard only the one off
        # would step half way towards it), or, once WHOLE_FLEET_WAIT_WALL_S has passed without
        # every peer (one lost, or out of range), on a majority of them
        known = len(self.offsets_s())
        if known and self._first_estimate_wall is None:
            self._first_estimate_wall = time.monotonic()
        waited = self._first_estimate_wall is not None and time.monotonic() - self._first_estimate_wall >= WHOLE_FLEET_WAIT_WALL_S
        if known < (max(1, self.fleet_size // 2) if waited else self.fleet_size - 1):
            return
        m = self.fleet_offset_s()
        if m is None or abs(m) <= STEP_S:
            return
        # the limit holds for the offset to the others (their median, without itself: with one
        # peer heard so far the fleet's median is only half way) and for the whole correction
        peers = float(np.median([o for o, _ in self.offsets_s().values()]))
        if max(abs(peers), abs(self.clock.correction_s + m)) > self.limit_s:
            self.beyond_limit_s = peers
            return
        with self._lock:
            self.clock.cell[0] += m
            for p in self._peers.values():
                p.samples.clear()
                p.heard = None  # its arrival was stamped by the clock before the step
            self._first_valid_seq = self._seq
            self.steps.append((self.clock.now_s(), m))
        self.beyond_limit_s = None

    # ------------------------------------------------------------------ receiving (Zenoh's thread)
    def _on_clock(self, sample: zenoh.Sample) -> None:
        t4 = self.clock.now_s()
        try:
            vid = int(str(sample.key_expr).rsplit("/", 1)[-1])
        except ValueError:
            return
        if vid == self.vehicle_id:
            return
        body, why = self._auth.verify(vid, sample.payload.to_bytes())
        try:
            if why is not None:
                raise ValueError(why)
            doc = json.loads(body)
            n, k, t3 = int(doc["n"]), int(doc["k"]), float(doc["t3"])
            mine = doc["echo"].get(str(self.vehicle_id))
            if not math.isfinite(t3):
                raise ValueError("t3")
        except (TypeError, ValueError, KeyError, AttributeError):
            with self._lock:
                self.refused += 1
            return
        with self._lock:
            peer = self._peers.setdefault(vid, _Peer())
            peer.heard = (n, t3, t4)
            if k != peer.steps:  # it stepped its clock: what was measured before is of another clock
                peer.steps = k
                peer.samples.clear()
            if not (isinstance(mine, list) and len(mine) == 3):
                return
            seq, t1, t2 = int(mine[0]), float(mine[1]), float(mine[2])
            if seq < self._first_valid_seq:
                return
            delay = (t4 - t1) - (t3 - t2)
            if not (math.isfinite(delay) and delay >= 0):
                return
            # theirs minus ours: the negative of NTP's ours-minus-theirs from their side
            peer.samples.append((delay, ((t2 - t1) + (t3 - t4)) / 2.0))

    # ------------------------------------------------------------------ the estimates
    def offsets_s(self) -> dict[int, tuple[float, float]]:
        """Per peer with enough samples: (its clock minus this boat's, the round trip it came
        from), emulated s: the sample of least delay."""
        with self._lock:
            return {v: (min(p.samples)[1], min(p.samples)[0]) for v, p in self._peers.items() if len(p.samples) >= MIN_SAMPLES}

    def fleet_offset_s(self) -> float | None:
        """The fleet's clock minus this boat's (the median of 0 and the peers' offsets), or None
        before any peer's offset is known."""
        offs = [o for o, _ in self.offsets_s().values()]
        if not offs:
            return None
        vals = sorted([0.0, *offs])
        k = len(vals)
        return 0.5 * (vals[(k - 1) // 2] + vals[k // 2])

    def report(self) -> dict[str, Any]:
        """For the telemetry and the summary: the correction applied, the steps, the peers' offsets."""
        offs = self.offsets_s()
        return {
            "correction_s": round(self.clock.correction_s, 4),
            "steps": [[round(t, 3), round(s, 4)] for t, s in self.steps[-5:]],
            "peers_offset_s": {str(v): round(o, 4) for v, (o, _) in sorted(offs.items())},
            "round_trip_ms": {str(v): round(d * 1000.0, 2) for v, (_, d) in sorted(offs.items())},
            "beyond_limit_s": None if self.beyond_limit_s is None else round(self.beyond_limit_s, 3),
            "estimated": bool(offs),
        }
