"""`fleetctl mission`: launch, arm, fly, inject faults, stop and summarise a HIL fleet.

Per boat i it launches (unless the mission's ``vehicles:`` give boat i a MAVLink connection of
its own, or ``--no-launch``) one ``vehicle-sim`` process — the autopilot — and one
``fleetctl agent`` process — the onboard computer. It talks to the agents only, over Zenoh
(fleetctl.fleet_protocol), as a ground station would talk to its companion computers; it records
what they report into the run folder of docs/conventions.md. Timing is the fleet clock (emulated time).
"""

from __future__ import annotations

import json
import logging
import math
import os
import signal
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any, Callable

import numpy as np
import zenoh

from comms.degradation import LinkStats, network_summary
from comms.link import EmulatedClock
from comms.zenoh_config import fleet_config, free_tcp_port
from fleetctl.fleet_protocol import (
    Ack, Command, ProtocolAuth, Telemetry, ack_key, cmd_key, supervisor_key, telemetry_group_key, telemetry_key,
)
from fleetctl.ground.processes import ProcessEntry, start_ticks
from fleetctl.ground.abort import Operator, out_of_formation
from fleetctl.ground.inbox import Inbox
from fleetctl.ground.readiness import blind_in_flight, fit_to_fly
from fleetctl.recording.run_log import RunLog
from fleetctl.guidance.swarm import algebraic_connectivity, pair_distances
from fleetctl.ground.launch import (
    ANY_PORT, FleetArgs, Layout, ProcessPlan, agent_plan, agent_plans, emulator_plan, emulator_plans, group_listen, ready_endpoints,
    resolve_topology,
)
from fleetctl.recording.plots import plot_network, plot_profiles, plot_trajectory
from fleetctl.recording.run_folder import write_summary, write_telemetry
from fleetctl.ground.security import RunKeys, provision, security_summary
from fleetctl.guidance.paths import path_for
from fleetctl.evaluation.metrics import fleet_metrics
from fleetctl.sim.run import failures_of
from fleetctl.sim.start import initial_poses
from fleetctl.evaluation.truth import true_pair_figures
from missionfile import Mission
from missionfile.errors import RunFailed
from missionfile.files import write_json_atomic

