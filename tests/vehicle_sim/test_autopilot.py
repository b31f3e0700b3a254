"""The autopilot state machine (no sockets, no clocks), the link helpers, and bad CLI input."""

from __future__ import annotations

import math
import socket

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from comms.mavlink import SigningError, boat_port, default_connection, load_key_file, parse_connection, parse_key_hex
from vehicle_sim.autopilot import (
    MASK_POSITION,
    MASK_VELOCITY,
    MASK_VELOCITY_YAW,
    MASK_YAW,
    Autopilot,
    AutopilotParams,
    GuidedTarget,
    MissionItem,
    Mode,
    Result,
    TargetKind,
    decode_attitude_target,
    decode_position_target,
)
from vehicle_sim.params import ParamTable

P0 = (0.0, 0.0)
SOUTH_WEST = math.radians(-135)


def ready(**params: float) -> Autopilot:
    ap = Autopilot(AutopilotParams(), ParamTable(params))
    ap.position_ok = True
    ap.observe(P0, 0.0)
    ap.tick(0.5)
    assert ap.mode == Mode.HOLD and ap.home_set and ap.ekf_origin_set
    return ap


def decode(mask: int, vx: float = 0.0, vy: float = 0.0, yaw: float = 0.0, rate: float = 0.0, body: bool = False, psi: float = 0.0, x: float = 0.0, y: float = 0.0):
    return decode_position_target(mask, body, psi, x, y, vx, vy, yaw, rate, 1.5)


def test_world_velocity_with_yaw_drives_astern_for_southward_headings() -> None:
    """Rover's speed_dir: velocity + yaw used and vx < 0 → negative speed, whatever the frame.
    The old agent encoding (mask 2535, v = u(cos ψ, sin ψ), yaw ψ) reverses at |ψ| > 90°."""
    u = 1.0
    north = decode(MASK_VELOCITY_YAW, u * math.cos(0.3), u * math.sin(0.3), yaw=0.3)
    assert north == GuidedTarget(TargetKind.HEADING_AND_SPEED, speed_mps=1.0, heading_rad=pytest.approx(0.3))
    south = decode(MASK_VELOCITY_YAW, u * math.cos(SOUTH_WEST), u * math.sin(SOUTH_WEST), yaw=SOUTH_WEST)
    assert south.speed_mps == pytest.approx(-1.0) and south.heading_rad == pytest.approx(SOUTH_WEST)
    # the agent's encoding: velocity only, forward in every heading
    for psi in np.linspace(-math.pi, math.pi, 37):
        t = decode(MASK_VELOCITY, u * math.cos(psi), u * math.sin(psi))
        assert t.speed_mps == pytest.approx(1.0) and math.cos(t.heading_rad - psi) == pytest.approx(1.0)
    # velocity + yaw rate: vx < 0 reverses too
    assert decode(1511, -0.5, 0.0, rate=0.1).speed_mps == pytest.approx(-0.5)


def test_rover_type_mask_rules() -> None:
    assert decode(MASK_VELOCITY, 3.0, 4.0).speed_mps == 1.5  # capped at WP_SPEED (speed_max 1.5 here)
    assert decode(MASK_VELOCITY, 0.0, 0.0).heading_rad == 0.0  # a zero vector means North to Rover
    assert decode(MASK_VELOCITY, 0.0, 0.0, body=True, psi=1.0).heading_rad == pytest.approx(1.0)  # body: + heading
    assert decode(MASK_VELOCITY_YAW, 1.0, 0.0, yaw=0.5, body=True, psi=1.0).heading_rad == pytest.approx(1.5)
    assert decode(MASK_POSITION, x=3, y=4) == GuidedTarget(TargetKind.WAYPOINT, x_m=3, y_m=4)
    # position used wins over velocity (Rover returns after set_desired_location)
    assert decode(MASK_POSITION & ~(8 | 16), 1.0, 0.0, x=3, y=4).kind == TargetKind.WAYPOINT
    assert decode(MASK_YAW, yaw=1.0) == GuidedTarget(TargetKind.HEADING_AND_SPEED, speed_mps=0.0, heading_rad=1.0)
    assert decode(MASK_VELOCITY & ~(64 | 128), 1.0) == "acceleration"  # AX, AY not masked out
    assert decode(MASK_VELOCITY & ~4 & ~32 & ~256, 1.0).speed_mps == 1.0  # Z, VZ, AZ bits are never read
    assert decode(MASK_VELOCITY | 8, 1.0) is None  # VX ignored → no velocity; nothing else used: nothing
    assert decode(MASK_VELOCITY_YAW & ~2048, 1.0) is None  # velocity + yaw + yaw rate: no such case in Rover
    assert decode(MASK_VELOCITY_YAW, math.nan) == "non-finite field"
    # NaN in an ignored field does not matter (Rover never reads it)
    assert decode_position_target(MASK_VELOCITY, False, 0.0, math.nan, math.nan, 1, 0, math.nan, math.nan, 1.5).speed_mps == 1.0


