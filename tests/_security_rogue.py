"""A stranger on the fleet's network, as a real process (tests/ground/test_security_rogue.py).

    python tests/_security_rogue.py '{"run": RUN_DIR, "attacks": ["fake", "replay", "setpoints", "flood"], ...}'

It holds no key. It learns the fleet from the run folder's ``fleet.json`` (what a sniffer on the
WiFi would learn from the traffic), opens its own Zenoh session to every endpoint, reads the
boats' states (they are authenticated, not encrypted) and, on the fleet clock, from when it
first sees a boat flying (GUIDED flag):

- ``fake``: a boat that is not there (id 9), FAKE_OFFSET_M East of the fleet's centroid, moving
  with it, at the state rate; alternately without a trailer and with a random 16-byte tag;
- ``replay``: every genuine state it hears, published again REPLAY_DELAY_S later (inside the
  receivers' time window: caught by the order check), and at REPLAY_OLD_AT_S the first states
  it recorded (outside the window);
- ``setpoints``: to every boat's autopilot, as its agent (system i, component 191): unsigned
  setpoints, setpoints signed with a wrong key, one forged frame with a far-future signing
  timestamp (it would lock the agent out with pymavlink's own check), and the agent's genuine
  signed setpoints replayed from the emulator's tlog;
- ``flood``: FLOOD_RATE_HZ forged states a second (of the wall) for FLOOD_S, while recording
  every agent's telemetry (one per guidance tick, stamped with the tick's fleet time): per agent
  the longest gap between two ticks during the flood (in guidance periods), the share of its
  ticks it kept, and the rates in equal windows of fleet time before and during.

Its clock is the fleet's (tests/_fleet_clock.py): the wall's in real time, the supervisor's
steps in lockstep, so every attack lands at the same time of the boats' clock whatever the load.

Prints one JSON line with what it sent and measured, then exits; bounded by ``max_wall_s``.
"""

from __future__ import annotations

import json
import math
import os
import random
import sys
import threading
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import zenoh  # noqa: E402
from _fleet_clock import FleetClock  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from comms.auth import split_sealed  # noqa: E402
from comms.link import state_key  # noqa: E402
from comms.mavlink import setup_signing  # noqa: E402
from comms.payload import FLAG_GUIDED, PayloadError, StateMsg, decode, encode  # noqa: E402
from comms.zenoh_config import fleet_config  # noqa: E402
from fleetctl.fleet_protocol import Telemetry, telemetry_group_key, telemetry_key  # noqa: E402

FAKE_ID = 9
FAKE_OFFSET_M = (0.0, 20.0)  # (North, East) from the fleet's centroid
FAKE_FROM_S = 5.0  # emulated, after the first flying state
REPLAY_DELAY_S = 1.0
REPLAY_OLD_AT_S = 20.0
SETPOINTS_FROM_S, SETPOINTS_TO_S = 10.0, 20.0
FLOOD_AT_S = 25.0
FLOOD_RATE_HZ = 10_000  # forged states a second (issue 23's flood), for FLOOD_S
FLOOD_S = 2.0
RATE_WINDOW_MIN_S = 10.0  # fleet time: the windows before and during the flood
STATE_PERIOD_S = 0.1  # the fleet's state rate (10 Hz of fleet time): the fake boat's and the loop's


