"""The emulator's MAVLink contract (docs/emulator.md), against a real process over real UDP sockets,
with pymavlink as the ground station. Emulated time runs 5-10× faster to keep this short."""

from __future__ import annotations

import math
import os
import signal
import time
from pathlib import Path

import pymap3d
import pytest

from missionfile import Home

REPO = Path(__file__).resolve().parents[2]
GUIDED, HOLD = 15, 4

MASK_VEL_YAW, MASK_VEL, MASK_POS = 2535, 3559, 3580


def local_pos(g) -> tuple[float, float]:
    m = g.wait("LOCAL_POSITION_NED", timeout=3)
    assert m is not None
    return m.x, m.y


def test_heartbeat_fields_follow_mode_and_arming(emulator) -> None:
    e = emulator(sysid=3)
    g = e.gcs()
    hb = g.wait("HEARTBEAT", lambda m: m.custom_mode == HOLD, 10)
    assert hb is not None, e.stderr()
    assert hb.get_srcSystem() == 3 and hb.get_srcComponent() == 1
    assert (hb.type, hb.autopilot) == (11, 3)  # MAV_TYPE_SURFACE_BOAT, MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.base_mode == 1 and hb.system_status == 3  # CUSTOM_MODE_ENABLED; STANDBY in HOLD
    g.guided_armed()
    hb = g.wait("HEARTBEAT", lambda m: m.custom_mode == GUIDED and m.base_mode & 128, 5)
    assert hb is not None
    assert hb.base_mode == 1 | 8 | 128 and hb.system_status == 4  # GUIDED_ENABLED, SAFETY_ARMED; ACTIVE


def test_commands_are_acknowledged_with_rover_codes(emulator) -> None:
    e = emulator(sysid=2)
    g = e.gcs()
    assert g.wait("HEARTBEAT", lambda m: m.custom_mode == HOLD, 10) is not None
    assert g.command(176, 1, GUIDED).result == 0  # MAV_CMD_DO_SET_MODE
    assert g.command(176, 1, 99).result == 4  # unknown mode: FAILED
    assert g.command(176, 0, GUIDED).result == 3  # no CUSTOM_MODE flag: UNSUPPORTED
    assert g.command(400, 1).result == 0  # arm
    assert g.command(400, 7).result == 3
    assert g.command(400, float("nan")).result == 4
    assert g.command(31000).result == 3  # a command we do not implement
    g.mav.set_mode_send(2, 1, HOLD)  # the SET_MODE message, answered with command = 11
    ack = g.wait("COMMAND_ACK", lambda m: m.command == 11, 3)
    assert ack is not None and ack.result == 0
    assert g.wait("HEARTBEAT", lambda m: m.custom_mode == HOLD, 3) is not None
    assert g.command(400, 0).result == 0
    assert g.wait("HEARTBEAT", lambda m: not m.base_mode & 128, 3) is not None
    av = g.command(520)  # REQUEST_AUTOPILOT_CAPABILITIES → AUTOPILOT_VERSION
    assert av is not None and av.result == 0
    assert "AUTOPILOT_VERSION" in g.last or g.wait("AUTOPILOT_VERSION", timeout=1) is not None


