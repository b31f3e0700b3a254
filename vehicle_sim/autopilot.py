"""The boat's autopilot logic, imitating ArduPilot Rover (boat frame): modes, arming,
setpoint decoding by type_mask, the GUIDED setpoint timeout and the GCS failsafe.

A state machine with no sockets and no clocks: every call takes the emulated time ``t_s``
(seconds since boot) and, where needed, the boat's position (local NED, metres) and heading
(radians from North towards East). Its output is the pair of references the inner loops track,
:meth:`Autopilot.references`, and the events a pilot should see (:meth:`Autopilot.pop_events`,
sent as STATUSTEXT by the endpoint).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

__all__ = [
    "AutopilotParams",
    "Autopilot",
    "Event",
    "Mode",
    "Result",
    "Setpoint",
    "SetpointKind",
    "decode_type_mask",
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

MASK_VELOCITY = 3559  # vx, vy only
MASK_VELOCITY_YAW = 2535  # vx, vy + yaw: what our agents send (speed and heading)
MASK_POSITION = 3580  # x, y only
MASK_YAW = 2559  # yaw only


class Mode(IntEnum):
    """Rover's custom_mode numbers (the ones this emulator implements)."""

    MANUAL = 0
    HOLD = 4
    LOITER = 5
    GUIDED = 15
    INITIALISING = 16


class Result(IntEnum):
    """MAV_RESULT codes used in COMMAND_ACK."""

    ACCEPTED = 0
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class SetpointKind(IntEnum):
    VELOCITY = 1  # speed ‖(vx, vy)‖, heading atan2(vy, vx)
    VELOCITY_YAW = 2  # speed ‖(vx, vy)‖, heading yaw
    VELOCITY_YAW_RATE = 3  # speed ‖(vx, vy)‖, heading turning at yaw_rate
    POSITION = 4  # go to (x, y)
    YAW = 5  # turn to yaw, speed 0


@dataclass(frozen=True)
class Setpoint:
    """A decoded setpoint in the local NED frame (metres, m/s, radians, rad/s)."""

    kind: SetpointKind
    x_m: float = 0.0
    y_m: float = 0.0
    vn_mps: float = 0.0
    ve_mps: float = 0.0
    yaw_rad: float = 0.0
    yaw_rate_rps: float = 0.0


@dataclass(frozen=True)
class Event:
    """Something a pilot should see (STATUSTEXT). ``severity``: MAV_SEVERITY (0 emergency .. 7 debug)."""

    t_s: float
    severity: int
    text: str


SEV_CRITICAL, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 4, 5, 6


@dataclass(frozen=True)
class AutopilotParams:
    """Rover-like parameters (Rover's parameter names in brackets).

    ``max_speed_mps`` and ``setpoint_timeout_s`` come from the mission's BoatParams."""

    max_speed_mps: float = 1.5  # setpoint speeds are clamped to [0, max]
    setpoint_timeout_s: float = 3.0  # [GUID_TIMEOUT] speed/heading setpoints older than this: stop
    cruise_speed_mps: float = 1.0  # [WP_SPEED] speed towards a position target (and in LOITER)
    wp_radius_m: float = 2.0  # [WP_RADIUS] a position target is reached within this distance
    approach_gain_ps: float = 0.25  # speed ≤ gain·distance near a target: slows within cruise/gain = 4 m [1/s]
    loiter_radius_m: float = 2.0  # [LOIT_RADIUS] LOITER/reached targets: drift beyond this → return
    gcs_failsafe_timeout_s: float | None = None  # [FS_GCS_ENABLE, FS_GCS_TIMEOUT] None = off
    init_time_s: float = 0.5  # INITIALISING lasts this long after boot (emulated)
    initial_mode: Mode = Mode.HOLD  # [INITIAL_MODE] a boat idles in HOLD (Rover's default is MANUAL)


