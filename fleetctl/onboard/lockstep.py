"""The agents' loop in lockstep: each tick is one of the supervisor's steps (comms.stepclock).

In real time an agent ticks when its autopilot's position arrives (fleetctl.onboard.loop). In
lockstep the supervisor's step is the tick: the process's time base becomes the step's fleet
time (comms.timebase), and for each of its agents the loop

1. waits (bounded) for its autopilot's mark of the step, a SYSTEM_TIME stamped t_k that the
   emulator sends after the step's telemetry (vehicle_sim/lockstep.py): then the position of
   t_k is in the socket. Only once the agent has sent a heartbeat: the emulator's link talks
   to it from the step after that one (the heartbeat is in its socket before the next step);
2. waits (bounded) until every neighbour state the step names has arrived — the step carries
   each boat's last published sequence number, so Zenoh's delivery order across sessions
   cannot change what a tick sees;
3. settles the link: the mission's network model decides those states in fleet time
   (comms.link.FleetLink.settle);
4. ticks (Agent.tick);

then sends the process's telemetry and reports the step done with its boats' last state
numbers and the boats that sent their autopilot a setpoint (whose emulators wait for it at the
next step: comms.stepclock). Between steps it handles the supervisor's commands at once, at the step's time: the
supervisor sends them only between steps and waits for the acks, the emulators answer their
MAVLink while the clock stands still. A supervisor gone (its liveliness token, and no step for
:data:`SUPERVISOR_GONE_WALL_S`) triggers the dead-man's failsafe, as in real time.
"""

from __future__ import annotations

import queue
import select
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from comms import timebase
from comms.stepclock import StepFollower, proc_name

__all__ = ["NEIGHBOUR_WAIT_WALL_S", "lockstep_loop"]

# how long a tick waits for the neighbour states its step names, and for its autopilot's mark:
# as long as the supervisor waits for a step (a live process always delivers; a wait that runs
# out would let the load into the flight, and says so in the agent's log)
NEIGHBOUR_WAIT_WALL_S = 10.0
MARK_WAIT_WALL_S = 10.0
# no step this long and the supervisor's token gone: the dead-man acts. Longer than the
# supervisor's own bound on a step (10 s: fleetctl/ground/lockstep.py STEP_TIMEOUT_WALL_S), within
# which a step may wait for a restarted process to start; and a token's loss alone can be a route
# lost in a mesh (a killed peer), not the supervisor's death
SUPERVISOR_GONE_WALL_S = 12.0
SELECT_WALL_S = 0.2


class _WakingQueue(queue.Queue):
    """The agent's command queue, whose every put wakes the loop (commands are handled between steps)."""

    def __init__(self, wake: Callable[[], None]) -> None:
        super().__init__()
        self._wake_loop = wake

    def put(self, item: Any, block: bool = True, timeout: float | None = None) -> None:
        super().put(item, block, timeout)
        self._wake_loop()


def _handle_commands(agent: Any) -> None:
    while not agent._commands.empty() and not agent.stopped():
        agent._handle(agent._commands.get_nowait())


def _await_mark(ap: Any, t_ms: int, timeout_wall_s: float, stop: threading.Event) -> bool:
    """Pump the autopilot link until its SYSTEM_TIME says ``t_ms`` (the step's mark); False on
    timeout or stop."""
    end = time.monotonic() + timeout_wall_s
    while True:
        if ap.system_time_ms is not None and ap.system_time_ms >= t_ms:
            return True
        left = end - time.monotonic()
        if left <= 0 or stop.is_set():
            return False
        select.select([ap.mav.fd], [], [], min(left, 0.05))
        ap.pump()


def _await_states(link: Any, seqs: Mapping[int, int], timeout_wall_s: float, stop: threading.Event) -> list[int]:
    """The senders whose states of ``seqs`` are still missing after waiting (bounded; at once on stop)."""
    end = time.monotonic() + timeout_wall_s
    missing = link.wait_arrived(seqs, 0.0)
    while missing and not stop.is_set() and time.monotonic() < end:
        missing = link.wait_arrived(seqs, min(0.2, max(0.0, end - time.monotonic())))
    return missing


