"""`fleetctl mission --lockstep`: the supervisor drives fleet time, one step at a time.

The same processes as in real time — emulators speaking MAVLink over UDP, agents on Zenoh —
with only the clock shared (docs/architecture.md, "The clock"; the protocol: comms.stepclock).
Each step of one guidance period the supervisor

1. publishes step k (fleet time t_k and every boat's last published state number): the
   emulators advance their physics to t_k, send the telemetry due and the step's mark; each
   agent, once its autopilot's mark and its neighbours' states are in, ticks (comms.stepclock);
2. waits until every process, emulator and agent, has reported the step done;
3. waits (bounded) for every agent's telemetry of the step, then looks at the flight as it
   does in real time (fleetctl.ground.supervisor.Supervisor._fly: events, end, blind check).

Commands (arm, go, hold, ...) go out between steps, while the clock stands still: the agents
handle them as they wait for a step and the emulators answer their MAVLink meanwhile. So
everything the flight depends on happens at a step's fleet time, never at a wall instant: the
same mission and seed fly the same flight whatever the load. A process that does not finish a
step (it died, it hangs) stops the flight with one line naming it (exit 1, the recordings
kept, every process reaped).

Faults (``faults:``) kill and restart processes at a step: a process killed on purpose is no
longer waited for; a restarted one is waited for from the step it was started at (the step is
re-published until it answers, as at the start), and a restarted emulator boots at that step's
fleet time (vehicle_sim/lockstep.py). So a fault flight, too, is the same every time.
"""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any, TypeGuard

from comms import timebase
from comms.stepclock import Step, StepDriver, StepTimeout, proc_name
from fleetctl.ground.heartbeat import PER_TIMEOUT
from fleetctl.ground.launch import FleetArgs
from fleetctl.ground.readiness import (
    CLOCK_SAMPLES,
    clock_offset_s,
    clock_problem,
    expected_neighbours,
    neighbour_problem,
    start_problem,
)
from fleetctl.ground.supervisor import READY_TIMEOUT_WALL_S, MissionError, Supervisor
from missionfile import Mission
from missionfile.errors import BadInput

__all__ = ["LockstepSupervisor", "check_lockstep"]

STEP_TIMEOUT_WALL_S = 10.0  # a process silent this long on one step stops the flight
TELEMETRY_WAIT_WALL_S = 5.0  # after the agents' dones: their telemetry of the step (same session, so there already)
READY_LIMIT_S = 60.0  # fleet time for every agent to be ready, hear its neighbours and report its clock
PROGRESS_EVERY_WALL_S = 0.25


# up to this many boats a lockstep fleet flies in one group (one emulator process, one agent
# process): as fast as one group per core and cheaper in CPU; above it one per core is faster
# (docs/benchmarks.md, "Lockstep", "One group or one per core")
ONE_GROUP_MAX_BOATS = 4


