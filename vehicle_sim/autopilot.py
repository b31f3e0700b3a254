"""The boat's autopilot logic, imitating ArduPilot Rover (boat frame): modes, arming with
pre-arm checks, GUIDED setpoints read exactly as Rover reads them, waypoint navigation (AUTO,
RTL, GUIDED go-to), LOITER, the 3 s guided timeout and the GCS failsafe.

A state machine with no sockets and no clocks: every call takes the emulated time ``t_s``
(seconds since boot); the navigation state (the position the autopilot believes, local NED
metres; heading, radians from North towards East; ground velocity) comes in through
:meth:`Autopilot.observe` before each use. Its output is the pair of references the inner
loops track, :meth:`Autopilot.references` (the speed is signed: negative drives astern, as
Rover does when told to), and the events a pilot should see (:meth:`Autopilot.pop_events`).

Sources (ArduPilot master): Rover/GCS_MAVLink_Rover.cpp (setpoint handlers, DO_REPOSITION,
DO_CHANGE_SPEED), Rover/mode_guided.cpp (sub-modes, 3 s timeout, boats loiter), Rover/
mode_loiter.cpp (LOIT_RADIUS, LOIT_SPEED_GAIN), Rover/events.cpp and Rover/Rover.cpp
(failsafe_trigger, gcs_failsafe_check), Rover/defines.h (type_mask groups), Rover/mode_rtl.cpp
(boats loiter at home, still in RTL), Rover/mode_manual.cpp, Rover/mode_hold.cpp (motors at
zero: the boat drifts), Rover/failsafe.cpp (handle_battery_failsafe), RC_Channel_Rover
(mode_switch_changed: MODEn by the mode switch, vehicle_sim/rc.py), AP_BattMonitor
(vehicle_sim/battery.py).

Who changed the mode last is kept in ``mode_reason`` (Rover's ModeReason, by name: "gcs",
"rc", "gcs_failsafe", "battery_failsafe", "ekf_failsafe", "mission_end", "startup", "exit");
Rover does not send it, the stats file shows it.

Why this module is long: :class:`Autopilot` is Rover's one mode state machine (modes, arming,
failsafes, GUIDED targets, RTL and LOITER navigation), which every input — MAVLink, RC, the
battery, the fence — drives; its pure pieces live beside it (rc.py, battery.py, fence.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

from comms.mavlink import MASK_POSITION, MASK_VELOCITY, MASK_VELOCITY_YAW, MASK_YAW

from .battery import Battery, BatteryPack
from .params import ParamTable
from .rc import RcInput, stick

__all__ = [
    "Autopilot",
    "AutopilotParams",
    "Event",
    "GuidedTarget",
    "MissionItem",
    "Mode",
    "Result",
    "TargetKind",
    "decode_position_target",
    "decode_attitude_target",
    "MASK_VELOCITY",
    "MASK_VELOCITY_YAW",
    "MASK_POSITION",
    "MASK_YAW",
]

# POSITION_TARGET_TYPEMASK bits (a set bit means "ignore this field")
BIT_X, BIT_Y, BIT_Z = 1, 2, 4
BIT_VX, BIT_VY, BIT_VZ = 8, 16, 32
BIT_AX, BIT_AY, BIT_AZ = 64, 128, 256
BIT_FORCE = 512
BIT_YAW, BIT_YAW_RATE = 1024, 2048
# Rover/defines.h: a group is ignored if ANY of its bits is set (Z bits are not part of them)
POS_IGNORE, VEL_IGNORE, ACC_IGNORE = BIT_X | BIT_Y, BIT_VX | BIT_VY, BIT_AX | BIT_AY


# SET_ATTITUDE_TARGET type_mask bits (Rover/defines.h)
ATT_YAW_RATE_IGNORE, ATT_THROTTLE_IGNORE = 4, 64

GUIDED_TIMEOUT_S = 3.0  # hard-coded in Rover's mode_guided.cpp (Rover has no GUID_TIMEOUT)
FORCE_ARM_MAGIC = 21196  # COMPONENT_ARM_DISARM param2: arm without pre-arm checks

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_UNLIM = 17
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_DO_CHANGE_SPEED = 178


class Mode(IntEnum):
    """Rover's custom_mode numbers (the ones this emulator implements)."""

    MANUAL = 0
    HOLD = 4
    LOITER = 5
    AUTO = 10
    RTL = 11
    GUIDED = 15
    INITIALISING = 16


# modes that need a position estimate (Rover's Mode::requires_position) and set
# MAV_MODE_FLAG_GUIDED_ENABLED (Mode::is_autopilot_mode)
POSITION_MODES = frozenset({Mode.LOITER, Mode.AUTO, Mode.RTL, Mode.GUIDED})


