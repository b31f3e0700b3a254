"""What ground stations need from a Rover, over real UDP with pymavlink as the ground station:
parameters (and that setting one changes the behaviour), FTP's NAK, missions (upload,
download, AUTO, RTL), guided go-to both ways, health messages, the GPS model, arming refusals;
and the process's robustness: a full disk under the tlog, dying with its parent."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pymap3d
import pytest

from missionfile import Home

GUIDED, HOLD, AUTO, RTL = 15, 4, 10, 11
REPO = Path(__file__).resolve().parents[2]


def local_pos(g) -> tuple[float, float]:
    m = g.wait("LOCAL_POSITION_NED", timeout=3)
    assert m is not None
    return m.x, m.y


def lat_lon_e7(north: float, east: float) -> tuple[int, int]:
    h = Home()
    lat, lon, _ = pymap3d.ned2geodetic(north, east, 0.0, h.lat, h.lon, h.alt_m)
    return int(round(lat * 1e7)), int(round(lon * 1e7))


def test_parameters_list_read_set_and_wp_speed_caps_velocity_setpoints(emulator) -> None:
    e = emulator(speedup=10)
    g = e.gcs()
    assert g.wait("HEARTBEAT", lambda m: m.custom_mode == HOLD, 10) is not None
    g.mav.param_request_list_send(1, 1)
    values = {}
    end = time.monotonic() + 3
    while time.monotonic() < end and (not values or len(values) < next(iter(values.values())).param_count):
        for m in g.poll():
            if m.get_type() == "PARAM_VALUE":
                values[m.param_id] = m
        g.conn.select(0.02)
    n = len(values)
    assert n >= 20 and {m.param_index for m in values.values()} == set(range(n))
    assert values["SYSID_THISMAV"].param_value == 1 and values["SYSID_THISMAV"].param_type == 4  # INT16
    assert values["WP_SPEED"].param_value == pytest.approx(1.5) and values["WP_SPEED"].param_type == 9  # REAL32
    g.mav.param_request_read_send(1, 1, b"WP_RADIUS", -1)
    pv = g.wait("PARAM_VALUE", lambda m: m.param_id == "WP_RADIUS", 2)
    assert pv is not None and pv.param_value == pytest.approx(2.0)
    g.mav.param_set_send(1, 1, b"WP_SPEED", 0.8, 9)
    pv = g.wait("PARAM_VALUE", lambda m: m.param_id == "WP_SPEED", 2)
    assert pv is not None and pv.param_value == pytest.approx(0.8) and pv.param_count == n
    g.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, 9)
    assert g.wait("STATUSTEXT", lambda m: "NO_SUCH_PARAM" in m.text, 2) is not None
    g.guided_armed()
    g.collect(2.0, every=lambda: g.speed_heading(1.5, 0.0))  # 20 s emulated, asking 1.5 m/s
    assert g.last["GLOBAL_POSITION_INT"].vx == pytest.approx(80, abs=4)  # capped at WP_SPEED 0.8 m/s


def test_ftp_is_refused_at_once_and_timesync_home_version_health_answer(emulator) -> None:
    e = emulator(sysid=2, speedup=5)
    g = e.gcs()
    assert g.wait("HEARTBEAT", lambda m: m.custom_mode == HOLD, 10) is not None
    req = [0] * 251
    req[0], req[3], req[4] = 7, 4, 16  # seq 7, OpenFileRO, size
    req[12:28] = list(b"@PARAM/param.pck")
    g.mav.file_transfer_protocol_send(0, 2, 1, req)
    ftp = g.wait("FILE_TRANSFER_PROTOCOL", timeout=2)
    assert ftp is not None and ftp.payload[0] == 8 and ftp.payload[3] == 129 and ftp.payload[5] == 4 and ftp.payload[12] == 10  # NAK FileNotFound
    g.mav.timesync_send(0, 123456789)
    ts = g.wait("TIMESYNC", lambda m: m.tc1 != 0, 2)
    assert ts is not None and ts.ts1 == 123456789
    assert g.command(410).result == 0  # GET_HOME_POSITION
    hp = g.wait("HOME_POSITION", timeout=2) or g.last.get("HOME_POSITION")
    assert hp is not None and hp.latitude == round(Home().lat * 1e7)
    assert g.command(512, 148).result == 0  # REQUEST_MESSAGE AUTOPILOT_VERSION
    av = g.last.get("AUTOPILOT_VERSION") or g.wait("AUTOPILOT_VERSION", timeout=2)
    assert av is not None and av.uid != 0 and av.flight_sw_version >> 24 == 4
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    for cap in (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT, mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT, mavlink.MAV_PROTOCOL_CAPABILITY_FTP):
        assert av.capabilities & cap
    ss = g.wait("SYS_STATUS", timeout=3)
    for bit in (mavlink.MAV_SYS_STATUS_PREARM_CHECK, mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL, mavlink.MAV_SYS_STATUS_SENSOR_GPS, mavlink.MAV_SYS_STATUS_GEOFENCE):
        assert ss.onboard_control_sensors_present & bit and ss.onboard_control_sensors_health & bit, bit
    assert g.wait("EKF_STATUS_REPORT", timeout=0.5) is None  # off until asked for (it costs every boat)
    assert g.command(511, 193, 1_000_000).result == 0
    ekf = g.wait("EKF_STATUS_REPORT", timeout=3)
    assert ekf is not None and ekf.flags & mavlink.EKF_PRED_POS_HORIZ_ABS and not ekf.flags & mavlink.EKF_CONST_POS_MODE


def upload(g, items: list[tuple[int, int, int, tuple]], mission_type: int = 0) -> int:
    """MISSION_COUNT then answer each MISSION_REQUEST_INT; the MISSION_ACK type."""
    g.mav.mission_count_send(1, 1, len(items), mission_type)
    end = time.monotonic() + 5
    while time.monotonic() < end:
        for m in g.poll():
            if m.get_type() == "MISSION_REQUEST_INT":
                seq = m.seq
                cmd, lat, lon, params = items[seq]
                g.mav.mission_item_int_send(1, 1, seq, 0, cmd, 0, 1, *params, lat, lon, 0.0, mission_type)
            elif m.get_type() == "MISSION_ACK":
                return m.type
        g.conn.select(0.02)
    raise AssertionError("no MISSION_ACK")


def download(g, mission_type: int = 0) -> list:
    g.mav.mission_request_list_send(1, 1, mission_type)
    cnt = g.wait("MISSION_COUNT", timeout=3)
    assert cnt is not None
    out = []
    for seq in range(cnt.count):
        g.mav.mission_request_int_send(1, 1, seq, mission_type)
        it = g.wait("MISSION_ITEM_INT", lambda m: m.seq == seq, 3)
        assert it is not None
        out.append(it)
    g.mav.mission_ack_send(1, 1, 0, mission_type)
    return out


def test_a_lost_mission_request_is_asked_again_and_the_upload_completes(emulator) -> None:
    """ArduPilot's MissionItemProtocol asks again for the item it wants every second until the
    upload's 8 s timeout: a MISSION_REQUEST_INT lost on the way (here: ignored by the ground
    station) does not end the upload (a ground station's full socket ended one in a fleet test)."""
    e = emulator(speedup=10)
    g = e.gcs()
    assert g.wait("HEARTBEAT", timeout=10) is not None
    fence = [(5001, 444056000 + dy, 89463000 + dx, (4, 0, 0, 0)) for dy, dx in ((-900, -900), (900, -900), (900, 900), (-900, 900))]
    g.mav.mission_count_send(1, 1, len(fence), 1)
    first = g.wait("MISSION_REQUEST_INT", lambda m: m.mission_type == 1, 3)
    assert first is not None and first.seq == 0
    t_first = g.t_boot_ms
    again = g.wait("MISSION_REQUEST_INT", lambda m: m.mission_type == 1, 3)  # not answered: asked again
    assert again is not None and again.seq == 0
    assert 0.8 <= (g.t_boot_ms - t_first) / 1000.0 <= 1.5, g.t_boot_ms - t_first  # ≈ 1 s of the boat's time later
    assert upload_answering(g, fence, 1, first=again) == 0  # MAV_MISSION_ACCEPTED


def upload_answering(g, items: list[tuple[int, int, int, tuple]], mission_type: int, first) -> int:
    """The rest of an upload from its request ``first`` on: the MISSION_ACK type."""
    pending = [first]
    end = time.monotonic() + 5
    while time.monotonic() < end:
        for m in pending + g.poll():
            if m.get_type() == "MISSION_REQUEST_INT" and m.mission_type == mission_type:
                cmd, lat, lon, params = items[m.seq]
                g.mav.mission_item_int_send(1, 1, m.seq, 0, cmd, 0, 1, *params, lat, lon, 0.0, mission_type)
            elif m.get_type() == "MISSION_ACK" and m.mission_type == mission_type:
                return m.type
        pending = []
        g.conn.select(0.02)
    raise AssertionError("no MISSION_ACK")


def test_mission_upload_download_and_auto_flies_it_then_rtl_goes_home(emulator) -> None:
    e = emulator(speedup=10)
    g = e.gcs()
    assert g.wait("HEARTBEAT", lambda m: m.custom_mode == HOLD, 10) is not None
    home = download(g)
    assert len(home) == 1 and home[0].command == 16 and home[0].x == round(Home().lat * 1e7)  # item 0: home
    wp1, wp2 = lat_lon_e7(15.0, 0.0), lat_lon_e7(15.0, 15.0)
    plan = [(16, *lat_lon_e7(0, 0), (0, 0, 0, 0)), (16, *wp1, (0, 0, 0, 0)), (178, 0, 0, (1, 1.0, -1, 0)), (16, *wp2, (0, 0, 0, 0))]
    assert upload(g, plan) == 0
    got = download(g)
    assert [(m.command, m.x, m.y) for m in got[1:]] == [(c, la, lo) for c, la, lo, _ in plan[1:]]
    fence = [(5003, *lat_lon_e7(50, 50), (4, 0, 0, 0)), (5003, *lat_lon_e7(-50, 50), (4, 0, 0, 0))]
    assert upload(g, fence, mission_type=1) == 0
    assert [(m.command, m.x) for m in download(g, 1)] == [(c, la) for c, la, _, _ in fence]
    assert len(download(g)) == 4  # the fence did not touch the plan
    assert g.command(400, 1).result == 0
    assert g.command(176, 1, AUTO).result == 0
    assert g.wait("HEARTBEAT", lambda m: m.custom_mode == AUTO, 2) is not None
    reached: list[int] = []
    end = time.monotonic() + 8  # ≈ 30 m at 1–1.5 m/s: 30 s emulated
    while time.monotonic() < end and g.last["HEARTBEAT"].custom_mode != HOLD:
        reached += [m.seq for m in g.poll() if m.get_type() == "MISSION_ITEM_REACHED"]
        g.conn.select(0.02)
    assert reached == [1, 3] and g.last["HEARTBEAT"].custom_mode == HOLD  # MIS_DONE_BEHAVE 0: HOLD
    x, y = local_pos(g)
    assert math.hypot(x - 15, y - 15) < 3.0
    assert g.command(20).result == 0  # NAV_RETURN_TO_LAUNCH
    assert g.wait("HEARTBEAT", lambda m: m.custom_mode == RTL, 2) is not None
    g.collect(3.0)  # 30 s emulated: 21 m home at 1.5 m/s
    assert math.hypot(*local_pos(g)) < 3.0


def test_guided_go_to_by_reposition_and_by_mission_item_current_2_with_change_speed(emulator) -> None:
    e = emulator(speedup=10)
    g = e.gcs()
    assert g.wait("HEARTBEAT", lambda m: m.custom_mode == HOLD, 10) is not None
    lat, lon = lat_lon_e7(30.0, 0.0)
    g.mav.command_int_send(1, 1, 6, 192, 0, 0, -1, 0, 0, 0, lat, lon, 0)  # DO_REPOSITION out of GUIDED, no flag
    assert g.wait("COMMAND_ACK", lambda m: m.command == 192, 2).result == 2  # DENIED (Rover)
    assert g.command(400, 1).result == 0
    g.mav.command_int_send(1, 1, 6, 192, 0, 0, 0.7, 1, 0, 0, lat, lon, 0)  # CHANGE_MODE flag, 0.7 m/s
    assert g.wait("COMMAND_ACK", lambda m: m.command == 192, 2).result == 0
    assert g.wait("HEARTBEAT", lambda m: m.custom_mode == GUIDED, 2) is not None
    g.collect(0.8)
    assert g.last["GLOBAL_POSITION_INT"].vx == pytest.approx(70, abs=5)  # the reposition's speed
    assert g.command(178, 1, 1.2).result == 0  # DO_CHANGE_SPEED 1.2 m/s
    g.collect(0.5)
    assert g.last["GLOBAL_POSITION_INT"].vx == pytest.approx(120, abs=6)
    assert g.wait("MISSION_ITEM_REACHED", timeout=4) is not None
    lat2, lon2 = lat_lon_e7(30.0, -10.0)
    g.mav.mission_item_int_send(1, 1, 0, 6, 16, 2, 0, 0, 0, 0, 0, lat2, lon2, 0)  # current=2: guided go-to
    ack = g.wait("MISSION_ACK", timeout=2)
    assert ack is not None and ack.type == 0
    assert g.wait("STATUSTEXT", lambda m: "Reached destination" in m.text, 3) is not None
    x, y = local_pos(g)
    assert math.hypot(x - 30, y + 10) < 3.0


def test_gps_noise_fix_loss_refuses_arming_with_prearm_text_and_ekf_flags(emulator) -> None:
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    e = emulator("--gps", "plain", speedup=10)
    g = e.gcs()
    assert g.wait("HEARTBEAT", lambda m: m.custom_mode == HOLD, 10) is not None
    xs = [(m.x, m.y) for m in g.collect(3.0) if m.get_type() == "LOCAL_POSITION_NED"]  # the boat is at rest at (0, 0)
    err = [math.hypot(x, y) for x, y in xs]
    rms = math.sqrt(sum(v * v for v in err) / len(err))
    assert 0.3 < rms < 5.0 and max(err) > 0.1, rms  # a plain receiver: metres, not millimetres
    g.mav.request_data_stream_send(1, 1, 12, 2, 1)  # EXTRA3 (EKF_STATUS_REPORT) at 2 Hz, as DroneKit asks
    g.mav.param_set_send(1, 1, b"SIM_GPS_DISABLE", 1, 2)
    assert g.wait("GPS_RAW_INT", lambda m: m.fix_type == 1, 2) is not None
    ekf = g.wait("EKF_STATUS_REPORT", timeout=3)
    assert ekf.flags & mavlink.EKF_CONST_POS_MODE and not ekf.flags & mavlink.EKF_POS_HORIZ_ABS
    ack = g.command(400, 1)
    assert ack.result == 4  # FAILED, Rover's answer to a failing pre-arm check
    st = g.wait("STATUSTEXT", lambda m: m.text.startswith("PreArm:"), 2) or g.last.get("STATUSTEXT")
    assert st is not None and st.text == "PreArm: GPS 1: Bad fix"
    assert g.command(176, 1, GUIDED).result == 4  # GUIDED needs a position
    ss = g.wait("SYS_STATUS", timeout=3)
    assert not ss.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK


def test_a_full_disk_under_the_tlog_is_one_line_and_the_boat_goes_on(emulator) -> None:
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full on this system")
    e = emulator("--tlog", "/dev/full", speedup=5)  # the later --tlog wins
    g = e.gcs()
    g.guided_armed()
    g.collect(1.0, every=lambda: g.speed_heading(1.0, 0.0))
    assert e.proc.poll() is None
    assert local_pos(g)[0] > 1.0  # still flying
    assert e.stop() == 0
    err = e.proc.stderr.read().decode()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "tlog /dev/full" in lines[0] and "No space left" in lines[0], err
    assert e.stats()["tlog_errors"] >= 1


def alive(pid: int) -> bool:
    """Running (an orphan that exited may stay a zombie until someone reaps it: that is dead)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


def test_die_with_parent_ends_the_emulator_cleanly_when_its_parent_dies(tmp_path: Path) -> None:
    stats = tmp_path / "stats.json"
    tlog = tmp_path / "b.tlog"
    # a parent that starts the emulator and then is killed (as a crashed supervisor would be)
    parent = subprocess.Popen(
        [sys.executable, "-c", (
            "import subprocess, sys, time\n"
            f"p = subprocess.Popen([sys.executable, '-m', 'vehicle_sim', '--sysid', '1', '--mavlink', 'udpin:127.0.0.1:0', "
            f"'--die-with-parent', '--stats-file', {str(stats)!r}, '--tlog', {str(tlog)!r}], stdout=subprocess.PIPE)\n"
            "print(p.stdout.readline().decode().strip(), p.pid, flush=True)\n"
            "time.sleep(60)\n"
        )],
        stdout=subprocess.PIPE, cwd=REPO, start_new_session=True,
    )
    try:
        line = parent.stdout.readline().decode().split()
        assert line and line[0] == "READY", line
        child = int(line[-1])
        from comms.mavlink import open_connection

        gcs = open_connection(f"udpout:{line[1].split(':', 1)[1]}", 255, 190)
        gcs.mav.heartbeat_send(6, 8, 0, 0, 0)  # something to record
        assert gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=5) is not None
        gcs.close()
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(5)
        end = time.monotonic() + 10
        while time.monotonic() < end and alive(child):
            time.sleep(0.1)
        if alive(child):
            os.kill(child, signal.SIGKILL)
            raise AssertionError("the emulator outlived its parent by 10 s")
        assert stats.exists() and tlog.stat().st_size > 0  # the clean exit path: stats and tlog flushed
    finally:
        if parent.poll() is None:
            os.kill(parent.pid, signal.SIGKILL)
            parent.wait(5)
        parent.stdout.close()


def test_an_emulator_whose_launcher_died_while_it_started_ends_too(tmp_path: Path) -> None:
    """The supervisor passes its pid (``--parent-pid``): an emulator re-parented before it could
    look at its parent (its launcher killed in the half second it takes to start) ends at once,
    cleanly, instead of running for good (seen: three emulators of a lockstep flight left
    running after a Ctrl-C of the test suite)."""
    gone = subprocess.Popen(["true"])
    gone.wait(5)
    stats, tlog = tmp_path / "stats.json", tmp_path / "b.tlog"
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "vehicle_sim", "--sysid", "1", "--mavlink", "udpin:127.0.0.1:0", "--die-with-parent",
                        "--parent-pid", str(gone.pid), "--stats-file", str(stats), "--tlog", str(tlog)],
                       capture_output=True, text=True, cwd=REPO, timeout=30)
    assert r.returncode == 0, r.stderr[-2000:]
    assert time.monotonic() - t0 < 10, "the emulator outlived its launcher"
    assert r.stdout.startswith("READY") and stats.exists() and tlog.exists()  # the clean exit path
