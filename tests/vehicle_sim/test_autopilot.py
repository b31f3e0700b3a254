"""The autopilot state machine (no sockets, no clocks), the link helpers, and bad CLI input."""

from __future__ import annotations

import math
import socket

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
    Mode,
    Result,
    Setpoint,
    SetpointKind,
    decode_type_mask,
)

P0 = (0.0, 0.0)


def ready(params: AutopilotParams = AutopilotParams()) -> Autopilot:
    ap = Autopilot(params)
    ap.tick(params.init_time_s, P0, 0.0)
    assert ap.mode == Mode.HOLD
    return ap


def test_type_masks_decode_as_rover_reads_them() -> None:
    sp = decode_type_mask(MASK_VELOCITY_YAW, 9, 9, 0.0, 1.0, 0.3, 0)
    assert sp == Setpoint(SetpointKind.VELOCITY_YAW, vn_mps=0.0, ve_mps=1.0, yaw_rad=0.3)
    assert decode_type_mask(MASK_VELOCITY, 0, 0, 1, 1, 0, 0).kind == SetpointKind.VELOCITY
    assert decode_type_mask(MASK_POSITION, 3, 4, 0, 0, 0, 0) == Setpoint(SetpointKind.POSITION, x_m=3, y_m=4)
    assert decode_type_mask(MASK_YAW, 0, 0, 0, 0, 1.0, 0).kind == SetpointKind.YAW
    assert "acceleration" in decode_type_mask(MASK_VELOCITY & ~(64 | 128), 0, 0, 1, 0, 0, 0)  # AX, AY not masked out
    assert decode_type_mask(MASK_VELOCITY | 8, 0, 0, 1, 0, 0, 0).startswith("type_mask")  # VX ignored → no group
    assert decode_type_mask(MASK_VELOCITY_YAW, 0, 0, math.nan, 0, 0, 0) == "non-finite field"
    # NaN in an ignored field does not matter (Rover never reads it)
    assert isinstance(decode_type_mask(MASK_VELOCITY, math.nan, math.nan, 1, 0, math.nan, math.nan), Setpoint)


@given(st.integers(0, 0xFFFF), st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=6, max_size=6))
def test_decoder_never_raises_and_never_passes_non_finite(mask: int, vals: list[float]) -> None:
    sp = decode_type_mask(mask, *vals)
    if isinstance(sp, Setpoint):
        assert all(math.isfinite(getattr(sp, f)) for f in ("x_m", "y_m", "vn_mps", "ve_mps", "yaw_rad", "yaw_rate_rps"))


def test_setpoints_need_armed_and_guided_and_are_clamped() -> None:
    ap = ready()
    sp = Setpoint(SetpointKind.VELOCITY_YAW, vn_mps=3.0, ve_mps=0.0, yaw_rad=1.0)
    assert ap.setpoint(sp, 1.0, 0.0) is not None  # HOLD, disarmed
    assert ap.arm(True, 1.0) == Result.ACCEPTED
    assert ap.setpoint(sp, 1.0, 0.0) is not None  # HOLD, armed
    assert ap.set_mode(Mode.GUIDED, 1.0, P0, 0.0) == Result.ACCEPTED
    assert ap.setpoint(sp, 1.0, 0.0) is None
    assert ap.references(1.0, P0, 0.0) == (1.5, 1.0)  # clamped to max_speed_mps
    assert (ap.setpoints_accepted, ap.setpoints_ignored) == (1, 2)
    ap.arm(False, 2.0)
    assert ap.references(2.0, P0, 0.0)[0] == 0.0


def test_initialising_refuses_arming_and_mode_changes() -> None:
    ap = Autopilot(AutopilotParams())
    assert ap.mode == Mode.INITIALISING and ap.system_status() == 1
    assert ap.arm(True, 0.1) == Result.DENIED
    assert ap.set_mode(Mode.GUIDED, 0.1, P0, 0.0) == Result.DENIED
    assert ap.set_mode(99, 0.1, P0, 0.0) == Result.DENIED


def test_guided_timeout_stops_once_and_says_so() -> None:
    ap = ready()
    ap.arm(True, 1.0)
    ap.set_mode(Mode.GUIDED, 1.0, P0, 0.0)
    ap.pop_events()
    ap.setpoint(Setpoint(SetpointKind.VELOCITY, vn_mps=1.0), 10.0, 0.0)
    for t in (11.0, 12.0, 13.0):
        ap.tick(t, P0, 0.0)
        assert ap.references(t, P0, 0.0)[0] == 1.0
    ap.tick(13.02, P0, 0.0)
    assert ap.references(13.02, P0, 0.0)[0] == 0.0
    ap.tick(20.0, P0, 0.0)
    ev = ap.pop_events()
    assert len(ev) == 1 and "not received" in ev[0].text and ev[0].t_s == pytest.approx(13.02)


def test_position_target_pursuit_reaches_and_holds() -> None:
    ap = ready(AutopilotParams(cruise_speed_mps=1.0, wp_radius_m=2.0))
    ap.arm(True, 1.0)
    ap.set_mode(Mode.GUIDED, 1.0, P0, 0.0)
    ap.setpoint(Setpoint(SetpointKind.POSITION, x_m=0.0, y_m=20.0), 1.0, 0.0)
    u, psi = ap.references(1.0, P0, 0.0)
    assert u == 1.0 and psi == pytest.approx(math.pi / 2)
    assert ap.references(2.0, (0.0, 17.0), 0.0)[0] == pytest.approx(0.75)  # slows down near the point
    assert ap.references(3.0, (0.0, 18.5), 0.0)[0] == 0.0  # reached
    ap.tick(100.0, (0.0, 18.5), 0.0)  # no GUID_TIMEOUT for position targets
    assert ap.references(100.0, (0.0, 18.5), 0.0)[0] == 0.0
    assert ap.references(101.0, (0.0, 15.0), 0.0)[0] > 0  # pushed away: comes back


def test_gcs_failsafe_holds_after_timeout_only_once_a_gcs_was_heard() -> None:
    ap = ready(AutopilotParams(gcs_failsafe_timeout_s=2.0))
    ap.arm(True, 1.0)
    ap.set_mode(Mode.GUIDED, 1.0, P0, 0.0)
    ap.tick(10.0, P0, 0.0)
    assert ap.mode == Mode.GUIDED  # never heard a GCS: failsafe not armed (Rover)
    ap.gcs_heartbeat(10.0)
    ap.tick(12.5, P0, 0.0)
    assert ap.mode == Mode.HOLD and ap.failsafe and ap.system_status() == 5
    ap.gcs_heartbeat(13.0)
    assert not ap.failsafe and ap.system_status() == 3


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
