"""The emulator's loop in lockstep: emulated time advances only when the supervisor says so.

The wall-paced loop (vehicle_sim.sim_loop.run) derives emulated time from the wall clock; here
it comes from the supervisor's steps (comms.stepclock, docs/emulator.md "Lockstep"). Between
steps the loop waits in ``select()`` on the MAVLink sockets and the step pipe: a message that
arrives (a command, a heartbeat, a setpoint) is handled at once at the current emulated time,
so an agent's command round trip is answered while the clock stands still. On a step it first
drains the sockets and waits (bounded) for the setpoint of every boat of its that the step names
(``Step.setpoints``: its agent sent one in the last step; on a loaded machine the kernel may
hand a loopback datagram on after its sender reported done, comms.stepclock), then runs the
physics steps up to the step's time, each
followed by the telemetry that fell due (the same ``control`` / ``step`` / ``after_step``
sequence as the wall-paced loop), sends the step's mark (``mark``: a SYSTEM_TIME at the step's
time on every link, after which the agent knows the step's telemetry is all in its socket) and
reports the step done. Nothing here reads a clock but to bound that wait.
"""

from __future__ import annotations

import gc
import select
import time
from collections.abc import Callable, Sequence

from comms.stepclock import StepFollower

from .sim_loop import LoopStats, Plant

__all__ = ["SELECT_WALL_S", "SETPOINT_WAIT_WALL_S", "connect_follower", "run_lockstep"]

SELECT_WALL_S = 0.2  # wake at least this often to see a stop request or a parent gone
# how long a step waits for a setpoint it names: a datagram on loopback is in within milliseconds
# even when the kernel defers it; past this the agent's process is gone or hung, and the
# supervisor's own bound on a step (10 s) names it
SETPOINT_WAIT_WALL_S = 5.0


def connect_follower(endpoint: str, fleet: str, mode: str, first_sysid: int) -> tuple[object, StepFollower]:
    """A Zenoh session to the supervisor's endpoint and this process's step follower."""
    import zenoh

    from comms.stepclock import proc_name
    from comms.zenoh_config import fleet_config

    session = zenoh.open(fleet_config(listen=[], connect=[endpoint], mode=mode))
    return session, StepFollower(session, fleet, "vehicle-sim", proc_name("vehicle-sim", first_sysid))


def run_lockstep(
    plant: Plant,
    follower: StepFollower,
    control: Callable[[float], tuple[float, float]],
    after_step: Callable[[float], None],
    on_readable: Callable[[Sequence[int]], None],
    fds: Callable[[], Sequence[int]],
    should_stop: Callable[[], bool],
    on_idle: Callable[[], None] = lambda: None,
    until_t_s: float | None = None,
    stats: LoopStats | None = None,
    mark: Callable[[float], None] = lambda t: None,
    awaiting_setpoint: Callable[[Sequence[int]], list[int]] = lambda boats: [],
) -> LoopStats:
    """Step ``plant`` on the supervisor's steps until ``should_stop()`` (or emulated ``until_t_s``).

    ``plant``: anything with ``dt_s``, ``k``, ``t_s`` and ``step`` (a :class:`Plant` or the boats
    of a process, vehicle_sim.multi.PlantGroup); the callbacks are the wall-paced loop's, and
    ``awaiting_setpoint(boats)``: those of ``boats`` that are this process's and have had no
    setpoint since the last ``mark``."""
    st = stats or LoopStats()
    gc.freeze()  # what start-up allocated lives as long as the process (sim_loop.run says why)
    dt = plant.dt_s
    wake = follower.fileno()
    first = True  # the first step this process answers: step 0, or a restart's mid-flight one

    def drain(mav: list[int], timeout_s: float) -> None:  # what the MAVLink sockets hold, handled now
        ready, _, _ = select.select(mav, [], [], timeout_s)
        if ready:
            on_readable(ready)

    while not should_stop():
        mav = list(fds())
        readable, _, _ = select.select(mav + [wake], [], [], SELECT_WALL_S)
        st.wakeups += 1
        sockets = [fd for fd in readable if fd != wake]
        if sockets:
            on_readable(sockets)
        if wake not in readable:
            continue
        step = follower.next_step()
        if step is None:
            continue
        # the setpoints of the last step first: those in the sockets, then those the step names
        drain(mav, 0.0)
        if step.setpoints:
            st.setpoints_named += 1
            if not first and (waiting := awaiting_setpoint(step.setpoints)):
                st.setpoints_waited += 1  # named, and not in the socket yet: the race this wait closes
                end = time.monotonic() + SETPOINT_WAIT_WALL_S
                while waiting and time.monotonic() < end and not should_stop():
                    drain(mav, 0.05)
                    waiting = awaiting_setpoint(step.setpoints)
                if waiting:
                    st.setpoints_late += 1
        target_k = round(step.t_s / dt)
        if first and plant.k == 0 and target_k > 0:
            # started mid-flight (a fault's restart): the boat boots at this step's fleet time,
            # where it is, instead of living the seconds before its start in one step
            plant.k = target_k
        first = False
        while plant.k < target_k and not (until_t_s is not None and plant.t_s >= until_t_s - 1e-9):
            speed_ref, heading_ref = control(plant.t_s)
            plant.step(speed_ref, heading_ref)
            after_step(plant.t_s)
            st.steps += 1
        mark(plant.t_s)  # the step's last message on every link: SYSTEM_TIME at t_k (comms.stepclock)
        on_idle()
        follower.done(step.k)
        if until_t_s is not None and plant.t_s >= until_t_s - 1e-9:
            break
    return st
