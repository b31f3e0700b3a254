"""The battery monitor, the RC input and the failsafe actions as Rover has them (no process:
the state machines on emulated time; the real-process tests are test_pilot_and_failsafes.py)."""

from __future__ import annotations

import pytest

from vehicle_sim.autopilot import Autopilot, AutopilotParams, Mode, Result
from vehicle_sim.battery import FAILSAFE_CRITICAL, FAILSAFE_LOW, Battery, BatteryPack
from vehicle_sim.params import ParamTable
from vehicle_sim.rc import RcInput, mode_switch_position, stick


def test_mode_switch_bands_and_sticks_follow_rc_channel() -> None:
    # RC_Channel::read_mode_switch: ≤ 900 or ≥ 2200 no reading; six bands
    assert [mode_switch_position(p) for p in (900, 901, 1230, 1231, 1360, 1361, 1490, 1491, 1620, 1621, 1749, 1750, 2199, 2200)] == [
        None, 0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, None]
    assert stick(1500) == 0.0 and stick(1529) == 0.0 and stick(0) == 0.0  # trim, dead zone, no pulse
    assert stick(1900) == 1.0 and stick(1100) == -1.0 and stick(2000) == 1.0
    assert stick(1700) == pytest.approx((1700 - 1530) / 370)


def test_overrides_keep_release_and_expire_and_the_switch_debounces() -> None:
    rc = RcInput()
    chans = [65535] * 8 + [0] * 10
    chans[7], chans[2] = 1800, 1600
    rc.override(chans, 0.0)
    assert rc.pwm(8, 0.0, 3.0) == 1800 and rc.pwm(3, 2.9, 3.0) == 1600 and rc.pwm(3, 3.0, 3.0) == 0  # RC_OVERRIDE_TIME
    assert rc.pwm(3, 100.0, -1.0) == 1600  # −1: for ever
    rc.override([65535] * 18, 1.0)  # 65535 everywhere: nothing changes (nor refreshes)
    assert rc.pwm(8, 3.5, 3.0) == 0
    rc.override([0] + [65535] * 7 + [1500] + [0] * 9, 4.0)  # ch1 released, ch9 set
    assert rc.pwm(1, 4.0, 3.0) == 0 and rc.pwm(9, 4.0, 3.0) == 1500
    rc.override([65535] * 8 + [65534] + [0] * 9, 4.1)  # 65534 releases ch9
    assert rc.pwm(9, 4.1, 3.0) == 0
    # the switch: a position counts once held 200 ms; the same position again is no change
    rc = RcInput()
    rc.override([65535] * 7 + [1800] + [0] * 10, 0.0)
    assert rc.mode_switch(8, 0.0, 3.0) is None and rc.mode_switch(8, 0.1, 3.0) is None
    assert rc.mode_switch(8, 0.21, 3.0) == 5
    assert rc.mode_switch(8, 0.5, 3.0) is None
    rc.override([65535] * 7 + [1000] + [0] * 10, 0.6)
    assert rc.mode_switch(8, 0.6, 3.0) is None and rc.mode_switch(8, 0.81, 3.0) == 0


