"""Flight logs → the time series the identification needs (docs/identification.md).

Two formats, both read through pymavlink:

- **tlog** (MAVProxy / QGroundControl / our emulator: every message in both directions, each
  stamped with the receive time): the boat's GLOBAL_POSITION_INT (ground velocity, heading),
  ATTITUDE (yaw, yaw rate), VFR_HUD (ground speed, heading), and the setpoints a companion
  computer sent it, SET_POSITION_TARGET_LOCAL_NED with a velocity (speed ‖v‖, heading
  atan2(vy, vx), as Rover reads them: docs/emulator.md, "Setpoints") or a yaw;
- **DataFlash** ``.bin`` (ArduPilot Rover's onboard log): ATT (DesYaw, Yaw), GPS (Spd, GCrs),
  PIDA (the speed controller's target and actual, Tar/Act), GUIP (the GUIDED velocity target
  vX, vY), STER (TurnRate).

The boat is the system that sends GLOBAL_POSITION_INT (or the one named). Times are the tlog's
stamps (our emulator writes wall start + emulated time, so ``--speedup`` logs read as flown).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink import mavutil  # after comms.mavlink: it sets MAVLINK20 first

from comms import mavlink as _mavlink_setup  # noqa: F401, I001  (MAVLink 2 before pymavlink loads)

__all__ = ["FlightLog", "LogError", "Series", "read_log", "read_logs"]

# SET_POSITION_TARGET_* type_mask bits (MAVLink POSITION_TARGET_TYPEMASK)
_VEL_IGNORE = 0b011 << 3  # vx, vy (vz is always ignored on a boat)
_YAW_IGNORE = 1 << 10
_BODY_FRAMES = (8, 9)  # MAV_FRAME_BODY_NED, BODY_OFFSET_NED: the velocity's direction is relative to the heading


class LogError(ValueError):
    """A log that cannot be read or holds nothing to identify from (one line, the file named)."""


@dataclass(frozen=True)
class Series:
    """Samples ``value (k,)`` at times ``t_s (k,)``, increasing."""

    t_s: np.ndarray
    value: np.ndarray

    def __len__(self) -> int:
        return len(self.t_s)

    @classmethod
    def of(cls, pairs: Iterable[tuple[float, float]]) -> Series:
        a = np.array(list(pairs), float).reshape(-1, 2)
        a = a[np.isfinite(a).all(axis=1)]
        order = np.argsort(a[:, 0], kind="stable")
        return cls(a[order, 0], a[order, 1])


@dataclass(frozen=True)
class FlightLog:
    """What one log says about the boat's loops. Headings in radians from North (wrapped),
    speeds in m/s over ground, times in s."""

    source: str
    speed: Series  # measured
    heading: Series  # measured
    speed_ref: Series  # commanded, at each setpoint
    heading_ref: Series  # commanded, at each setpoint
    yaw_rate: Series | None = None  # measured rad/s (ATTITUDE.yawspeed, STER.TurnRate)


def read_log(path: str | Path, sysid: int | None = None) -> FlightLog:
    """One log (tlog, or DataFlash ``.bin``/``.log`` by its first bytes); LogError if unreadable."""
    p = Path(path)
    try:
        head = p.read_bytes()[:3]
    except OSError as exc:
        raise LogError(f"{p}: cannot read: {exc.strerror or exc}") from None
    if not head:
        raise LogError(f"{p}: empty file")
    if head[:2] == b"\xa3\x95":  # DataFlash's message header
        return _read_dataflash(p)
    return _read_tlog(p, sysid)


def read_logs(paths: Iterable[str | Path], sysid: int | None = None) -> list[FlightLog]:
    return [read_log(p, sysid) for p in paths]


def _read_tlog(p: Path, sysid: int | None) -> FlightLog:
    try:
        conn = mavutil.mavlink_connection(str(p), dialect="ardupilotmega", robust_parsing=True)
    except Exception as exc:  # noqa: BLE001 - pymavlink raises anything on a bad file
        raise LogError(f"{p}: not a MAVLink log: {exc}") from None
    kinds = ["GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD", "SET_POSITION_TARGET_LOCAL_NED"]
    msgs = []
    while True:
        try:
            m = conn.recv_match(type=kinds)
        except Exception:  # noqa: BLE001 - a torn record at the end of a killed log
            break
        if m is None:
            break
        msgs.append(m)
    conn.close()
    sources = [m.get_srcSystem() for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
    if not sources:
        raise LogError(f"{p}: no GLOBAL_POSITION_INT: not the log of a boat")
    boat = sysid if sysid is not None else max(set(sources), key=sources.count)
    speed: list[tuple[float, float]] = []
    heading: list[tuple[float, float]] = []
    yaw: list[tuple[float, float]] = []
    rate: list[tuple[float, float]] = []
    hud: list[tuple[float, float]] = []
    sp_speed: list[tuple[float, float]] = []
    sp_heading: list[tuple[float, float]] = []
    for m in msgs:
        kind, t = m.get_type(), float(m._timestamp)
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            if m.target_system != boat:
                continue
            psi_now = _latest(heading, yaw)
            vel = not m.type_mask & _VEL_IGNORE
            if vel:
                sp_speed.append((t, math.hypot(m.vx, m.vy)))
            h = None
            if not m.type_mask & _YAW_IGNORE:
                h = m.yaw
            elif vel and math.hypot(m.vx, m.vy) > 1e-3:
                h = math.atan2(m.vy, m.vx)
            if h is not None:
                if m.coordinate_frame in _BODY_FRAMES:
                    if psi_now is None:
                        continue
                    h += psi_now
                sp_heading.append((t, _wrap(h)))
            continue
        if m.get_srcSystem() != boat:
            continue
        if kind == "GLOBAL_POSITION_INT":
            speed.append((t, math.hypot(m.vx, m.vy) / 100.0))
            if m.hdg != 65535:
                heading.append((t, _wrap(math.radians(m.hdg / 100.0))))
        elif kind == "ATTITUDE":
            yaw.append((t, _wrap(m.yaw)))
            rate.append((t, m.yawspeed))
        elif kind == "VFR_HUD":
            hud.append((t, m.groundspeed))
    # the float sources (VFR_HUD.groundspeed, ATTITUDE.yaw) when streamed about as often as
    # GLOBAL_POSITION_INT: its velocity is in whole cm/s, a noise floor the speed loop's ωn feels
    if len(hud) >= 0.5 * len(speed):
        speed = hud
    if len(yaw) >= 0.5 * len(heading):
        heading = yaw
    return _finish(p, speed, heading, sp_speed, sp_heading, rate)


def _read_dataflash(p: Path) -> FlightLog:
    try:
        conn = mavutil.mavlink_connection(str(p))
    except Exception as exc:  # noqa: BLE001
        raise LogError(f"{p}: not a DataFlash log: {exc}") from None
    speed, heading, rate, sp_speed, sp_heading, gps_speed = [], [], [], [], [], []
    while True:
        try:
            m = conn.recv_match(type=["ATT", "GPS", "PIDA", "GUIP", "STER"])
        except Exception:  # noqa: BLE001
            break
        if m is None:
            break
        kind = m.get_type()
        t = float(getattr(m, "TimeUS", 0)) * 1e-6
        if kind == "ATT":
            heading.append((t, _wrap(math.radians(m.Yaw))))
            sp_heading.append((t, _wrap(math.radians(m.DesYaw))))
        elif kind == "GPS":
            gps_speed.append((t, float(m.Spd)))
        elif kind == "PIDA":  # the speed controller: target and actual (m/s)
            sp_speed.append((t, float(m.Tar)))
            speed.append((t, float(m.Act)))
        elif kind == "GUIP" and not sp_speed:
            sp_speed.append((t, math.hypot(m.vX, m.vY)))
        elif kind == "STER":
            rate.append((t, math.radians(float(m.TurnRate))))
    conn.close()  # DFReader holds the file and its mmap open until told
    return _finish(p, speed or gps_speed, heading, sp_speed, sp_heading, rate)


def _finish(p: Path, speed, heading, sp_speed, sp_heading, rate) -> FlightLog:
    if not speed or not heading:
        raise LogError(f"{p}: no speed or heading of the boat in the log")
    if not sp_speed and not sp_heading:
        raise LogError(f"{p}: no setpoints sent to the boat (a tlog must hold both directions: record it on the "
                       "companion computer or the autopilot's side, not a ground station that only listens)")
    return FlightLog(str(p), Series.of(speed), Series.of(heading), Series.of(sp_speed), Series.of(sp_heading),
                     Series.of(rate) if rate else None)


def _latest(*series: list) -> float | None:
    for s in series:
        if s:
            return s[-1][1]
    return None


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))
