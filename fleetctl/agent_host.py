"""Several boats' guidance agents in one process, and the tick loop every agent runs.

``fleetctl agent BOAT_ARGS [::: BOAT_ARGS ...]``: each ``BOAT_ARGS`` is the argument list of one
``fleetctl agent`` (``--mission M --boat 3 --mavlink udpout:... --stats-file ...``). The boats of
a process share

- one Zenoh session (the first boat's ``--zenoh-*`` options, with every boat's listen and
  connect endpoints): a process is one participant of the fleet network however many boats it
  holds, so the mesh (or the router's client count) grows with processes, not boats;
- one subscriber to ``state/*`` (:class:`comms.link.SharedReceiver`), which decodes and
  authenticates each state once and hands it to every local boat's
  :class:`comms.link.FleetLink`: one Zenoh callback and one MAC check per message and process
  instead of one per message and boat;
- one telemetry message per round of ticks for all of them (:class:`TelemetryGroup`);
- one loop (:func:`tick_loop`): a ``select()`` over every boat's MAVLink socket.

The tick is driven by the autopilot: an agent ticks as soon as a new GLOBAL_POSITION_INT has
arrived (requested at the guidance rate), so the setpoint answers the position within the
tick's own computing time instead of up to a period later; without one it ticks on its period
(``1.25 /`` the rate: a boat still connecting, or whose autopilot is silent, keeps reporting).
"""

from __future__ import annotations

import gc
import select
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, Callable, Sequence

import zenoh

from comms.link import SharedReceiver
from fleetctl.fleet_protocol import Telemetry, telemetry_group_key
from comms.zenoh_config import fleet_config
from fleetctl.grouping import SEPARATOR, split_groups  # noqa: F401  (the A ::: B grammar of the CLI)

if TYPE_CHECKING:
    from fleetctl.agent import Agent, AgentConfig

FALLBACK_PERIODS = 1.25  # without a new position, tick after this many periods
MIN_PERIODS = 0.75  # never tick twice within this share of a period (an autopilot may send positions faster)
MAX_SELECT_WALL_S = 0.05  # wake at least this often to see a stop request


@dataclass
class _Due:
    """When one agent last ticked, and on which position (wall s, time_boot_ms)."""

    last_tick_wall: float = 0.0  # time.time()
    last_boot_ms: int = -1


def _fresh_position(agent: "Agent", due: _Due, min_wall_s: float) -> bool:
    """A position not yet ticked on that *arrived* at least ``min_wall_s`` after the last tick
    (one that arrived earlier was skipped on purpose and would be stale by now)."""
    own = agent.ap.own
    return own is not None and own.time_boot_ms != due.last_boot_ms and own.received_wall_s - due.last_tick_wall >= min_wall_s


def tick_loop(agents: Sequence["Agent"], stop: threading.Event, after_round: Callable[[], None] | None = None) -> None:
    """Tick every agent until ``stop`` is set, each on its autopilot's positions (module doc).

    ``stop``: set by a signal handler or by a ``quit`` command (each agent's own stop event is
    also honoured: an agent that was told to quit stops ticking, the others go on).
    ``after_round``: called after each pass over the agents (the group telemetry's send).
    """
    # what start-up allocated (pymavlink's dialect, numpy, zenoh, the mission) lives as long as
    # the process: keep it out of the collector, whose full pass over it took ≈ 30 ms, a stall
    # of every boat of the process at once (docs/benchmarks.md, "Scale")
    gc.freeze()
    dues = [_Due() for _ in agents]
    fd_index = {a.ap.mav.fd: k for k, a in enumerate(agents) if getattr(a.ap.mav, "fd", None) is not None}
    while not stop.is_set():
        live = [k for k, a in enumerate(agents) if not a._stop.is_set()]
        if not live:
            return
        now = time.time()  # wall clock: the positions' arrival times are time.time()
        # the next fallback deadline over the live agents
        wake = min(dues[k].last_tick_wall + FALLBACK_PERIODS * agents[k].period_s / agents[k].cfg.speedup for k in live)
        timeout = min(max(0.0, wake - now), MAX_SELECT_WALL_S)
        fds = [fd for fd, k in fd_index.items() if k in live]
        readable, _, _ = select.select(fds, [], [], timeout) if fds else ([], [], time.sleep(timeout))
        for fd in readable:
            agents[fd_index[fd]].ap.pump()
        for k in live:
            a, d = agents[k], dues[k]
            wall_period = a.period_s / a.cfg.speedup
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


