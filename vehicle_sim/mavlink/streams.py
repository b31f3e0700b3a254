"""Telemetry: the streams and their per-endpoint intervals (SRn_*, SET_MESSAGE_INTERVAL,
REQUEST_DATA_STREAM, MAV_CMD_REQUEST_MESSAGE), each message as Rover builds it, STATUSTEXT."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"  # MAVLink 2 framing: before pymavlink is imported

import math

import numpy as np
import pymap3d
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from missionfile import Home

from ..autopilot import Result
from .core import VehicleCore
from .link import Endpoint
from .stream_table import DATA_STREAMS, DEFAULT_RATES_HZ, MIN_INTERVAL_S, STREAMS

# Rover's capabilities (GCS_MAVLINK_Rover::capabilities + GCS_MAVLINK::capabilities)
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    | mavlink.MAV_PROTOCOL_CAPABILITY_FTP
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
)


# the firmware this emulator stands in for: Rover 4.5.7 official (major<<24 | minor<<16 | patch<<8 | type)
FLIGHT_SW_VERSION = (4 << 24) | (5 << 16) | (7 << 8) | mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL


UID_BASE = 0x5553_5646_0000_0000  # "USVF": the board uid is this | sysid (non-zero, unique per boat)


# SYS_STATUS sensors of a healthy Rover boat
SENSORS_PRESENT = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink.MAV_SYS_STATUS_AHRS
    | mavlink.MAV_SYS_STATUS_GEOFENCE | mavlink.MAV_SYS_STATUS_PREARM_CHECK | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
)


# EKF_STATUS_REPORT flags of a healthy EKF with GPS, and of one in constant-position mode
EKF_GOOD = (
    mavlink.EKF_ATTITUDE | mavlink.EKF_VELOCITY_HORIZ | mavlink.EKF_VELOCITY_VERT | mavlink.EKF_POS_HORIZ_REL
    | mavlink.EKF_POS_HORIZ_ABS | mavlink.EKF_POS_VERT_ABS | mavlink.EKF_PRED_POS_HORIZ_REL | mavlink.EKF_PRED_POS_HORIZ_ABS
)


EKF_NO_POSITION = mavlink.EKF_ATTITUDE | mavlink.EKF_CONST_POS_MODE


class Streams(VehicleCore):
    """What the boat sends unasked (streams) and on request (one-off messages, STATUSTEXT)."""

    # ---- telemetry ------------------------------------------------------------------------------
    def _build(self, name: str, ep: Endpoint, t_s: float) -> mavlink.MAVLink_message | None:
        s, ap, mav = self.plant.state, self.ap, ep.mav
        ms = int(round(t_s * 1000)) & 0xFFFFFFFF
        if name == "HEARTBEAT":
            base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if ap.guided_enabled:
                base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
            if ap.armed:
                base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            return mav.heartbeat_encode(
                mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base, int(ap.mode), ap.system_status()
            )
        if name == "GLOBAL_POSITION_INT":
            lat, lon, _ = self._lat_lon_alt()
            alt = self._alt_m(t_s)
            return mav.global_position_int_encode(
                ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)), int(round((alt - self.home.alt_m) * 1000)),
                _cms(s.vn_mps), _cms(s.ve_mps), 0, _cdeg(self.plant.heading_rad),
            )
        if name == "GPS_RAW_INT":
            lat, lon, _ = self._lat_lon_alt()
            vn, ve = float(s.vn_mps), float(s.ve_mps)
            gps = self.gps
            sats = 12 if gps.has_fix else 0
            return mav.gps_raw_int_encode(
                int(round(t_s * 1e6)), gps.fix_type, int(round(lat * 1e7)), int(round(lon * 1e7)),
                int(round(self._alt_m(t_s) * 1000)), gps.eph_cm, gps.eph_cm, int(round(math.hypot(vn, ve) * 100)),
                _cdeg(math.atan2(ve, vn)), sats,
            )
        if name == "ATTITUDE":
            return mav.attitude_encode(ms, 0.0, 0.0, self.plant.heading_rad, 0.0, 0.0, float(s.r_rps))
        if name == "LOCAL_POSITION_NED":
            x, y = self.nav_position_ne
            return mav.local_position_ned_encode(ms, x, y, 0.0, float(s.vn_mps), float(s.ve_mps), 0.0)
        if name == "VFR_HUD":
            vn, ve = float(s.vn_mps), float(s.ve_mps)
            throttle = int(round(100 * min(1.0, abs(float(s.u_mps)) / self.plant.p.max_speed_mps)))  # uint16: astern shows as its magnitude
            hdg = int(round(math.degrees(self.plant.heading_rad))) % 360
            return mav.vfr_hud_encode(float(s.u_mps), math.hypot(vn, ve), hdg, throttle, self._alt_m(t_s), 0.0)
        if name == "SYS_STATUS":
            return self._sys_status(mav)
        if name == "EKF_STATUS_REPORT":
            good = self.gps.has_fix and ap.ekf_origin_set
            flags = EKF_GOOD if good else EKF_NO_POSITION
            var = 0.05 if good else 1.2  # normalised innovations: < 0.5 healthy, > 1 failing
            return mav.ekf_status_report_encode(flags, var, var, 0.05, 0.05, 0.0, 0.0)
        if name == "MISSION_CURRENT":
            return mav.mission_current_encode(self._mission_seq(), len(ap.mission) + 1)
        if name == "BATTERY_STATUS":
            b = ap.battery  # as GCS_MAVLINK::send_battery_status: no cells, the pack's mV in voltages[0]
            cells = [min(round(b.voltage_v * 1000), 65534)] + [65535] * 9
            return mav.battery_status_encode(
                0, mavlink.MAV_BATTERY_FUNCTION_UNKNOWN, mavlink.MAV_BATTERY_TYPE_LIPO, 32767, cells,
                round(b.current_a * 100), round(b.consumed_mah), round(b.consumed_wh * 36), b.remaining_pct,
                0, b.charge_state, [0, 0, 0, 0], 0, 0,
            )
        return None

    def _mission_seq(self) -> int:
        return min(self.ap.mission_current, len(self.ap.mission)) if self.ap.mission else 0

    def _sys_status(self, mav: mavlink.MAVLink) -> mavlink.MAVLink_message:
        ap = self.ap
        present = SENSORS_PRESENT
        enabled = present & ~mavlink.MAV_SYS_STATUS_GEOFENCE
        if self.params["FENCE_ENABLE"]:
            enabled |= mavlink.MAV_SYS_STATUS_GEOFENCE
        health = present
        if not self.gps.has_fix:
            health &= ~(mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_AHRS)
        if not ap.armed and ap.prearm_failure() is not None:
            health &= ~mavlink.MAV_SYS_STATUS_PREARM_CHECK  # ArduPilot re-runs the checks only disarmed
        errors = min(65535, self.c.garbage + self.c.bad_crc + self.c.truncated)
        b = ap.battery
        if b.failsafe:
            health &= ~mavlink.MAV_SYS_STATUS_SENSOR_BATTERY  # AP: battery unhealthy once failsafed
        return mav.sys_status_encode(
            present, enabled, health, 100, round(b.voltage_v * 1000), round(b.current_a * 100), b.remaining_pct, 0, errors, 0, 0, 0, 0
        )

    def service_streams(self, t_s: float) -> None:
        """Send every stream message that fell due at emulated time ``t_s`` (called each step)."""
        if self.truth is not None:
            self.truth.add(t_s, *self.plant.position_ne)
        ap = self.ap
        for ev in ap.pop_events():
            if ev.reached_seq >= 0:
                for ep in self.endpoints:
                    ep.send(ep.mav.mission_item_reached_encode(ev.reached_seq), t_s)
                if ev.reached_seq > 0:
                    self.send_mission_current(t_s)
            if "not received" in ev.text:
                self.c.setpoint_timeouts += 1
            self.statustext(ev.severity, ev.text, t_s)
        if ap.home_version != self._home_version:  # the autopilot moved home (first fix, disarmed, DO_SET_HOME)
            self._home_version = ap.home_version
            o = self.origin
            lat, lon, _ = pymap3d.ned2geodetic(ap.home_ne[0], ap.home_ne[1], 0.0, o.lat, o.lon, o.alt_m)
            self.home, self._home_announced = Home(lat=float(lat), lon=float(lon), alt_m=self.home.alt_m), False
        if ap.home_set and not self._home_announced:
            self._home_announced = True  # ArduPilot sends HOME_POSITION when home is set
            for ep in self.endpoints:
                ep.send(self._home_position(ep, t_s), t_s)
        for ep in self.endpoints:
            if not ep.has_peer:
                continue
            if not ep.aligned:
                # first peer: start every stream on its own grid (time_boot_ms multiples of the interval)
                for name, interval in ep.interval_s.items():
                    if interval is not None:
                        ep.next_due[name] = math.ceil(t_s / interval - 1e-9) * interval
                ep.aligned = True
            for name, interval in ep.interval_s.items():
                if interval is None or t_s + 1e-9 < ep.next_due[name]:
                    continue
                msg = self._build(name, ep, t_s)
                if msg is not None:
                    ep.send(msg, t_s)
                nxt = ep.next_due[name] + interval
                ep.next_due[name] = nxt if nxt > t_s else t_s + interval  # no bursts after a pause
        self.missions.expire(t_s)

    def next_due(self, t_s: float, max_idle_s: float = 0.25) -> float:
        """Emulated time of the next stream message due (at most ``max_idle_s`` ahead, so events
        such as the setpoint timeout leave within that even with every stream off)."""
        due = t_s + max_idle_s
        for ep in self.endpoints:
            if ep.has_peer and ep.aligned:
                for name, interval in ep.interval_s.items():
                    if interval is not None:
                        due = min(due, ep.next_due[name])
            elif ep.has_peer:
                return t_s  # a new peer: align its streams at the next step
        return due

    def step_mark(self, t_s: float, epoch_wall_s: float) -> None:
        """Lockstep: a SYSTEM_TIME at ``t_s`` on every link, the last message of the step
        (vehicle_sim/lockstep.py): whoever reads it has every message the step sent before it.
        A setpoint after it answers this step's telemetry (its agent waited for the mark)."""
        self.setpoint_since_mark = False
        for ep in self.endpoints:
            ep.send(ep.mav.system_time_encode(int(round((epoch_wall_s + t_s) * 1e6)), int(round(t_s * 1000))), t_s)

    def statustext(self, severity: int, text: str, t_s: float) -> None:
        for ep in self.endpoints:
            ep.send(ep.mav.statustext_encode(severity, text.encode()[:50]), t_s)

    def send_mission_current(self, t_s: float) -> None:
        for ep in self.endpoints:
            ep.send(ep.mav.mission_current_encode(self._mission_seq(), len(self.ap.mission) + 1), t_s)

    def param_changed(self, name: str, t_s: float) -> None:
        """Effects a parameter has beyond being read on use."""
        if name == "SYSID_THISMAV" and int(self.params[name]) != self.sysid:
            self.statustext(4, "SYSID_THISMAV: reboot to take effect", t_s)

    def _home_position(self, ep: Endpoint, t_s: float) -> mavlink.MAVLink_message:
        h = self.home
        x, y = self.ap.home_ne
        return ep.mav.home_position_encode(
            int(round(h.lat * 1e7)), int(round(h.lon * 1e7)), int(round(h.alt_m * 1000)), x, y, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
            int(round(t_s * 1e6)),
        )

    def one_off(self, msg_id: int, ep: Endpoint, t_s: float) -> mavlink.MAVLink_message | None:
        """A message sent once on request (MAV_CMD_REQUEST_MESSAGE)."""
        if msg_id in STREAMS:
            return self._build(STREAMS[msg_id], ep, t_s)
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            custom = list(b"usvfleet")  # flight_custom_version: 8 bytes (a git hash on a real board)
            uid2 = list((UID_BASE | self.sysid).to_bytes(8, "big")) + [0] * 10
            return ep.mav.autopilot_version_encode(
                CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, custom, [0] * 8, [0] * 8, 0x1209, 0x5741, UID_BASE | self.sysid, uid2
            )
        if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            return self._home_position(ep, t_s) if self.ap.home_set else None
        return None

    def set_interval(self, msg_id: int, interval_us: float, ep: Endpoint, t_s: float) -> Result:
        """MAV_CMD_SET_MESSAGE_INTERVAL: −1 stops, 0 restores the default, > 0 sets µs."""
        name = STREAMS.get(msg_id)
        if name is None:
            return Result.UNSUPPORTED
        if interval_us == -1:
            ep.interval_s[name] = None
        elif interval_us == 0:
            hz = DEFAULT_RATES_HZ[name]
            ep.interval_s[name] = None if hz is None else 1.0 / hz
        elif interval_us > 0:
            ep.interval_s[name] = max(MIN_INTERVAL_S, interval_us * 1e-6)
        else:
            return Result.FAILED
        ep.next_due[name] = t_s  # start the new rate now
        return Result.ACCEPTED

    def request_data_stream(self, stream_id: int, rate_hz: int, start: int, ep: Endpoint, t_s: float) -> None:
        """REQUEST_DATA_STREAM (legacy, no ACK): rate 0 or start_stop 0 stops the group."""
        names = [n for g in DATA_STREAMS.values() for n in g] if stream_id == mavlink.MAV_DATA_STREAM_ALL else DATA_STREAMS.get(stream_id, ())
        for name in names:
            ep.interval_s[name] = max(MIN_INTERVAL_S, 1.0 / rate_hz) if start and rate_hz > 0 else None
            ep.next_due[name] = t_s


def _cms(v: float | np.ndarray) -> int:
    """m/s → cm/s, clamped to int16."""
    return max(-32768, min(32767, int(round(float(v) * 100))))


def _cdeg(a_rad: float) -> int:
    """Angle → centidegrees in 0..35999."""
    return int(round(math.degrees(a_rad) * 100)) % 36000