SAMPLE_S = 0.1  # emulated: the recording grid of telemetry.csv and the metrics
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
        self._session: zenoh.Session | None = None
        self._entities: list[Any] = []
        self.lost: set[int] = set()
        self._area_breached: set[int] = set()  # boats whose area_breach is reported (fleetctl/guidance/area_check.py)
        self.t_end_s: float | None = None  # mission time the flight ended (end, interruption)
        self.runlog: RunLog | None = None  # telemetry and events on disk as they arrive (run_mission)
        self.processes: list[ProcessEntry] = []  # every process started, in fleet.json
        self.error: MissionError | None = None  # why the flight stopped early, first of the failures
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
                                 start_new_session=True, pass_fds=self.keys.pass_fds(plan.role, plan.boats))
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
        self.keys = provision(self.mission, self.boats, launch=self.launch)
        self.inbox.protocol = ProtocolAuth(self.keys.command, self.fleet, self.mission.security.fleet_time_window_s)
        if self.keys.command is None:
            self.log("warning: commands unauthenticated (no security.fleet_key_file and --no-launch): "
                     "anyone on the fleet's Zenoh network can command the boats (docs/security.md)")
        self.write_fleet_file()
        if not self.launch:
            return
        for vid, listen in group_listen(self.boats, self.boats_per_process, {v: b.zenoh_listen for v, b in self.boats.items()}).items():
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
            "mavlink": {str(b.vid): b.mavlink for b in self.boats.values()},
            "mission_file": str(FsPath(self.mission.source).resolve()),
            "command_key": self.keys.command_source,  # fleet_key, per_run or None (unauthenticated); never the key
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
        cfg = fleet_config(listen=[self.zenoh_listen], connect=list(self.zenoh_connect), mode=mode, lease_s=self.mission.network.lease_s)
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
        pending, got = set(vids), {}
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
        with self.inbox.lock:
            silent = [v for v in self.boats if self.inbox.latest.get(v) is None]
            no_ap = [v for v in self.boats if v not in silent and self.inbox.latest[v].phase == "connecting"]
        parts = []
        if silent:
            parts.append(f"no agent reported for boat(s) {', '.join(map(str, silent))}")
        if no_ap:
            parts.append(f"no autopilot heard by the agent of boat(s) {', '.join(map(str, no_ap))}")
        raise MissionError(f"fleet not ready after {timeout_wall_s:g} s: " + "; ".join(parts or ["interrupted"]))

    def arm_and_go(self) -> None:
        vids = sorted(self.boats)
        from fleetctl.guidance.area_check import check_positions_at_go  # the real boats inside the area (issue 24)

        with self.recorder.lock:
            where = {v: (t.x_m, t.y_m) for v, t in self.recorder.latest.items() if math.isfinite(t.x_m)}
        why = check_positions_at_go(self.mission, self.path, where)
        if why:
            raise MissionError(f"area: {why}")
        acks = self.send(vids, "arm")
        bad = {v: a for v, a in acks.items() if a is None or not a.ok}
        if bad:
            raise MissionError("arming failed: " + "; ".join(f"boat {v}: {'no answer' if a is None else a.detail}" for v, a in bad.items()))
        # start a moment ahead (0.3 s of wall time) so the go reaches every agent first and all
        # boats start on the same tick of the fleet clock, as the batch simulator's do
        self.t0_s = self.clock.now_s() + GO_LEAD_WALL_S * self.speedup
        acks = self.send(vids, "go", t0_s=self.t0_s)
        missing = [v for v, a in acks.items() if a is None or not a.ok]
        if missing:
            raise MissionError(f"go not acknowledged by boat(s) {missing}")
        self.event("go", detail=f"{len(vids)} boats armed in GUIDED")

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
        with self.inbox.lock:
            latest = dict(self.inbox.latest)
            walls = dict(self.inbox.latest_wall)
        for vid in self.boats:
            t = latest.get(vid)
            silent_s = (now_wall - walls.get(vid, 0.0)) * self.speedup
            in_fleet = t is not None and silent_s < LOST_AFTER_S and t.autopilot_age_s < LOST_AFTER_S
            if not in_fleet and vid not in self.lost:
                self.lost.add(vid)
                why = "agent silent" if silent_s >= LOST_AFTER_S else "autopilot silent"
                self.event("lost", vid, why)
            elif in_fleet and t.phase in ("ready", "armed") and self.t0_s is not None:
                # a restarted agent: arm it and send it the mission start again
                a = self.send([vid], "arm", timeout_wall_s=2.0).get(vid)
                if a is not None and a.ok:
                    self.send([vid], "go", t0_s=self.t0_s, timeout_wall_s=2.0)
            elif in_fleet and vid in self.lost and t.phase == "flying":
                self.lost.discard(vid)
                self.event("rejoined", vid)
            elif in_fleet and vid in self.lost and t.phase in ("yielded", "aborted"):
                self.lost.discard(vid)  # back, and taken by its pilot / autopilot / the abort: reported as such (fleetctl/ground/abort.py)

    def watch_area(self) -> None:
        """``area_breach`` events: a boat off the operating area (fleetctl/guidance/area_check.py; its agent holds it)."""
        if self.mission.area is None:
            return
        from fleetctl.guidance.area_check import new_breaches

        with self.recorder.lock:
            where = {v: (t.x_m, t.y_m) for v, t in self.recorder.latest.items() if math.isfinite(t.x_m)}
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
                raise MissionError(f"recording failed, every boat put in HOLD: {_os_error(self.runlog.error)}")
            t = self.mission_time()
            verdict = self.operator.poll() if self.operator is not None else None
            if verdict is not None:
                raise MissionError(verdict)  # an operator's abort: every boat in its mode, exit 1
            while faults and faults[0].at_s <= t:
                self.apply_fault(faults.pop(0))
            self.watch_boats(time.time())
            self.watch_area()
            blind = blind_in_flight(self.inbox, self.mission, t, self.t0_s or 0.0, self.fleet_view()[0])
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
            self._stop.wait(max(0.02, 0.25 / self.speedup))
        self.partial = True
        self.event("interrupted", detail="stopped before the end; every boat put in HOLD")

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
        with self.inbox.lock:  # a boat its pilot, autopilot or the operator's abort took keeps their mode
            taken = {v for v, t in self.inbox.latest.items() if t.phase in ("yielded", "aborted")}
        land = [v for v in vids if v not in taken]
        # the end of a mission: failsafe.end_action (HOLD then disarm, or LOITER / RTL armed);
        # anything else (Ctrl-C, a failure): HOLD and disarm
        end = self.mission.failsafe.end_mode if self.ended else "hold"
        hold = self.send(land, "hold", timeout_wall_s=1.5, action=end) if land else {}
        refused = [v for v, a in hold.items() if a is None or not a.ok]
        if refused:
            self.event("hold_not_confirmed", detail=f"boat(s) {refused}")
        if end == "hold":
            self.send([v for v in land if v not in refused], "disarm", timeout_wall_s=1.0)
        self.send(vids, "quit", timeout_wall_s=0.5)


