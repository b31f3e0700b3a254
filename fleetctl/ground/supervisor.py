"""`fleetctl mission`: launch, arm, fly, inject faults, stop and summarise a HIL fleet.

Per boat i it launches (unless the mission's ``vehicles:`` give boat i a MAVLink connection of
its own, or ``--no-launch``) one ``vehicle-sim`` process — the autopilot — and one
``fleetctl agent`` process — the onboard computer. It talks to the agents only, over Zenoh
(fleetctl.fleet_protocol), as a ground station would talk to its companion computers; it records
what they report into the run folder of docs/conventions.md. Timing is the fleet clock (emulated time).

Why this module is long: :class:`Supervisor` is one state machine of a flight (launch, ready,
go, watch, land) around one inbox and one set of processes; its parts that are not the flight
itself live beside it (inbox.py, readiness.py, launch.py, flight.py, abort.py).
"""

from __future__ import annotations

import logging
import math
import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, Any

import numpy as np
import zenoh

from comms import timebase
from comms.link import EmulatedClock
from comms.zenoh_config import fleet_config, free_tcp_port
from fleetctl.fleet_protocol import (
    Ack,
    Command,
    ProtocolAuth,
    Telemetry,
    ack_key,
    cmd_key,
    held_by_failsafe,
    supervisor_key,
    telemetry_group_key,
    telemetry_key,
)
from fleetctl.ground.abort import Operator, out_of_formation
from fleetctl.ground.flight import Flight, MissionOutcome, os_error, write_run_folder
from fleetctl.ground.inbox import Inbox
from fleetctl.ground.launch import (
    ANY_PORT,
    FleetArgs,
    Layout,
    ProcessPlan,
    agent_plan,
    agent_plans,
    child_env,
    emulator_plan,
    emulator_plans,
    group_listen,
    ready_endpoints,
    resolve_topology,
)
from fleetctl.ground.plausible import TelemetryBounds
from fleetctl.ground.processes import ProcessEntry, start_ticks
from fleetctl.ground.readiness import blind_in_flight, fit_to_fly
from fleetctl.ground.security import RunKeys, provision
from fleetctl.guidance.paths import path_for
from fleetctl.guidance.swarm import pair_distances
from fleetctl.recording.run_log import RunLog
from missionfile import Mission
from missionfile.errors import RunFailed
from missionfile.files import write_json_atomic
from missionfile.logs import LOG_FORMAT
from missionfile.start import initial_poses

if TYPE_CHECKING:
    from fleetctl.ground.heartbeat import HeartbeatSender

LOST_AFTER_S = 3.0  # emulated: a boat whose agent or autopilot is silent this long is lost
READY_TIMEOUT_WALL_S = 30.0
ACK_TIMEOUT_WALL_S = 5.0
GO_LEAD_WALL_S = 0.3  # the mission starts this long after the go is sent


@dataclass
class BoatProcs:
    """The processes and endpoints of one boat (None where it is not ours to launch)."""

    vid: int
    mavlink: str  # the autopilot's endpoint: our emulator's udpin, or the mission's connection
    zenoh_listen: str
    emulator: subprocess.Popen | None = None
    agent: subprocess.Popen | None = None
    launch_emulator: bool = True
    emulator_starts: int = 0
    agent_starts: int = 0
    history: list[tuple[str, int]] = field(default_factory=list)  # (name, pid) of every process started

    @property
    def agent_mavlink(self) -> str:
        """What the agent connects with: to our emulator's udpin it pushes (udpout); a mission's
        own connection string is used as written (udpin to let a real autopilot push to it)."""
        return self.mavlink.replace("udpin:", "udpout:", 1) if self.launch_emulator else self.mavlink


class MissionError(RunFailed):
    """The mission could not go on (a boat never reported, a command was refused)."""


