"""The tick loop every agent runs (one agent, or the boats of a process), driven by the
autopilot: an agent ticks as soon as a new GLOBAL_POSITION_INT has arrived (requested at the
guidance rate), so the setpoint answers the position within the tick's own computing time
instead of up to a period later; without one it ticks on its period (``1.25 /`` the rate: a
boat still connecting, or whose autopilot is silent, keeps reporting).

The loop knows an agent only by :class:`Tickable` (it imports no agent: fleetctl.onboard.agent
and fleetctl.onboard.host both import it).
"""

from __future__ import annotations

import gc
import select
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

__all__ = ["FALLBACK_PERIODS", "MIN_PERIODS", "Tickable", "tick_loop"]


class Tickable(Protocol):
    """What the loop needs of an agent: its autopilot link (``ap.mav.fd``, ``ap.pump()``,
    ``ap.own``: the last position with ``time_boot_ms`` and ``received_wall_s``), its period
    (emulated s) and speedup, whether it was told to stop, and its tick."""

    ap: Any
    period_s: float

    @property
    def speedup(self) -> float: ...

    def stopped(self) -> bool: ...

    def tick(self) -> None: ...


FALLBACK_PERIODS = 1.25  # without a new position, tick after this many periods
MIN_PERIODS = 0.75  # never tick twice within this share of a period (an autopilot may send positions faster)
MAX_SELECT_WALL_S = 0.05  # wake at least this often to see a stop request


@dataclass
class _Due:
    """When one agent last ticked, and on which position (wall s, time_boot_ms)."""

    last_tick_wall: float = 0.0  # time.time()
    last_boot_ms: int = -1


def _fresh_position(agent: Tickable, due: _Due, min_wall_s: float) -> bool:
    """A position not yet ticked on that *arrived* at least ``min_wall_s`` after the last tick
    (one that arrived earlier was skipped on purpose and would be stale by now)."""
    own = agent.ap.own
    return own is not None and own.time_boot_ms != due.last_boot_ms and own.received_wall_s - due.last_tick_wall >= min_wall_s


def tick_loop(agents: Sequence[Tickable], stop: threading.Event, after_round: Callable[[], None] | None = None) -> None:
    """Tick every agent until ``stop`` is set, each on its autopilot's positions (module doc).

    ``stop``: set by a signal handler or by a ``quit`` command (each agent's own stop event is
    also honoured: an agent that was told to quit stops ticking, the others go on).
    ``after_round``: called after each pass over the agents (the group telemetry's send).
    """
    # what start-up allocated (pymavlink's dialect, numpy, zenoh, the mission) lives as long as
    # the process: keep it out of the collector, whose full pass over it stalls every boat of
    # the process at once (docs/benchmarks.md, "Scale and latency")
    gc.freeze()
    dues = [_Due() for _ in agents]
    fd_index = {a.ap.mav.fd: k for k, a in enumerate(agents) if getattr(a.ap.mav, "fd", None) is not None}
    while not stop.is_set():
        live = [k for k, a in enumerate(agents) if not a.stopped()]
        if not live:
            return
        now = time.time()  # wall clock: the positions' arrival times are time.time()
        # the next fallback deadline over the live agents
        wake = min(dues[k].last_tick_wall + FALLBACK_PERIODS * agents[k].period_s / agents[k].speedup for k in live)
        timeout = min(max(0.0, wake - now), MAX_SELECT_WALL_S)
        fds = [fd for fd, k in fd_index.items() if k in live]
        if fds:
            readable, _, _ = select.select(fds, [], [], timeout)
        else:
            readable = []
            time.sleep(timeout)
        for fd in readable:
            agents[fd_index[fd]].ap.pump()
        for k in live:
            a, d = agents[k], dues[k]
            wall_period = a.period_s / a.speedup
            now = time.time()
            if _fresh_position(a, d, MIN_PERIODS * wall_period):
                # timed from the position's arrival, not from when this process got to it, so
                # a tick started late (other boats of the process first) does not skip the next
                assert a.ap.own is not None
                d.last_tick_wall = a.ap.own.received_wall_s
                a.tick()
            elif now - d.last_tick_wall >= FALLBACK_PERIODS * wall_period:
                d.last_tick_wall = now
                a.tick()
                d.last_boot_ms = a.ap.own.time_boot_ms if a.ap.own is not None else -1
        if after_round is not None:
            after_round()