# ------------------------------------------------------------------------------------------
# Recordings → run folder
# ------------------------------------------------------------------------------------------
def resample(rec: Inbox, n: int, t0_s: float, t_end_s: float) -> dict[str, np.ndarray]:
    """Agents' telemetry on a common grid of SAMPLE_S (mission time), NaN where a boat had no
    sample in the last 2 grid steps."""
    grid = np.arange(0.0, max(t_end_s, SAMPLE_S) + 1e-9, SAMPLE_S)
    T = len(grid)
    fields = ("x_m", "y_m", "vn_mps", "ve_mps", "heading_rad", "speed_ref_mps", "heading_ref_rad", "s_m")
    out = {f: np.full((T, n), np.nan) for f in fields}
    heard = np.zeros((T, n, n), bool)
    phase_flying = np.zeros((T, n), bool)
    with rec.lock:
        samples = {v: list(s) for v, s in rec.samples.items()}
    for vid, ss in samples.items():
        ts = np.array([s.t_s - t0_s for s in ss])
        if len(ts) == 0:
            continue
        idx = np.searchsorted(ts, grid, side="right") - 1
        ok = (idx >= 0) & (grid - ts[np.maximum(idx, 0)] <= 2 * SAMPLE_S + 1e-9)
        for k in np.flatnonzero(ok):
            s = ss[idx[k]]
            if not s.phase == "flying" or s.detail:  # out of the formation (fell behind): not the fleet's
                continue
            phase_flying[k, vid - 1] = True
            for f in fields:
                out[f][k, vid - 1] = getattr(s, f)
            for j in s.heard:
                if 1 <= j <= n:
                    heard[k, vid - 1, j - 1] = True
    out["t_s"] = grid
    out["heard"] = heard
    out["flying"] = phase_flying & np.isfinite(out["x_m"])
    return out


def summarise_network(rec: Inbox, agent_stats: dict[int, dict]) -> dict[str, Any]:
    links: list[LinkStats] = []
    invalid = 0
    with rec.lock:
        merged = {**rec.link_stats, **agent_stats}
    for doc in merged.values():
        links.extend(LinkStats.from_dict(d) for d in doc.get("links", []))
        invalid += sum(doc.get("invalid", {}).values())
    s = network_summary(links)
    s["invalid_payloads"] = invalid
    return s