def test_speed_and_heading_setpoint_moves_the_boat_east_at_1_mps(emulator) -> None:
    e = emulator(speedup=10)
    g = e.gcs()
    g.guided_armed()
    msgs = g.collect(2.5, every=lambda: g.speed_heading(1.0, math.pi / 2))  # 25 s emulated
    gpi = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
    assert len(gpi) > 100
    late = [m for m in gpi if m.time_boot_ms >= gpi[-1].time_boot_ms - 10000]  # last 10 s: settled
    assert all(abs(m.vy - 100) <= 5 and abs(m.vx) <= 5 for m in late), [(m.vx, m.vy) for m in late[::10]]
    assert all(abs(m.hdg - 9000) <= 100 for m in late)
    assert all(0 < m.relative_alt < 140 and m.alt != 0 for m in gpi)  # the sea surface, a little swell (mm)
    home = Home()
    (n0, e0, _), (n1, e1, _) = (
        pymap3d.geodetic2ned(m.lat * 1e-7, m.lon * 1e-7, 0.0, home.lat, home.lon, 0.0) for m in (late[0], late[-1])
    )
    dt = (late[-1].time_boot_ms - late[0].time_boot_ms) / 1000
    assert dt > 8
    assert (e1 - e0) / dt == pytest.approx(1.0, abs=0.03) and abs(n1 - n0) / dt < 0.03
    lp = g.last["LOCAL_POSITION_NED"]
    n, ea, _ = pymap3d.geodetic2ned(gpi[-1].lat * 1e-7, gpi[-1].lon * 1e-7, 0.0, home.lat, home.lon, 0.0)
    assert math.hypot(n - lp.x, ea - lp.y) < 0.5  # GLOBAL_POSITION_INT and LOCAL_POSITION_NED agree


def test_velocity_only_setpoint_sets_speed_and_heading_and_is_clamped(emulator) -> None:
    e = emulator(speedup=10)
    g = e.gcs()
    g.guided_armed()
    send = lambda: g.mav.set_position_target_local_ned_send(0, 1, 1, 1, MASK_VEL, 0, 0, 0, 0.0, -3.0, 0, 0, 0, 0, 0, 0)
    msgs = g.collect(2.0, every=send)  # 20 s emulated, heading West, asked 3 m/s
    gpi = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"][-20:]
    assert all(abs(m.hdg - 27000) <= 150 for m in gpi)
    assert all(abs(m.vy + 150) <= 6 for m in gpi), [m.vy for m in gpi]  # clamped to max_speed 1.5 m/s