def decode_type_mask(
    type_mask: int,
    x_m: float,
    y_m: float,
    vn_mps: float,
    ve_mps: float,
    yaw_rad: float,
    yaw_rate_rps: float,
) -> Setpoint | str:
    """Read a SET_POSITION_TARGET_* the way Rover does; a :class:`Setpoint` or a reason string.

    A group (position X|Y, velocity VX|VY, acceleration AX|AY, yaw, yaw rate) is used only
    if none of its bits is set; Z bits are never read (a boat has no altitude). The inputs are
    already in the local NED frame. Non-finite values in a used group are refused.
    """
    use_pos = not type_mask & (BIT_X | BIT_Y)
    use_vel = not type_mask & (BIT_VX | BIT_VY)
    use_acc = not type_mask & (BIT_AX | BIT_AY)
    use_yaw = not type_mask & BIT_YAW
    use_rate = not type_mask & BIT_YAW_RATE
    if use_acc:
        # Rover has no acceleration control for boats; refusing beats silently ignoring it
        return "acceleration setpoints not supported"
    used = [v for flag, vs in ((use_pos, (x_m, y_m)), (use_vel, (vn_mps, ve_mps)), (use_yaw, (yaw_rad,)), (use_rate, (yaw_rate_rps,))) if flag for v in vs]
    if not all(math.isfinite(v) for v in used):
        return "non-finite field"
    if use_pos and not use_vel and not use_yaw and not use_rate:
        return Setpoint(SetpointKind.POSITION, x_m=x_m, y_m=y_m)
    if not use_pos and use_vel and not use_yaw and not use_rate:
        return Setpoint(SetpointKind.VELOCITY, vn_mps=vn_mps, ve_mps=ve_mps)
    if not use_pos and use_vel and use_yaw and not use_rate:
        return Setpoint(SetpointKind.VELOCITY_YAW, vn_mps=vn_mps, ve_mps=ve_mps, yaw_rad=yaw_rad)
    if not use_pos and use_vel and not use_yaw and use_rate:
        return Setpoint(SetpointKind.VELOCITY_YAW_RATE, vn_mps=vn_mps, ve_mps=ve_mps, yaw_rate_rps=yaw_rate_rps)
    if not use_pos and not use_vel and use_yaw and not use_rate:
        return Setpoint(SetpointKind.YAW, yaw_rad=yaw_rad)
    return f"type_mask {type_mask} not supported"


def _wrap(a: float) -> float:
    """Wrap to (−π, π] (scalar twin of control.wrap_angle)."""
    return math.pi - (math.pi - a) % (2.0 * math.pi)


