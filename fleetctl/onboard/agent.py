"""One boat's guidance agent: the process on its onboard computer (docs/agent.md).

Every guidance tick (``guidance.rate_hz``, emulated) it
1. reads its autopilot (own position and velocity from GLOBAL_POSITION_INT, mode, armed);
2. publishes its state to the fleet over Zenoh (comms.link) and reads the neighbours it hears,
   each extrapolated by its velocity over its age (latency is measured, not assumed away);
3. reconciles the fleet's shared virtual target (below) and, when flying, runs the one law of
   fleetctl.guidance on its own view of the fleet: the swarm term over the neighbours it hears,
   the centroid of itself and them, the target's eqs 24/27, eqs 28–29;
4. sends the speed + heading setpoint (SET_POSITION_TARGET_LOCAL_NED, velocity only: autopilot_link.MASK_VELOCITY);
5. reports its telemetry to the supervisor (fleetctl.fleet_protocol).

The shared virtual target: every agent integrates its own ṡ, and every tick replaces its s by
the mean of its own value and its flying neighbours' values, each advanced by that neighbour's
ṡ over the message's age. With every boat heard this keeps all agents on one s; a boat that
hears nobody follows the path on its own; groups split by a partition drift apart and average
back when it heals; an agent that (re)joins adopts the median of its neighbours' values at once.

Why this module is long: :class:`Agent` is one boat's tick — its autopilot, its link, its
target and who commands it share one state that every step of the tick reads; the pieces that
are pure live beside it (authority.py, loop.py, autopilot_link.py, guidance.decision).
"""

from __future__ import annotations

import logging
import math
import os
import queue
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import zenoh

from comms import timebase
from comms.auth import Keyring
from comms.clocksync import ClockSync, SyncedClock
from comms.degradation import LatencyHistogram
from comms.link import EmulatedClock, FleetLink, NeighbourView
from comms.payload import FLAG_ARMED, FLAG_GUIDED, FLAG_NO_FIX, FLAG_OUT_OF_FORMATION, FLAG_PATH_DONE, uncertainty_m
from fleetctl.fleet_protocol import Ack, Command, ProtocolAuth, Telemetry, ack_key, cmd_key, heartbeat_key, supervisor_key, telemetry_key
from fleetctl.guidance.area import breached
from fleetctl.guidance.decision import View, decide, own_target
from fleetctl.guidance.paths import path_for
from fleetctl.keys import mission_fleet_key
from fleetctl.onboard import authority
from fleetctl.onboard.autopilot_link import (
    MODE_GUIDED,
    MODE_HOLD,
    MODE_INITIALISING,
    MODE_OF,
    MSG_EKF_STATUS_REPORT,
    MSG_GLOBAL_POSITION_INT,
    AutopilotLink,
    CommandFailed,
    mode_name,
)
from fleetctl.onboard.deadman import SupervisorWatch
from fleetctl.onboard.log import RecentLog
from fleetctl.onboard.loop import tick_loop
from missionfile import Mission
from missionfile.files import write_json_atomic

# ATTITUDE, GPS_RAW_INT, LOCAL_POSITION_NED, VFR_HUD, SYS_STATUS, MISSION_CURRENT: not read by the agent
UNREAD_STREAMS = (30, 24, 32, 74, 1, 42)
AUTOPILOT_STALE_S = 1.5  # emulated: an own position older than this is not steered on
NO_FIX_REPORT_S = 2.0  # emulated: a fix gone this long is reported (no_fix), not a late packet
# how often (emulated s) the link statistics ride along the telemetry: every 2 s up to 8 boats,
# every 2 s × n / 8 above (their JSON grows with n: docs/benchmarks.md, "Scale and latency"); the agents'
# stats files have the final ones
LINK_STATS_EVERY_S = 2.0
LINK_STATS_BOATS = 8
# fleet time between two looks at how far behind the target the boat is: the closest path point
# is a costly part of a tick, and a lag of failsafe.fell_behind_m does not build up in a second
# (docs/agent.md, "Falling behind")
BEHIND_CHECK_S = 1.0


@dataclass(frozen=True)
class AgentConfig:
    mission: Mission
    boat: int
    mavlink: str  # the autopilot's connection string (udpout:HOST:PORT to an emulator / a boat)
    fleet: str = "default"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    zenoh_mode: str = "peer"
    zenoh_overrides: str | None = None
    epoch_wall_s: float = field(default_factory=time.time)
    speedup: float = 1.0
    signing_key: bytes | None = None  # MAVLink 2 signing with the autopilot (docs/security.md)
    fleet_key: bytes | None = None  # MAC on fleet states (comms.auth); None: unauthenticated
    # MAC on the supervisor's commands and this agent's acks (fleetctl.fleet_protocol.ProtocolAuth);
    # None: the fleet key; neither: commands unauthenticated (docs/security.md)
    command_key: bytes | Keyring | None = None
    degrade: bool = True  # apply the mission's network model on receipt (off on real radios)
    exit_without_supervisor: bool = False  # launched by a supervisor: after the dead-man's HOLD, exit too
    clock_offset_s: float = 0.0  # testing only: this computer's clock runs this far ahead [wall s] (--clock-offset-s)
    lockstep: bool = False  # fleet time is the supervisor's step (fleetctl/onboard/lockstep.py), not the wall clock