def test_attitude_target_thrust_is_a_fraction_of_the_default_speed() -> None:
    half = math.sqrt(0.5)
    t = decode_attitude_target(4, (half, 0.0, 0.0, half), 0.0, 0.5, 1.5)  # yaw 90°, half thrust
    assert t.speed_mps == pytest.approx(0.75) and t.heading_rad == pytest.approx(math.pi / 2)
    assert decode_attitude_target(0, (1, 0, 0, 0), 0.2, -1.0, 1.5) == GuidedTarget(TargetKind.TURN_RATE_AND_SPEED, speed_mps=-1.5, turn_rate_rps=0.2)
    assert decode_attitude_target(64, (1, 0, 0, 0), 0.0, 1.0, 1.5) is None  # throttle ignored


@given(st.integers(0, 0xFFFF), st.booleans(), st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=7, max_size=7))
def test_decoder_never_raises_and_never_passes_non_finite(mask: int, body: bool, vals: list[float]) -> None:
    t = decode_position_target(mask, body, *vals, 1.5)
    if isinstance(t, GuidedTarget):
        assert all(math.isfinite(getattr(t, f)) for f in ("x_m", "y_m", "speed_mps", "heading_rad", "turn_rate_rps"))
        assert abs(t.speed_mps) <= 1.5


def test_setpoints_are_taken_in_guided_armed_or_not_and_acted_on_only_armed() -> None:
    ap = ready()
    fwd = GuidedTarget(TargetKind.HEADING_AND_SPEED, speed_mps=1.2, heading_rad=1.0)
    assert ap.guided_setpoint(fwd, 1.0) is not None  # HOLD: Rover ignores setpoints
    assert ap.set_mode(Mode.GUIDED, 1.0) == Result.ACCEPTED  # GUIDED while disarmed
    assert ap.guided_setpoint(fwd, 1.0) is None  # taken...
    assert ap.references(1.0) == (0.0, pytest.approx(0.0))  # ... but the motors are off
    assert ap.arm(True, 1.5) == Result.ACCEPTED
    assert ap.references(1.5) == (1.2, 1.0)  # armed within 3 s of the setpoint: it drives
    assert (ap.setpoints_accepted, ap.setpoints_ignored) == (1, 1)
    ap.arm(False, 2.0)
    assert ap.references(2.0)[0] == 0.0


def test_initialising_refuses_arming_with_a_prearm_text_and_mode_changes() -> None:
    ap = Autopilot(AutopilotParams(), ParamTable())
    assert ap.mode == Mode.INITIALISING and ap.system_status() == 2
    assert ap.arm(True, 0.1) == Result.FAILED
    assert [e.text for e in ap.pop_events()] == ["PreArm: AHRS: waiting for home"]
    assert ap.set_mode(Mode.GUIDED, 0.1) == Result.FAILED
    assert ap.arm(True, 0.1, force=True) == Result.ACCEPTED  # param2 21196 skips the checks


def test_no_fix_refuses_arming_and_position_modes_and_holds() -> None:
    ap = ready()
    ap.position_ok = False
    assert ap.arm(True, 1.0) == Result.FAILED and ap.pop_events()[-1].text == "PreArm: GPS 1: Bad fix"
    assert ap.set_mode(Mode.GUIDED, 1.0) == Result.FAILED
    ap.position_ok = True
    ap.arm(True, 1.0)
    ap.set_mode(Mode.GUIDED, 1.0)
    ap.position_ok = False
    ap.tick(2.0)
    assert ap.mode == Mode.HOLD and ap.system_status() == 5  # EKF failsafe