def lockstep_boats_per_process(n: int, cores: int | None = None) -> int:
    """K for ``--boats-per-process auto`` in lockstep. Nothing waits on the wall clock, so the
    fewer processes the less each step costs (wake-ups, Zenoh messages): a small fleet
    (:data:`ONE_GROUP_MAX_BOATS`) in one group, a bigger one in one group per core, which keeps
    every core busy once a step's ticks are enough to share. On a machine shared with other
    work, ``--boats-per-process N`` (N ≥ the fleet) spends the least CPU at any size."""
    if n <= ONE_GROUP_MAX_BOATS:
        return max(n, 1)
    groups = max(1, min(n, cores if cores is not None else len(os.sched_getaffinity(0))))  # the cores this process may use
    return -(-n // groups)


def check_lockstep(mission: Mission, speedup: float, launch: bool) -> None:
    """BadInput when a mission cannot be flown in lockstep (one line naming why)."""
    if not launch:
        raise BadInput("--lockstep: needs the fleet's processes launched here (not --no-launch): real boats fly in real time")
    if speedup != 1.0:
        raise BadInput(f"--lockstep: fleet time runs as fast as the machine allows, --speedup means nothing; got {speedup:g}")
    if any(v.mavlink for v in mission.vehicles):
        raise BadInput(f"{mission.source}: vehicles: a boat's own MAVLink connection is a real autopilot; lockstep steps emulators only")


class LockstepSupervisor(Supervisor):
    """A :class:`Supervisor` whose clock is its own steps (module doc)."""

    def __init__(self, mission: Mission, out: Any, **kw: Any) -> None:
        super().__init__(mission, out, **kw)
        self.step_s = 1.0 / mission.guidance.rate_hz  # one guidance period
        self.k = -1  # the last step done
        self.seqs: dict[int, int] = {}  # every boat's last published state number, from the agents' dones
        self.setpoints: tuple[int, ...] = ()  # the boats whose agent sent a setpoint in the last step (their dones)
        self._driver: StepDriver | None = None
        self.step_wall_s = 0.0  # wall time spent in steps
        self.phase_wall_s = {"step": 0.0, "telemetry": 0.0}  # ... the round trip, the telemetry's wait
        self.late_telemetry = 0
        self._killed: set[int] = set()  # id() of the processes a fault killed: not waited for
        timebase.enter_lockstep(self.clock.epoch_wall_s)  # this process's clock: the step

    # ------------------------------------------------------------------ the launch
    def fleet_args(self) -> FleetArgs:
        return replace(super().fleet_args(), lockstep=True)

    def open_session(self) -> None:
        super().open_session()
        assert self._session is not None
        self._driver = StepDriver(self._session, self.fleet)

    def close_session(self) -> None:
        if self._driver is not None:
            self._driver.close()
            self._driver = None
        super().close_session()
        timebase.leave_lockstep()

    # ------------------------------------------------------------------ the step
    def _procs(self, role: str) -> dict[str, tuple[subprocess.Popen, list[int]]]:
        """The processes of ``role`` that are to answer steps: name → (process, its boats)."""
        out: dict[int, tuple[subprocess.Popen, list[int]]] = {}
        for vid in sorted(self.boats):
            b = self.boats[vid]
            p = b.emulator if role == "vehicle-sim" else b.agent
            if self._stepped(p):
                out.setdefault(id(p), (p, []))[1].append(vid)
        return {proc_name(role, vids[0]): (p, vids) for p, vids in out.values()}

    def _stepped(self, p: subprocess.Popen | None) -> TypeGuard[subprocess.Popen]:
        """Whether process ``p`` takes part in the steps (it exists and no fault killed it)."""
        return p is not None and id(p) not in self._killed

    def apply_fault(self, f: Any) -> None:
        """As in real time (Supervisor.apply_fault), at this step; a process it kills is no
        longer waited for, and one it starts is, from the next step on."""
        b = self.boats[f.target]
        victim = b.emulator if f.action == "kill_vehicle" else b.agent if f.action == "kill_agent" else None
        if victim is not None:
            self._killed.add(id(victim))
        super().apply_fault(f)

    def _dead(self, procs: dict[str, tuple[subprocess.Popen, list[int]]]) -> Callable[[], str | None]:
        def dead() -> str | None:
            gone = [(name, p.returncode) for name, (p, _) in procs.items() if p.poll() is not None]
            if not gone:
                return None
            return "; ".join(f"{name.replace('-', ' ', 1).replace('vehicle sim', 'vehicle-sim')} exited with code {rc}" for name, rc in gone)
        return dead

    def step(self, timeout_wall_s: float = STEP_TIMEOUT_WALL_S) -> None:
        """One step of the fleet (module doc); MissionError naming the process that did not finish it."""
        assert self._driver is not None
        k = self.k + 1
        t = k * self.step_s
        start = time.perf_counter()
        timebase.set_step(t)
        if self.heartbeat is not None:  # the dead-man's heartbeats on fleet time (fleetctl/ground/heartbeat.py)
            self.heartbeat.beat_if_due(t, self.mission.failsafe.supervisor_timeout_s / PER_TIMEOUT)
        try:
            procs = {**self._procs("vehicle-sim"), **self._procs("agent")}
            down = tuple(v for v, b in sorted(self.boats.items()) if not self._stepped(b.emulator))
            dones = self._driver.step(Step(k, t, dict(self.seqs), down, self.setpoints), procs, timeout_wall_s, self._dead(procs))
            for d in dones.values():
                self.seqs.update(d.seqs)
            self.setpoints = tuple(sorted(v for d in dones.values() for v in d.setpoints))
            self.phase_wall_s["step"] += time.perf_counter() - start
        except StepTimeout as exc:
            raise MissionError(f"lockstep: {exc} (see {self.out}/logs/)") from None
        t_phase = time.perf_counter()
        self._await_telemetry(t)
        self.phase_wall_s["telemetry"] += time.perf_counter() - t_phase
        self.k = k
        self.step_wall_s += time.perf_counter() - start

    def _await_telemetry(self, t: float) -> None:
        """Every agent's telemetry of step t is in (it left before the agent's done, on the same session)."""
        end = time.monotonic() + TELEMETRY_WAIT_WALL_S
        # not the boats whose agent a fault killed: they have nothing to send (each step would
        # wait out the bound for them)
        boats = [v for v, b in self.boats.items() if self._stepped(b.agent)]
        while True:
            with self.inbox.lock:
                behind = [v for v in boats if (x := self.inbox.latest.get(v)) is None or x.t_s < t - 1e-9]
            if not behind:
                return
            if time.monotonic() >= end:
                self.late_telemetry += 1
                return
            time.sleep(0.0002)

    # ------------------------------------------------------------------ the phases, stepped
    def wait_ready(self, timeout_wall_s: float = READY_TIMEOUT_WALL_S) -> None:
        """Step until every agent is ready, has reported its clock and heard its neighbours
        (fleetctl/ground/readiness.py: the same checks as in real time, judged at a step)."""
        self.step(timeout_wall_s)  # step 0: every process up and subscribed (re-published until then)
        vids = sorted(self.boats)
        since: dict[int, int] | None = None
        while not self._stop.is_set():
            snap = self.inbox.snapshot()
            ready = all(snap.latest.get(v) is not None and snap.latest[v].phase != "connecting" for v in vids)
            if ready and since is None:
                since = snap.counts
            if since is not None and all(snap.counts.get(v, 0) - since.get(v, 0) >= CLOCK_SAMPLES for v in vids):
                why = self._fit(snap, since, vids)
                if why is None or not why.startswith("flying blind"):
                    if why is not None:
                        raise MissionError(why)
                    return
            if self.clock.now_s() >= READY_LIMIT_S:
                if since is None:
                    silent = [v for v in vids if snap.latest.get(v) is None]
                    raise MissionError(f"fleet not ready after {READY_LIMIT_S:g} s of fleet time: no autopilot heard or no agent "
                                       f"reported for boat(s) {', '.join(map(str, silent or [v for v in vids if snap.latest[v].phase == 'connecting']))}")
                why = self._fit(self.inbox.snapshot(), since, vids)
                raise MissionError(why or "fleet not ready")
            self.step()

    def _fit(self, snap: Any, since: dict[int, int], vids: list[int]) -> str | None:
        offsets = {v: clock_offset_s(snap.offsets[v]) for v in vids if snap.offsets.get(v)}
        why = clock_problem(offsets, self.mission)
        if why is not None:
            return why
        positions = {v: (t.x_m, t.y_m) for v, t in snap.latest.items() if v in vids}
        why = start_problem(positions, self.mission.swarm.eta_m)
        if why is not None:
            return why
        heard = self.inbox.heard_since(since, vids)
        invalid = {v: dict(snap.link_stats.get(v, {}).get("invalid", {})) for v in vids}
        return neighbour_problem(heard, expected_neighbours(self.mission, positions, 0.0), invalid)

    def go_time(self) -> float:
        return self.clock.now_s() + self.step_s  # the next step is the mission's first

    def fly(self, progress: Callable[[dict[str, Any]], None] | None = None) -> None:
        last = [0.0]

        def throttled(status: dict[str, Any]) -> None:  # the console at its own pace, not every step
            now = time.monotonic()
            if progress is not None and now - last[0] >= PROGRESS_EVERY_WALL_S:
                last[0] = now
                progress(status)

        super().fly(throttled if progress is not None else None)

    def pace(self) -> None:
        self.step()

    def status(self) -> dict[str, Any]:
        """The console's figures, computed at most every PROGRESS_EVERY_WALL_S (they only feed
        the display; the flight's checks run at every step)."""
        now = time.monotonic()
        cached = getattr(self, "_status", None)
        if cached is None or now - cached[0] >= PROGRESS_EVERY_WALL_S:
            self._status = cached = (now, super().status())
        return cached[1]

    clock_name = "lockstep"

    def clock_summary(self) -> dict[str, Any]:
        steps = self.k + 1
        fleet_s = steps * self.step_s
        wall = self.step_wall_s
        return {
            "clock": self.clock_name,
            "lockstep": {
                "step_s": self.step_s, "steps": steps,
                "steps_per_wall_s": round(steps / wall, 1) if wall > 0 else None,
                "speedup": round(fleet_s / wall, 2) if wall > 0 else None,  # fleet time over the wall time of the steps
                "late_telemetry_steps": self.late_telemetry,
                "wall_ms_per_step": {role: round(1000 * w / max(steps, 1), 2) for role, w in self.phase_wall_s.items()},
            },
        }

