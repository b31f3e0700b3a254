"""The agent's side of the authenticated dead-man (docs/agent.md, "Dead-man"; docs/security.md).

The supervisor is *present* only while the last heartbeat this agent could verify
(fleetctl.fleet_protocol.Heartbeat, sealed with this boat's command key: fleetctl/ground/heartbeat.py)
is fresh; the supervisor's liveliness token can only end that presence, never stand for it
(any session may declare the same key). The failsafe is due ``failsafe.supervisor_timeout_s``
after the last verified heartbeat, on the fleet clock; a supervisor never heard at all is
waited for :data:`NEVER_SEEN_GRACE_WALL_S` (an agent started before its supervisor).

A heartbeat counts from ``min(its stamp, this agent's clock at receipt)``: one held back by
somebody on the path (within the MAC's time window) cannot make the supervisor alive for
longer than its own stamp says, and one stamped ahead by a clock that runs fast cannot either.
"""

from __future__ import annotations

import threading
from typing import Any

import zenoh

from comms import timebase
from comms.link import EmulatedClock
from fleetctl.fleet_protocol import ProtocolAuth

__all__ = ["NEVER_SEEN_GRACE_WALL_S", "SupervisorWatch"]

# wall: a supervisor never heard at all (an agent started before it, or it died while the agent
# was starting) is waited for this long before the dead-man acts, as long as the fleet's start
NEVER_SEEN_GRACE_WALL_S = 30.0


class SupervisorWatch:
    """Whether one boat's supervisor is alive: its verified heartbeats and its token.

    ``timeout_s``: ``failsafe.supervisor_timeout_s`` [emulated s]. Callbacks from Zenoh's
    threads (:meth:`on_heartbeat`, :meth:`on_token`), reads from the agent's tick."""

    def __init__(self, boat: int, protocol: ProtocolAuth, clock: EmulatedClock, timeout_s: float) -> None:
        self.boat = boat
        self.protocol = protocol
        self.clock = clock
        self.timeout_s = timeout_s
        self.started_wall = timebase.wall_s()  # the wall as the agent's logic sees it (lockstep: the step's)
        self.last_alive_s: float | None = None  # fleet time of the newest verified heartbeat
        self.token_lost_s: float | None = None  # fleet time the token went, if it went after that heartbeat
        self.heartbeats = 0
        self._lock = threading.Lock()

    def on_heartbeat(self, sample: zenoh.Sample) -> None:
        now = self.clock.now_s()
        hb, _ = self.protocol.open_heartbeat(self.boat, sample.payload.to_bytes(), now)  # refused ones are counted there
        if hb is None:
            return
        with self._lock:
            alive = min(hb.t_s, now)
            if self.last_alive_s is None or alive > self.last_alive_s:
                self.last_alive_s = alive
            self.heartbeats += 1
            if self.token_lost_s is not None and alive > self.token_lost_s:
                self.token_lost_s = None  # a heartbeat sent after the loss: the supervisor is back

    def on_token(self, sample: Any) -> None:
        """The liveliness subscriber's callback: a DELETE ends the presence now; a PUT is no evidence."""
        if sample.kind == zenoh.SampleKind.DELETE:
            with self._lock:
                self.token_lost_s = self.clock.now_s()

    def present(self, now_s: float) -> bool:
        """A verified heartbeat younger than the timeout, and no token lost since it."""
        with self._lock:
            last, lost = self.last_alive_s, self.token_lost_s
        return last is not None and now_s - last < self.timeout_s and lost is None

    def gone(self) -> bool:
        """The supervisor was heard (a verified heartbeat) and its token has gone since: in
        lockstep, where no step means no fleet time for a heartbeat to be overdue in, this is
        how its death shows (fleetctl/onboard/lockstep.py)."""
        with self._lock:
            return self.last_alive_s is not None and self.token_lost_s is not None

    def overdue(self, now_s: float, wall_s: float, speedup: float) -> float | None:
        """How long the supervisor has been silent [emulated s] once the failsafe is due, else None."""
        with self._lock:
            last = self.last_alive_s
        if last is None:
            waited = (wall_s - self.started_wall) * speedup
            return waited if wall_s - self.started_wall >= max(self.timeout_s / speedup, NEVER_SEEN_GRACE_WALL_S) else None
        return now_s - last if now_s - last >= self.timeout_s else None