def test_guided_timeout_loiters_at_the_stopping_point_and_says_so_once() -> None:
    ap = ready()
    ap.arm(True, 1.0)
    ap.set_mode(Mode.GUIDED, 1.0)
    ap.pop_events()
    ap.guided_setpoint(GuidedTarget(TargetKind.HEADING_AND_SPEED, speed_mps=1.0, heading_rad=0.0), 10.0)
    for t in (11.0, 12.0, 13.0):
        ap.tick(t)
        assert ap.references(t)[0] == 1.0
    ap.observe((10.0, 0.0), 0.0, (1.0, 0.0))
    ap.tick(13.02)
    assert ap.references(13.02)[0] == 0.0  # inside LOIT_RADIUS of its stopping point
    assert ap.desired_location() == pytest.approx((10.5, 0.0))  # p + v|v|/(2 WP_ACCEL)
    ap.observe((10.5, -6.0), 0.0, (0.0, 0.0))  # the current pushes it 6 m West
    u, psi = ap.references(14.0)
    # drives back East; Rover's ModeLoiter halves the speed at a 90° yaw error
    assert u == pytest.approx(min(1.5, 0.5 * (6.0 - 2.0)) * 0.5) and psi == pytest.approx(math.pi / 2)
    ap.tick(20.0)
    ev = ap.pop_events()
    assert len(ev) == 1 and "not received last 3secs" in ev[0].text and ev[0].t_s == pytest.approx(13.02)


def test_go_to_reaches_then_loiters_and_change_speed_applies() -> None:
    ap = ready(WP_SPEED=1.0, WP_RADIUS=2.0)
    ap.arm(True, 1.0)
    ap.set_mode(Mode.GUIDED, 1.0)
    assert ap.go_to(0.0, 20.0, 1.0)
    u, psi = ap.references(1.0)
    assert u == 1.0 and psi == pytest.approx(math.pi / 2)
    assert ap.set_desired_speed(0.6) and ap.references(1.1)[0] == 0.6  # DO_CHANGE_SPEED
    ap.observe((0.0, 18.5), 0.0)
    assert ap.references(3.0)[0] == 0.0  # reached (WP_RADIUS)
    assert any(e.reached_seq == 0 for e in ap.pop_events())
    ap.tick(100.0)  # no timeout for go-to
    ap.observe((0.0, 15.0), 0.0)
    assert ap.references(101.0)[0] > 0  # pushed beyond LOIT_RADIUS: comes back
    ap.guided_setpoint(GuidedTarget(TargetKind.HEADING_AND_SPEED, speed_mps=1.0), 102.0)
    assert not ap.set_desired_speed(0.5)  # Rover refuses it in the heading-and-speed sub-mode


def test_parameters_change_behaviour_at_once() -> None:
    ap = ready()
    assert ap.speed_default_mps == 1.5
    ap.params.set("WP_SPEED", 0.0)
    assert ap.speed_default_mps == ap.params["CRUISE_SPEED"] == 1.0  # WP_SPEED 0 → CRUISE_SPEED
    assert ap.params.set("WP_RADIUS", -3) == 0.1 and ap.params.set("NO_SUCH", 1) is None
    assert ap.params.set("FS_GCS_ENABLE", 1.4) == 1.0  # integer parameters are rounded


def test_auto_flies_the_plan_then_holds_and_rtl_goes_home() -> None:
    ap = ready(WP_SPEED=1.0)
    ap.mission = [
        MissionItem(1, 0, 16, (0, 0, 0, 0), 0, 0, 0.0, x_m=10.0, y_m=0.0),
        MissionItem(2, 0, 178, (1, 0.7, -1, 0), 0, 0, 0.0),  # DO_CHANGE_SPEED 0.7 m/s
        MissionItem(3, 0, 16, (0, 0, 0, 0), 0, 0, 0.0, x_m=10.0, y_m=10.0),
    ]
    ap.arm(True, 1.0)
    assert ap.set_mode(Mode.AUTO, 1.0) == Result.ACCEPTED
    assert ap.references(1.0) == (1.0, 0.0)
    ap.observe((9.0, 0.0), 0.0)
    u, psi = ap.references(11.0)  # item 1 reached, the speed item runs, item 3 is next
    ap.observe((9.0, 0.5), 0.0)
    u, psi = ap.references(11.1)
    assert ap.mission_current == 3 and u == pytest.approx(0.7) and psi == pytest.approx(math.atan2(9.5, 1.0))
    ap.observe((10.0, 9.0), 0.0)
    ap.references(30.0)
    assert ap.mode == Mode.HOLD and [e.reached_seq for e in ap.pop_events() if e.reached_seq > 0] == [1, 3]
    assert ap.set_mode(Mode.RTL, 31.0) == Result.ACCEPTED
    u, psi = ap.references(31.0)
    assert u == 1.0 and psi == pytest.approx(math.atan2(-9.0, -10.0))