def test_position_setpoint_goes_to_the_point_and_stops(emulator) -> None:
    e = emulator(speedup=10)
    g = e.gcs()
    g.guided_armed()
    g.mav.set_position_target_local_ned_send(0, 1, 1, 1, MASK_POS, 15.0, 10.0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    st = g.wait("STATUSTEXT", lambda m: "Reached" in m.text, 6)  # ~18 m at 1 m/s: < 30 s emulated
    assert st is not None
    g.collect(0.5)  # 5 s emulated to come to rest: position targets have no timeout
    x, y = local_pos(g)
    assert math.hypot(x - 15, y - 10) < 3.0
    assert math.hypot(g.last["LOCAL_POSITION_NED"].vx, g.last["LOCAL_POSITION_NED"].vy) < 0.2
    # the same through SET_POSITION_TARGET_GLOBAL_INT, a point 10 m North of home
    home = Home()
    lat, lon, _ = pymap3d.ned2geodetic(25.0, 10.0, 0.0, home.lat, home.lon, 0.0)
    g.mav.set_position_target_global_int_send(0, 1, 1, 6, MASK_POS, int(lat * 1e7), int(lon * 1e7), 0, 0, 0, 0, 0, 0, 0, 0, 0)
    assert g.wait("STATUSTEXT", lambda m: "Reached" in m.text, 4) is not None
    x, y = local_pos(g)
    assert math.hypot(x - 25, y - 10) < 3.0


def test_setpoints_are_ignored_in_hold_and_taken_but_not_acted_on_when_disarmed(emulator) -> None:
    e = emulator(speedup=10)
    g = e.gcs()
    assert g.wait("HEARTBEAT", lambda m: m.custom_mode == HOLD, 10) is not None
    assert g.command(400, 1).result == 0  # armed, but in HOLD: Rover ignores setpoints
    g.collect(1.0, every=lambda: g.speed_heading(1.0, 0.0))
    assert math.hypot(*local_pos(g)) < 0.05
    assert g.command(400, 0).result == 0 and g.command(176, 1, GUIDED).result == 0  # GUIDED, disarmed
    g.collect(1.0, every=lambda: g.speed_heading(1.0, 0.0))
    assert math.hypot(*local_pos(g)) < 0.05  # taken (Rover does), but the motors are off
    e.stop()
    s = e.stats()
    assert s["setpoints_accepted"] > 10 and s["setpoints_ignored"] > 10


def test_the_old_world_velocity_plus_yaw_encoding_drives_a_rover_astern(emulator) -> None:
    """Rover's speed_dir rule: heading South with mask 2535 (vx = −1 m/s, yaw π) makes the boat
    point South and back up North; the agents' velocity-only encoding goes South, bow first."""
    e = emulator(speedup=10)
    g = e.gcs()
    g.guided_armed()
    g.collect(1.5, every=lambda: g.speed_heading_with_yaw(1.0, math.pi))  # 15 s emulated
    x, y = local_pos(g)
    hdg = g.last["GLOBAL_POSITION_INT"].hdg
    assert abs(hdg - 18000) < 300 and x > 5.0, (x, hdg)  # pointing South, moving North: astern
    x0 = x
    g.collect(2.5, every=lambda: g.speed_heading(1.0, math.pi))  # 25 s emulated
    x, y = local_pos(g)
    gpi = g.last["GLOBAL_POSITION_INT"]
    assert abs(gpi.hdg - 18000) < 300 and gpi.vx < -90 and x < x0 - 10.0, (x, gpi.vx)  # South, forward, ≈1 m/s
    e.stop()
    s = e.stats()
    assert s["setpoints_astern"] > 20 and s["setpoints_accepted"] > 2 * 20


def test_setpoint_timeout_stops_the_boat_about_3_s_after_the_last_one(emulator) -> None:
    e = emulator(speedup=5)
    g = e.gcs()
    g.guided_armed()
    g.collect(2.0, every=lambda: g.speed_heading(1.0, 0.0))  # 10 s emulated
    t_last = g.t_boot_ms  # emulated ms of the boat's newest message when the last setpoint left
    st = g.wait("STATUSTEXT", lambda m: "not received" in m.text, 3)
    assert st is not None
    t_stop = g.t_boot_ms
    assert 2.7 <= (t_stop - t_last) / 1000 <= 3.5, (t_last, t_stop)
    g.collect(2.0)  # 10 s emulated: the boat coasts to rest
    assert g.wait("GLOBAL_POSITION_INT", timeout=2).vx < 10  # cm/s
    e.stop()
    assert e.stats()["setpoint_timeouts"] == 1


def test_message_intervals_are_honoured(emulator) -> None:
    e = emulator(speedup=5)
    g = e.gcs()
    assert g.wait("HEARTBEAT", timeout=10) is not None

    def rate(kind: str, wall: float = 1.0) -> float:
        ms = [m.time_boot_ms for m in g.collect(wall) if m.get_type() == kind]
        return (len(ms) - 1) / ((ms[-1] - ms[0]) / 1000) if len(ms) > 2 else 0.0

    assert rate("GLOBAL_POSITION_INT") == pytest.approx(10, rel=0.1)  # default
    assert g.command(511, 33, 250_000).result == 0  # 4 Hz
    assert rate("GLOBAL_POSITION_INT") == pytest.approx(4, rel=0.1)
    assert g.command(511, 30, -1).result == 0  # ATTITUDE off
    assert not [m for m in g.collect(0.5) if m.get_type() == "ATTITUDE"]
    assert g.command(511, 30, 0).result == 0  # back to its default (10 Hz)
    assert rate("ATTITUDE") == pytest.approx(10, rel=0.1)
    assert g.command(511, 12345, 100_000).result == 3  # not a stream: UNSUPPORTED
    g.mav.request_data_stream_send(1, 1, 6, 2, 1)  # POSITION group at 2 Hz (legacy, no ACK)
    g.collect(0.3)
    assert rate("GLOBAL_POSITION_INT") == pytest.approx(2, rel=0.15)
    g.mav.command_long_send(1, 1, 510, 0, 33, 0, 0, 0, 0, 0, 0)  # GET_MESSAGE_INTERVAL
    mi = g.wait("MESSAGE_INTERVAL", timeout=3)
    assert mi is not None and mi.interval_us == 500_000


def test_commands_for_another_system_get_no_answer(emulator) -> None:
    e = emulator(sysid=4)
    g = e.gcs()
    assert g.wait("HEARTBEAT", lambda m: m.custom_mode == HOLD, 10) is not None
    assert g.command(400, 1, target=5, timeout=1.0) is None
    g.mav.set_mode_send(9, 1, GUIDED)
    assert g.wait("COMMAND_ACK", timeout=1.0) is None
    assert g.wait("HEARTBEAT", lambda m: m.base_mode & 128 or m.custom_mode != HOLD, 1.0) is None
    assert g.command(400, 1, target=4).result == 0  # ours: answered
    e.stop()
    assert e.stats()["wrong_target"] == 2


KEY = bytes(range(32))


def test_signing_accepts_signed_and_rejects_unsigned_and_wrong_key(emulator, tmp_path) -> None:
    from fleetctl.keys import write_key_file

    e = emulator("--signing-key-file", str(write_key_file(tmp_path / "keys" / "boat.key", KEY)))  # never on its command line
    good, unsigned, wrong = e.gcs(key=KEY), e.gcs(), e.gcs(key=bytes(32 * [7]))
    hb = good.wait("HEARTBEAT", lambda m: m.custom_mode == HOLD, 10)
    assert hb is not None and hb.get_signed()  # telemetry is signed
    assert unsigned.command(400, 1, timeout=1.0) is None
    assert wrong.command(400, 1, timeout=1.0) is None
    assert good.wait("HEARTBEAT", lambda m: m.base_mode & 128, 1.0) is None  # still disarmed
    assert good.command(400, 1).result == 0
    assert good.wait("HEARTBEAT", lambda m: m.base_mode & 128, 3) is not None
    e.stop()
    s = e.stats()
    assert s["unsigned_rejected"] >= 2 and s["bad_signature"] >= 2  # heartbeat + command each


def test_garbage_and_mutated_datagrams_never_stop_the_boat(emulator) -> None:
    import random
    import socket

    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    e = emulator(speedup=5)
    g = e.gcs()
    assert g.wait("HEARTBEAT", lambda m: m.custom_mode == HOLD, 10) is not None
    rng = random.Random(4)
    enc = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    nan = float("nan")
    valid = [
        enc.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(enc),
        enc.command_long_encode(1, 1, 511, 0, 33, nan, 0, 0, 0, 0, 0).pack(enc),
        enc.set_position_target_local_ned_encode(0, 1, 1, 1, 2535, 0, 0, 0, nan, math.inf, 0, 0, 0, 0, nan, 0).pack(enc),
        enc.set_position_target_global_int_encode(0, 1, 1, 6, 3580, 2**31 - 1, -(2**31), 0, 0, 0, 0, 0, 0, 0, 0, 0).pack(enc),
        enc.heartbeat_encode(6, 8, 0, 0, 0).pack(enc),
        enc.request_data_stream_encode(1, 1, 0, 0, 1).pack(enc),
    ]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    n = 0
    try:
        for i in range(12000):
            kind = i % 4
            if kind == 0:
                d = rng.randbytes(rng.randint(0, 300))
            elif kind == 1:
                d = bytearray(rng.choice(valid))
                for _ in range(rng.randint(1, 4)):
                    j = rng.randrange(len(d))
                    d[j] ^= 1 << rng.randrange(8)  # bit flips: mostly bad CRC
                d = bytes(d)
            elif kind == 2:
                v = rng.choice(valid)
                d = v[: rng.randint(1, len(v) - 1)]  # truncated frames
            else:
                d = b"\xfd" + rng.randbytes(rng.randint(0, 40)) if rng.random() < 0.5 else rng.choice(valid) * rng.randint(1, 3)
            sock.sendto(d, ("127.0.0.1", e.port))
            n += 1
            if i % 200 == 0:
                time.sleep(0.01)  # let the boat drain its socket (a 2-core shared machine)
    finally:
        sock.close()
    assert n >= 10000
    g.collect(0.5)  # let it drain what the kernel kept
    # a datagram the kernel dropped while the boat's socket buffer was full is lost, as UDP
    # goes: a ground station retries a command (MAVProxy does), so do we
    acks = [g.command(176, 1, GUIDED, timeout=2.0) for _ in range(3)]
    assert any(a is not None and a.result == 0 for a in acks)  # still answering
    assert e.proc.poll() is None
    e.stop()
    s = e.stats()
    assert s["garbage"] > 100 and s["bad_crc"] > 100 and s["truncated"] > 100 and s["nan_fields"] > 100, s


def test_tlog_holds_what_was_sent_and_received(emulator) -> None:
    import subprocess
    import sys

    from pymavlink import mavutil

    e = emulator(speedup=5)
    g = e.gcs()
    g.guided_armed()
    g.collect(0.5, every=lambda: g.speed_heading(1.0, 1.0))
    assert e.stop() == 0
    log = mavutil.mavlink_connection(str(e.tlog_path))
    seen: dict[tuple[str, int], int] = {}
    stamps = []
    while (m := log.recv_msg()) is not None:
        seen[(m.get_type(), m.get_srcSystem())] = seen.get((m.get_type(), m.get_srcSystem()), 0) + 1
        stamps.append(m._timestamp)
    for sent in ("HEARTBEAT", "GLOBAL_POSITION_INT", "COMMAND_ACK", "STATUSTEXT", "ATTITUDE"):
        assert seen.get((sent, 1), 0) > 0, sent
    for received in ("HEARTBEAT", "COMMAND_LONG", "SET_POSITION_TARGET_LOCAL_NED"):
        assert seen.get((received, 255), 0) > 0, received
    assert stamps == sorted(stamps)
    dump = [sys.executable, os.path.join(os.path.dirname(sys.executable), "mavlogdump.py"), "--types", "COMMAND_ACK", str(e.tlog_path)]
    out = subprocess.run(dump, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "COMMAND_ACK" in out.stdout, out.stderr[-500:]


def test_kill_9_loses_at_most_the_last_second_of_tlog(emulator) -> None:
    from pymavlink import mavutil

    e = emulator(speedup=1)
    g = e.gcs()
    assert g.wait("HEARTBEAT", lambda m: m.custom_mode == HOLD, 10) is not None
    g.collect(2.0)
    t_seen = g.t_boot_ms
    e.stop(signal.SIGKILL)
    log = mavutil.mavlink_connection(str(e.tlog_path))
    last = 0
    while (m := log.recv_msg()) is not None:
        if m.get_type() == "GLOBAL_POSITION_INT":
            last = max(last, m.time_boot_ms)
    assert t_seen - last <= 1000, (t_seen, last)


def test_speedup_10_runs_60_s_of_emulated_time_in_under_7_s(emulator) -> None:
    e = emulator("--duration", "60", speedup=10)
    g = e.gcs()
    msgs = []
    end = time.monotonic() + 9
    while e.proc.poll() is None and time.monotonic() < end:
        msgs.extend(g.collect(0.5))
        g.heartbeat()
    wall = time.monotonic() - e.t_ready
    assert e.proc.wait(5) == 0
    s = e.stats()
    assert s["t_emulated_s"] == pytest.approx(60, abs=0.05)
    # the emulator's own wall, set-up to exit (6 s at 10x plus its start and its files); seen
    # from here the end is noticed only between two 0.5 s collects (7.12 s once, the loop on time)
    print(f"emulator wall {s['wall_s']} s, seen from here {wall:.2f} s")
    assert s["wall_s"] <= 7.0, s["wall_s"]
    assert wall <= 8.0, wall
    ms = [m.time_boot_ms for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
    assert ms == sorted(ms) and len(ms) > 400
    # what the emulator sent, from its own tlog: 10 Hz in emulated time, none skipped. What this
    # process received may miss a run of datagrams (a stall of the test process on a shared host
    # overflows its socket's buffer at 10x: CI saw a 3.8 s hole), so the received ones are only
    # checked to be among those sent.
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(e.tlog_path))
    sent = []
    while (m := log.recv_msg()) is not None:
        if m.get_type() == "GLOBAL_POSITION_INT" and m.get_srcSystem() == 1:
            sent.append(m.time_boot_ms)
    assert sent == sorted(sent) and len(sent) >= 595, len(sent)  # 60 s at 10 Hz
    steps = {b - a for a, b in zip(sent, sent[1:])}
    assert steps == {100}, sorted(steps)[:10]
    assert set(ms) <= set(sent)
    us = [m.time_usec for m in msgs if m.get_type() == "GPS_RAW_INT"]
    assert us == sorted(us) and abs(us[-1] / 1000 - ms[-1]) < 300


def test_gcs_failsafe_switches_to_hold(emulator) -> None:
    e = emulator("--gcs-failsafe", "2", speedup=5)
    g = e.gcs()
    g.guided_armed()
    g.collect(0.3, every=g.heartbeat, period=0.1)
    assert g.last["HEARTBEAT"].custom_mode == GUIDED
    st = g.wait("STATUSTEXT", lambda m: "Failsafe" in m.text, 3)  # heartbeats stopped: 2 s emulated
    assert st is not None
    hb = g.wait("HEARTBEAT", lambda m: m.custom_mode == HOLD, 2)
    assert hb is not None and hb.system_status == 5  # CRITICAL
    g.heartbeat()
    assert g.wait("HEARTBEAT", lambda m: m.system_status == 3, 2) is not None  # cleared, STANDBY in HOLD


def test_mission_current_makes_the_boat_drift_in_hold(emulator, tmp_path) -> None:
    e = emulator("--mission", str(REPO / "configs" / "paper" / "exp4_current.yaml"), "--start", "5,5,45", speedup=10)
    g = e.gcs()
    assert g.wait("HEARTBEAT", lambda m: m.custom_mode == HOLD, 10) is not None
    x0, y0 = local_pos(g)
    t0 = g.last["LOCAL_POSITION_NED"].time_boot_ms
    g.collect(1.5)
    x1, y1 = local_pos(g)
    dt = (g.last["LOCAL_POSITION_NED"].time_boot_ms - t0) / 1000
    assert (x1 - x0) / dt == pytest.approx(0.25, abs=0.05)  # 0.25 m/s towards North (with noise)
    assert abs(y1 - y0) / dt < 0.1


def test_sigterm_and_sigint_exit_cleanly(emulator) -> None:
    for sig in (signal.SIGTERM, signal.SIGINT):
        e = emulator()
        g = e.gcs()
        assert g.wait("HEARTBEAT", timeout=10) is not None
        assert e.stop(sig) == 0
        assert e.stats()["rx_messages"] >= 1


def test_udpout_pushes_to_a_listening_ground_station_and_ready_file(emulator, tmp_path) -> None:
    import json

    from comms.mavlink import free_udp_port, open_connection

    port = free_udp_port()
    gs = open_connection(f"udpin:127.0.0.1:{port}", 255, 190)
    try:
        ready = tmp_path / "ready.json"
        e = emulator("--mavlink", "udpin:127.0.0.1:0", "--mavlink", f"udpout:127.0.0.1:{port}", "--ready-file", str(ready), sysid=6)
        assert e.ready[1] == f"udpout:127.0.0.1:{port}"
        info = json.loads(ready.read_text())
        assert info["sysid"] == 6 and info["pid"] == e.proc.pid and info["endpoints"] == e.ready
        hb = gs.recv_match(type="HEARTBEAT", blocking=True, timeout=5)  # pushed without being asked
        assert hb is not None and hb.get_srcSystem() == 6
        gs.mav.command_long_send(6, 1, 176, 0, 1, GUIDED, 0, 0, 0, 0, 0)  # and it answers there
        ack = gs.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
        assert ack is not None and ack.result == 0
    finally:
        gs.close()
