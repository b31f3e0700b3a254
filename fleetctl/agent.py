"""One boat's guidance agent: the process on its onboard computer (docs/agent.md).

Every guidance tick (``guidance.rate_hz``, emulated) it
1. reads its autopilot (own position and velocity from GLOBAL_POSITION_INT, mode, armed);
2. publishes its state to the fleet over Zenoh (comms.link) and reads the neighbours it hears,
   each extrapolated by its velocity over its age (latency is measured, not assumed away);
3. reconciles the fleet's shared virtual target (below) and, when flying, runs the one law of
   fleetctl.guidance on its own view of the fleet: the swarm term over the neighbours it hears,
   the centroid of itself and them, the target's eqs 24/27, eqs 28–29;
4. sends the speed + heading setpoint (SET_POSITION_TARGET_LOCAL_NED, type_mask 2535);
5. reports its telemetry to the supervisor (fleetctl.fleet_protocol).

The shared virtual target: every agent integrates its own ṡ, and every tick replaces its s by
the mean of its own value and its flying neighbours' values, each advanced by that neighbour's
ṡ over the message's age. With every boat heard this keeps all agents on one s; a boat that
hears nobody follows the path on its own; groups split by a partition drift apart and average
back when it heals; an agent that (re)joins adopts the median of its neighbours' values at once.
"""

from __future__ import annotations

import math
import queue
import signal
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path as FsPath
from typing import Any, Callable

import numpy as np
import zenoh

from comms.degradation import LatencyHistogram
from comms.link import EmulatedClock, FleetLink, NeighbourView
from comms.payload import FLAG_ARMED, FLAG_GUIDED, FLAG_PATH_DONE
from fleetctl.autopilot_link import MODE_GUIDED, MODE_HOLD, MSG_EKF_STATUS_REPORT, MSG_GLOBAL_POSITION_INT, AutopilotLink, CommandFailed
from fleetctl.fleet_protocol import Ack, Command, ProtocolAuth, Telemetry, ack_key, cmd_key, supervisor_key, telemetry_key
from fleetctl.keys import mission_fleet_key
from fleetctl.guidance.decision import View, decide
from fleetctl.guidance.paths import path_for
from missionfile import Mission

# ATTITUDE, GPS_RAW_INT, LOCAL_POSITION_NED, VFR_HUD, SYS_STATUS, MISSION_CURRENT: not read by the agent
UNREAD_STREAMS = (30, 24, 32, 74, 1, 42)
AUTOPILOT_STALE_S = 1.5  # emulated: an own position older than this is not steered on
# how often (emulated s) the link statistics ride along the telemetry: every 2 s up to 8 boats,
# every 2 s × n / 8 above (they grow with n: ≈ 7 ms and 120 kB of JSON for 63 links, so every
# 16 s at n = 64); the agents' stats files have the final ones
LINK_STATS_EVERY_S = 2.0
LINK_STATS_BOATS = 8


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
    command_key: bytes | None = None
    degrade: bool = True  # apply the mission's network model on receipt (off on real radios)
    exit_without_supervisor: bool = False  # launched by a supervisor: after the dead-man's HOLD, exit too
    clock_offset_s: float = 0.0  # testing only: this computer's clock runs this far ahead [wall s] (--clock-offset-s)


# wall: a supervisor never heard at all (an agent started before it, or it died while the agent
# was starting) is waited for this long before the dead-man acts, as long as the fleet's start
NEVER_SEEN_GRACE_WALL_S = 30.0


def own_view(
    own_position_m: tuple[float, float], own_velocity_mps: tuple[float, float], own_age_s: float, view: NeighbourView,
    stale_after_s: float = math.inf, own_heading_rad: float | None = None,
) -> View:
    """The agent's view for the shared per-tick decision (fleetctl.guidance.decision): itself and
    every neighbour of ``view``; those older than ``stale_after_s`` are known but not heard (the
    lattice law's remembered obstacles, eq. L3)."""
    return View(
        own_position_m=np.asarray(own_position_m, float), own_velocity_mps=np.asarray(own_velocity_mps, float),
        own_age_s=np.asarray(own_age_s, float), position_m=view.position_m, velocity_mps=view.velocity_mps,
        age_s=view.age_s, s_m=view.s_m, s_dot_mps=view.s_dot_mps, heard=view.age_s <= stale_after_s,
        guided=(view.flags & FLAG_GUIDED) != 0, known=np.ones(len(view.ids), bool), own_heading_rad=own_heading_rad,
    )