class Supervisor:
    def __init__(
        self,
        mission: Mission,
        out: FsPath,
        *,
        speedup: float = 1.0,
        gcs: str | None = None,
        launch: bool = True,
        fleet: str | None = None,
        zenoh_connect: tuple[str, ...] = (),
        log: Callable[[str], None] = print,
        layout: Layout = Layout(),
        live: str | None = None,
    ) -> None:
        self.mission = mission
        self.boats_per_process = layout.boats_per_process
        self.topology = resolve_topology(layout.topology, mission.count, layout.boats_per_process)
        self.out = out
        self.speedup = speedup
        self.gcs = gcs
        self.launch = launch
        self.fleet = fleet or f"{mission.name}-{os.getpid()}".replace("/", "_").replace("*", "_")
        self.log = log
        self.path = path_for(mission)
        # the fleet clock: every process gets this epoch and speedup
        self.clock = EmulatedClock(layout.fleet_epoch(launch), speedup)
        self.t0_s: float | None = None
        self.inbox = Inbox(mission.count)
        self.inbox.clock = self.clock  # each agent's clock offset, from its telemetry (fleetctl/ground/readiness.py)
        self.inbox.bounds = TelemetryBounds.of(mission, self.path.length_m)  # a real boat's telemetry (fleetctl/ground/plausible.py)
        from fleetctl.recording.mcap_writer import FleetRecorder  # fleet.mcap as the run goes; --live serves it

        self.views = FleetRecorder(out, mission, self.path, epoch_wall_s=self.clock.epoch_wall_s, t0_s=lambda: self.t0_s, live=live)
        self.inbox.sink = self.views.telemetry
        self.events: list[dict[str, Any]] = []
        self._seq = 0
        self._stop = threading.Event()
        self.partial = False
        self.boats: dict[int, BoatProcs] = {}
        self.keys = RunKeys()  # MAVLink key files per boat (docs/security.md), set by launch_fleet
        self.zenoh_listen = layout.zenoh_listen or f"tcp/127.0.0.1:{free_tcp_port()}"
        self.zenoh_connect = zenoh_connect
        self.zenoh_config = layout.zenoh_config  # its own session's configuration file (fleetctl pki), or None
        self.command_keys = layout.command_keys  # every boat's command keyring (fleetctl pki), or None
        self._session: zenoh.Session | None = None
        self._entities: list[Any] = []
        self.lost: set[int] = set()
        # the wall when watch_boats last ran, and when this process was last found to have not run
        # for a while (stopped, starved): a boat is judged silent only over time this process ran
        self._watched_wall: float | None = None
        self._resumed_wall, self._resumed_t_s = 0.0, -math.inf  # (wall s, mission s)
        self._area_breached: set[int] = set()  # boats whose area_breach is reported (fleetctl/guidance/area_check.py)
        self.t_end_s: float | None = None  # mission time the flight ended (end, interruption)
        self.runlog: RunLog | None = None  # telemetry and events on disk as they arrive (run_mission)
        self.processes: list[ProcessEntry] = []  # every process started, in fleet.json
        self.error: MissionError | None = None  # why the flight stopped early, first of the failures
        self.heartbeat: HeartbeatSender | None = None  # the dead-man's sealed heartbeats (set once the session is open)
        self.operator: Operator | None = None  # `fleetctl abort` / `rejoin` and the console (fleetctl/ground/abort.py)
        self.ended = False  # the flight reached its end (path done, duration): failsafe.end_action at landing
        pos, head = initial_poses(mission, np.array([mission.seed]))
        self.start_pose = {i + 1: (float(pos[0, i, 0]), float(pos[0, i, 1]), math.degrees(head[0, i])) for i in range(mission.count)}

    # ------------------------------------------------------------------ time
    def mission_time(self) -> float:
        return self.clock.now_s() - (self.t0_s if self.t0_s is not None else self.clock.now_s())

    def event(self, kind: str, boat: int | None = None, detail: str = "") -> None:
        t = round(self.mission_time(), 2) if self.t0_s is not None else None
        self.events.append({"t_s": t, "kind": kind, "boat": boat, "detail": detail})
        if self.runlog is not None:
            self.runlog.event({**self.events[-1], "t0_s": self.t0_s})
        self.views.event(t, kind, boat, detail)
        self.log(f"{'' if t is None else f'[{t:7.1f} s] '}{kind}{'' if boat is None else f' boat {boat}'}{': ' + detail if detail else ''}")

    # ------------------------------------------------------------------ processes
    def fleet_args(self) -> FleetArgs:
        """What every process of this fleet is told (fleetctl/ground/launch.py)."""
        return FleetArgs(self.mission.source, self.out, self.speedup, self.fleet, self.clock.epoch_wall_s, self.topology,
                         self.zenoh_listen, self.gcs)

    def spawn(self, plan: ProcessPlan) -> subprocess.Popen:
        """Start one process of the launch plan."""
        with (self.out / "logs").joinpath(plan.log).open("ab") as logf:
            # own session: a Ctrl-C in the terminal reaches the supervisor only, which then puts
            # every boat in HOLD before ending the processes in order; the run's in-memory keys
            # as inherited descriptors (fleetctl/ground/security.py): none on disk
            p = subprocess.Popen(list(plan.argv), stdout=logf, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                 start_new_session=True, pass_fds=self.keys.pass_fds(plan.role, plan.boats), env=child_env())
        # in fleet.json at once: a later `fleetctl stop` finds it even if this supervisor dies now
        self.processes.append(ProcessEntry(p.pid, start_ticks(p.pid) or 0, plan.role, plan.boats))
        self.write_fleet_file()
        self.boats[plan.boats[0]].history.append((plan.name, p.pid))
        for vid in plan.boats:
            b = self.boats[vid]
            if plan.role == "agent":
                b.agent, b.agent_starts = p, b.agent_starts + 1
            else:
                b.emulator, b.emulator_starts = p, b.emulator_starts + 1
        return p

    def start_emulator(self, b: BoatProcs, start: tuple[float, float, float]) -> None:
        """(Re)start one boat's emulator (a restart binds the port the agent knows)."""
        self.spawn(emulator_plan(self.fleet_args(), [b], {b.vid: start}, self.keys))

    def start_agent(self, b: BoatProcs) -> None:
        self.spawn(agent_plan(self.fleet_args(), [b], self.boats, self.keys))

    def launch_fleet(self) -> None:
        (self.out / "logs").mkdir(parents=True, exist_ok=True)
        overrides = {v.id: v for v in self.mission.vehicles}
        for vid in range(1, self.mission.count + 1):
            ov = overrides.get(vid)
            own_conn = ov.mavlink if ov is not None and ov.mavlink else None
            self.boats[vid] = BoatProcs(
                vid=vid,
                mavlink=own_conn or ANY_PORT,  # ours bind port 0 and say which port they got (READY)
                zenoh_listen=f"tcp/127.0.0.1:{free_tcp_port()}",
                launch_emulator=own_conn is None,
            )
        self.keys = provision(self.mission, self.boats, launch=self.launch, command_keys=self.command_keys)
        self.inbox.protocol = ProtocolAuth(self.keys.command, self.fleet, self.mission.security.fleet_time_window_s)
        self._start_heartbeat()
        if self.keys.command is None:
            self.log("warning: commands unauthenticated (--no-launch --insecure, no command keys): "
                     "anyone on the fleet's Zenoh network can command the boats (docs/security.md)")
        self.write_fleet_file()
        if not self.launch:
            return
        for vid, listen in group_listen(sorted(self.boats), self.boats_per_process, {v: b.zenoh_listen for v, b in self.boats.items()}).items():
            self.boats[vid].zenoh_listen = listen  # the boats of one agent process share its session
        self.start_emulators_listening()
        if self._stop.is_set():
            return
        for plan in agent_plans(self.fleet_args(), self.boats, self.boats_per_process, self.keys):
            self.spawn(plan)

    def start_emulators_listening(self) -> None:
        """Start every emulator process and wait until each prints READY with the MAVLink ports
        it bound (port 0: the system's choice, so no other program can take them in between),
        before any agent starts: the agents are told those ports."""
        per_boat = 1 + (self.gcs is not None)
        plans = emulator_plans(self.fleet_args(), self.boats, self.boats_per_process, self.start_pose, self.keys)
        logs = {plan.boats: self.out / "logs" / plan.log for plan in plans}
        offset = {k: (f.stat().st_size if f.exists() else 0) for k, f in logs.items()}  # this start's part of the log
        for plan in plans:
            self.spawn(plan)
        end = time.time() + READY_TIMEOUT_WALL_S
        waiting = list(plans)
        while waiting and time.time() < end and not self._stop.is_set():
            for plan in list(waiting):
                text = logs[plan.boats].read_bytes()[offset[plan.boats]:].decode(errors="replace")
                proc = self.boats[plan.boats[0]].emulator
                assert proc is not None
                eps = ready_endpoints(text, len(plan.boats), per_boat)
                if eps is not None:
                    waiting.remove(plan)
                    for vid, ep in zip(plan.boats, eps):
                        self.boats[vid].mavlink = ep
                elif proc.poll() is not None:
                    raise MissionError(f"boat {plan.boats[0]}: its vehicle-sim process exited with code {proc.returncode} "
                                       f"at start (see {logs[plan.boats]})")
            time.sleep(0.05)
        if self._stop.is_set():
            return  # interrupted: the caller lands and reaps what started
        if waiting:
            raise MissionError(f"boats {[p.boats[0] for p in waiting]}: vehicle-sim not listening after {READY_TIMEOUT_WALL_S:.0f} s")
        self.write_fleet_file()  # with the bound ports

    def write_fleet_file(self) -> None:
        """``fleet.json`` in the run folder at launch: how a tool joins this fleet while it flies
        (fleet name, Zenoh endpoints, clock, each boat's MAVLink endpoint). No keys: those stay
        in their files."""
        me = os.getpid()
        doc = {
            "fleet": self.fleet, "zenoh_endpoints": [self.zenoh_listen] + [b.zenoh_listen for b in self.boats.values()],
            "epoch_wall_s": self.clock.epoch_wall_s, "speedup": self.speedup,
            "clock": self.clock_name,  # "real time" or "lockstep" (the supervisor's steps)
            "mavlink": {str(b.vid): b.mavlink for b in self.boats.values()},
            "mission_file": str(FsPath(self.mission.source).resolve()),
            "command_key": self.keys.command_source,  # per_boat, fleet_key, per_run or None (unauthenticated); never a key
            # `fleetctl abort --direct` seals and connects as this supervisor would (paths, never keys)
            "command_keys": None if self.command_keys is None else str(FsPath(self.command_keys).resolve()),
            "zenoh_config": None if self.zenoh_config is None else str(FsPath(self.zenoh_config).resolve()),
            # every process (pid, start time, role, boats): `fleetctl stop RUN_DIR` (fleetctl/ground/processes.py)
            "supervisor": ProcessEntry(me, start_ticks(me) or 0, "supervisor").to_dict(),
            "processes": [e.to_dict() for e in self.processes],
            "control": None if self.operator is None else self.operator.address,  # `fleetctl abort RUN_DIR`
        }
        write_json_atomic(self.out / "fleet.json", doc)

    def kill(self, proc: subprocess.Popen | None, sig: int = signal.SIGKILL) -> None:
        if proc is not None and proc.poll() is None:
            try:
                os.kill(proc.pid, sig)
            except ProcessLookupError:
                pass

    def reap_all(self, grace_wall_s: float = 2.0) -> list[str]:
        """SIGTERM every process we started, then SIGKILL what is left after the grace; returns
        what had to be killed."""
        procs = [(f"agent {b.vid}", b.agent) for b in self.boats.values()] + [(f"vehicle {b.vid}", b.emulator) for b in self.boats.values()]
        procs = list({id(p): (name, p) for name, p in reversed(procs)}.values())[::-1]  # a process of several boats once
        for _, p in procs:
            self.kill(p, signal.SIGTERM)
        end = time.time() + grace_wall_s
        forced = []
        for name, p in procs:
            if p is None:
                continue
            try:
                p.wait(timeout=max(0.05, end - time.time()))
            except subprocess.TimeoutExpired:
                forced.append(name)
                self.kill(p)
                p.wait(timeout=2.0)
        return forced

    # ------------------------------------------------------------------ Zenoh
    def open_session(self) -> None:
        mode = "router" if self.topology == "router" else "peer"
        cfg = fleet_config(listen=[self.zenoh_listen], connect=list(self.zenoh_connect), mode=mode, lease_s=self.mission.network.lease_s,
                           overrides=self.zenoh_config)
        self._session = zenoh.open(cfg)
        s = self._session
        # the agents' dead-man watches this token (docs/agent.md): it goes when this process does,
        # however it ends (the TCP links close, or Zenoh's lease runs out)
        self._entities.append(s.liveliness().declare_token(supervisor_key(self.fleet)))
        self._entities.append(s.declare_subscriber(telemetry_key(self.fleet, "*"), self.inbox.on_telemetry))
        self._entities.append(s.declare_subscriber(telemetry_group_key(self.fleet, "*"), self.inbox.on_telemetry_group))
        self._entities.append(s.declare_subscriber(ack_key(self.fleet, "*"), self.inbox.on_ack))
        self._pubs = {vid: s.declare_publisher(cmd_key(self.fleet, vid)) for vid in range(1, self.mission.count + 1)}
        self._entities.extend(self._pubs.values())

    def _start_heartbeat(self) -> None:
        """The dead-man's sealed heartbeats to every boat (fleetctl/ground/heartbeat.py)."""
        from fleetctl.ground.heartbeat import HeartbeatSender, heartbeat_period_wall_s

        if self._session is not None and self.inbox.protocol is not None:
            period = heartbeat_period_wall_s(self.mission.failsafe.supervisor_timeout_s, self.speedup)
            self.heartbeat = HeartbeatSender(self._session, self.fleet, sorted(self.boats), self.inbox.protocol, self.clock, period,
                                             driven=timebase.in_lockstep())
            self._entities.append(self.heartbeat)

    def close_session(self) -> None:
        for e in reversed(self._entities):
            try:
                e.undeclare()
            except Exception:  # noqa: BLE001 - closing goes on
                pass
        self._entities.clear()
        if self._session is not None:
            self._session.close()
            self._session = None

    def send(self, vids: list[int], verb: str, *, t0_s: float | None = None, timeout_wall_s: float = ACK_TIMEOUT_WALL_S,
             action: str | None = None, on_ack: Callable[[int], Any] | None = None) -> dict[int, Ack | None]:
        """Send a command to some agents, re-sending every 0.3 s until each has acknowledged
        (``on_ack(boat)`` as each ack arrives)."""
        self._seq += 1
        seq = self._seq
        auth = self.inbox.protocol or ProtocolAuth(None, self.fleet)
        pending, got = set(vids), dict[int, Ack | None]()
        end = time.time() + timeout_wall_s
        last_sent = 0.0
        while pending and time.time() < end:
            if time.time() - last_sent > 0.3:
                for vid in pending:  # stamped and sealed at each send (fleetctl/fleet_protocol.py)
                    self._pubs[vid].put(auth.seal_command(vid, Command(seq=seq, verb=verb, t0_s=t0_s, t_s=self.clock.now_s(), action=action)))
                last_sent = time.time()
            time.sleep(0.01)
            with self.inbox.lock:
                for vid in list(pending):
                    a = self.inbox.acks.get((vid, seq))
                    if a is not None:
                        got[vid] = a
                        pending.discard(vid)
                        if on_ack is not None:
                            on_ack(vid)
        for vid in pending:
            got[vid] = None
        return got

    # ------------------------------------------------------------------ phases
    def wait_ready(self, timeout_wall_s: float = READY_TIMEOUT_WALL_S) -> None:
        end = time.time() + timeout_wall_s
        while time.time() < end and not self._stop.is_set():
            with self.inbox.lock:
                phases = {vid: t.phase for vid, t in self.inbox.latest.items()}
            if all(phases.get(v) not in (None, "connecting") for v in self.boats):
                # ready is not fit to fly: clocks, start separation, neighbours heard (fleetctl/ground/readiness.py)
                why = fit_to_fly(self.inbox, self.mission, sorted(self.boats), self._stop.is_set)
                if why is not None:
                    raise MissionError(why)
                return
            for b in self.boats.values():
                for name, p in (("vehicle-sim", b.emulator), ("agent", b.agent)):
                    if p is not None and p.poll() is not None:
                        raise MissionError(f"boat {b.vid}: its {name} process exited with code {p.returncode} before the mission (see {self.out}/logs/)")
            time.sleep(0.05)
        if self._stop.is_set():
            return  # Ctrl-C or SIGTERM, not a fleet that failed to get ready: run_mission says "interrupted"
        with self.inbox.lock:
            silent = [v for v in self.boats if self.inbox.latest.get(v) is None]
            no_ap = [v for v in self.boats if v not in silent and self.inbox.latest[v].phase == "connecting"]
        parts = []
        if silent:
            parts.append(f"no agent reported for boat(s) {', '.join(map(str, silent))}")
            refused = self.inbox.rejected_summary()["per_boat"]  # a wrong key, a clock far off (docs/security.md)
            parts += [f"boat {v}'s telemetry refused: " + ", ".join(f"{k} {n}" for k, n in refused[str(v)].items())
                      for v in silent if str(v) in refused]
        if no_ap:
            parts.append(f"no autopilot heard by the agent of boat(s) {', '.join(map(str, no_ap))}")
        raise MissionError(f"fleet not ready after {timeout_wall_s:g} s: " + "; ".join(parts or ["interrupted"]))

    def arm_and_go(self) -> None:
        vids = sorted(self.boats)
        from fleetctl.guidance.area_check import check_positions_at_go  # the real boats inside the area (issue 24)

        with self.inbox.lock:
            where = {v: (t.x_m, t.y_m) for v, t in self.inbox.latest.items() if math.isfinite(t.x_m)}
        why = check_positions_at_go(self.mission, self.path, where)
        if why:
            raise MissionError(f"area: {why}")
        acks = self.send(vids, "arm")
        bad = {v: a for v, a in acks.items() if a is None or not a.ok}
        if bad:
            raise MissionError("arming failed: " + "; ".join(f"boat {v}: {'no answer' if a is None else a.detail}" for v, a in bad.items()))
        # start a moment ahead (0.3 s of wall time) so the go reaches every agent first and all
        # boats start on the same tick of the fleet clock, as the batch simulator's do
        self.t0_s = self.go_time()
        acks = self.send(vids, "go", t0_s=self.t0_s)
        missing = [v for v, a in acks.items() if a is None or not a.ok]
        if missing:
            raise MissionError(f"go not acknowledged by boat(s) {missing}")
        self.event("go", detail=f"{len(vids)} boats armed in GUIDED")

    def go_time(self) -> float:
        """The fleet time the mission starts at, once every boat is armed (a moment ahead)."""
        return self.clock.now_s() + GO_LEAD_WALL_S * self.speedup

    def pace(self) -> None:
        """Between two looks at the flight: a wall-clock pause in real time (lockstep: a step)."""
        self._stop.wait(max(0.02, 0.25 / self.speedup))

    clock_name = "real time"  # fleet.json's and the summary's word on the clock (lockstep: "lockstep")

    def clock_summary(self) -> dict[str, Any]:
        """The summary's word on the clock (fleetctl/ground/lockstep.py adds its rates)."""
        return {"clock": self.clock_name}

    def apply_fault(self, f: Any) -> None:
        b = self.boats[f.target]
        if f.action == "kill_vehicle":
            self.kill(b.emulator)
            self.event("kill_vehicle", f.target, "autopilot process killed (SIGKILL)")
        elif f.action == "restart_vehicle":
            with self.inbox.lock:
                last = self.inbox.latest.get(f.target)
            pose = self.start_pose[f.target]
            if last is not None and math.isfinite(last.x_m):
                pose = (last.x_m, last.y_m, math.degrees(last.heading_rad))
            if b.emulator is not None:
                b.emulator.wait(timeout=2.0)
            self.start_emulator(b, pose)
            self.event("restart_vehicle", f.target, f"autopilot restarted at ({pose[0]:.1f}, {pose[1]:.1f})")
        elif f.action == "kill_agent":
            self.kill(b.agent)
            self.event("kill_agent", f.target, "agent process killed (SIGKILL)")
        elif f.action == "restart_agent":
            if b.agent is not None:
                b.agent.wait(timeout=2.0)
            self.start_agent(b)
            self.event("restart_agent", f.target, "agent restarted")

    def watch_boats(self, now_wall: float) -> None:
        """Lost / rejoined events; and a restarted agent is brought back into the flight."""
        if self._watched_wall is not None and (now_wall - self._watched_wall) * self.speedup >= 0.5 * LOST_AFTER_S:
            # this loop did not look for a while (the process stopped or starved, or busy starting a
            # process): telemetry that came meanwhile may still be queued, so the boats' silence is
            # judged from now on, not over the pause (a boat truly gone is lost LOST_AFTER_S later)
            self._resumed_wall, self._resumed_t_s = now_wall, self.mission_time()
            logging.getLogger("usvfleet.supervisor").info(
                "the flight loop paused %.2f s (wall): boats' silence judged from now", now_wall - self._watched_wall)
        with self.inbox.lock:
            latest = dict(self.inbox.latest)
            walls = dict(self.inbox.latest_wall)
        for vid in self.boats:
            t = latest.get(vid)
            silent_s = (now_wall - max(walls.get(vid, 0.0), self._resumed_wall)) * self.speedup
            in_fleet = t is not None and silent_s < LOST_AFTER_S and t.autopilot_age_s < LOST_AFTER_S
            if not in_fleet and vid not in self.lost:
                self.lost.add(vid)
                why = "agent silent" if silent_s >= LOST_AFTER_S else "autopilot silent"
                self.event("lost", vid, why)
            elif t is None:
                continue
            elif in_fleet and t.phase in ("ready", "armed") and self.t0_s is not None:
                # a restarted agent: arm it and send it the mission start again
                a = self.send([vid], "arm", timeout_wall_s=2.0).get(vid)
                if a is not None and a.ok:
                    self.send([vid], "go", t0_s=self.t0_s, timeout_wall_s=2.0)
            elif in_fleet and vid in self.lost and t.phase == "flying":
                self.lost.discard(vid)
                self.event("rejoined", vid)
            elif in_fleet and vid in self.lost and t.phase in ("yielded", "aborted", "holding", "disarmed"):
                # back, and taken by its pilot / autopilot / the abort, or in its failsafe: reported
                # as such (fleetctl/ground/abort.py: yielded, abort, held)
                self.lost.discard(vid)
        self._watched_wall = timebase.wall_s()  # after this look's own commands (a restarted agent's arm and go)

    def watch_area(self) -> None:
        """``area_breach`` events: a boat off the operating area (fleetctl/guidance/area_check.py; its agent holds it)."""
        if self.mission.area is None:
            return
        from fleetctl.guidance.area_check import new_breaches

        with self.inbox.lock:
            where = {v: (t.x_m, t.y_m) for v, t in self.inbox.latest.items() if math.isfinite(t.x_m)}
        for vid, detail in new_breaches(self.mission, where, self._area_breached):
            self.event("area_breach", vid, detail)

    def fleet_view(self) -> tuple[list[Telemetry], np.ndarray, float]:
        """The boats in the fleet now: their latest telemetry, positions ``(m, 2)`` and the
        furthest target s any of them holds."""
        with self.inbox.lock:  # a boat out of the formation is not waited for (fleetctl/ground/abort.py)
            latest = [t for v, t in self.inbox.latest.items() if v not in self.lost and not out_of_formation(t)]
        pts = np.array([(t.x_m, t.y_m) for t in latest if math.isfinite(t.x_m)]).reshape(-1, 2)
        s = max((t.s_m for t in latest if math.isfinite(t.s_m)), default=0.0)
        return latest, pts, s

    def flight(self) -> Flight:
        """What the run folder is written from (fleetctl.ground.flight)."""
        t_end = self.t_end_s if self.t_end_s is not None else (self.mission_time() if self.t0_s is not None else 0.0)
        return Flight(
            mission=self.mission, out=self.out, inbox=self.inbox, path=self.path, t0_s=self.t0_s, t_end_s=t_end,
            boats=tuple(sorted(self.boats)), speedup=self.speedup, fleet=self.fleet, zenoh_listen=self.zenoh_listen,
            partial=self.partial, events=self.events, lost=frozenset(self.lost),
            processes=tuple((name, pid) for b in self.boats.values() for name, pid in b.history),
            command_key_source=self.keys.command_source,
            operator_summary=self.operator.summary() if self.operator is not None else {},
            error=self.error,
        )

    def fleet_done(self) -> bool:
        _, pts, s = self.fleet_view()
        if s < self.path.length_m - 1e-6 or len(pts) == 0:
            return False
        end = self.path.position(self.path.length_m)
        return float(np.hypot(*(pts.mean(axis=0) - end))) <= self.mission.guidance.end_tolerance_m

    def stop(self) -> None:
        self._stop.set()

    # ------------------------------------------------------------------ the run
    def fly(self, progress: Callable[[dict[str, Any]], None] | None = None) -> None:
        try:
            self._fly(progress)
        finally:
            self.t_end_s = self.mission_time()

    def _fly(self, progress: Callable[[dict[str, Any]], None] | None) -> None:
        faults = sorted(self.mission.faults, key=lambda f: f.at_s)
        while not self._stop.is_set():
            if self.runlog is not None and self.runlog.error is not None:
                raise MissionError(f"recording failed, every boat put in HOLD: {os_error(self.runlog.error)}")
            t = self.mission_time()
            verdict = self.operator.poll() if self.operator is not None else None
            if verdict is not None:
                raise MissionError(verdict)  # an operator's abort: every boat in its mode, exit 1
            while faults and faults[0].at_s <= t:
                self.apply_fault(faults.pop(0))
            self.watch_boats(timebase.wall_s())
            if (held := self.operator.held if self.operator is not None else {}) and all(v in held or v in self.lost for v in self.boats):
                # no boat left to fly, and none to come back: a failsafe is never taken back (docs/agent.md)
                raise MissionError("every boat stopped by its failsafe, nothing left to fly: "
                                   + "; ".join(f"boat {v} {d}" for v, d in sorted(held.items())))
            self.watch_area()
            blind = blind_in_flight(self.inbox, self.mission, t, self.t0_s or 0.0, self.fleet_view()[0], since_t_s=self._resumed_t_s)
            if blind is not None:
                raise MissionError(blind)
            if self.operator is not None and self.operator.abort is not None:
                pass  # aborted: recording until every boat reports its mode (Operator.poll)
            elif t >= self.mission.duration_s:
                self.ended = True
                self.event("end", detail=f"duration {self.mission.duration_s:g} s reached")
                return
            elif self.fleet_done():
                self.ended = True
                self.event("end", detail="path done")
                return
            if progress is not None:
                progress(self.status())
            self.pace()
        self.partial = True  # stopped (Ctrl-C, SIGTERM): run_mission says "interrupted"

    def status(self) -> dict[str, Any]:
        latest, pts, s = self.fleet_view()
        xt = float(self.path.cross_track(pts.mean(axis=0))) if len(pts) else math.nan
        dmin = float(pair_distances(pts[:, 0], pts[:, 1]).min()) if len(pts) > 1 else math.nan
        heard = [len(t.heard) / max(self.mission.count - 1, 1) for t in latest]
        return {
            "t_s": self.mission_time(), "progress": s / self.path.length_m, "cross_track_m": xt, "min_distance_m": dmin,
            "link_quality": float(np.mean(heard)) if heard else math.nan, "alive": len(latest), "count": self.mission.count,
        }

    def land(self) -> None:
        """Every boat to HOLD and disarmed (best effort, bounded), then quit the agents."""
        vids = [v for v in self.boats if v not in self.lost]
        if self._session is None or not vids:
            return
        if self.operator is not None:
            self.operator.refuse_pending("the mission is landing")
        with self.inbox.lock:  # a boat its pilot, autopilot or the operator's abort took keeps their mode,
            # and one its agent's failsafe stopped keeps the failsafe's (an RTL home is not cut short)
            taken = {v for v, t in self.inbox.latest.items() if t.phase in ("yielded", "aborted") or held_by_failsafe(t.phase, t.detail)}
        land = [v for v in vids if v not in taken]
        # the end of a mission: failsafe.end_action (HOLD then disarm, or LOITER / RTL armed);
        # anything else (Ctrl-C, a failure): HOLD and disarm
        end = self.mission.failsafe.end_mode if self.ended else "hold"
        hold = self.send(land, "hold", timeout_wall_s=1.5, action=end) if land else {}
        refused = [v for v, a in hold.items() if a is None or not a.ok]
        if refused:
            self.event("hold_not_confirmed", detail=f"boat(s) {refused}")
        if confirmed := sorted(v for v, a in hold.items() if a is not None and a.ok):
            # when the fleet was confirmed stopped (the event's time), in the record: what an
            # operator's Ctrl-C is judged by; no wall figure in it (lockstep's events are the flight's)
            self.event("landed", detail=f"boat(s) {confirmed} confirmed in {end.upper()}")
        if end == "hold":
            self.send([v for v in land if v not in refused], "disarm", timeout_wall_s=1.0)
        self.send(vids, "quit", timeout_wall_s=0.5)