class Result(IntEnum):
    """MAV_RESULT codes used in COMMAND_ACK."""

    ACCEPTED = 0
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class TargetKind(IntEnum):
    """Rover's ModeGuided sub-modes a setpoint selects."""

    HEADING_AND_SPEED = 1  # set_desired_heading_and_speed
    TURN_RATE_AND_SPEED = 2  # set_desired_turn_rate_and_speed
    WAYPOINT = 3  # set_desired_location


@dataclass(frozen=True)
class GuidedTarget:
    """A decoded guided setpoint: local NED metres, signed speed m/s, radians, rad/s."""

    kind: TargetKind
    speed_mps: float = 0.0  # signed: negative = astern
    heading_rad: float = 0.0
    turn_rate_rps: float = 0.0
    x_m: float = 0.0
    y_m: float = 0.0


@dataclass(frozen=True)
class Event:
    """Something a peer should see: a STATUSTEXT (``severity`` MAV_SEVERITY, 0 emergency .. 7
    debug), or with ``reached_seq`` ≥ 0 a MISSION_ITEM_REACHED."""

    t_s: float
    severity: int
    text: str
    reached_seq: int = -1


@dataclass(frozen=True)
class MissionItem:
    """One stored mission item (MISSION_ITEM_INT fields) and, for navigation, its local NED point."""

    seq: int
    frame: int
    command: int
    params: tuple[float, float, float, float]
    lat_e7: int
    lon_e7: int
    alt_m: float
    autocontinue: int = 1
    x_m: float = 0.0
    y_m: float = 0.0


SEV_CRITICAL, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 4, 5, 6


@dataclass(frozen=True)
class AutopilotParams:
    """What is not a Rover parameter: the boat's top speed (the plant's limit) and start-up."""

    max_speed_mps: float = 1.5  # the boat's physical limit (both ways): the plant clamps to it
    max_yaw_rate_rps: float = 0.5  # full steering in MANUAL turns the heading reference this fast
    init_time_s: float = 0.5  # INITIALISING (no position yet) lasts this long after boot (emulated)
    approach_gain_ps: float = 0.25  # waypoint navigation: speed ≤ gain·distance near the point [1/s]
    guided_timeout_s: float = GUIDED_TIMEOUT_S  # Rover's is fixed at 3 s; the mission's vehicle.setpoint_timeout_s


def _wrap(a: float) -> float:
    """Wrap to (−π, π] (scalar twin of control.wrap_angle)."""
    return math.pi - (math.pi - a) % (2.0 * math.pi)


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


def decode_position_target(
    type_mask: int,
    body_frame: bool,
    heading_now_rad: float,
    x_m: float,
    y_m: float,
    vx: float,
    vy: float,
    yaw_rad: float,
    yaw_rate_rps: float,
    speed_max_mps: float,
) -> GuidedTarget | str | None:
    """SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT as Rover's handlers read them
    (GCS_MAVLink_Rover.cpp ``handle_set_position_target_*``); a target, a STATUSTEXT reason
    (str), or None when Rover silently does nothing.

    ``x_m, y_m``: the target point already in local NED (the caller converted the frame).
    ``vx, vy, yaw`` as sent; ``body_frame``: BODY_NED/BODY_OFFSET_NED, where Rover adds the
    current heading to the velocity's direction and to ``yaw`` (not the speed: ‖v‖ is frame-free).

    - speed = clamp(‖(vx, vy)‖, ±WP_SPEED) ≥ 0; heading = atan2(vy, vx) — (0, 0) gives North;
    - yaw used: heading = yaw;
    - velocity AND (yaw or yaw rate) used and vx < 0: speed_dir = −1, the boat drives astern,
      whatever the frame (Rover's own comment: "we are using the x-axis velocity to determine
      direction even though the frame may have been provided in ... LOCAL_NED");
    - acceleration not masked out: refused with Rover's "Ignoring ...; set ACC_IGNORE in mask";
    - position used: go there (velocity and yaw are then ignored);
    - the five supported combinations, anything else silently nothing.
    Non-finite values in a used field are refused (Rover would fly NaN; an emulator cannot).
    """
    pos_ignore = bool(type_mask & POS_IGNORE)
    vel_ignore = bool(type_mask & VEL_IGNORE)
    acc_ignore = bool(type_mask & ACC_IGNORE)
    yaw_ignore = bool(type_mask & BIT_YAW)
    rate_ignore = bool(type_mask & BIT_YAW_RATE)
    used = (() if pos_ignore else (x_m, y_m)) + (() if vel_ignore else (vx, vy)) + (() if yaw_ignore else (yaw_rad,))
    used += () if rate_ignore else (yaw_rate_rps,)
    if not _finite(*used):
        return "non-finite field"
    speed, heading = 0.0, 0.0
    if not vel_ignore:
        speed = min(math.hypot(vx, vy), speed_max_mps)
        heading = math.atan2(vy, vx)
        if body_frame:
            heading += heading_now_rad
    if not yaw_ignore:
        heading = yaw_rad + (heading_now_rad if body_frame else 0.0)
    speed_dir = -1.0 if (not vel_ignore and (not yaw_ignore or not rate_ignore) and vx < 0) else 1.0
    if not acc_ignore:
        return "acceleration"
    if not pos_ignore:
        return GuidedTarget(TargetKind.WAYPOINT, x_m=x_m, y_m=y_m)
    heading = _wrap(heading)
    if not vel_ignore and yaw_ignore and rate_ignore:
        return GuidedTarget(TargetKind.HEADING_AND_SPEED, speed_mps=speed_dir * speed, heading_rad=heading)
    if not vel_ignore and yaw_ignore and not rate_ignore:
        return GuidedTarget(TargetKind.TURN_RATE_AND_SPEED, speed_mps=speed_dir * speed, turn_rate_rps=yaw_rate_rps)
    if not vel_ignore and not yaw_ignore and rate_ignore:
        return GuidedTarget(TargetKind.HEADING_AND_SPEED, speed_mps=speed_dir * speed, heading_rad=heading)
    if vel_ignore and not yaw_ignore and rate_ignore:
        return GuidedTarget(TargetKind.HEADING_AND_SPEED, speed_mps=0.0, heading_rad=heading)
    if vel_ignore and yaw_ignore and not rate_ignore:
        return GuidedTarget(TargetKind.TURN_RATE_AND_SPEED, speed_mps=0.0, turn_rate_rps=yaw_rate_rps)
    return None


