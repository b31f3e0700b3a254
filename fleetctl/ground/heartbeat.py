"""The supervisor's side of the authenticated dead-man (docs/security.md, "The dead-man").

A liveliness token proves nothing: any session on the fleet's network may declare the
supervisor's key, and a stranger who does so before the supervisor dies would keep every
agent's dead-man satisfied. So the supervisor also sends each boat, at least
:data:`PER_TIMEOUT` times per ``failsafe.supervisor_timeout_s``, a heartbeat sealed with that
boat's command key (fleetctl.fleet_protocol.Heartbeat: a sequence number and the fleet clock at
the send); the agent (fleetctl/onboard/deadman.py) counts its supervisor present only while the
last heartbeat it could verify is fresh.

It runs on its own thread: the supervisor's main loop blocks in a command's re-sends or a
process's start for longer than a heartbeat period, and the boats must not take that for the
supervisor's death.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from typing import Any

from comms.link import EmulatedClock
from fleetctl.fleet_protocol import Heartbeat, ProtocolAuth, heartbeat_key

__all__ = ["MIN_PERIOD_WALL_S", "PER_TIMEOUT", "HeartbeatSender", "heartbeat_period_wall_s"]

PER_TIMEOUT = 5  # heartbeats per supervisor_timeout_s (the issue asks for at least 4): one or two lost never fire the dead-man
MIN_PERIOD_WALL_S = 0.01  # at a high --speedup the period would shrink below what a Python thread keeps


def heartbeat_period_wall_s(supervisor_timeout_s: float, speedup: float) -> float:
    """Wall seconds between two heartbeats: ``supervisor_timeout_s`` (emulated) / :data:`PER_TIMEOUT`."""
    return max(MIN_PERIOD_WALL_S, supervisor_timeout_s / PER_TIMEOUT / speedup)


class HeartbeatSender:
    """Publishes a sealed heartbeat to every boat of ``vids`` every ``period_wall_s``, until
    :meth:`undeclare`; ``driven``: no thread, the caller's :meth:`beat_if_due` (lockstep)."""

    def __init__(self, session: Any, fleet: str, vids: Sequence[int], protocol: ProtocolAuth, clock: EmulatedClock,
                 period_wall_s: float, driven: bool = False) -> None:
        self._pubs = {v: session.declare_publisher(heartbeat_key(fleet, v)) for v in vids}
        self._protocol = protocol
        self._clock = clock
        self.period_wall_s = period_wall_s
        self.sent = 0
        self._stop = threading.Event()
        self._last_s: float | None = None
        self._thread: threading.Thread | None = None
        if not driven:
            self._thread = threading.Thread(target=self._run, name="supervisor-heartbeat", daemon=True)
            self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self._beat()
            self._stop.wait(self.period_wall_s)

    def _beat(self) -> None:
        self.sent += 1
        for vid, pub in self._pubs.items():  # stamped per boat at its send
            pub.put(self._protocol.seal_heartbeat(vid, Heartbeat(seq=self.sent, t_s=self._clock.now_s())))

    def beat_if_due(self, now_s: float, period_s: float) -> None:
        """``driven``: the caller's clock says when (lockstep: fleet time, which runs as fast as
        the machine allows, so a wall-clock period would let the dead-man fire between beats)."""
        if self._last_s is None or now_s - self._last_s >= period_s - 1e-9:
            self._last_s = now_s
            self._beat()

    def undeclare(self) -> None:
        """Stop (the supervisor closes it with its session's other entities)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for pub in self._pubs.values():
            try:
                pub.undeclare()
            except Exception:  # noqa: BLE001 - closing goes on
                pass