def _os_error(exc: OSError) -> str:
    """One line for a failed write: the file, the reason, and 'disk full' when it is that."""
    import errno

    where = f"{FsPath(exc.filename).name}: " if getattr(exc, "filename", None) else ""
    full = " (disk full)" if exc.errno in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT) else ""
    return f"{where}{exc.strerror or exc}{full}"


@dataclass(frozen=True)
class MissionOutcome:
    summary: dict[str, Any]
    failures: list[str]
    out: FsPath


def write_run_folder(sup: Supervisor, wall_s: float, command: str, extra_fields: dict[str, Any] | None = None) -> MissionOutcome:
    m, out = sup.mission, sup.out
    t_end = sup.t_end_s if sup.t_end_s is not None else (sup.mission_time() if sup.t0_s is not None else 0.0)
    r = resample(sup.inbox, m.count, sup.t0_s if sup.t0_s is not None else 0.0, t_end)
    flying = r["flying"]
    speed = np.hypot(r["vn_mps"], r["ve_mps"])  # ground speed, what GLOBAL_POSITION_INT reports
    pos = np.stack([r["x_m"], r["y_m"]], axis=-1)
    pos = np.where(flying[..., None], pos, np.nan)
    ok_rows = flying.any(axis=1)
    agent_stats = {}
    for b in sup.boats.values():
        f = out / f"agent_{b.vid}.stats.json"
        if f.exists():
            try:
                agent_stats[b.vid] = json.loads(f.read_text())
            except ValueError:
                pass
    network = summarise_network(sup.inbox, agent_stats)
    sent = {}
    with sup.inbox.lock:
        for vid, t in sup.inbox.latest.items():
            sent[vid] = t.setpoints_sent
    for vid, doc in agent_stats.items():
        sent[vid] = max(sent.get(vid, 0), int(doc.get("setpoints_sent", 0)))
    fly_time = max(t_end, 1e-9)
    setpoints = {
        "sent": int(sum(sent.values())),
        "rate_hz": round(float(np.mean([v / fly_time for v in sent.values()])) if sent else 0.0, 3),
        "nominal_rate_hz": m.guidance.rate_hz,
        "per_boat": {str(k): v for k, v in sorted(sent.items())},
    }
    # the fleet's target: the furthest any flying agent has it (they agree within a few cm)
    s_fly = np.where(flying & np.isfinite(r["s_m"]), r["s_m"], -np.inf).max(axis=1)
    s_fleet = np.maximum.accumulate(np.where(np.isfinite(s_fly), s_fly, 0.0)) if len(s_fly) else np.zeros(0)
    if ok_rows.any():
        figures = fleet_metrics(r["t_s"][ok_rows], np.nan_to_num(pos[ok_rows]), s_fleet[ok_rows], sup.path, m.swarm.eta_m, alive=flying[ok_rows])
    else:
        figures = {k: None for k in ("centroid_cross_track_rms_m", "centroid_cross_track_max_m", "convergence_time_s",
                                     "min_pair_distance_m", "final_mean_neighbour_distance_m")}
        figures.update(collisions=0, path_progress=0.0, duration_s=0.0)
    # collisions from the emulators' own position records (every fix, no telemetry gaps:
    # fleetctl/evaluation/truth.py) where every boat's emulator is ours; the telemetry's figures kept beside
    truth = true_pair_figures(out, m, sup.t0_s, t_end) if sup.t0_s is not None and ok_rows.any() else None
    if truth is not None:
        truth.update(telemetry_collisions=figures["collisions"], telemetry_min_pair_distance_m=figures["min_pair_distance_m"])
        figures.update(collisions=truth["collisions"], min_pair_distance_m=truth["min_pair_distance_m"])
    lambda2 = algebraic_connectivity(r["heard"]) if m.count > 1 else np.zeros(len(r["t_s"]))
    title = f"{m.name} (mission, ×{sup.speedup:g})"
    ids = list(range(1, m.count + 1))
    write_errors: list[str] = []
    try:
        write_telemetry(out, r["t_s"], pos, speed, r["heading_rad"], r["speed_ref_mps"], r["heading_ref_rad"], ids)
        if ok_rows.any():
            plot_trajectory(out, pos[ok_rows], sup.path, title, ids, area=m.area)
            plot_profiles(out, r["t_s"][ok_rows], speed[ok_rows], r["heading_rad"][ok_rows], r["speed_ref_mps"][ok_rows], r["heading_ref_rad"][ok_rows], title, ids)
            heard_frac = r["heard"].sum(axis=2) / max(m.count - 1, 1)
            plot_network(out, r["t_s"][ok_rows], np.where(flying, heard_frac, np.nan)[ok_rows], lambda2[ok_rows], title, ids)
    except OSError as exc:
        # disk full or folder gone: no half-written figure is left behind (telemetry.csv is atomic)
        if getattr(exc, "filename", None) and str(exc.filename).endswith(".png"):
            FsPath(exc.filename).unlink(missing_ok=True)
        for png in ("trajectory.png", "profiles.png", "network.png"):
            p = out / png
            if p.exists() and p.stat().st_size == 0:
                p.unlink()
        write_errors.append(f"cannot write the run folder: {_os_error(exc)}")
    lost_at_end = sorted(sup.lost)
    # the reason the flight stopped first (a boat never ready, the recording failed...), then the figures'
    error = getattr(sup, "error", None)
    fails = ([str(error)] if error is not None else []) + ([] if sup.partial else failures_of(figures, m.path.kind))
    for vid in lost_at_end:
        fails.append(f"boat {vid} lost: not in the fleet at the end")
    if m.count > 1 and error is None and not sup.partial and sup.t0_s is not None and m.network.dropout < 1.0 and not network.get("delivered"):
        # a fleet that flew on without hearing itself did not fly as a swarm (fleetctl/ground/readiness.py)
        fails.append(f"network: no state delivered between boats (sent {network.get('sent', 0)}, "
                     f"invalid payloads {network.get('invalid_payloads', 0)})")
    tlogs = sorted(p.name for p in out.glob("*.tlog"))
    extra = {
        "mode": "mission",
        "partial": sup.partial,
        "speedup": sup.speedup,
        "failures": fails,
        "events": sup.events,
        "network": network,
        "setpoints": setpoints,
        "lost_boats": lost_at_end,
        "algebraic_connectivity_min": round(float(np.min(lambda2[ok_rows])), 4) if ok_rows.any() else None,
        "tlogs": tlogs,
        "collisions_from": f"emulators' {truth['source']}" if truth is not None else "agent telemetry",
        "truth": truth,
        "path_length_m": round(sup.path.length_m, 3),
        "fleet": sup.fleet,
        "zenoh_endpoint": sup.zenoh_listen,
        "processes": [{"name": name, "pid": pid} for b in sup.boats.values() for name, pid in b.history],
        **(sup.operator.summary() if getattr(sup, "operator", None) is not None else {}),
        "security": security_summary(
            out, m, sup.boats, command_source=sup.keys.command_source,
            acks_rejected=sup.inbox.protocol.rejected if sup.inbox.protocol is not None else None,
        ),
        **(extra_fields or {}),
    }
    fails.extend(write_errors)
    write_summary(out, figures, m, command=command, wall_time_s=wall_s, extra=extra)
    return MissionOutcome(summary={**figures, **extra}, failures=fails, out=out)


