"""The pilot and the autopilot take the boat, as on a Rover (issue 22): RC_CHANNELS_OVERRIDE with
the mode switch and the sticks, the battery failsafe's RTL home then loiter, LOITER against a
current, HOLD drifting with it, and the speed loop over ground against through the water.

Real ``vehicle-sim`` processes over real UDP (conftest), accelerated; every figure asserted was
measured on this machine (the comment beside it says what it was)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from conftest import Gcs

GUIDED, HOLD = 15, 4

MANUAL, LOITER, RTL = 0, 5, 11
NO_CHANGE = 65535


def mission(tmp: Path, name: str, vehicle: str, current: str = "{speed_mps: 0.0}") -> Path:
    f = tmp / f"{name}.yaml"
    f.write_text(
        f"name: {name}\nfleet: {{count: 1}}\npath: {{kind: course, course_deg: 0}}\n"
        f"vehicle: {vehicle}\ndisturbance: {{current: {current}}}\n"
    )
    return f


def pos(g: Gcs) -> tuple[float, float, float]:
    """North, East [m] and emulated time [s] of the last LOCAL_POSITION_NED."""
    m = g.last["LOCAL_POSITION_NED"]
    return m.x, m.y, m.time_boot_ms / 1000.0


def rc(g: Gcs, chans: dict[int, int]) -> None:
    """One RC_CHANNELS_OVERRIDE: the given channels, the others left as they are (UINT16_MAX for 1-8, 0 for 9-18)."""
    raw = [chans.get(i, NO_CHANGE if i <= 8 else 0) for i in range(1, 19)]
    g.mav.rc_channels_override_send(g.target, 1, *raw)


def until(g: Gcs, cond, timeout: float, every=None) -> list[str] | None:
    """Poll (calling ``every()`` each 50 ms) until ``cond(texts)`` holds, ``texts`` the
    STATUSTEXTs seen so far: those, or None at the timeout."""
    import time

    texts: list[str] = []
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        texts += [m.text for m in g.collect(0.05, every) if m.get_type() == "STATUSTEXT"]
        if cond(texts):
            return texts
    return None


def goto(g: Gcs, north_m: float, east_m: float) -> None:
    """A position-only setpoint (type_mask 3580, LOCAL_NED): GUIDED drives there at WP_SPEED,
    with no setpoint timeout (so a loaded test process cannot stop the boat)."""
    g.mav.set_position_target_local_ned_send(0, g.target, 1, 1, 3580, north_m, east_m, 0, 0, 0, 0, 0, 0, 0, 0, 0)


def run_for(g: Gcs, emulated_s: float, every=None, wall_timeout: float = 10.0) -> None:
    """Collect (calling ``every()`` each 50 ms) until the boat's clock (LOCAL_POSITION_NED's
    time_boot_ms) has advanced ``emulated_s``: robust to a loaded machine slowing the emulator."""
    import time

    g.collect(0.05, every)
    t0 = pos(g)[2]
    end = time.monotonic() + wall_timeout
    while pos(g)[2] < t0 + emulated_s and time.monotonic() < end:
        g.collect(0.05, every)


def mode(g: Gcs) -> int | None:
    hb = g.last.get("HEARTBEAT")
    return None if hb is None else hb.custom_mode


def test_rc_override_mode_switch_takes_the_boat_to_manual_and_the_sticks_drive_it(emulator, tmp_path) -> None:
    # 5×: the overrides (every 50 ms wall) must come within RC_OVERRIDE_TIME (3 s emulated)
    e = emulator("--mission", str(mission(tmp_path, "rc", "{speed_over_ground: true}")), "--start", "0,0,0", speedup=5)
    g = e.gcs()
    g.guided_armed()
    intruder = e.gcs(sysid=200)  # not SYSID_MYGCS: Rover ignores its overrides
    intruder.collect(0.6, lambda: rc(intruder, {8: 1800, 3: 1900}))  # 3 s emulated
    g.collect(0.15)
    assert mode(g) == GUIDED
    sticks = {8: 1800, 3: 1900, 1: 1500}  # switch position 6 (MODE6 = MANUAL, Rover's default), full ahead, centred steering
    texts = until(g, lambda _: mode(g) == MANUAL, 3, lambda: rc(g, sticks))
    assert texts is not None and "Mode MANUAL" in texts, texts
    # full throttle: through-water speed demand = max_speed 1.5 m/s; ahead (North) along the heading
    run_for(g, 15.0, lambda: (rc(g, sticks), g.speed_heading(1.0, math.pi / 2)))  # setpoints East: ignored out of GUIDED
    x0, y0, t0 = pos(g)
    run_for(g, 10.0, lambda: rc(g, sticks))
    x1, y1, t1 = pos(g)
    v_north = (x1 - x0) / (t1 - t0)
    assert v_north == pytest.approx(1.5, abs=0.05), v_north  # measured 1.50 m/s
    assert abs(y1 - y0) < 0.5
    # full right steering: the heading turns clockwise at about max_yaw_rate (Otter ≈ 0.45 rad/s)
    sticks = {8: 1800, 3: 1700, 1: 1900}
    run_for(g, 10.0, lambda: rc(g, sticks))
    a0 = g.last["ATTITUDE"]
    run_for(g, 3.0, lambda: rc(g, sticks))
    a1 = g.last["ATTITUDE"]
    rate = math.remainder(a1.yaw - a0.yaw, 2 * math.pi) / ((a1.time_boot_ms - a0.time_boot_ms) / 1000)
    assert 0.4 < rate < 0.56, rate  # measured 0.48 rad/s
    # the pilot's switch does not re-assert itself: a ground station may set GUIDED again (as on Rover)
    assert g.command(176, 1, GUIDED).result == 0
    g.collect(0.5, lambda: rc(g, sticks))
    assert g.last["HEARTBEAT"].custom_mode == GUIDED
    assert e.stop() == 0 and e.stats()["mode_reason"] == "gcs"  # the stats file's last word (written at exit)


def test_a_tiny_battery_trips_low_then_the_boat_drives_home_in_rtl_and_loiters(emulator, tmp_path) -> None:
    m = mission(tmp_path, "batt", "{battery_capacity_mah: 50}")
    # the critical level off (Rover's default 0): this test follows the low failsafe's RTL home
    e = emulator("--mission", str(m), "--start", "0,0,0", "--param", "BATT_CRT_VOLT=0", speedup=10)
    g = e.gcs()
    g.guided_armed()

    goto(g, 1000.0, 0.0)  # North at WP_SPEED 1.5 m/s

    def drive() -> None:
        g.heartbeat()
        goto(g, 1000.0, 0.0)  # RTL ignores it

    texts = until(g, lambda _: mode(g) == RTL, 20, drive)  # ≈ 18 s emulated: 45 mAh at 20.5 A, then BATT_LOW_TIMER 10 s
    assert texts is not None
    low = [t for t in texts if t.startswith("Battery 1 is low")]
    assert low and low[0].endswith("mAh"), texts
    x, y, t_rtl = pos(g)
    out = math.hypot(x, y)
    # measured 27.7-28.8 m out when it struck, "Battery 1 is low 12.79V used 102 mAh": below
    # BATT_LOW_VOLT from ≈ 45 mAh on, then BATT_LOW_TIMER's 10 s
    assert out > 22, out
    assert g.last["SYS_STATUS"].voltage_battery < 14000
    # RTL: drives home at WP_SPEED (1.5 m/s), setpoints ignored; arrives, says so, loiters in RTL
    peak = [0.0]

    def home(seen: list[str]) -> bool:
        lp = g.last["LOCAL_POSITION_NED"]
        peak[0] = max(peak[0], math.hypot(lp.vx, lp.vy))
        return "Reached destination" in seen

    arrived = until(g, home, 20, drive)
    assert arrived is not None, (pos(g), mode(g), e.stats())
    x, y, t_home = pos(g)
    mean = (out - math.hypot(x, y)) / (t_home - t_rtl)
    assert peak[0] == pytest.approx(1.5, abs=0.05), peak  # WP_SPEED (measured 1.50 m/s)
    assert 0.9 < mean < 1.5, mean  # less the turn and the approach: measured 1.04-1.17 m/s
    run_for(g, 20.0, drive)  # loitering
    x, y, _ = pos(g)
    assert math.hypot(x, y) < 3.0  # LOIT_RADIUS 2 m + 1 (measured 1.37 m)
    assert g.last["HEARTBEAT"].custom_mode == RTL
    assert e.stop() == 0 and e.stats()["mode_reason"] == "battery_failsafe"


def test_loiter_holds_within_loit_radius_against_a_current_and_hold_drifts_with_it(emulator, tmp_path) -> None:
    m = mission(tmp_path, "loiter", "{speed_over_ground: true}", "{speed_mps: 0.3, direction_deg: 90}")
    e = emulator("--mission", str(m), "--start", "0,0,0", speedup=20)
    g = e.gcs()
    assert g.wait("HEARTBEAT", lambda h: h.custom_mode != 16, 10) is not None
    assert g.command(400, 1).result == 0  # armed in HOLD
    assert g.command(176, 1, LOITER).result == 0
    g.collect(0.2, g.heartbeat)
    x0, y0, t0 = pos(g)
    worst = 0.0
    while pos(g)[2] < t0 + 60.0 and not worst > 10:
        g.collect(0.05, g.heartbeat)
        x, y, _ = pos(g)
        worst = max(worst, math.hypot(x - x0, y - y0))
    # 0.3 m/s East for 60 s would be 18 m; LOITER keeps it near LOIT_RADIUS (2 m)
    assert worst < 2.6, worst  # measured 1.37-2.12 m
    assert g.last["HEARTBEAT"].custom_mode == LOITER
    assert g.command(176, 1, HOLD).result == 0  # HOLD: motors at zero, the boat drifts
    run_for(g, 10.0, g.heartbeat)
    x0, y0, t0 = pos(g)
    run_for(g, 20.0, g.heartbeat)
    x1, y1, t1 = pos(g)
    ve = (y1 - y0) / (t1 - t0)
    assert ve == pytest.approx(0.3, abs=0.05), ve  # measured 0.30 m/s: with the current
    assert abs(x1 - x0) / (t1 - t0) < 0.05


@pytest.mark.parametrize("sog, expected", [(True, 1.0), (False, 0.7)])
def test_speed_over_ground_against_a_current(emulator, tmp_path, sog: bool, expected: float) -> None:
    """1 m/s North asked, 0.3 m/s current towards South: over ground the boat makes 1 m/s (the
    loop pushes 1.3 m/s through the water); through the water it makes 0.7 m/s over ground."""
    m = mission(tmp_path, f"sog{sog}", f"{{speed_over_ground: {str(sog).lower()}}}", "{speed_mps: 0.3, direction_deg: 180}")
    e = emulator("--mission", str(m), "--start", "0,0,0", "--param", "WP_SPEED=1.0", speedup=20)
    g = e.gcs()
    g.guided_armed()
    goto(g, 1000.0, 0.0)  # at WP_SPEED

    def drive() -> None:
        g.heartbeat()

    run_for(g, 15.0, drive)  # settled
    x0, _, t0 = pos(g)
    run_for(g, 10.0, drive)
    x1, _, t1 = pos(g)
    assert (x1 - x0) / (t1 - t0) == pytest.approx(expected, abs=0.04)  # measured 1.00 / 0.70 m/s