def test_battery_low_then_critical_latch_only_armed_with_rover_priorities() -> None:
    params = ParamTable({"BATT_CAPACITY": 100})
    b = Battery(BatteryPack(capacity_mah=100), params)
    dt, t = 0.02, 0.0
    first = None
    while t < 200 and b.failsafe < FAILSAFE_CRITICAL:
        b.update(dt, 1.5, 1.5, True)
        fs = b.check_failsafes(t, armed=t > 5.0)  # disarmed for the first 5 s: never checked
        if fs is not None:
            first = first or (t, fs)
            if fs[0] == "critical":
                crit = (t, fs)
        t += dt
    assert first is not None and first[1][0] == "low" and first[1][1] == 1  # BATT_FS_LOW_ACT 1 RTL
    assert first[1][2].startswith("Battery 1 is low ") and first[1][2].endswith(" mAh")
    assert crit[1][1] == 2  # Hold ranks above RTL: it runs
    # each level's own BATT_LOW_TIMER runs from its own threshold: at full speed on this tiny
    # pack the critical voltage comes ≈ 1 s after the low one, and so does its failsafe (0.9 s)
    assert 0.5 < crit[0] - first[0] < 2.0
    assert b.check_failsafes(t + 1, True) is None and b.charge_state == 3  # latched
    # a lower-ranked action after a higher one is reported, not run (-1)
    p2 = ParamTable({"BATT_CAPACITY": 100, "BATT_FS_LOW_ACT": 2, "BATT_FS_CRT_ACT": 1, "BATT_LOW_TIMER": 0, "BATT_LOW_MAH": 50, "BATT_CRT_MAH": 20})
    b2 = Battery(BatteryPack(capacity_mah=100), p2)
    b2.consumed_mah = 60
    assert b2.check_failsafes(0.0, True)[:2] == ("low", 2)  # by capacity (the voltage's timer is off)
    b2.consumed_mah = 90
    assert b2.check_failsafes(1.0, True)[:2] == ("critical", -1)
    assert b2.failsafe == FAILSAFE_CRITICAL != FAILSAFE_LOW


def ready(**params: float) -> Autopilot:
    ap = Autopilot(AutopilotParams(), ParamTable(params))
    ap.position_ok = True
    ap.observe((0.0, 0.0), 0.0)
    ap.tick(1.0)
    assert ap.mode == Mode.HOLD
    return ap


def test_a_battery_failsafe_overrules_the_pilot_and_terminate_disarms() -> None:
    ap = ready(BATT_LOW_MAH=9000)
    assert ap.arm(True, 1.0) == Result.ACCEPTED
    ap.rc_override([65535] * 7 + [1800] + [0] * 10, 1.0)
    for t in (1.02, 1.3):
        ap.tick(t)
    assert ap.mode == Mode.MANUAL and ap.mode_reason == "rc"
    ap.battery.consumed_mah = 1500  # fewer than BATT_LOW_MAH left
    ap.tick(1.5)
    assert ap.mode == Mode.RTL and ap.mode_reason == "battery_failsafe" and ap.system_status() == 5
    assert any(e.text.startswith("Battery 1 is low") for e in ap.pop_events())
    # RTL: home reached → "Reached destination", the mode stays RTL (boats loiter)
    ap.references(1.5)
    ap.tick(1.6)
    ap.references(1.6)
    assert ap.mode == Mode.RTL and any(e.text == "Reached destination" for e in ap.pop_events())
    ap2 = ready(BATT_LOW_MAH=9000, BATT_FS_LOW_ACT=5)
    ap2.arm(True, 1.0)
    ap2.battery.consumed_mah = 1500
    ap2.tick(1.5)
    assert not ap2.armed  # Terminate


def test_home_follows_the_disarmed_boat_and_rtl_goes_where_it_was_armed() -> None:
    ap = Autopilot(AutopilotParams(), ParamTable())
    ap.position_ok = True
    ap.observe((12.0, -5.0), 0.0)  # a fleet's boat starts away from the shared EKF origin
    ap.tick(1.0)
    assert ap.home_ne == (12.0, -5.0)  # home at the first fix, not the origin
    ap.observe((12.3, -5.0), 0.0)
    ap.tick(2.5)
    assert ap.home_ne == (12.0, -5.0)  # moved less than 0.5 m: kept
    ap.observe((14.0, -5.0), 0.0)
    ap.tick(4.0)
    assert ap.home_ne == (14.0, -5.0)  # Rover::update_home while disarmed
    ap.arm(True, 4.0)
    ap.observe((40.0, 0.0), 0.0)
    ap.tick(6.0)
    assert ap.home_ne == (14.0, -5.0)  # armed: home stays
    assert ap.set_mode(Mode.RTL, 6.0) == Result.ACCEPTED and ap.desired_location() == (14.0, -5.0)
    ap.arm(False, 7.0)
    ap.set_home((0.0, 0.0), lock=True)  # DO_SET_HOME locks it
    ap.tick(9.0)
    assert ap.home_ne == (0.0, 0.0)