def lockstep_loop(agents: Sequence[Any], stop: threading.Event, session: Any,
                  after_round: Callable[[], None] | None = None) -> None:
    """Tick ``agents`` (fleetctl.onboard.agent.Agent, opened) on the supervisor's steps until
    ``stop`` or every agent is stopped (module doc). ``session``: their Zenoh session."""
    first = agents[0].cfg
    timebase.enter_lockstep(first.epoch_wall_s)
    follower = StepFollower(session, first.fleet, "agent", proc_name("agent", first.boat))
    poke = follower.poke
    for a in agents:  # commands from now on wake the loop; any already queued move over
        old, a._commands = a._commands, _WakingQueue(poke)
        while not old.empty():
            a._commands.put(old.get_nowait())
    late = {a.cfg.boat: 0 for a in agents}
    talking = {a.cfg.boat: False for a in agents}  # the agent had sent a heartbeat before this step
    # the autopilot's mark missed once: not waited for again until the autopilot speaks (a dead
    # emulator costs one wait, not one a step; the supervisor names it and stops the flight)
    silent_since: dict[int, int | None] = {a.cfg.boat: None for a in agents}
    last_step_wall = time.monotonic()
    first_step = True
    try:
        while not stop.is_set():
            live = [a for a in agents if not a.stopped()]
            if not live:
                return
            select.select([follower.fileno()], [], [], SELECT_WALL_S)
            for a in live:
                _handle_commands(a)
            step = follower.next_step()
            if step is None:
                if time.monotonic() - last_step_wall > SUPERVISOR_GONE_WALL_S:
                    for a in live:
                        if a.watch is not None and a.watch.gone():
                            a.lose_supervisor(a.clock.now_s(), "(lockstep: no step)")
                continue
            last_step_wall = time.monotonic()
            timebase.set_step(step.t_s)
            sent_before = {a.cfg.boat: a.ap.setpoints_sent for a in live}
            for a in live:
                b = a.cfg.boat
                if silent_since[b] is not None and a.ap.datagrams > silent_since[b]:
                    silent_since[b] = None  # it speaks again
                # an autopilot the supervisor does not step (a fault killed it) sends no mark: not waited for
                if talking[b] and silent_since[b] is None and (
                        b in step.down or not _await_mark(a.ap, round(step.t_s * 1000), MARK_WAIT_WALL_S, stop)):
                    silent_since[b] = a.ap.datagrams
                    a.ap.forget()  # a step without its mark: the autopilot is gone
                    if a.phase not in ("connecting", "yielded", "aborted", "lost_autopilot"):
                        # as the tick would say it, but before the tick's commands: a hold for a
                        # dead autopilot is refused at once, not retried for seconds
                        a._resume_phase, a.phase = a.phase, "lost_autopilot"
                        a.log.append(f"{step.t_s:.2f} autopilot lost")
                    if b in step.down:
                        a.log.append(f"{step.t_s:.2f} lockstep: the autopilot is not stepped (gone)")
                    else:
                        late[b] += 1
                        if late[b] <= 5:
                            a.log.append(f"{step.t_s:.2f} lockstep: no step mark from the autopilot after {MARK_WAIT_WALL_S:g} s")
                talking[b] = a.ap.heartbeats_sent > 0
                link = a.link
                # the first step this process answers names states sent before it existed (a
                # fault's restart mid-flight): none of them can come; from the next one on, all do
                missing = [] if first_step else _await_states(link, step.seqs, NEIGHBOUR_WAIT_WALL_S, stop)
                if missing:
                    late[a.cfg.boat] += len(missing)
                    if late[a.cfg.boat] <= 5:
                        a.log.append(f"{step.t_s:.2f} lockstep: states of boat(s) {missing} not arrived after {NEIGHBOUR_WAIT_WALL_S:g} s")
                link.settle()
                a.tick()
            if after_round is not None:
                after_round()
            follower.done(step.k, {a.cfg.boat: a.link.last_seq for a in agents},
                          [a.cfg.boat for a in live if a.ap.setpoints_sent > sent_before[a.cfg.boat]])
            first_step = False
    finally:
        follower.close()
