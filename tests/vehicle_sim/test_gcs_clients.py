"""Real ground stations against a standalone emulator, each scripted as its own tutorial uses
it: DroneKit (dronekit2), MAVProxy (a subprocess fed on stdin) and MAVSDK (the C++ library's
Python binding). A pymavlink observer on a second endpoint of the boat checks, independently
of the client, that the boat really moved. Emulated time runs 2× (the clients' own timeouts
are wall time, and 2× keeps them comfortable on a loaded machine)."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

GUIDED = 15
SPEEDUP = 2.0
TARGET_NORTH_M = 20.0


def boat(emulator):
    """An emulator with two endpoints: [0] the observer's, [1] the client's."""
    e = emulator("--mavlink", "udpin:127.0.0.1:0", "--mavlink", "udpin:127.0.0.1:0", speedup=SPEEDUP)
    obs = e.gcs()  # on the first endpoint
    assert obs.wait("HEARTBEAT", lambda m: m.custom_mode == 4, 10) is not None, e.stderr()
    client_port = int(e.ready[1].rsplit(":", 1)[1])
    return e, obs, client_port


def north_of_home(obs, timeout: float = 3.0) -> float:
    m = obs.wait("LOCAL_POSITION_NED", timeout=timeout)
    assert m is not None
    return m.x


def wait_north(obs, metres: float, timeout: float) -> float:
    """Poll the observer until the boat is ``metres`` North of home (or time out); the last x."""
    end = time.monotonic() + timeout
    x = north_of_home(obs)
    while time.monotonic() < end and x < metres:
        obs.heartbeat()
        x = north_of_home(obs)
    return x


def target_lat_lon(north_m: float) -> tuple[float, float]:
    import pymap3d

    from missionfile import Home

    h = Home()
    lat, lon, _ = pymap3d.ned2geodetic(north_m, 0.0, 0.0, h.lat, h.lon, h.alt_m)
    return float(lat), float(lon)


@pytest.mark.timeout(90)
def test_dronekit_connects_ready_sees_an_armable_boat_and_simple_goto_moves_it(emulator) -> None:
    dronekit = pytest.importorskip("dronekit")
    e, obs, port = boat(emulator)
    t0 = time.monotonic()
    v = dronekit.connect(f"udpout:127.0.0.1:{port}", wait_ready=True, timeout=30, heartbeat_timeout=15)
    try:
        connect_s = time.monotonic() - t0
        assert connect_s < 10, connect_s  # parameters, GPS, mode, attitude all in
        assert v.parameters["WP_SPEED"] == pytest.approx(1.5) and v.parameters["SYSID_THISMAV"] == 1
        end = time.monotonic() + 10
        while not v.is_armable and time.monotonic() < end:  # EKF_STATUS_REPORT + GPS fix + not INITIALISING
            time.sleep(0.1)
        assert v.is_armable
        assert v.location.global_frame.alt is not None and v.location.global_frame.lat == pytest.approx(44.4056, abs=1e-4)
        v.mode = dronekit.VehicleMode("GUIDED")
        v.armed = True
        end = time.monotonic() + 10
        while not (v.armed and v.mode.name == "GUIDED") and time.monotonic() < end:
            time.sleep(0.1)
        assert v.armed and v.mode.name == "GUIDED"
        lat, lon = target_lat_lon(TARGET_NORTH_M)
        v.simple_goto(dronekit.LocationGlobalRelative(lat, lon, 0))  # MISSION_ITEM current=2
        x = wait_north(obs, TARGET_NORTH_M - 2.5, timeout=25)  # 20 m at 1.5 m/s, 2×: ≈ 8 s wall
        assert x >= TARGET_NORTH_M - 2.5, x
        assert v.location.global_relative_frame.lat > 44.4056 + 1e-4  # DroneKit sees it too
    finally:
        v.close()


@pytest.mark.timeout(90)
def test_mavproxy_fetches_parameters_lists_waypoints_and_guided_moves_the_boat(emulator, tmp_path: Path) -> None:
    exe = Path(sys.executable).with_name("mavproxy.py")
    if not exe.exists():
        pytest.skip("MAVProxy not installed (pip install MAVProxy)")
    from vehicle_sim.params import PARAM_SPECS

    e, obs, port = boat(emulator)
    lat, lon = target_lat_lon(TARGET_NORTH_M)
    mp = subprocess.Popen(
        [sys.executable, str(exe), f"--master=udpout:127.0.0.1:{port}", f"--state-basedir={tmp_path}"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd=tmp_path,
        env={**os.environ, "TERM": "dumb"},
    )
    # MAVProxy's console read as it prints (a thread): each command waits for the line that says
    # it is done, not a fixed sleep (those were 14.5 s of every run)
    chunks: list[bytes] = []

    def reader() -> None:
        assert mp.stdout is not None
        for line in iter(mp.stdout.readline, b""):
            chunks.append(line)

    def console() -> str:
        return b"".join(chunks).decode(errors="replace")

    def say(cmd: str, until: str, count: int = 1, timeout_s: float = 20.0) -> None:
        """``cmd`` on MAVProxy's stdin, then wait until ``until`` is printed ``count`` times in all."""
        assert mp.stdin is not None
        mp.stdin.write((cmd + "\n").encode())
        mp.stdin.flush()
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and console().count(until) < count:
            time.sleep(0.05)

    t_read = threading.Thread(target=reader, daemon=True)
    t_read.start()
    received = f"Received {len(PARAM_SPECS)} parameters"
    try:
        end = time.monotonic() + 20
        while time.monotonic() < end and received not in console():  # connect, first parameter download
            time.sleep(0.05)
        say("param fetch", received, count=2)
        say("param show WP_SPEED", "WP_SPEED         1.5")
        say("wp list", "Saved 1 waypoints")
        say("mode GUIDED", "DO_SET_MODE: ACCEPTED")
        say("arm throttle", "COMPONENT_ARM_DISARM: ACCEPTED")
        say(f"guided {lat:.7f} {lon:.7f} 0", "", timeout_s=0)  # the observer below sees it move
        x = wait_north(obs, TARGET_NORTH_M - 2.5, timeout=25)
    finally:
        # the end of its console's input (a Ctrl-D): MAVProxy does not end on SIGTERM (that waited
        # 10 s, then SIGKILL); on EOF it unloads its modules and exits in a fraction of a second
        try:
            assert mp.stdin is not None
            mp.stdin.close()
            mp.wait(timeout=5)
        except (OSError, subprocess.TimeoutExpired):
            mp.kill()
            mp.wait(timeout=5)
        t_read.join(timeout=5)
    out = b"".join(chunks)
    text = out.decode(errors="replace")

    assert f"Received {len(PARAM_SPECS)} parameters" in text, text[-3000:]
    assert "WP_SPEED         1.5" in text
    assert "Saved 1 waypoints" in text  # home, item 0
    assert "DO_SET_MODE: ACCEPTED" in text and "COMPONENT_ARM_DISARM: ACCEPTED" in text
    assert "UNSUPPORTED" not in text and "fence breach" not in text.lower(), text[-3000:]
    assert x >= TARGET_NORTH_M - 2.5, (x, text[-2000:])