def supervisor_log(out: FsPath) -> logging.Logger:
    """``usvfleet.supervisor``, written to ``out/logs/supervisor.log`` line by line (flushed)."""
    (out / "logs").mkdir(parents=True, exist_ok=True)
    logger = logging.getLogger("usvfleet.supervisor")
    for h in list(logger.handlers):  # one run folder at a time in this process
        logger.removeHandler(h)
        h.close()
    h = logging.FileHandler(out / "logs" / "supervisor.log", encoding="utf-8")
    h.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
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
) -> MissionOutcome:
    """Fly a mission end to end. Ctrl-C (SIGINT) or SIGTERM: every boat to HOLD, recordings
    flushed, a summary marked partial, every process reaped."""
    t_wall = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    console, file_log = log, supervisor_log(out)

    def log(line: str) -> None:  # every console line also in RUN_DIR/logs/supervisor.log, as it is said
        console(line)
        file_log.info(line)

    sup = Supervisor(mission, out, speedup=speedup, gcs=gcs, launch=launch, zenoh_connect=zenoh_connect, log=log, layout=layout, fleet=layout.fleet, live=live)
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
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
                    error = MissionError(f"recording failed: {_os_error(sup.runlog.error)}")
                sup.error = error
                sup.views.close()
                outcome = write_run_folder(sup, time.perf_counter() - t_wall, command)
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