class Rogue:
    def __init__(self, spec: dict) -> None:
        self.spec = spec
        self.run = Path(spec["run"])
        self.attacks = set(spec["attacks"])
        fleet_file = self.run / "fleet.json"
        end = time.time() + 30.0
        while not fleet_file.exists() and time.time() < end:
            time.sleep(0.05)
        time.sleep(0.1)  # the file is written in one go; give the writer a moment anyway
        self.fleet = json.loads(fleet_file.read_text())
        self.name = self.fleet["fleet"]
        from missionfile import load_mission

        self.rate_hz = load_mission(self.fleet["mission_file"]).guidance.rate_hz
        self.lock = threading.Lock()
        self.latest: dict[int, StateMsg] = {}
        self.heard: list[tuple[float, bytes, str]] = []  # (emulated receipt time, payload, key) for replays
        self.replay_next = 0
        self.t_go: float | None = None
        self.ticks: dict[int, list[float]] = {}  # agent id → fleet times of its telemetry
        self.sent: dict[str, int] = {}
        self.session = zenoh.open(fleet_config(connect=self.fleet["zenoh_endpoints"]))
        self.clock = FleetClock(self.session, self.fleet)
        self.subs = [
            self.session.declare_subscriber(state_key(self.name, "*"), self.on_state, allowed_origin=zenoh.Locality.REMOTE),
            self.session.declare_subscriber(telemetry_key(self.name, "*"), self.on_telemetry),
            # an agent process of several boats sends their telemetry as one group message
            self.session.declare_subscriber(telemetry_group_key(self.name, "*"), self.on_group_telemetry),
        ]

    def now(self) -> float:
        return self.clock.now()

    def count(self, what: str, n: int = 1) -> None:
        self.sent[what] = self.sent.get(what, 0) + n

    # ---------------------------------------------------------------- listening
    def on_state(self, sample: zenoh.Sample) -> None:
        buf = sample.payload.to_bytes()
        try:
            msg, _ = decode(buf)
        except PayloadError:
            return
        if msg.vehicle_id == FAKE_ID:
            return
        with self.lock:
            self.latest[msg.vehicle_id] = msg
            if self.t_go is None and msg.flags & FLAG_GUIDED:
                self.t_go = msg.t_s
            if len(self.heard) < 200_000:
                self.heard.append((self.now(), buf, str(sample.key_expr)))

    def on_telemetry(self, sample: zenoh.Sample) -> None:
        self.record_tick(Telemetry.decode(split_sealed(sample.payload.to_bytes())[0]))  # sealed, not encrypted

    def on_group_telemetry(self, sample: zenoh.Sample) -> None:
        for _, buf in Telemetry.decode_group(sample.payload.to_bytes()) or []:
            self.record_tick(Telemetry.decode(split_sealed(buf)[0]))

    def record_tick(self, t: Telemetry | None) -> None:
        if t is None:
            return
        vid = t.vehicle_id
        # when the agent ticked (its own stamp on the fleet clock), not when this busy process
        # got round to reading it: the flood loop here must not count against the agents
        with self.lock:
            self.ticks.setdefault(vid, []).append(t.t_s)

    # ---------------------------------------------------------------- attacks
    def publish_fake(self, seq: int) -> None:
        with self.lock:
            real = [m for m in self.latest.values()]
        if not real:
            return
        cx = sum(m.x_m for m in real) / len(real) + FAKE_OFFSET_M[0]
        cy = sum(m.y_m for m in real) / len(real) + FAKE_OFFSET_M[1]
        vn = sum(m.vn_mps for m in real) / len(real)
        ve = sum(m.ve_mps for m in real) / len(real)
        msg = StateMsg(FAKE_ID, seq, self.now(), time.time(), cx, cy, vn, ve, math.atan2(ve, vn), 0.0, 0.0, 0)
        trailer = b"" if seq % 2 == 0 else os.urandom(16)  # no MAC, or a guessed one
        self.session.put(state_key(self.name, FAKE_ID), encode(msg, trailer))
        self.count("fake_states")

    def replay_recent(self, t: float) -> None:
        with self.lock:
            due = []
            while self.replay_next < len(self.heard) and self.heard[self.replay_next][0] <= t - REPLAY_DELAY_S:
                due.append(self.heard[self.replay_next])
                self.replay_next += 1
        for _, buf, key in due:
            self.session.put(key, buf)
        self.count("replayed_recent", len(due))

    def replay_old(self) -> None:
        with self.lock:
            old = self.heard[:50]
        for _, buf, key in old:
            self.session.put(key, buf)
        self.count("replayed_old", len(old))

    def attack_setpoints(self) -> None:
        """Every boat's autopilot, as its agent, at 20 Hz of fleet time until SETPOINTS_TO_S."""
        conns, outs = [], {}
        # read again: the emulators bind port 0 and fleet.json gets the ports they were given (READY)
        for vid, conn in json.loads((self.run / "fleet.json").read_text())["mavlink"].items():
            _, host, port = conn.split(":")
            out = outs[int(vid)] = f"udpout:{host}:{port}"
            plain = mavutil.mavlink_connection(out, source_system=int(vid), source_component=191, dialect="ardupilotmega")
            wrong = mavutil.mavlink_connection(out, source_system=int(vid), source_component=191, dialect="ardupilotmega")
            setup_signing(wrong, os.urandom(32), allow_unsigned=None)
            conns.append((int(vid), plain, wrong))
        # a forged frame whose timestamp is ~89 years ahead: pymavlink's own check would adopt it
        for vid, plain, _ in conns:
            poison = mavutil.mavlink_connection(outs[vid], source_system=vid, source_component=191, dialect="ardupilotmega")
            setup_signing(poison, os.urandom(32), allow_unsigned=None, initial_timestamp=2**48 - 10_000)
            poison.mav.heartbeat_send(18, 8, 0, 0, 0)
            self.count("poison_frames")
            poison.close()
        replays = {vid: self.recorded_setpoints(vid) for vid, _, _ in conns}
        k = 0
        while self.t_go is not None and self.now() - self.t_go < SETPOINTS_TO_S:
            for vid, plain, wrong in conns:
                for c in (plain, wrong):
                    # East at full speed: nothing like what the fleet is doing (North along the path)
                    c.mav.set_position_target_local_ned_send(0, vid, 1, 1, 2535, 0, 0, 0, 0.0, 1.5, 0, 0, 0, 0, math.pi / 2, 0)
                self.count("setpoints_unsigned")
                self.count("setpoints_wrong_key")
                if replays[vid]:
                    plain.write(replays[vid][k % len(replays[vid])])
                    self.count("setpoints_replayed")
            k += 1
            self.clock.wait(0.05)
        for _, plain, wrong in conns:
            plain.close()
            wrong.close()

    def recorded_setpoints(self, vid: int) -> list[bytes]:
        """The agent's genuine signed setpoints, as the emulator logged them."""
        log = mavutil.mavlink_connection(str(self.run / f"vehicle_{vid}.tlog"), dialect="ardupilotmega", robust_parsing=True)
        frames = []
        while len(frames) < 100:
            m = log.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")
            if m is None:
                break
            if m.get_srcComponent() == 191:
                frames.append(bytes(m.get_msgbuf()))
        log.close()
        return frames

    def flood(self) -> dict:
        start_wall, start = time.time(), self.now()
        ids = [int(v) for v in self.fleet["mavlink"]] + [FAKE_ID, 77, 1234]
        count = int(FLOOD_RATE_HZ * FLOOD_S)
        for k in range(count):
            vid = ids[k % len(ids)]
            msg = StateMsg(vid, random.getrandbits(32), self.now(), time.time(), random.uniform(-50, 50), random.uniform(-50, 50), 0.0, 0.0, 0.0, 0.0, 0.0, 0)
            self.session.put(state_key(self.name, vid), encode(msg, os.urandom(16)))
            if k % 100 == 99:  # paced: FLOOD_RATE_HZ on average
                time.sleep(max(0.0, start_wall + (k + 1) / FLOOD_RATE_HZ - time.time()))
        end_wall, end = time.time(), self.now()
        self.count("flood_states", count)
        window = max(end - start, RATE_WINDOW_MIN_S)
        wait_end = time.time() + 30.0
        while self.now() < start + window + 5 * STATE_PERIOD_S and time.time() < wait_end:
            self.clock.wait(STATE_PERIOD_S)  # the agents' telemetry of the window is in
        with self.lock:
            ticks = {v: list(t) for v, t in self.ticks.items()}
        rates = {}
        period = 1.0 / self.rate_hz  # fleet s between two guidance ticks
        for vid, ts in sorted(ticks.items()):
            before = sum(start - window <= t < start for t in ts) / window
            during = sum(start <= t < start + window for t in ts) / window
            # the flood itself (and one period either side): every gap between two ticks, and the
            # ticks there are against the ticks there would have been
            around = sorted(t for t in ts if start - period <= t <= end + period)
            gaps = [b - a for a, b in zip(around, around[1:])]
            # against the agent's own rate just before (a busy machine's agents tick below nominal anyway)
            kept = sum(start <= t <= end for t in ts) / max(1.0, (end - start) * before)
            rates[str(vid)] = {"before_hz": round(before, 2), "during_hz": round(during, 2),
                               "longest_gap_periods": round(max(gaps, default=math.inf) / period, 2), "kept": round(kept, 3)}
        return {"flood_wall_s": round(end_wall - start_wall, 3), "flood_fleet_s": round(end - start, 3),
                "window_s": round(window, 3), "agent_tick_rate": rates, "period_s": period}

    # ---------------------------------------------------------------- the run
    def main(self) -> dict:
        deadline = time.time() + self.spec.get("max_wall_s", 60.0)
        seq, did_old, did_flood = 0, False, False
        result: dict = {}
        mav_thread: threading.Thread | None = None
        last_state_wall = time.time()
        while time.time() < deadline:
            with self.lock:
                go = self.t_go
                fresh = any(self.now() - m.t_s < 2.0 for m in self.latest.values())
            if fresh:
                last_state_wall = time.time()
            elif go is not None and time.time() - last_state_wall > 2.0:
                break  # the fleet is gone: the mission ended
            if go is not None and self.clock.stalled_wall_s() > 2.0:
                break  # lockstep: the steps stopped, the mission ended
            if go is not None:
                t = self.now() - go
                if "fake" in self.attacks and t >= FAKE_FROM_S:
                    self.publish_fake(seq)
                    seq += 1
                if "replay" in self.attacks:
                    self.replay_recent(self.now())
                    if t >= REPLAY_OLD_AT_S and not did_old:
                        self.replay_old()
                        did_old = True
                if "setpoints" in self.attacks and mav_thread is None and t >= SETPOINTS_FROM_S:
                    mav_thread = threading.Thread(target=self.attack_setpoints, daemon=True)
                    mav_thread.start()
                if "flood" in self.attacks and t >= FLOOD_AT_S and not did_flood:
                    did_flood = True
                    result.update(self.flood())
            self.clock.wait(STATE_PERIOD_S)
        if mav_thread is not None:
            mav_thread.join(timeout=5.0)
        result.update(sent=self.sent, saw_go=self.t_go is not None)
        return result

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()
        self.clock.close()
        self.session.close()


def main() -> None:
    rogue = Rogue(json.loads(sys.argv[1]))
    try:
        out = rogue.main()
    finally:
        rogue.close()
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