@pytest.mark.timeout(90)
def test_mavsdk_health_all_ok_lists_parameters_downloads_the_mission_and_goto_moves_it(emulator) -> None:
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.info import Info
    from mavsdk.plugins.mission_raw import MissionRaw
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import Telemetry

    e, obs, port = boat(emulator)
    m = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
    try:
        m.add_any_connection(f"udpout://127.0.0.1:{port}")
        system = m.first_autopilot(15)
        assert system is not None
        tel = Telemetry(system)
        end = time.monotonic() + 15
        while not tel.health_all_ok() and time.monotonic() < end:
            time.sleep(0.2)
        assert tel.health_all_ok(), tel.health()
        params = Param(system).get_all_params()
        names = {p.name for p in params.int_params} | {p.name for p in params.float_params}
        assert {"SYSID_THISMAV", "WP_SPEED", "CRUISE_SPEED", "FS_GCS_ENABLE", "SYSID_MYGCS", "WP_RADIUS"} <= names
        items = MissionRaw(system).download_mission()
        assert len(items) == 1 and items[0].command == 16  # home only: an empty plan
        version = Info(system).get_version()
        assert (version.flight_sw_major, version.flight_sw_minor) == (4, 5)
        assert int(Info(system).get_identification().legacy_uid) != 0
        action = Action(system)
        action.arm()
        lat, lon = target_lat_lon(TARGET_NORTH_M)
        action.goto_location(lat, lon, tel.position().absolute_altitude_m, 0.0)  # COMMAND_INT DO_REPOSITION
        x = wait_north(obs, TARGET_NORTH_M - 2.5, timeout=25)
        assert x >= TARGET_NORTH_M - 2.5, x
    finally:
        m.destroy()