class Agent:
    def __init__(self, cfg: AgentConfig, session: zenoh.Session | None = None, link_lock: threading.Lock | None = None) -> None:
        self.cfg = cfg
        self._shared_session = session  # several boats in one process share it (fleetctl.agent_host)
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
        # earlier (--clock-offset-s simulates it for tests; fleetctl/readiness.py catches it)
        self.clock = EmulatedClock(cfg.epoch_wall_s - cfg.clock_offset_s, cfg.speedup)
        self.phase = "connecting"
        self.t0_s: float | None = None
        self.s: float | None = None
        self.s_dot = 0.0
        self.speed_ref = math.nan
        self.heading_ref = math.nan
        self.heard: tuple[int, ...] = ()
        self._commands: queue.Queue[Command] = queue.Queue()
        self._stop = threading.Event()
        self._last_rearm_s = -math.inf
        self._resume_phase = "ready"
        self._last_stats_slot = -1
        self._done_seqs: dict[int, Ack] = {}
        self.log: list[str] = []
        self.ap = AutopilotLink(cfg.mavlink, cfg.boat, m.home, signing_key=cfg.signing_key, speedup=cfg.speedup)
        self.link: FleetLink | None = None
        self.fleet_key: bytes | None = None  # set by open(): the config's or the mission's key file
        self.protocol: ProtocolAuth | None = None  # set by open(): commands checked, acks sealed
        # where telemetry goes instead of its own key: a process of several boats sends theirs
        # together (fleetctl.agent_host.TelemetryGroup)
        self.report_sink: Callable[[Telemetry], None] | None = None
        self._cmd_sub: Any = None
        self._ack_pub: Any = None
        self._tel_pub: Any = None
        # the dead-man (docs/agent.md): the supervisor's liveliness token, seen or not
        self._sup_sub: Any = None
        self._supervisor_present = False
        self._supervisor_seen_wall: float | None = None
        self._started_wall = time.time()
        self.failsafe_done = False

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
        )
        session = self.link._session  # one Zenoh session per boat carries both protocols
        self._cmd_sub = session.declare_subscriber(cmd_key(cfg.fleet, cfg.boat), self._on_command)
        self._ack_pub = session.declare_publisher(ack_key(cfg.fleet, cfg.boat))
        if self.report_sink is None:  # else the process sends its boats' telemetry together
            self._tel_pub = session.declare_publisher(telemetry_key(cfg.fleet, cfg.boat))
        self._sup_sub = session.liveliness().declare_subscriber(supervisor_key(cfg.fleet), self._on_supervisor, history=True)

    def _on_supervisor(self, sample: zenoh.Sample) -> None:
        self._supervisor_present = sample.kind == zenoh.SampleKind.PUT
        if self._supervisor_present:
            self._supervisor_seen_wall = time.time()

    def dead_man(self, wall_s: float) -> None:
        """No supervisor for ``failsafe.supervisor_timeout_s`` (emulated): HOLD, and disarm if the
        mission says so; then, for an agent its supervisor launched, stop. A supervisor that comes
        back finds the boat holding: only its own arm and go fly it again."""
        if self._supervisor_present:
            self._supervisor_seen_wall = wall_s
            self.failsafe_done = False
            return
        if self.failsafe_done:
            return
        seen = self._supervisor_seen_wall
        wait_s = self.mission.failsafe.supervisor_timeout_s / self.cfg.speedup
        if seen is None:
            seen, wait_s = self._started_wall, max(wait_s, NEVER_SEEN_GRACE_WALL_S)
        if wall_s - seen < wait_s:
            return
        self.failsafe_done = True
        self.log.append(f"{self.clock.now_s():.2f} supervisor lost for {(wall_s - seen) * self.cfg.speedup:.1f} s: failsafe")
        self.failsafe("supervisor lost")
        if self.cfg.exit_without_supervisor:
            self._stop.set()

    def failsafe(self, why: str) -> None:
        """Leave the boat safe: HOLD (setpoints stop), and disarmed if ``failsafe.disarm``. Only
        a boat this agent may be steering and whose autopilot it hears; bounded (ACK retries)."""
        # what the agent did last decides (the autopilot's heartbeat may not show its HOLD yet)
        steering = self.phase in ("armed", "flying") or (self.phase not in ("holding", "disarmed") and self.ap.armed and self.ap.mode == MODE_GUIDED)
        if not self.autopilot_ok() or not steering:
            return
        self.phase, self.speed_ref = "holding", 0.0
        try:
            self.ap.set_mode(MODE_HOLD)
            self.log.append(f"{self.clock.now_s():.2f} {why}: HOLD")
            if self.mission.failsafe.disarm:
                self.ap.arm(False)
                self.phase = "disarmed"
                self.log.append(f"{self.clock.now_s():.2f} {why}: disarmed")
        except CommandFailed as exc:
            self.log.append(f"{self.clock.now_s():.2f} {why}: {exc}")

    def close(self) -> None:
        for ent in (self._sup_sub, self._cmd_sub, self._ack_pub, self._tel_pub):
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
        from fleetctl.agent_host import tick_loop  # one loop serves one agent or a process of them

        tick_loop([self], self._stop)

    def autopilot_ok(self) -> bool:
        own = self.ap.own
        if own is None:
            return False
        age = (time.time() - own.received_wall_s) * self.cfg.speedup
        # a position the autopilot's EKF does not trust (fix lost) is neither published nor steered on
        return age < AUTOPILOT_STALE_S and self.ap.autopilot_age_wall_s() * self.cfg.speedup < 3.0 and self.ap.position_healthy

    def tick(self) -> None:
        ap, link = self.ap, self.link
        assert link is not None
        ap.pump()
        ap.heartbeat(1.0 / self.cfg.speedup)  # 1 Hz emulated
        for ev in link.poll():
            self.log.append(f"{ev.t_s:.2f} {ev.kind} {ev.vehicle_id}")
        while not self._commands.empty() and not self._stop.is_set():
            self._handle(self._commands.get_nowait())
        self.dead_man(time.time())
        now = self.clock.now_s()
        ok = self.autopilot_ok()
        if self.phase == "connecting" and ok:
            self._ready()
        if not ok and self.phase not in ("connecting",):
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
        if ok:
            own = ap.own
            assert own is not None
            flags = (FLAG_ARMED if ap.armed else 0) | (FLAG_GUIDED if flying and ap.mode == MODE_GUIDED else 0)
            if self.s is not None and self.s >= self.path.length_m:
                flags |= FLAG_PATH_DONE
            link.publish_if_due(
                x_m=own.x_m, y_m=own.y_m, vn_mps=own.vn_mps, ve_mps=own.ve_mps, heading_rad=own.heading_rad,
                s_m=self.s if self.s is not None else 0.0, s_dot_mps=self.s_dot, flags=flags, t_s=now,
            )
        if flying and ok:
            self._guide(now, view)
        else:
            self.heard = self._fresh_ids(view)
        self._report(now)

    def _fresh_ids(self, view: NeighbourView) -> tuple[int, ...]:
        """The neighbours heard lately (not the remembered ones)."""
        return tuple(view.ids[view.age_s <= self.mission.network.stale_after_s].tolist())

    def _guide(self, now: float, view: NeighbourView) -> None:
        ap = self.ap
        own = ap.own
        assert own is not None
        if self.mission.area is not None and self._area_breach(own.x_m, own.y_m, now):
            return
        if not (ap.armed and ap.mode == MODE_GUIDED):
            # the autopilot came back (restarted) or someone changed its mode: take it back,
            # at most every 2 s emulated so that a refusing autopilot is not flooded
            if now - self._last_rearm_s > 2.0:
                self._last_rearm_s = now
                try:
                    ap.set_mode(MODE_GUIDED)
                    ap.arm(True)
                    self.log.append(f"{now:.2f} re-armed in GUIDED")
                except CommandFailed as exc:
                    self.log.append(f"{now:.2f} {exc}")
            return
        wall = time.time()
        own_age = (wall - own.received_wall_s) * self.cfg.speedup
        self._note_first_use(view, wall)
        self.heard = self._fresh_ids(view)
        # the one per-tick decision, shared with the decentralised batch simulator
        d = decide(
            own_view(
                (own.x_m, own.y_m), (own.vn_mps, own.ve_mps), own_age, view, self.mission.network.stale_after_s,
                own.heading_rad,
            ),
            np.asarray(math.nan if self.s is None else self.s), self.path, self.mission.swarm, self.mission.guidance,
            period_s=self.period_s, follow=self.follow,
        )
        self.speed_ref = float(d.speed_mps)
        self.heading_ref = float(d.heading_rad)
        ap.send_speed_heading(self.speed_ref, self.heading_ref, own.time_boot_ms)
        self.setpoint_latency.add((time.time() - own.received_wall_s) * 1000.0)
        self.s_dot = float(d.s_dot_mps)
        self.s = float(d.s_next_m)

    def _area_breach(self, x_m: float, y_m: float, now: float) -> bool:
        """Off the operating area, or the autopilot's fence says so: the failsafe (HOLD), kept
        (the agent does not take the boat back into GUIDED; docs/operating-area.md)."""
        from fleetctl.guidance.area import breached

        fence = self.ap.mode != MODE_GUIDED and any(t.startswith("Fence breached") for t in self.ap.statustext[-3:])
        if not (fence or bool(breached(np.array([x_m, y_m]), self.mission.area))):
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
        # (fleetctl.agent_host), so the setpoint answers a position ≈ 1 ms old. The swarm law is
        # stiff (≈ 4 1/s near equilibrium) and own-position age shows as formation jitter; when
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
        if self.mission.area is not None:  # the autopilot holds the area too (fleetctl/fence_upload.py)
            from fleetctl.fence_upload import upload_fence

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
            if c.verb in ("arm", "hold", "disarm") and self.phase in ("connecting", "lost_autopilot"):
                raise CommandFailed(f"boat {self.cfg.boat}: no autopilot heard")
            if c.verb == "arm":
                self.ap.set_mode(MODE_GUIDED)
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
                self.ap.set_mode(MODE_HOLD)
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
        age = math.inf if own is None else (time.time() - own.received_wall_s) * self.cfg.speedup
        t = Telemetry(
            vehicle_id=self.cfg.boat, t_s=now, phase=self.phase,
            x_m=own.x_m if own else math.nan, y_m=own.y_m if own else math.nan,
            vn_mps=own.vn_mps if own else math.nan, ve_mps=own.ve_mps if own else math.nan,
            heading_rad=own.heading_rad if own else math.nan,
            speed_ref_mps=self.speed_ref, heading_ref_rad=self.heading_ref,
            s_m=self.s if self.s is not None else math.nan, s_dot_mps=self.s_dot, heard=self.heard,
            armed=self.ap.armed, mode=self.ap.mode, setpoints_sent=self.ap.setpoints_sent,
            autopilot_age_s=age, link=link_stats,
        )
        if self.report_sink is not None:
            self.report_sink(t)
        elif self._tel_pub is not None:
            self._tel_pub.put(t.encode())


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
    import json

    assert agent.link is not None
    doc = {
        "vehicle_id": agent.cfg.boat, "setpoints_sent": agent.ap.setpoints_sent, "log": agent.log[-200:], **agent.link.stats_dict(),
        "use_latency": agent.use_latency.to_dict(), "setpoint_latency": agent.setpoint_latency.to_dict(),
        "commands_rejected": dict(agent.protocol.rejected) if agent.protocol is not None else {},
    }
    tmp = stats_file.with_suffix(".tmp")
    tmp.write_text(json.dumps(doc, indent=1))
    tmp.replace(stats_file)