class Autopilot:
    """Rover-like mode/arming/setpoint logic for one boat, on emulated time.

    Counters (``setpoints_accepted``, ``setpoints_ignored``) feed the stats file.
    """

    def __init__(self, params: AutopilotParams, heading_rad: float = 0.0, t_s: float = 0.0) -> None:
        self.p = params
        self.mode = Mode.INITIALISING
        self.armed = False
        self.failsafe = False  # GCS failsafe active
        self._boot_s = t_s
        self._events: list[Event] = []
        self._speed_ref = 0.0
        self._heading_ref = heading_rad
        self._last_sp_s: float | None = None  # time of the last speed/heading setpoint (for GUID_TIMEOUT)
        self._timed_out = False
        self._yaw_rate = 0.0  # VELOCITY_YAW_RATE: heading reference turns at this rate
        self._rate_t0 = 0.0
        self._rate_psi0 = 0.0
        self._target: tuple[float, float] | None = None  # GUIDED position target or LOITER point
        self._reached = False
        self._last_gcs_s: float | None = None
        self.setpoints_accepted = 0
        self.setpoints_ignored = 0

    # ---- events ------------------------------------------------------------------------------
    def _say(self, t_s: float, severity: int, text: str) -> None:
        self._events.append(Event(t_s, severity, text))

    def pop_events(self) -> list[Event]:
        ev, self._events = self._events, []
        return ev

    # ---- status for HEARTBEAT ----------------------------------------------------------------
    @property
    def guided_enabled(self) -> bool:
        """MAV_MODE_FLAG_GUIDED_ENABLED: Rover sets it in its autopilot modes (GUIDED, LOITER, AUTO...)."""
        return self.mode in (Mode.GUIDED, Mode.LOITER)

    def system_status(self) -> int:
        """MAV_STATE: BOOT 1 while initialising, CRITICAL 5 in a failsafe, STANDBY 3 in HOLD, else ACTIVE 4."""
        if self.mode == Mode.INITIALISING:
            return 1
        if self.failsafe:
            return 5
        return 3 if self.mode == Mode.HOLD else 4

    # ---- commands ----------------------------------------------------------------------------
    def arm(self, arm: bool, t_s: float) -> Result:
        """MAV_CMD_COMPONENT_ARM_DISARM. Refused while initialising (Rover's pre-arm checks fail then)."""
        if self.mode == Mode.INITIALISING:
            return Result.DENIED
        if arm and not self.armed:
            self.armed = True
            self._say(t_s, SEV_INFO, "Arming motors")
        elif not arm and self.armed:
            self.armed = False
            self._speed_ref = 0.0
            self._say(t_s, SEV_INFO, "Disarming motors")
        return Result.ACCEPTED

    def set_mode(self, mode: int, t_s: float, pos_ne: tuple[float, float], heading_rad: float) -> Result:
        """MAV_CMD_DO_SET_MODE / SET_MODE with a Rover custom_mode number."""
        if self.mode == Mode.INITIALISING:
            return Result.DENIED
        try:
            new = Mode(int(mode))
        except ValueError:
            return Result.FAILED  # Rover: an unknown mode number fails
        if new == Mode.INITIALISING:
            return Result.FAILED
        self._enter(new, t_s, pos_ne, heading_rad)
        return Result.ACCEPTED

    def _enter(self, new: Mode, t_s: float, pos_ne: tuple[float, float], heading_rad: float) -> None:
        if new != self.mode:
            self._say(t_s, SEV_INFO, f"Mode {new.name}")
        self.mode = new
        # every mode entry starts from rest: Rover's GUIDED enters with "stop" until a setpoint comes
        self._speed_ref = 0.0
        self._heading_ref = heading_rad
        self._last_sp_s = None
        self._timed_out = False
        self._yaw_rate = 0.0
        self._reached = False
        self._target = (float(pos_ne[0]), float(pos_ne[1])) if new == Mode.LOITER else None

    def gcs_heartbeat(self, t_s: float) -> None:
        """A HEARTBEAT from a ground station or the onboard computer (the GCS failsafe's input)."""
        self._last_gcs_s = t_s
        if self.failsafe:
            self.failsafe = False
            self._say(t_s, SEV_INFO, "GCS Failsafe Cleared")

    def setpoint(self, sp: Setpoint, t_s: float, heading_rad: float) -> str | None:
        """Apply a decoded setpoint; None if accepted, else why it was ignored."""
        if not self.armed or self.mode != Mode.GUIDED:
            self.setpoints_ignored += 1
            return "not armed in GUIDED"
        self.setpoints_accepted += 1
        if sp.kind == SetpointKind.POSITION:
            self._target = (sp.x_m, sp.y_m)
            self._reached = False
            self._last_sp_s = None  # Rover: position targets are held, no GUID_TIMEOUT
            self._timed_out = False
            return None
        self._target = None
        self._yaw_rate = 0.0
        speed = math.hypot(sp.vn_mps, sp.ve_mps)
        if sp.kind == SetpointKind.VELOCITY:
            # a zero velocity carries no direction: keep the previous heading (Rover does the same)
            heading = math.atan2(sp.ve_mps, sp.vn_mps) if speed > 1e-6 else self._heading_ref
        elif sp.kind == SetpointKind.VELOCITY_YAW_RATE:
            heading = heading_rad
            self._yaw_rate, self._rate_t0, self._rate_psi0 = sp.yaw_rate_rps, t_s, heading_rad
        elif sp.kind == SetpointKind.YAW:
            heading, speed = sp.yaw_rad, 0.0
        else:
            heading = sp.yaw_rad
        self._speed_ref = min(max(speed, 0.0), self.p.max_speed_mps)
        self._heading_ref = _wrap(heading)
        self._last_sp_s = t_s
        if self._timed_out:
            self._timed_out = False
            self._say(t_s, SEV_INFO, "Guided setpoints resumed")
        return None

    def reject_setpoint(self) -> None:
        """Count a setpoint refused before it reached the state machine (bad frame, mask, NaN)."""
        self.setpoints_ignored += 1

    # ---- time ----------------------------------------------------------------------------------
    def tick(self, t_s: float, pos_ne: tuple[float, float], heading_rad: float) -> None:
        """Advance the timers: end of INITIALISING, GUID_TIMEOUT, GCS failsafe."""
        if self.mode == Mode.INITIALISING:
            if t_s - self._boot_s >= self.p.init_time_s:
                self._enter(self.p.initial_mode, t_s, pos_ne, heading_rad)
                self._say(t_s, SEV_INFO, "Ready to drive")
            return
        if self.mode == Mode.GUIDED and self._last_sp_s is not None and not self._timed_out:
            if t_s - self._last_sp_s > self.p.setpoint_timeout_s:
                # Rover mode_guided.cpp: "target not received last 3secs, stopping"
                self._timed_out = True
                self._speed_ref = 0.0
                self._yaw_rate = 0.0
                self._heading_ref = _wrap(heading_rad)
                self._say(t_s, SEV_WARNING, f"target not received last {self.p.setpoint_timeout_s:g}secs, stopping")
        fs = self.p.gcs_failsafe_timeout_s
        # Rover arms the GCS failsafe only once a GCS has been heard, and only when armed
        if fs is not None and self.armed and not self.failsafe and self._last_gcs_s is not None:
            if t_s - self._last_gcs_s > fs:
                self.failsafe = True
                self._say(t_s, SEV_CRITICAL, "Failsafe: GCS heartbeat lost, HOLD")
                self._enter(Mode.HOLD, t_s, pos_ne, heading_rad)

    def references(self, t_s: float, pos_ne: tuple[float, float], heading_rad: float) -> tuple[float, float]:
        """Speed [m/s] and heading [rad] references for the inner loops at time ``t_s``.

        Disarmed, HOLD, MANUAL (no RC sticks here) and INITIALISING: speed 0, heading held
        (the boat drifts with the current, as a real one does). GUIDED: the last setpoint, or
        pursuit of a position target. LOITER: return to the loiter point when it drifts away.
        """
        if not self.armed or self.mode in (Mode.HOLD, Mode.MANUAL, Mode.INITIALISING):
            return 0.0, self._heading_ref
        if self._target is not None:
            return self._go_to(t_s, pos_ne, heading_rad)
        if self._yaw_rate != 0.0:
            self._heading_ref = _wrap(self._rate_psi0 + self._yaw_rate * (t_s - self._rate_t0))
        return self._speed_ref, self._heading_ref

    def _go_to(self, t_s: float, pos_ne: tuple[float, float], heading_rad: float) -> tuple[float, float]:
        """Pure pursuit of the target point at cruise speed, slowing within ``cruise/gain`` metres,
        stopping within WP_RADIUS and coming back when pushed beyond LOIT_RADIUS (a boat cannot
        anchor; Rover boats loiter at a reached destination)."""
        assert self._target is not None
        dn, de = self._target[0] - pos_ne[0], self._target[1] - pos_ne[1]
        d = math.hypot(dn, de)
        if self._reached:
            if d <= max(self.p.loiter_radius_m, self.p.wp_radius_m):
                return 0.0, self._heading_ref
            self._reached = False
        elif d <= self.p.wp_radius_m:
            self._reached = True
            if self.mode == Mode.GUIDED:
                self._say(t_s, SEV_INFO, "Reached destination")
            self._heading_ref = _wrap(heading_rad)
            return 0.0, self._heading_ref
        speed = min(self.p.cruise_speed_mps, self.p.max_speed_mps, self.p.approach_gain_ps * d)
        self._heading_ref = math.atan2(de, dn)
        return speed, self._heading_ref