class TelemetryGroup:
    """The telemetry of a process's boats, sent as one message per round of ticks on
    ``telemetry/group/<first>-<last>`` (fleetctl.fleet_protocol) instead of one per boat."""

    def __init__(self, session: zenoh.Session, fleet: str, boats: Sequence[int]) -> None:
        self._pub = session.declare_publisher(telemetry_group_key(fleet, min(boats), max(boats)))
        self._items: list[Telemetry] = []

    def add(self, t: Telemetry) -> None:
        self._items.append(t)

    def flush(self) -> None:
        if self._items:
            items, self._items = self._items, []
            self._pub.put(Telemetry.encode_group(items))

    def close(self) -> None:
        self.flush()
        try:
            self._pub.undeclare()
        except Exception:  # noqa: BLE001 - closing goes on
            pass


def shared_session(cfgs: Sequence["AgentConfig"]) -> zenoh.Session:
    """One Zenoh session for the boats of a process: the first boat's mode and overrides, every
    boat's listen and connect endpoints (duplicates once)."""
    first = cfgs[0]
    listen = list(dict.fromkeys(e for c in cfgs for e in c.listen))
    connect = list(dict.fromkeys(e for c in cfgs for e in c.connect))
    cfg = fleet_config(
        listen=listen, connect=connect, mode=first.zenoh_mode, lease_s=first.mission.network.lease_s, overrides=first.zenoh_overrides
    )
    return zenoh.open(cfg)


def run_agents(cfgs: Sequence["AgentConfig"], stats_files: Sequence[FsPath | None]) -> int:
    """Run several agents in this process until SIGINT/SIGTERM or every one was told to quit;
    always closes cleanly (each agent's stats file written, the shared session closed last)."""
    from fleetctl.agent import Agent, write_agent_stats

    fleets = {c.fleet for c in cfgs}
    if len(fleets) != 1:
        raise ValueError(f"the boats of one process must be in one fleet, got {sorted(fleets)}")
    if len({c.boat for c in cfgs}) != len(cfgs):
        raise ValueError("two agents for the same boat")
    stop = threading.Event()

    def _signal(*_: object) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, _signal)
    signal.signal(signal.SIGINT, _signal)
    session = shared_session(cfgs)
    link_lock = threading.Lock()  # one for the boats' links: they share their peers' records
    agents = [Agent(c, session=session, link_lock=link_lock) for c in cfgs]
    shared: SharedReceiver | None = None
    group: TelemetryGroup | None = None
    try:
        if len(agents) > 1:
            group = TelemetryGroup(session, cfgs[0].fleet, [c.boat for c in cfgs])
            for a in agents:
                a.report_sink = group.add
        for a in agents:
            a.open()
        first = agents[0]
        shared = SharedReceiver(
            session, cfgs[0].fleet, [a.link for a in agents if a.link is not None], clock=first.clock,
            fleet_key=first.fleet_key, window_s=first.mission.security.fleet_time_window_s,
        )
        print(f"AGENT {','.join(str(c.boat) for c in cfgs)} READY", flush=True)
        tick_loop(agents, stop, group.flush if group is not None else None)
    finally:
        if group is not None:
            group.close()
        if shared is not None:
            shared.close()
        for a in agents:
            a.failsafe("agent stopping")  # never leave a boat steering towards the last setpoint
        for a, f in zip(agents, stats_files):
            if f is not None and a.link is not None:
                write_agent_stats(a, f)
            a.close()
        session.close()
    return 0


if __name__ == "__main__":  # pragma: no cover - `fleetctl agent A ::: B` is the way in
    from fleetctl.cli import main

    sys.exit(main(["agent", *sys.argv[1:]]))