def own_view(
    own_position_m: tuple[float, float], own_velocity_mps: tuple[float, float], own_age_s: float, view: NeighbourView,
    stale_after_s: float = math.inf, own_heading_rad: float | None = None,
) -> View:
    """The agent's view for the shared per-tick decision (fleetctl.guidance.decision): itself and
    every neighbour of ``view``; those older than ``stale_after_s`` are known but not heard (the
    lattice law's remembered obstacles, eq. L3)."""
    no_fix = (view.flags & FLAG_NO_FIX) != 0
    # a no-fix state carries its disc's radius where the velocity goes (comms/payload.py)
    velocity = np.where(no_fix[:, None], 0.0, view.velocity_mps)
    return View(
        own_position_m=np.asarray(own_position_m, float), own_velocity_mps=np.asarray(own_velocity_mps, float),
        own_age_s=np.asarray(own_age_s, float), position_m=view.position_m, velocity_mps=velocity,
        age_s=view.age_s, s_m=view.s_m, s_dot_mps=view.s_dot_mps, heard=view.age_s <= stale_after_s,
        guided=(view.flags & FLAG_GUIDED) != 0, known=np.ones(len(view.ids), bool), own_heading_rad=own_heading_rad,
        out_of_formation=(view.flags & (FLAG_OUT_OF_FORMATION | FLAG_NO_FIX)) != 0,
        uncertainty_m=np.where(no_fix, view.velocity_mps[:, 0], 0.0),
    )