# ------------------------------------------------------------------------------------------
# `fleetctl report RUN_DIR`: the run folder again, from what is on disk
# ------------------------------------------------------------------------------------------
def rebuild_run_folder(out: FsPath, command: str = "report") -> MissionOutcome:
    """summary.json, telemetry.csv and the plots of a mission rebuilt from its run log
    (telemetry.jsonl, events.jsonl: fleetctl/recording/run_log.py), fleet.json and its mission.yaml: what a
    supervisor killed mid-flight never wrote. Without an ``end`` event the summary is partial."""
    from types import SimpleNamespace

    from fleetctl.ground.processes import read_fleet_file
    from fleetctl.recording.run_log import read_events, read_telemetry
    from missionfile import parse_mission
    from missionfile.reader import load_yaml

    fleet = read_fleet_file(out)
    source = str(fleet.get("mission_file", out / "mission.yaml"))
    mission = parse_mission(load_yaml((out / "mission.yaml").read_text(encoding="utf-8"), source), source)
    events, samples = read_events(out), read_telemetry(out)
    t0 = next((e["t0_s"] for e in events if isinstance(e.get("t0_s"), (int, float))), None)
    if t0 is None:
        t0 = min((t.t_s for t in samples), default=0.0)
    rec = Inbox(mission.count)
    for t in samples:
        if 1 <= t.vehicle_id <= mission.count:
            rec._record(t, 0.0)
    ends = [e for e in events if e.get("kind") in ("end", "interrupted") and isinstance(e.get("t_s"), (int, float))]
    t_end = ends[-1]["t_s"] if ends else max((t.t_s - t0 for t in samples), default=0.0)
    lost: set[int] = set()
    for e in events:  # the supervisor's own verdicts, replayed
        if e.get("kind") == "lost":
            lost.add(e.get("boat"))
        elif e.get("kind") == "rejoined":
            lost.discard(e.get("boat"))
    history = [(f"{p.get('role')} {'-'.join(map(str, p.get('boats', [])))}".strip(), p.get("pid")) for p in fleet.get("processes", [])]
    boats = {vid: SimpleNamespace(vid=vid, history=history if vid == 1 else []) for vid in range(1, mission.count + 1)}
    replay = SimpleNamespace(
        mission=mission, out=out, t_end_s=t_end, t0_s=t0, inbox=rec, boats=boats, path=path_for(mission), lost=lost,
        partial=not any(e.get("kind") == "end" for e in events), events=[{k: v for k, v in e.items() if k != "t0_s"} for e in events],
        speedup=fleet.get("speedup", 1.0), fleet=fleet.get("fleet"), zenoh_listen=(fleet.get("zenoh_endpoints") or [None])[0],
        mission_time=lambda: t_end, keys=SimpleNamespace(command_source=fleet.get("command_key")),
    )
    return write_run_folder(replay, 0.0, command, {"rebuilt_from_disk": True, "samples_on_disk": len(samples)})  # type: ignore[arg-type]