def test_gcs_failsafe_counts_only_sysid_mygcs_after_fs_gcs_timeout_plus_fs_timeout() -> None:
    ap = ready(FS_GCS_ENABLE=1, FS_GCS_TIMEOUT=2.0, FS_TIMEOUT=1.5)
    ap.arm(True, 1.0)
    ap.set_mode(Mode.GUIDED, 1.0)
    ap.tick(10.0)
    assert ap.mode == Mode.GUIDED  # never heard the GCS: no failsafe (Rover)
    ap.gcs_heartbeat(10.0)
    ap.tick(12.5)
    assert ap.mode == Mode.GUIDED  # condition on since 12.0, FS_TIMEOUT not over
    ap.tick(13.6)
    assert ap.mode == Mode.HOLD and ap.failsafe and ap.system_status() == 5
    ap.gcs_heartbeat(14.0)
    ap.tick(14.0)
    assert not ap.failsafe and ap.system_status() == 3
    assert [e.text for e in ap.pop_events() if "Failsafe" in e.text] == ["GCS Failsafe", "GCS Failsafe Cleared"]


def test_link_helpers() -> None:
    assert boat_port(1) == 14560 and boat_port(3, 1) == 14581
    assert default_connection(2) == "udpin:127.0.0.1:14570"
    assert parse_connection("udpout:10.0.0.3:14550") == ("udpout", "10.0.0.3", 14550)
    for bad in ("tcp:1.2.3.4:5", "udpin:host", "udpout:h:0", "udpin:h:70000"):
        with pytest.raises(ValueError):
            parse_connection(bad)
    key = bytes(range(32))
    assert parse_key_hex(key.hex()) == key and parse_key_hex("0x" + key.hex().upper()) == key
    for bad in ("zz" * 32, "ab" * 31):
        with pytest.raises(SigningError):
            parse_key_hex(bad)


def test_key_files(tmp_path) -> None:
    key = bytes(range(32))
    (tmp_path / "hex").write_text(key.hex() + "\n")
    (tmp_path / "raw").write_bytes(key)
    (tmp_path / "bad").write_text("nope")
    assert load_key_file(tmp_path / "hex") == key == load_key_file(tmp_path / "raw")
    for bad in ("bad", "missing"):
        with pytest.raises(SigningError):
            load_key_file(tmp_path / bad)


@pytest.mark.parametrize(
    "args,words",
    [
        (["--sysid", "1", "--start", "1,2"], "--start"),
        (["--sysid", "1", "--start", "1,nan,3"], "--start"),
        (["--sysid", "1", "--signing-key", "abc"], "signing key"),
        (["--sysid", "0"], "--sysid"),
        (["--sysid", "1", "--mavlink", "tcp:1.2.3.4:5"], "connection"),
        (["--sysid", "1", "--mission", "/nonexistent.yaml"], "no such file"),
        (["--sysid", "1", "--speedup", "-1"], "--speedup"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(run_cli, args: list[str], words: str) -> None:
    r = run_cli(*args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0] and "Traceback" not in r.stderr, r.stderr


def test_port_in_use_is_exit_2(run_cli) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        r = run_cli("--sysid", "1", "--mavlink", f"udpin:127.0.0.1:{port}")
    assert r.returncode == 2 and "port in use" in r.stderr, r.stderr


def test_bad_mission_is_exit_2(run_cli, tmp_path) -> None:
    f = tmp_path / "m.yaml"
    f.write_text("name: x\nfleet: {count: 2}\npath: {kind: course, course_deg: 90}\nvehicle: {max_speed_mps: -1}\n")
    r = run_cli("--sysid", "1", "--mission", str(f))
    assert r.returncode == 2 and "max_speed_mps" in r.stderr, r.stderr