class Agent:
    def __init__(self, cfg: AgentConfig, session: zenoh.Session | None = None, link_lock: threading.Lock | None = None) -> None:
        self.cfg = cfg
        self._shared_session = session  # several boats in one process share it (fleetctl.onboard.host)
        self._link_lock = link_lock  # ... and the lock of their links (comms.link.SharedReceiver)
        # publish → used by this agent's guidance, per neighbour state (emulated ms; docs/benchmarks.md)
        self.use_latency = LatencyHistogram()
        self.setpoint_latency = LatencyHistogram()  # own position received → setpoint sent (wall ms)
        self._used_seq: dict[int, int] = {}
        m = cfg.mission
        self.mission = m
        self.path = path_for(m)
        self.follow = m.path.kind != "course"
        self.period_s = 1.0 / m.guidance.rate_hz
        # a computer whose clock is δ ahead stamps its states as if its fleet clock's zero were δ
        # earlier (--clock-offset-s simulates it for tests); in real time the clock exchange
        # (comms/clocksync.py) steps it onto the fleet's, fleetctl/ground/readiness.py refuses what it cannot
        self.clock: EmulatedClock = (EmulatedClock if cfg.lockstep else SyncedClock)(cfg.epoch_wall_s - cfg.clock_offset_s, cfg.speedup)
        self.clocksync: ClockSync | None = None
        # the rig watching itself (fleetctl/ground/rig.py): consecutive guidance ticks while the
        # agent steers its boat in the formation, the time they span, the longest gap between two,
        # how many came later than 1.5 periods and how many missed one (fleet time). Not steering
        # (before go, held, taken, aborted, no fix) breaks the chain: those gaps are not the rig's
        self._last_guide_t: float | None = None
        self.tick_gaps = {"ticks": 0, "steered_s": 0.0, "late": 0, "missed": 0, "max_gap_s": 0.0}
        # what the ticks cost (wall s, this thread's CPU s; and of it, the law's decide): the
        # stats file's "tick_cost", for docs/benchmarks.md ("Lockstep": where a step's time goes)
        self.tick_cost = {"ticks": 0, "wall_s": 0.0, "cpu_s": 0.0, "decide_wall_s": 0.0, "decide_cpu_s": 0.0}
        self.phase = "connecting"
        self.t0_s: float | None = None
        self.s: float | None = None  # the own virtual target decided at the fleet time _s_t
        self._s_t: float | None = None
        self.s_dot = 0.0
        self.speed_ref = math.nan
        self.heading_ref = math.nan
        self.heard: tuple[int, ...] = ()
        self._commands: queue.Queue[Command] = queue.Queue()
        self._stop = threading.Event()
        self._resume_phase = "ready"
        self._last_stats_slot = -1
        self._done_seqs: dict[int, Ack] = {}
        self.log = RecentLog(logging.getLogger(f"usvfleet.agent.{cfg.boat}"))  # to stderr as it happens, the last lines for the stats
        self.ap = AutopilotLink(cfg.mavlink, cfg.boat, m.home, signing_key=cfg.signing_key, speedup=cfg.speedup)
        self.link: FleetLink | None = None
        self.fleet_key: bytes | None = None  # set by open(): the config's or the mission's key file
        self.protocol: ProtocolAuth | None = None  # set by open(): commands checked, acks sealed
        # where telemetry goes instead of its own key: a process of several boats sends theirs
        # together (fleetctl.onboard.host.TelemetryGroup)
        self.report_sink: Callable[[bytes], None] | None = None  # each sealed telemetry message
        self._tel_seq = 0
        self._cmd_sub: Any = None
        self._ack_pub: Any = None
        self._tel_pub: Any = None
        # the dead-man (docs/agent.md; fleetctl/onboard/deadman.py): the supervisor's verified heartbeats and its token
        self._sup_sub: Any = None
        self._hb_sub: Any = None
        self.watch: SupervisorWatch | None = None  # set by open()
        self.failsafe_done = False
        self._parent_pid = os.getppid()  # a launched agent exits when its supervisor is gone (_supervisor_gone)
        # who commands the boat (fleetctl/onboard/authority.py): the mode the agent itself set last
        # (None: none yet), why it is out of the formation ("" : it is not), the restarts seen
        self._own_mode: int | None = None
        self.detail = ""
        self._restarts_seen = 0
        self._autopilot_silent = False
        self._fell_behind = False
        self._behind_checked_s = -math.inf
        self.no_fix = False  # no usable fix for NO_FIX_REPORT_S: publishing the last one and its disc
        self._last_fix_speed_mps = 0.0
        self._last_fix: tuple[float, float, float] | None = None  # x, y [m] and fleet time of the last good fix

    # ------------------------------------------------------------------ set-up / tear-down
    def open(self) -> None:
        cfg = self.cfg
        self.fleet_key = cfg.fleet_key or mission_fleet_key(self.mission)
        self.protocol = ProtocolAuth(cfg.command_key or self.fleet_key, cfg.fleet, self.mission.security.fleet_time_window_s)
        self.link = FleetLink(
            cfg.boat, fleet=cfg.fleet, network=self.mission.network, seed=self.mission.seed, clock=self.clock,
            listen=cfg.listen, connect=cfg.connect, mode=cfg.zenoh_mode, zenoh_overrides=cfg.zenoh_overrides, degrade=cfg.degrade,
            fleet_key=self.fleet_key, auth_window_s=self.mission.security.fleet_time_window_s,
            session=self._shared_session, subscribe_states=self._shared_session is None, lock=self._link_lock,
            lockstep=cfg.lockstep,
        )
        session = self.link._session  # one Zenoh session per boat carries both protocols
        if isinstance(self.clock, SyncedClock):  # in lockstep every process has the step's clock
            self.clocksync = ClockSync(session, cfg.fleet, cfg.boat, self.clock, self.fleet_key,
                                       0.5 * self.mission.security.fleet_time_window_s, self.mission.count)
        self._cmd_sub = session.declare_subscriber(cmd_key(cfg.fleet, cfg.boat), self._on_command)
        self._ack_pub = session.declare_publisher(ack_key(cfg.fleet, cfg.boat))
        if self.report_sink is None:  # else the process sends its boats' telemetry together
            self._tel_pub = session.declare_publisher(telemetry_key(cfg.fleet, cfg.boat))
        self.watch = SupervisorWatch(cfg.boat, self.protocol, self.clock, self.mission.failsafe.supervisor_timeout_s)
        self._hb_sub = session.declare_subscriber(heartbeat_key(cfg.fleet, cfg.boat), self.watch.on_heartbeat)
        self._sup_sub = session.liveliness().declare_subscriber(supervisor_key(cfg.fleet), self.watch.on_token, history=True)
        self.log.append(f"{self.clock.now_s():.2f} boat {cfg.boat} up: autopilot {cfg.mavlink}, fleet {cfg.fleet!r}, "
                        f"simulated network model {'on (--degrade)' if cfg.degrade else 'off'}")

    def dead_man(self, wall_s: float) -> None:
        """No verified heartbeat of the supervisor for ``failsafe.supervisor_timeout_s`` (emulated):
        ``failsafe.action``, and disarm if the mission says so; then, for an agent its supervisor
        launched, stop. A supervisor that comes back finds the boat holding: only its own arm and
        go fly it again."""
        if self.watch is None:
            return
        now = self.clock.now_s()
        if self.watch.present(now):
            self.failsafe_done = False
            return
        if not self.failsafe_done:
            silent_s = self.watch.overdue(now, wall_s, self.cfg.speedup)
            if silent_s is None:
                return
            self.lose_supervisor(now, f"for {silent_s:.1f} s")
        else:
            self.lose_supervisor(now, "")

    def lose_supervisor(self, now: float, how: str) -> None:
        """The dead-man's answer, in real time (:meth:`dead_man`) and in lockstep (no step and the
        supervisor's token gone: fleetctl/onboard/lockstep.py): the failsafe once, until the
        supervisor is heard again; then, for an agent its supervisor launched, stop once that
        supervisor is gone (:meth:`_supervisor_gone`)."""
        if not self.failsafe_done:
            self.failsafe_done = True
            self.log.append(f"{now:.2f} supervisor lost {how}: failsafe")
            self.failsafe("supervisor lost")
        if self.cfg.exit_without_supervisor and self._supervisor_gone():
            self.log.append(f"{now:.2f} supervisor gone: exiting")
            self._stop.set()

    def _supervisor_gone(self) -> bool:
        """Whether the supervisor that launched this agent is gone, not merely late: its token
        went after its last heartbeat, it was never heard, or this process's parent is no longer
        the one that started it. A supervisor that is only starved (a busy machine, a stalled
        process, its heartbeats late) keeps its token: its agent stays, its boat in the failsafe
        and its state published, so the neighbours keep avoiding a boat they can see instead of
        one that went silent where it stopped (docs/agent.md, "Dead-man")."""
        assert self.watch is not None
        return self.watch.gone() or self.watch.last_alive_s is None or os.getppid() != self._parent_pid

    def failsafe(self, why: str) -> None:
        """Leave the boat safe: ``failsafe.action`` (LOITER by default, RTL or HOLD: setpoints
        stop), and disarmed if ``failsafe.disarm`` (with HOLD). Only a boat this agent may be
        steering and whose autopilot it hears; bounded (ACK retries)."""
        # what the agent did last decides (the autopilot's heartbeat may not show its HOLD yet)
        steering = self.phase in ("armed", "flying") or (
            self.phase not in ("holding", "disarmed", "yielded", "aborted") and self.ap.armed and self.ap.mode == MODE_GUIDED)
        if not self.autopilot_ok() or not steering:
            return
        self.phase, self.speed_ref = "holding", 0.0
        mode = MODE_OF[self.mission.failsafe.action]
        try:
            self._set_mode(mode)
            # in its telemetry too: the supervisor records why the boat stopped (event `held`)
            self.detail = f"{why}: {mode_name(mode)}"
            self.log.append(f"{self.clock.now_s():.2f} {self.detail}")
            if self.mission.failsafe.disarm:
                self.ap.arm(False)
                self.phase = "disarmed"
                self.log.append(f"{self.clock.now_s():.2f} {why}: disarmed")
        except CommandFailed as exc:
            self.log.append(f"{self.clock.now_s():.2f} {why}: {exc}")

    def close(self) -> None:
        if self.clocksync is not None:
            self.clocksync.close()
        for ent in (self._sup_sub, self._hb_sub, self._cmd_sub, self._ack_pub, self._tel_pub):
            if ent is not None:
                try:
                    ent.undeclare()
                except Exception:  # noqa: BLE001 - closing goes on
                    pass
        if self.link is not None:
            self.link.close()
        self.ap.close()

    def stop(self) -> None:
        self._stop.set()

    def _on_command(self, sample: zenoh.Sample) -> None:
        assert self.protocol is not None
        # MAC, time window and order before anything is queued: a stranger's quit never acts
        c, why = self.protocol.open_command(self.cfg.boat, sample.payload.to_bytes(), self.clock.now_s())
        if c is not None:
            self._commands.put(c)
        elif sum(self.protocol.rejected.values()) <= 20:  # the first few in the log; all counted in the stats
            self.log.append(f"{self.clock.now_s():.2f} command refused: {why}")

    # ------------------------------------------------------------------ the loop
    def run(self) -> None:
        if self.cfg.lockstep:  # the supervisor's steps are the clock
            from fleetctl.onboard.lockstep import lockstep_loop

            lockstep_loop([self], self._stop, self.link._session if self.link is not None else None)
            return
        tick_loop([self], self._stop)  # one loop serves one agent or a process of them

    @property
    def speedup(self) -> float:
        return self.cfg.speedup

    def stopped(self) -> bool:
        """Told to stop (a quit command, the dead-man's exit, a signal)."""
        return self._stop.is_set()

    def autopilot_ok(self) -> bool:
        own = self.ap.own
        if own is None:
            return False
        age = (timebase.wall_s() - own.received_wall_s) * self.cfg.speedup
        # a position the autopilot's EKF does not trust (fix lost) is neither published nor steered on
        return age < AUTOPILOT_STALE_S and self.ap.autopilot_age_wall_s() * self.cfg.speedup < 3.0 and self.ap.position_healthy

    def tick(self) -> None:
        wall, cpu = time.perf_counter(), time.thread_time()
        try:
            self._tick()
        finally:
            c = self.tick_cost
            c["ticks"] += 1
            c["wall_s"] += time.perf_counter() - wall
            c["cpu_s"] += time.thread_time() - cpu

    def _tick(self) -> None:
        ap, link = self.ap, self.link
        assert link is not None
        ap.pump()
        ap.heartbeat(1.0 / self.cfg.speedup)  # 1 Hz emulated
        for ev in link.poll():
            self.log.append(f"{ev.t_s:.2f} {ev.kind} {ev.vehicle_id}")
        while not self._commands.empty() and not self._stop.is_set():
            self._handle(self._commands.get_nowait())
        self.dead_man(timebase.wall_s())
        if self.clocksync is not None:
            self.clocksync.tick()  # may step the clock onto the fleet's: before now is read
        now = self.clock.now_s()
        ok = self.autopilot_ok()
        if self.phase == "connecting" and ok:
            self._ready()
        self._check_authority(now)
        if ap.autopilot_age_wall_s() * self.cfg.speedup >= 3.0:
            self._autopilot_silent = True  # no heartbeat: one that comes back has restarted
        # a boat out of the formation is not steered anyway: it keeps its phase (and its no-fix flag)
        if not ok and self.phase not in ("connecting", "yielded", "aborted"):
            if self.phase != "lost_autopilot":
                self.log.append(f"{now:.2f} autopilot lost")
                self._resume_phase = self.phase
            self.phase = "lost_autopilot"
        elif ok and self.phase == "lost_autopilot":
            self.phase = self._resume_phase
            self.log.append(f"{now:.2f} autopilot back")
        # the lattice law remembers boats it no longer hears (eq. L3): the view keeps them that long
        memory = self.mission.swarm.memory_s if self.mission.swarm.law == "lattice" else None
        view = link.neighbour_view(memory)
        # the supervisor's go carries a mission start a little ahead, so that every boat
        # starts at the same instant of the fleet clock rather than when the command arrives
        flying = self.phase == "flying" and (self.t0_s is None or now >= self.t0_s)
        s_now = self._s_now(now)
        if ok:
            own = ap.own
            assert own is not None
            self._last_fix = (own.x_m, own.y_m, now)
            self._last_fix_speed_mps = math.hypot(own.vn_mps, own.ve_mps)
            self.no_fix = False
            flags = (FLAG_ARMED if ap.armed else 0) | (FLAG_GUIDED if flying and ap.mode == MODE_GUIDED and not self._fell_behind else 0)
            if s_now is not None and s_now >= self.path.length_m:
                flags |= FLAG_PATH_DONE
            if authority.out_of_formation(self.phase, self._fell_behind, self.detail):
                flags |= FLAG_OUT_OF_FORMATION  # its real state: the neighbours avoid it where it is
            link.publish_if_due(
                x_m=own.x_m, y_m=own.y_m, vn_mps=own.vn_mps, ve_mps=own.ve_mps, heading_rad=own.heading_rad,
                s_m=s_now if s_now is not None else 0.0, s_dot_mps=self.s_dot, flags=flags, t_s=now,
            )
        elif self._last_fix is not None and self.phase != "connecting" and ap.autopilot_age_wall_s() * self.cfg.speedup < 3.0:
            # degraded, not silent: no usable fix, the autopilot alive: the last fix, and the disc
            # the boat may be in by now (its top speed over the fix's age) where the velocity goes
            x, y, t_fix = self._last_fix
            # reported (telemetry, an event) once the fix has been gone a while, not for a late packet
            self.no_fix = now - t_fix >= NO_FIX_REPORT_S
            r = uncertainty_m(now - t_fix, self._no_fix_speed_mps())
            link.publish_if_due(
                x_m=x, y_m=y, vn_mps=r, ve_mps=0.0, heading_rad=ap.own.heading_rad if ap.own else 0.0,
                s_m=s_now if s_now is not None else 0.0, s_dot_mps=0.0,
                flags=FLAG_NO_FIX | FLAG_OUT_OF_FORMATION | (FLAG_ARMED if ap.armed else 0), t_s=now,
            )
        if flying and ok:
            self._guide(now, view, s_now)
        else:
            self._last_guide_t = None  # a gap while not steering is not the rig's
            self.heard = self._fresh_ids(view)
        self._report(now)

    def _s_now(self, now: float) -> float | None:
        """The own target at fleet time ``now``: while flying, the last tick's s advanced by its ṡ
        over the measured time since (fleetctl.guidance.decision.own_target: a late or skipped
        tick loses nothing); otherwise it stays where the last tick left it. None before any."""
        if self.s is None or self._s_t is None or self.phase != "flying":
            return self.s
        return float(own_target(np.asarray(self.s), np.asarray(self.s_dot), now - self._s_t, self.path.length_m))

    def _no_fix_speed_mps(self) -> float:
        """How fast a boat without a fix may be moving away from its last one: its top speed while
        its autopilot may drive it; in HOLD or disarmed (motors at zero: Rover's EKF failsafe
        ends there) it only coasts down from its speed at the loss, and drifts with the
        mission's current."""
        ap = self.ap
        if ap.armed and ap.mode != MODE_HOLD:
            return self.mission.boat(self.cfg.boat).max_speed_mps
        return self._last_fix_speed_mps + self.mission.disturbance.current.speed_mps

    def _fresh_ids(self, view: NeighbourView) -> tuple[int, ...]:
        """The neighbours heard lately (not the remembered ones)."""
        return tuple(view.ids[view.age_s <= self.mission.network.stale_after_s].tolist())

    def _guide(self, now: float, view: NeighbourView, s_now: float | None) -> None:
        ap = self.ap
        own = ap.own
        assert own is not None
        if self.mission.area is not None and self._area_breach(own.x_m, own.y_m, now):
            self._last_guide_t = None  # not steered from here: its gaps are not the rig's
            return
        if authority.taken_over(ap.armed, ap.mode):
            # never taken back: _check_authority has yielded (docs/agent.md); and the gap until a
            # rejoin is the pilot's, not the rig's
            self._last_guide_t = None
            return
        wall = timebase.wall_s()
        own_age = (wall - own.received_wall_s) * self.cfg.speedup
        self._note_first_use(view, wall)
        self.heard = self._fresh_ids(view)
        # the one per-tick decision, shared with the decentralised batch simulator
        wall_d, cpu_d = time.perf_counter(), time.thread_time()
        d = decide(
            own_view(
                (own.x_m, own.y_m), (own.vn_mps, own.ve_mps), own_age, view, self.mission.network.stale_after_s,
                own.heading_rad,
            ),
            np.asarray(math.nan if s_now is None else s_now), self.path, self.mission.swarm, self.mission.guidance,
            period_s=self.period_s, follow=self.follow,
        )
        self.tick_cost["decide_wall_s"] += time.perf_counter() - wall_d
        self.tick_cost["decide_cpu_s"] += time.thread_time() - cpu_d
        self.speed_ref = float(d.speed_mps)
        self.heading_ref = float(d.heading_rad)
        ap.send_speed_heading(self.speed_ref, self.heading_ref, own.time_boot_ms)
        self.setpoint_latency.add((timebase.wall_s() - own.received_wall_s) * 1000.0)  # 0 in lockstep: the clock stands still
        self.s_dot = float(d.s_dot_mps)
        self.s, self._s_t = float(d.s_m), now  # advanced from here by the time to the next tick
        if self._last_guide_t is not None:
            gap, g = now - self._last_guide_t, self.tick_gaps
            g["ticks"] += 1
            g["steered_s"] = round(g["steered_s"] + gap, 4)
            g["late"] += gap > 1.5 * self.period_s
            g["missed"] += gap > 1.9 * self.period_s  # a whole tick missed (0.1 of a period for jitter)
            g["max_gap_s"] = max(g["max_gap_s"], round(gap, 4))
        self._last_guide_t = now
        self._check_behind(now, own.x_m, own.y_m)

    def _check_behind(self, now: float, x_m: float, y_m: float) -> None:
        """A boat whose along-path position lags the shared target by more than
        ``failsafe.fell_behind_m`` leaves the formation (flag, event): the fleet's centroid and
        target no longer wait for it; it keeps steering and comes back at half the bound."""
        if self.s is None or not self.follow or now - self._behind_checked_s < BEHIND_CHECK_S:
            return
        self._behind_checked_s = now
        lag = self.s - float(self.path.closest_s(np.array([[x_m, y_m]]))[0])
        bound = self.mission.failsafe.fell_behind_m
        if not self._fell_behind and lag > bound:
            self._fell_behind = True
            self.detail = f"fell behind: {lag:.1f} m behind the fleet's target (bound {bound:g} m)"
            self.log.append(f"{now:.2f} {self.detail}")
        elif self._fell_behind and lag < 0.5 * bound:
            self._fell_behind = False
            self.detail = ""
            self.log.append(f"{now:.2f} caught up with the fleet's target")

    def _set_mode(self, mode: int) -> None:
        """A mode the agent itself asks for (remembered: a boat still in it was not taken)."""
        self.ap.set_mode(mode)
        self._own_mode = mode

    def _check_authority(self, now: float) -> None:
        """Yield (fleetctl/onboard/authority.py): a boat the agent steers or armed that is no longer armed
        in GUIDED, or whose autopilot restarted, was taken by somebody above the agent: stop
        steering it at once and never take it back. Only on a fresh heartbeat of a live autopilot."""
        ap = self.ap
        # restarted: its boot clock went back, it is initialising, or it was silent and is back disarmed
        restarted = ap.restarts > self._restarts_seen or ap.mode == MODE_INITIALISING or (self._autopilot_silent and not ap.armed)
        if self.phase not in ("armed", "flying", "lost_autopilot") or ap.autopilot_age_wall_s() * self.cfg.speedup > 1.5:
            if self.phase not in ("armed", "flying", "lost_autopilot"):
                self._restarts_seen, self._autopilot_silent = ap.restarts, False
            return
        if self.phase == "lost_autopilot" and self._resume_phase not in ("armed", "flying"):
            return
        if not authority.taken_over(ap.armed, ap.mode):
            self._restarts_seen, self._autopilot_silent = ap.restarts, False
            return
        self._restarts_seen, self._autopilot_silent = ap.restarts, False
        texts = ap.recent_text(timebase.wall_s() - 3.0 / self.cfg.speedup)
        self.detail = authority.yield_detail(ap.armed, ap.mode, texts, restarted)
        self.phase = self._resume_phase = "yielded"
        self.speed_ref = math.nan
        self._own_mode = None
        self.log.append(f"{now:.2f} yielded: {self.detail}")

    def _area_breach(self, x_m: float, y_m: float, now: float) -> bool:
        """Off the operating area, or the autopilot's fence says so: the failsafe (HOLD), kept
        (the agent does not take the boat back into GUIDED; docs/operating-area.md)."""
        fence = self.ap.mode != MODE_GUIDED and any(t.startswith("Fence breached") for t in self.ap.statustext[-3:])
        area = self.mission.area
        if area is None or not (fence or bool(breached(np.array([x_m, y_m]), area))):
            return False
        self.log.append(f"{now:.2f} area_breach at ({x_m:.1f}, {y_m:.1f}) m{' (the autopilot fence)' if fence else ''}")
        self.failsafe("area breach")
        return True

    def _note_first_use(self, view: NeighbourView, wall_s: float) -> None:
        """Publish → use latency of every neighbour state used for the first time (emulated ms)."""
        last = self._used_seq
        for vid, seq, sent in zip(view.ids.tolist(), view.seq.tolist(), view.wall_s.tolist()):
            if last.get(vid) != seq:
                last[vid] = seq
                self.use_latency.add(max(0.0, wall_s - sent) * 1000.0 * self.cfg.speedup)

    def _ready(self) -> None:
        self.phase = "ready"
        # GLOBAL_POSITION_INT at the guidance rate: the tick follows each position
        # (fleetctl.onboard.loop), so the setpoint answers a fresh position (its age:
        # docs/benchmarks.md, "The latency budget"). The swarm law is stiff near equilibrium and own-position age shows as formation jitter; when
        # ticks ran on their own period, 2× the rate halved it, but with position-driven ticks 2×
        # only doubles the messages (exp2 at --speedup 5: speed-reference std 0.030 m/s at 2×,
        # 0.028 at 1×; docs/agent.md). A real Rover's SR rates are lower by default: this asks
        # for what the agent needs.
        try:
            self.ap.set_message_interval(MSG_GLOBAL_POSITION_INT, self.mission.guidance.rate_hz)
            # streams the agent never reads carry nothing new for it: off on its link only (a
            # ground station's endpoint keeps its own rates)
            for msg_id in UNREAD_STREAMS:
                self.ap.stop_stream(msg_id)
            # the EKF's health: its position is used only while the EKF trusts it (fix lost → not)
            self.ap.set_message_interval(MSG_EKF_STATUS_REPORT, 1.0)
        except CommandFailed as exc:
            self.log.append(str(exc))
        if self.mission.area is not None:  # the autopilot holds the area too (fleetctl/onboard/fence_upload.py)
            from fleetctl.onboard.fence_upload import upload_fence

            try:
                self.log.append(f"{self.clock.now_s():.2f} fence uploaded: {upload_fence(self.ap, self.mission.area)} items, FENCE_ACTION HOLD")
            except CommandFailed as exc:
                self.log.append(str(exc))

    def _handle(self, c: Command) -> None:
        if c.seq in self._done_seqs:  # a retry of a command already done: answer again
            self._publish_ack(self._done_seqs[c.seq])
            return
        ok, detail = True, ""
        try:
            if c.verb in ("arm", "hold", "disarm", "abort", "rejoin") and self.phase in ("connecting", "lost_autopilot"):
                raise CommandFailed(f"boat {self.cfg.boat}: no autopilot heard")
            if c.verb in ("hold", "disarm") and self.phase in ("yielded", "aborted"):
                # the landing's HOLD never overrides the pilot's, the autopilot's or the abort's mode
                raise CommandFailed(f"boat {self.cfg.boat}: {self.phase} ({self.detail}): its mode is not the supervisor's")
            if c.verb in ("arm", "go") and self.phase in ("yielded", "aborted"):
                # a restarted supervisor or a late retry never takes a boat back: only rejoin does
                raise CommandFailed(f"boat {self.cfg.boat}: {self.phase} ({self.detail}); only a rejoin flies it again")
            if c.verb == "abort":
                detail = self._abort(c.action or "hold")
            elif c.verb == "rejoin":
                detail = self._rejoin()
            elif c.verb == "arm":
                self._set_mode(MODE_GUIDED)
                self.ap.arm(True)
                if self.phase != "flying":
                    self.phase = "armed"
            elif c.verb == "go":
                if c.t0_s is None:
                    raise CommandFailed("go needs t0_s")
                self.t0_s = c.t0_s
                if self.link is not None:
                    self.link.t0_s = c.t0_s
                self.phase = "flying"
            elif c.verb == "hold":
                self.phase = "holding"
                self.speed_ref = 0.0
                self._set_mode(MODE_OF.get(c.action or "hold", MODE_HOLD))  # the end of a mission: failsafe.end_action
            elif c.verb == "disarm":
                self.ap.arm(False)
                self.phase = "disarmed"
            elif c.verb == "quit":
                self._stop.set()
        except CommandFailed as exc:
            ok, detail = False, str(exc)
        ack = Ack(seq=c.seq, verb=c.verb, ok=ok, detail=detail)
        if ok:
            self._done_seqs[c.seq] = ack
        self._publish_ack(ack)

    def _abort(self, action: str) -> str:
        """The operator's abort: RTL, LOITER or HOLD (or HOLD and disarm), never taken back. A
        boat its pilot or autopilot took is left to them (they outrank the operator's abort)."""
        if self.phase == "yielded":
            raise CommandFailed(f"boat {self.cfg.boat}: left to its pilot / autopilot ({self.detail})")
        self.phase, self.speed_ref = "aborted", 0.0
        self.detail = f"aborted by the operator: {action}"
        self._set_mode(MODE_OF.get(action, MODE_HOLD))
        if action == "disarm":
            self.ap.arm(False)
        self.log.append(f"{self.clock.now_s():.2f} {self.detail}")
        return f"{mode_name(self.ap.mode)}{'' if self.ap.armed else ' disarmed'}"

    def _rejoin(self) -> str:
        """The operator's rejoin of a yielded or aborted boat: refused while it is disarmed or
        in a mode its pilot or autopilot chose (fleetctl/onboard/authority.py); else GUIDED, and it flies
        with the fleet's t0, adopting the fleet's target (the median of its neighbours')."""
        if self.phase not in ("yielded", "aborted"):
            return f"already {self.phase}"
        why = authority.rejoin_refusal(self.cfg.boat, self.ap.armed, self.ap.mode, self._own_mode)
        if why is not None:
            raise CommandFailed(why)
        if self.ap.mode != MODE_GUIDED:
            self._set_mode(MODE_GUIDED)
        self._own_mode = MODE_GUIDED
        self.phase, self.detail, self.s = ("flying" if self.t0_s is not None else "armed"), "", None
        self.log.append(f"{self.clock.now_s():.2f} rejoined by the operator")
        return "GUIDED"

    def _publish_ack(self, ack: Ack) -> None:
        if self._ack_pub is not None and self.protocol is not None:
            # stamped and sealed at each send: a repeated ack is as fresh as a first one
            self._ack_pub.put(self.protocol.seal_ack(self.cfg.boat, replace(ack, t_s=self.clock.now_s())))

    def _report(self, now: float) -> None:
        own = self.ap.own
        link_stats: dict[str, Any] = {}
        every_s = LINK_STATS_EVERY_S * max(1.0, self.mission.count / LINK_STATS_BOATS)
        # each boat in its own slot of the period: the boats of one process do not all copy
        # their statistics (n links each) in the same tick
        slot = math.floor(now / every_s + (self.cfg.boat % LINK_STATS_BOATS) / LINK_STATS_BOATS)
        if slot != self._last_stats_slot and self.link is not None:
            self._last_stats_slot = slot
            link_stats = self.link.stats_dict()
            if self.clocksync is not None:
                link_stats["clock"] = self.clocksync.report()
            link_stats["ticks"] = dict(self.tick_gaps)
        age = math.inf if own is None else (timebase.wall_s() - own.received_wall_s) * self.cfg.speedup
        t = Telemetry(
            vehicle_id=self.cfg.boat, t_s=now, phase=self.phase,
            x_m=own.x_m if own else math.nan, y_m=own.y_m if own else math.nan,
            vn_mps=own.vn_mps if own else math.nan, ve_mps=own.ve_mps if own else math.nan,
            heading_rad=own.heading_rad if own else math.nan,
            speed_ref_mps=self.speed_ref, heading_ref_rad=self.heading_ref,
            s_m=s if (s := self._s_now(now)) is not None else math.nan, s_dot_mps=self.s_dot, heard=self.heard,
            armed=self.ap.reported_armed, mode=self.ap.reported_mode,  # what its autopilot's HEARTBEAT says
            setpoints_sent=self.ap.setpoints_sent,
            autopilot_age_s=age, link=link_stats, detail=self.detail, no_fix=self.no_fix, seq=self._tel_seq,
        )
        self._tel_seq += 1
        if self.protocol is None:
            return
        buf = self.protocol.seal_telemetry(self.cfg.boat, t)  # the supervisor records only what it can open (docs/security.md)
        if self.report_sink is not None:
            self.report_sink(buf)
        elif self._tel_pub is not None:
            self._tel_pub.put(buf)


