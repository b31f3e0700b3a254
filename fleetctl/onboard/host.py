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

import signal
import threading
from collections.abc import Callable, Sequence
from pathlib import Path as FsPath

import zenoh

from comms.link import SharedReceiver
from comms.zenoh_config import fleet_config
from fleetctl.fleet_protocol import Telemetry, telemetry_group_key
from fleetctl.onboard.agent import Agent, AgentConfig, write_agent_stats
from fleetctl.onboard.loop import tick_loop


class TelemetryGroup:
    """The telemetry of a process's boats, sent as one message per round of ticks on
    ``telemetry/group/<first>-<last>`` (fleetctl.fleet_protocol) instead of one per boat."""

    def __init__(self, session: zenoh.Session, fleet: str, boats: Sequence[int]) -> None:
        self._pub = session.declare_publisher(telemetry_group_key(fleet, min(boats), max(boats)))
        self._items: list[tuple[int, bytes]] = []

    def sink(self, vehicle_id: int) -> Callable[[bytes], None]:
        """What boat ``vehicle_id``'s agent reports to: its telemetry as it would be sent alone
        (sealed with that boat's key), framed with the others' at :meth:`flush`."""
        return lambda sealed: self._items.append((vehicle_id, sealed))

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


def shared_session(cfgs: Sequence[AgentConfig]) -> zenoh.Session:
    """One Zenoh session for the boats of a process: the first boat's mode and overrides, every
    boat's listen and connect endpoints (duplicates once)."""
    first = cfgs[0]
    listen = list(dict.fromkeys(e for c in cfgs for e in c.listen))
    connect = list(dict.fromkeys(e for c in cfgs for e in c.connect))
    cfg = fleet_config(
        listen=listen, connect=connect, mode=first.zenoh_mode, lease_s=first.mission.network.lease_s, overrides=first.zenoh_overrides
    )
    return zenoh.open(cfg)


def run_agents(cfgs: Sequence[AgentConfig], stats_files: Sequence[FsPath | None]) -> int:
    """Run several agents in this process until SIGINT/SIGTERM or every one was told to quit;
    always closes cleanly (each agent's stats file written, the shared session closed last)."""
    fleets = {c.fleet for c in cfgs}
    if len(fleets) != 1:
        raise ValueError(f"the boats of one process must be in one fleet, got {sorted(fleets)}")
    if len({c.boat for c in cfgs}) != len(cfgs):
        raise ValueError("two agents for the same boat")
    if len({c.lockstep for c in cfgs}) != 1:
        raise ValueError("the boats of one process must all be in lockstep or none (--lockstep)")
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
                a.report_sink = group.sink(a.cfg.boat)
        for a in agents:
            a.open()
        first = agents[0]
        shared = SharedReceiver(
            session, cfgs[0].fleet, [a.link for a in agents if a.link is not None], clock=first.clock,
            fleet_key=first.fleet_key, window_s=first.mission.security.fleet_time_window_s,
        )
        print(f"AGENT {','.join(str(c.boat) for c in cfgs)} READY", flush=True)
        if cfgs[0].lockstep:  # the supervisor's steps are the clock (fleetctl/onboard/lockstep.py)
            from fleetctl.onboard.lockstep import lockstep_loop

            lockstep_loop(agents, stop, session, group.flush if group is not None else None)
        else:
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