def decode_attitude_target(
    type_mask: int, q: tuple[float, float, float, float], body_yaw_rate: float, thrust: float, speed_default_mps: float
) -> GuidedTarget | None:
    """SET_ATTITUDE_TARGET as Rover reads it (``handle_set_attitude_target``): thrust −1..1 times
    the default speed (negative: astern), heading from the quaternion's yaw, or the body yaw
    rate when that is not ignored. Throttle ignored: nothing."""
    if type_mask & ATT_THROTTLE_IGNORE or not _finite(thrust, body_yaw_rate, *q):
        return None
    speed = speed_default_mps * min(max(thrust, -1.0), 1.0)
    if type_mask & ATT_YAW_RATE_IGNORE:
        w, x, y, z = q
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        return GuidedTarget(TargetKind.HEADING_AND_SPEED, speed_mps=speed, heading_rad=_wrap(yaw))
    return GuidedTarget(TargetKind.TURN_RATE_AND_SPEED, speed_mps=speed, turn_rate_rps=body_yaw_rate)


@dataclass
class _Nav:
    """Waypoint navigation towards a point (AR_WPNav, simplified): Rover's speed, WP_RADIUS."""

    x_m: float
    y_m: float
    speed_mps: float | None = None  # None: the mode's default speed
    reached: bool = False