def run_agent(cfg: AgentConfig, stats_file: FsPath | None = None) -> int:
    """Run an agent until SIGINT/SIGTERM or a ``quit`` command; always closes cleanly."""
    agent = Agent(cfg)

    def _signal(*_: object) -> None:
        agent.stop()

    signal.signal(signal.SIGTERM, _signal)
    signal.signal(signal.SIGINT, _signal)
    try:
        agent.open()
        print(f"AGENT {cfg.boat} READY", flush=True)
        agent.run()
    finally:
        agent.failsafe("agent stopping")  # never leave a boat steering towards the last setpoint
        if stats_file is not None and agent.link is not None:
            write_agent_stats(agent, stats_file)
        agent.close()
    return 0


def write_agent_stats(agent: Agent, stats_file: FsPath) -> None:
    """The agent's stats file (atomic): setpoints, its log, its link's statistics and its two
    latency histograms (``use_latency``: neighbour state published → used, emulated ms;
    ``setpoint_latency``: own position received → setpoint sent, wall ms)."""
    assert agent.link is not None
    doc = {
        "vehicle_id": agent.cfg.boat, "setpoints_sent": agent.ap.setpoints_sent, "log": agent.log.lines(), **agent.link.stats_dict(),
        "use_latency": agent.use_latency.to_dict(), "setpoint_latency": agent.setpoint_latency.to_dict(),
        "commands_rejected": dict(agent.protocol.rejected) if agent.protocol is not None else {},
        "heartbeats_rejected": dict(agent.protocol.heartbeats_rejected) if agent.protocol is not None else {},
        **({"clock": agent.clocksync.report()} if agent.clocksync is not None else {}), "ticks": dict(agent.tick_gaps),
        "tick_cost": {k: round(v, 4) if isinstance(v, float) else v for k, v in agent.tick_cost.items()},
        "cpu_s": round(time.process_time(), 3),  # the process's (its boats share it when it has several)
    }
    write_json_atomic(stats_file, doc)