# ------------------------------------------------------------------------------------------
# Recordings → run folder
# ------------------------------------------------------------------------------------------
def supervisor_log(out: FsPath) -> logging.Logger:
    """``usvfleet.supervisor``, written to ``out/logs/supervisor.log`` line by line (flushed)."""
    (out / "logs").mkdir(parents=True, exist_ok=True)
    logger = logging.getLogger("usvfleet.supervisor")
    for h in list(logger.handlers):  # one run folder at a time in this process
        logger.removeHandler(h)
        h.close()
    h = logging.FileHandler(out / "logs" / "supervisor.log", encoding="utf-8")
    h.setFormatter(logging.Formatter(LOG_FORMAT))
    logger.addHandler(h)
    logger.setLevel(logging.INFO)
    logger.propagate = False
    return logger


def run_mission(
    mission: Mission,
    out: FsPath,
    *,
    speedup: float = 1.0,
    gcs: str | None = None,
    launch: bool = True,
    zenoh_connect: tuple[str, ...] = (),
    progress: Callable[[dict[str, Any]], None] | None = None,
    log: Callable[[str], None] = print,
    command: str = "mission",
    layout: Layout = Layout(),
    live: str | None = None,
    supervisor: type[Supervisor] | None = None,
    plots: bool = True,
) -> MissionOutcome:
    """Fly a mission end to end. Ctrl-C (SIGINT) or SIGTERM: every boat to HOLD, recordings
    flushed, a summary marked partial, every process reaped. ``supervisor``: the flight's
    class (fleetctl/ground/lockstep.py's for ``--lockstep``; default :class:`Supervisor`);
    ``plots=False``: no PNGs in the run folder (`--no-plots`)."""
    t_wall = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    console, file_log = log, supervisor_log(out)

    def log_line(line: str) -> None:  # every console line also in RUN_DIR/logs/supervisor.log, as it is said
        console(line)
        file_log.info(line)

    kind = supervisor or Supervisor
    sup = kind(mission, out, speedup=speedup, gcs=gcs, launch=launch, zenoh_connect=zenoh_connect, log=log_line,
               layout=layout, fleet=layout.fleet, live=live)
    previous: dict[int, Any] = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        # the mission as flown, for `fleetctl report RUN_DIR` (key paths only: keys stay in their files)
        (out / "mission.yaml").write_text(FsPath(mission.source).read_text(encoding="utf-8"), encoding="utf-8")
    except OSError:
        pass  # a mission from memory, or the disk: the run log below will say
    sup.runlog = RunLog(out)
    sup.inbox.run_log = sup.runlog
    sup.operator = Operator(sup)
    sup.operator.start()  # `fleetctl abort RUN_DIR` and the console's keys from here on

    def _interrupt(*_: object) -> None:
        sup.partial = True
        sup.stop()

    for sig in previous:
        signal.signal(sig, _interrupt)
    # a file-size limit (ulimit -f) must fail our writes with EFBIG, not kill us mid-flight with
    # the boats still steering; subprocess restores the default for the children (restore_signals)
    previous_xfsz = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    error: MissionError | None = None
    try:
        sup.open_session()
        sup.launch_fleet()
        sup.wait_ready()
        if not sup._stop.is_set():
            sup.arm_and_go()
            sup.fly(progress)
        if sup._stop.is_set() and not sup.ended:
            # Ctrl-C or SIGTERM, in flight or while the fleet was getting ready: said once, here
            before = "go" if sup.t0_s is None else "the end"
            sup.event("interrupted", detail=f"stopped before {before}; every boat put in HOLD")
    except MissionError as exc:
        error = exc
        sup.event("error", detail=str(exc))
    finally:
        try:
            sup.land()
        finally:
            try:
                forced = sup.reap_all()
                sup.keys.close()  # a run's own keys die with it
                if forced:
                    sup.event("killed", detail=f"did not exit on SIGTERM: {', '.join(forced)}")
                sup.inbox.run_log = None
                sup.runlog.close()
                if sup.runlog.error is not None and error is None:
                    error = MissionError(f"recording failed: {os_error(sup.runlog.error)}")
                sup.error = error
                sup.views.close()
                outcome = write_run_folder(sup.flight(), time.perf_counter() - t_wall, command, sup.clock_summary(), plots=plots)
                if (rig := outcome.summary.get("rig")) and rig.get("verdict"):
                    log_line(rig["verdict"])  # said as it is found, before the failures' list
                from fleetctl.recording.html_report import write_report_html

                write_report_html(out)
            finally:
                # always: a session left open with callback subscribers hangs the interpreter at exit
                sup.close_session()
                for h in list(file_log.handlers):
                    file_log.removeHandler(h)
                    h.close()
                if sup.operator is not None:
                    sup.operator.close()
                for sig, h in previous.items():
                    signal.signal(sig, h)
                signal.signal(signal.SIGXFSZ, previous_xfsz)
    return outcome