class Autopilot:
    """Rover-like mode/arming/setpoint/mission logic for one boat, on emulated time.

    ``params`` (a :class:`~.params.ParamTable`) is read on every use, so PARAM_SET acts at once.
    Counters (``setpoints_accepted``, ``setpoints_ignored``) feed the stats file.
    """

    def __init__(self, limits: AutopilotParams, params: ParamTable, heading_rad: float = 0.0, t_s: float = 0.0) -> None:
        self.lim = limits
        self.params = params
        self.mode = Mode.INITIALISING
        self.armed = False
        self.failsafe = False  # a failsafe action has been taken (failsafe.triggered)
        self.position_ok = False  # the EKF has a position (set by the vehicle from the GPS state)
        self.ekf_origin_set = False  # set at the first good position, never cleared (Rover)
        self.home_set = False
        # where RTL goes, local NED: the boat's position at the first fix, then wherever it is
        # while disarmed (Rover::update_home), until DO_SET_HOME locks it; ``home_version``
        # counts the changes (the vehicle re-sends HOME_POSITION)
        self.home_ne = (0.0, 0.0)
        self.home_locked = False
        self.home_version = 0
        self._home_check_s = -math.inf
        self.ekf_failsafe = False  # position lost in a mode that needs it → HOLD (FS_EKF_ACTION 1)
        self._boot_s = t_s
        self._events: list[Event] = []
        # the navigation state the autopilot believes (observe())
        self._pos = (0.0, 0.0)
        self._psi = heading_rad
        self._vel = (0.0, 0.0)
        # guided sub-mode state
        self._target: GuidedTarget | None = None  # HEADING_AND_SPEED / TURN_RATE_AND_SPEED
        self._target_s = 0.0
        self._rate_t0, self._rate_psi0 = 0.0, 0.0
        self._nav: _Nav | None = None  # waypoint navigation (GUIDED WP, AUTO, RTL)
        self._loiter: tuple[float, float] | None = None  # loiter point (LOITER, boats at rest)
        self._heading_ref = heading_rad
        self._idle_heading = heading_rad
        self._speed_ref = 0.0
        # AUTO
        self.mission: list[MissionItem] = []  # items 1..n (item 0 is home, not stored here)
        self.mission_current = 1
        self._auto_speed: float | None = None  # DO_CHANGE_SPEED in AUTO
        # failsafe
        self._last_gcs_s: float | None = None
        self._fs_since: float | None = None  # the failsafe condition holds since then
        self.setpoints_accepted = 0
        self.setpoints_ignored = 0
        # the pilot and the battery (vehicle_sim/rc.py, vehicle_sim/battery.py)
        self.rc = RcInput()
        self.battery = Battery(BatteryPack(capacity_mah=params["BATT_CAPACITY"]), params)
        self.mode_reason = "startup"
        self._manual_t: float | None = None

    # ---- events ------------------------------------------------------------------------------
    def _say(self, t_s: float, severity: int, text: str) -> None:
        self._events.append(Event(t_s, severity, text))

    def pop_events(self) -> list[Event]:
        ev, self._events = self._events, []
        return ev

    # ---- parameters ----------------------------------------------------------------------------
    @property
    def speed_default_mps(self) -> float:
        """Rover's ``get_speed_default()``: WP_SPEED, or CRUISE_SPEED when WP_SPEED is 0."""
        wp = self.params["WP_SPEED"]
        return wp if wp > 0 else self.params["CRUISE_SPEED"]

    # ---- status for HEARTBEAT / SYS_STATUS ----------------------------------------------------
    @property
    def guided_enabled(self) -> bool:
        """MAV_MODE_FLAG_GUIDED_ENABLED: Rover sets it in its autopilot modes."""
        return self.mode in POSITION_MODES

    def system_status(self) -> int:
        """MAV_STATE as Rover's vehicle_system_status(): CRITICAL in a failsafe (GCS, EKF or
        battery), CALIBRATING 2 while initialising, STANDBY 3 in HOLD, else ACTIVE 4."""
        if self.failsafe or self.ekf_failsafe or self.battery.failsafe:
            return 5
        if self.mode == Mode.INITIALISING:
            return 2
        return 3 if self.mode == Mode.HOLD else 4

    def prearm_failure(self) -> str | None:
        """The first failing pre-arm check's text (Rover's "PreArm: ..."), or None."""
        if self.params["ARMING_CHECK"] == 0:
            return None
        if self.mode == Mode.INITIALISING or not self.home_set:
            return "AHRS: waiting for home"
        if not self.position_ok:
            return "GPS 1: Bad fix"
        return None

    # ---- the navigation state ------------------------------------------------------------------
    def observe(self, pos_ne: tuple[float, float], heading_rad: float, vel_ne: tuple[float, float] = (0.0, 0.0)) -> None:
        """The position (local NED, m), heading (rad) and ground velocity (m/s) the autopilot
        believes now (its GPS/EKF estimate, not the truth)."""
        self._pos, self._psi, self._vel = pos_ne, heading_rad, vel_ne

    def stopping_point(self) -> tuple[float, float]:
        """Where the boat comes to rest braking at WP_ACCEL: p + v‖v‖/(2a) (AR_WPNav's
        get_stopping_location, without its jerk limit)."""
        vn, ve = self._vel
        k = math.hypot(vn, ve) / (2.0 * self.params["WP_ACCEL"])
        return self._pos[0] + vn * k, self._pos[1] + ve * k

    # ---- commands ----------------------------------------------------------------------------
    def arm(self, arm: bool, t_s: float, force: bool = False) -> Result:
        """MAV_CMD_COMPONENT_ARM_DISARM: FAILED with "PreArm: ..." when a check fails (Rover's
        answer), unless forced (param2 21196). Disarming stops the motors."""
        if arm and not self.armed:
            why = None if force else self.prearm_failure()
            if why is not None:
                self._say(t_s, SEV_CRITICAL, f"PreArm: {why}")
                return Result.FAILED
            self.armed = True
            self._say(t_s, SEV_INFO, "Arming motors")
        elif not arm and self.armed:
            self.armed = False
            self._say(t_s, SEV_INFO, "Disarming motors")
        return Result.ACCEPTED

    def set_mode(self, mode: int, t_s: float, reason: str = "gcs") -> Result:
        """MAV_CMD_DO_SET_MODE / SET_MODE with a Rover custom_mode number (or the mode switch,
        a failsafe: ``reason``): FAILED for an unknown number, while initialising, or for a
        position mode without a position (Rover says "Mode change failed: requires position")."""
        try:
            new = Mode(int(mode))
        except ValueError:
            return Result.FAILED
        if new == Mode.INITIALISING or self.mode == Mode.INITIALISING:
            return Result.FAILED
        if new in POSITION_MODES and not self.position_ok:
            self._say(t_s, SEV_WARNING, f"Mode change to {new.name} failed: requires position")
            return Result.FAILED
        if new == Mode.RTL and not self.home_set:
            return Result.FAILED
        self._enter(new, t_s, reason)
        return Result.ACCEPTED

    def _enter(self, new: Mode, t_s: float, reason: str = "gcs") -> None:
        if new != self.mode:
            self._say(t_s, SEV_INFO, f"Mode {new.name}")
        self.mode, self.mode_reason = new, reason
        self._manual_t = None
        self._target = None
        self._nav = None
        self._loiter = None
        self._speed_ref = 0.0
        self._heading_ref = self._psi
        if new in (Mode.GUIDED, Mode.LOITER):
            # ModeGuided::_enter for boats: start_loiter() (at the stopping point); ModeLoiter::_enter
            self._loiter = self.stopping_point()
        elif new == Mode.RTL:
            rtl = self.params["RTL_SPEED"]
            self._nav = _Nav(self.home_ne[0], self.home_ne[1], rtl if rtl > 0 else None)
        elif new == Mode.AUTO:
            self._auto_speed = None
            self._auto_start(t_s)

    def go_to(self, x_m: float, y_m: float, t_s: float, speed_mps: float | None = None) -> bool:
        """GUIDED go-to (DO_REPOSITION, MISSION_ITEM current=2, a position setpoint): Rover's
        ``mode_guided.set_desired_location``. Only in GUIDED."""
        if self.mode != Mode.GUIDED:
            return False
        self._target, self._loiter = None, None
        keep = self._nav.speed_mps if self._nav is not None else None
        self._nav = _Nav(x_m, y_m, speed_mps if speed_mps is not None else keep)
        return True

    def set_desired_speed(self, speed_mps: float) -> bool:
        """MAV_CMD_DO_CHANGE_SPEED: the current mode's navigation speed. Rover refuses it in
        GUIDED heading/speed sub-modes (the speed comes from the setpoints) and in HOLD/MANUAL."""
        if not (math.isfinite(speed_mps) and speed_mps > 0):
            return False
        if self.mode == Mode.AUTO:
            self._auto_speed = speed_mps
            if self._nav is not None:
                self._nav.speed_mps = speed_mps
            return True
        if self.mode in (Mode.GUIDED, Mode.RTL) and self._nav is not None:
            self._nav.speed_mps = speed_mps
            return True
        return False

    def gcs_heartbeat(self, t_s: float) -> None:
        """A HEARTBEAT from SYSID_MYGCS (the only one Rover's GCS failsafe counts)."""
        self._last_gcs_s = t_s

    def guided_setpoint(self, target: GuidedTarget, t_s: float) -> str | None:
        """Apply a decoded guided setpoint; None if taken, else why not. Rover takes setpoints
        in GUIDED whether armed or not (a disarmed boat just does not move)."""
        if self.mode != Mode.GUIDED:
            self.setpoints_ignored += 1
            return "not in GUIDED"
        self.setpoints_accepted += 1
        if target.kind == TargetKind.WAYPOINT:
            self.go_to(target.x_m, target.y_m, t_s)
            return None
        self._nav, self._loiter = None, None
        self._target, self._target_s = target, t_s
        if target.kind == TargetKind.TURN_RATE_AND_SPEED:
            self._rate_t0, self._rate_psi0 = t_s, self._psi
        return None

    def reject_setpoint(self) -> None:
        """Count a setpoint refused before it reached the state machine (bad frame, mask, NaN)."""
        self.setpoints_ignored += 1

    # ---- AUTO ------------------------------------------------------------------------------------
    def _auto_start(self, t_s: float) -> None:
        self.mission_current = max(1, min(self.mission_current, len(self.mission) + 1))
        self._auto_next(t_s)

    def _auto_next(self, t_s: float) -> None:
        """Run DO items at ``mission_current`` and start its NAV item; HOLD at the end."""
        while self.mission_current <= len(self.mission):
            it = self.mission[self.mission_current - 1]
            if it.command == MAV_CMD_DO_CHANGE_SPEED:
                if it.params[1] > 0:
                    self._auto_speed = it.params[1]
                self.mission_current += 1
                continue
            if it.command == MAV_CMD_NAV_RETURN_TO_LAUNCH:
                self._nav = _Nav(self.home_ne[0], self.home_ne[1], self._auto_speed)
                return
            if it.command in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_UNLIM):
                self._nav = _Nav(it.x_m, it.y_m, self._auto_speed)
                return
            self.mission_current += 1  # a command this boat does not have: skipped, as Rover does
        self._say(t_s, SEV_INFO, "Mission Complete")
        self._enter(Mode.HOLD, t_s, "mission_end")  # MIS_DONE_BEHAVE 0

    def _auto_reached(self, t_s: float) -> None:
        it = self.mission[self.mission_current - 1]
        self._events.append(Event(t_s, SEV_INFO, f"Reached waypoint #{it.seq}", reached_seq=it.seq))
        if it.command == MAV_CMD_NAV_LOITER_UNLIM:
            return  # loiters there for ever
        self.mission_current += 1
        self._auto_next(t_s)

    def set_mission_current(self, seq: int, t_s: float) -> bool:
        if not 1 <= seq <= max(1, len(self.mission)):
            return False
        self.mission_current = seq
        if self.mode == Mode.AUTO:
            self._auto_next(t_s)
        return True

    # ---- time ----------------------------------------------------------------------------------
    def tick(self, t_s: float) -> None:
        """Advance the timers: end of INITIALISING, the guided timeout, the GCS failsafe."""
        if self.mode == Mode.INITIALISING:
            if t_s - self._boot_s >= self.lim.init_time_s and self.position_ok:
                self.ekf_origin_set = self.home_set = True  # home and origin at the first fix
                self.set_home(self._pos)
                self._say(t_s, SEV_INFO, "EKF3 IMU0 origin set")
                initial = int(self.params["INITIAL_MODE"])
                self._enter(Mode(initial) if initial in (Mode.MANUAL, Mode.HOLD) else Mode.HOLD, t_s, "startup")
                self._say(t_s, SEV_INFO, "Ready to drive")
            return
        self._rc_mode_switch(t_s)
        self._update_home(t_s)
        if self.position_ok:
            self.ekf_origin_set = True
            self.ekf_failsafe = False
        elif self.mode in POSITION_MODES:
            # Rover's EKF failsafe (FS_EKF_ACTION 1 = Hold): no position, no navigation
            self.ekf_failsafe = True
            self._say(t_s, SEV_CRITICAL, "EKF failsafe: no position, HOLD")
            self._enter(Mode.HOLD, t_s, "ekf_failsafe")
        if self._target is not None and t_s - self._target_s > self.lim.guided_timeout_s:
            # mode_guided.cpp: "target not received last 3secs, stopping"; boats start_loiter()
            self._say(t_s, SEV_WARNING, f"target not received last {self.lim.guided_timeout_s:g}secs, stopping")
            self._target = None
            self._loiter = self.stopping_point()
        self._gcs_failsafe(t_s)
        self._battery_failsafe(t_s)

    def set_home(self, home_ne: tuple[float, float], lock: bool = False) -> None:
        """Home (local NED m); ``lock`` as DO_SET_HOME does (no more automatic updates)."""
        self.home_ne, self.home_version = (float(home_ne[0]), float(home_ne[1])), self.home_version + 1
        self.home_locked = self.home_locked or lock

    def _update_home(self, t_s: float) -> None:
        """Rover::update_home, once a second while disarmed with a position: home follows the
        boat once it has moved DISTANCE_HOME_MINCHANGE (0.5 m), unless locked; so a boat's RTL
        brings it back to where it was armed, not to a shared point."""
        if self.armed or not self.position_ok or self.home_locked or t_s - self._home_check_s < 1.0:
            return
        self._home_check_s = t_s
        if math.hypot(self._pos[0] - self.home_ne[0], self._pos[1] - self.home_ne[1]) >= 0.5:
            self.set_home(self._pos)

    def rc_override(self, chans: list[int] | tuple[int, ...], t_s: float) -> None:
        """RC_CHANNELS_OVERRIDE's 18 channels from SYSID_MYGCS (the caller checks the sender)."""
        self.rc.override(chans, t_s)

    def _rc_mode_switch(self, t_s: float) -> None:
        """RC_Channel_Rover::mode_switch_changed: a new debounced position of MODE_CH sets its
        MODEn, a pilot's change (mode_reason "rc"); a mode the boat cannot enter is refused
        ("Flight mode change failed", as Rover::set_mode says) and the switch waits for the next move."""
        p = self.params
        pos = self.rc.mode_switch(int(p["MODE_CH"]), t_s, p["RC_OVERRIDE_TIME"])
        if pos is None:
            return
        if self.set_mode(int(p[f"MODE{pos + 1}"]), t_s, reason="rc") != Result.ACCEPTED:
            self._say(t_s, SEV_WARNING, "Flight mode change failed")

    def _failsafe_action(self, action: int, t_s: float, reason: str) -> None:
        """Rover's FailsafeAction (failsafe_trigger, handle_battery_failsafe): 1 RTL (HOLD when
        RTL cannot start), 2 HOLD, 3 SmartRTL and 4 SmartRTL-or-Hold (this emulator has no
        SmartRTL: RTL, resp. HOLD, their fallbacks), 5 Terminate (disarm), 0 nothing."""
        if action in (1, 3) and self.set_mode(Mode.RTL, t_s, reason) == Result.ACCEPTED:
            return
        if action in (1, 2, 3, 4):
            self._enter(Mode.HOLD, t_s, reason)
        elif action == 5 and self.armed:
            self.armed = False
            self._say(t_s, SEV_INFO, "Disarming motors")

    def _battery_failsafe(self, t_s: float) -> None:
        """AP_BattMonitor::check_failsafes → Rover::handle_battery_failsafe: "Battery 1 is low
        14.95V used 30 mAh" (WARNING), then BATT_FS_LOW_ACT / BATT_FS_CRT_ACT, in any mode."""
        fs = self.battery.check_failsafes(t_s, self.armed)
        if fs is None:
            return
        _kind, action, text = fs
        self._say(t_s, SEV_WARNING, text)
        if action >= 0:
            self._failsafe_action(action, t_s, "battery_failsafe")

    def _gcs_failsafe(self, t_s: float) -> None:
        """Rover::gcs_failsafe_check + failsafe_trigger: no SYSID_MYGCS heartbeat for
        FS_GCS_TIMEOUT (once one was heard) for a further FS_TIMEOUT → FS_ACTION, not in HOLD/RTL."""
        p = self.params
        if p["FS_GCS_ENABLE"] == 0 or self._last_gcs_s is None:
            on = False
        else:
            on = t_s - self._last_gcs_s >= p["FS_GCS_TIMEOUT"]
        if not on:
            if self.failsafe:
                self._say(t_s, SEV_INFO, "GCS Failsafe Cleared")
            self.failsafe, self._fs_since = False, None
            return
        if self._fs_since is None:  # when it became true (Rover checks at 10 Hz: as good as continuous)
            assert self._last_gcs_s is not None
            self._fs_since = self._last_gcs_s + p["FS_GCS_TIMEOUT"]
        if self.failsafe or t_s - self._fs_since <= p["FS_TIMEOUT"] or self.mode in (Mode.RTL, Mode.HOLD, Mode.INITIALISING):
            return
        self.failsafe = True
        self._say(t_s, SEV_WARNING, "GCS Failsafe")
        self.rc.clear()  # failsafe_trigger: RC_Channels::clear_overrides()
        if self.mode == Mode.AUTO and p["FS_GCS_ENABLE"] == 2:
            self._say(t_s, SEV_WARNING, "Failsafe - Continuing Auto Mode")
            return
        self._failsafe_action(int(p["FS_ACTION"]), t_s, "gcs_failsafe")

    def references(self, t_s: float) -> tuple[float, float]:
        """Speed [m/s, signed: < 0 astern] and heading [rad] references for the inner loops.

        Disarmed (motors off), HOLD and INITIALISING: speed 0, heading held (the boat drifts
        with the current, as a real one does: :attr:`speed_loop_closed` is False, the plant
        holds no speed over ground). MANUAL: the pilot's sticks (:meth:`_manual`). GUIDED: the
        last setpoint, the go-to point, or loitering. AUTO/RTL: waypoint navigation. LOITER:
        come back when pushed beyond LOIT_RADIUS."""
        self._step_modes(t_s)
        if self.armed and self.mode == Mode.MANUAL:
            return self._manual(t_s)
        if not self.armed or self.mode in (Mode.HOLD, Mode.MANUAL, Mode.INITIALISING):
            return 0.0, self._idle_heading  # motors off: the heading it had when they stopped
        self._idle_heading = self._psi
        return self._speed_ref, self._heading_ref

    @property
    def speed_loop_closed(self) -> bool:
        """The speed controller runs (AR_AttitudeControl, over ground when the boat's
        vehicle.speed_over_ground): armed in an autopilot mode. Disarmed, HOLD (motors at zero,
        Rover's ModeHold) and MANUAL (throttle straight to the motors) it does not."""
        return self.armed and self.mode in POSITION_MODES

    def _manual(self, t_s: float) -> tuple[float, float]:
        """ModeManual: throttle and steering from the sticks (RCMAP_THROTTLE, RCMAP_ROLL). Our
        plant takes references, so the throttle −1..1 is a through-water speed demand (its
        steady state: throttle × top speed) and the steering a turn of the heading reference
        at steering × max_yaw_rate, kept within 90° of the heading; no RC: motors at zero."""
        p, lim = self.params, self.lim
        timeout = p["RC_OVERRIDE_TIME"]
        throttle = stick(self.rc.pwm(int(p["RCMAP_THROTTLE"]), t_s, timeout))
        steering = stick(self.rc.pwm(int(p["RCMAP_ROLL"]), t_s, timeout))
        if self._manual_t is None:
            self._manual_t, self._heading_ref = t_s, self._psi
        dt, self._manual_t = t_s - self._manual_t, t_s
        lead = _wrap(self._heading_ref + steering * lim.max_yaw_rate_rps * dt - self._psi)
        self._heading_ref = _wrap(self._psi + min(max(lead, -math.pi / 2), math.pi / 2))
        self._idle_heading = self._heading_ref
        return throttle * lim.max_speed_mps, self._heading_ref

    def _step_modes(self, t_s: float) -> None:
        if self.mode not in POSITION_MODES:
            self._speed_ref = 0.0
            return
        if self._target is not None:
            tg = self._target
            if tg.kind == TargetKind.TURN_RATE_AND_SPEED:
                self._heading_ref = _wrap(self._rate_psi0 + tg.turn_rate_rps * (t_s - self._rate_t0))
            else:
                self._heading_ref = tg.heading_rad
            self._speed_ref = tg.speed_mps
            return
        if self._nav is not None:
            self._navigate(t_s)
            return
        if self._loiter is not None:
            self._loiter_at(self._loiter)
            return
        self._speed_ref = 0.0

    def _navigate(self, t_s: float) -> None:
        nav = self._nav
        assert nav is not None
        dn, de = nav.x_m - self._pos[0], nav.y_m - self._pos[1]
        d = math.hypot(dn, de)
        if d <= self.params["WP_RADIUS"]:
            self._nav, self._speed_ref = None, 0.0
            if self.mode == Mode.AUTO:
                self._auto_reached(t_s)  # starts the next item, or HOLD at the end
                if self.mode == Mode.AUTO and self._nav is None:
                    self._loiter = (nav.x_m, nav.y_m)
                return
            if self.mode == Mode.GUIDED:
                self._events.append(Event(t_s, SEV_INFO, "Reached destination", reached_seq=0))
                self._loiter = (nav.x_m, nav.y_m)  # boats loiter where they arrived (mode_guided.cpp)
                return
            # mode_rtl.cpp: "Reached destination", then boats loiter (mode_loiter.enter(): at
            # the stopping point), the mode staying RTL
            self._say(t_s, SEV_INFO, "Reached destination")
            self._loiter = self.stopping_point()
            return
        speed = nav.speed_mps if nav.speed_mps is not None else self.speed_default_mps
        self._speed_ref = min(speed, self.lim.approach_gain_ps * d)
        self._heading_ref = math.atan2(de, dn)

    def _loiter_at(self, point: tuple[float, float]) -> None:
        """ModeLoiter::update: inside LOIT_RADIUS speed 0 (keep the heading; with the speed
        over ground, Rover's stop controller holding the boat's ground speed along its bow at
        0), outside drive back at min(LOIT_SPEED_GAIN·(d − LOIT_RADIUS), WP_SPEED); LOIT_TYPE 0
        reverses to a point behind (yaw error > 90°), and the speed is scaled by
        1 − ½·min(|yaw error| / 90°, 1), as Rover's."""
        dn, de = point[0] - self._pos[0], point[1] - self._pos[1]
        d = math.hypot(dn, de)
        radius = self.params["LOIT_RADIUS"]
        if d <= radius:
            self._speed_ref = 0.0
            return
        speed = min((d - radius) * self.params["LOIT_SPEED_GAIN"], self.speed_default_mps)
        bearing = math.atan2(de, dn)
        err = _wrap(bearing - self._psi)
        if abs(err) > math.pi / 2 and self.params["LOIT_TYPE"] == 0:
            bearing, err, speed = _wrap(bearing + math.pi), _wrap(err + math.pi), -speed
        self._speed_ref = speed * (1.0 - min(abs(err) / (math.pi / 2), 1.0) * 0.5)
        self._heading_ref = bearing

    # ---- reporting ------------------------------------------------------------------------------
    def desired_location(self) -> tuple[float, float] | None:
        """The point the boat is heading for or holding (POSITION_TARGET / NAV_CONTROLLER_OUTPUT)."""
        if self._nav is not None:
            return self._nav.x_m, self._nav.y_m
        return self._loiter
