"""The boat's MAVLink side, imitating ArduPilot Rover (boat frame): endpoints, telemetry
streams with per-message intervals, commands and their COMMAND_ACKs, setpoints, signing and
the .tlog. docs/emulator.md lists the contract message by message.

- :class:`Endpoint` — one pymavlink UDP connection (``udpin`` answers whoever talks to it,
  ``udpout`` pushes to a listener). Each datagram is parsed on its own and whatever does not
  make a valid frame (garbage, truncated frames, bad CRC, failed signature) is counted and
  dropped, never raised.
- :class:`Tlog` — every valid message in and out, stamped with wall start + emulated time.
- :class:`MavlinkVehicle` — the glue between the endpoints, the :class:`~.autopilot.Autopilot`
  state machine and the :class:`~.sim_loop.Plant`; no loop and no clock of its own: every
  call takes the emulated time.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"  # MAVLink 2 framing: must be set before pymavlink.mavutil is imported

import json
import math
import struct
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import IO, Callable

import pymap3d
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from comms.mavlink import (
    COMP_AUTOPILOT,
    COMP_ONBOARD,
    GCS_SYSID,
    local_address,
    open_connection,
    parse_connection,
    setup_signing,
    signature_matches,
)
from missionfile import Home

from .autopilot import Autopilot, Result, decode_type_mask
from .sim_loop import Plant

__all__ = ["Counters", "DEFAULT_RATES_HZ", "Endpoint", "MavlinkVehicle", "Tlog", "STREAMS"]

# Streams and their default rates: GLOBAL_POSITION_INT at 10 Hz (what agents read), the rest at
# Rover-like SRx rates (SITL's SR0_* are 1-10 Hz). Each is settable per endpoint.
DEFAULT_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "GPS_RAW_INT": 5.0,
    "ATTITUDE": 10.0,
    "LOCAL_POSITION_NED": 5.0,
    "GLOBAL_POSITION_INT": 10.0,
    "VFR_HUD": 4.0,
}
STREAMS: dict[int, str] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: "HEARTBEAT",
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: "SYS_STATUS",
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: "GPS_RAW_INT",
    mavlink.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE",
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "LOCAL_POSITION_NED",
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: "GLOBAL_POSITION_INT",
    mavlink.MAVLINK_MSG_ID_VFR_HUD: "VFR_HUD",
}
# REQUEST_DATA_STREAM groups, as ArduPilot maps them (GCS_Common.cpp, STREAM_* tables)
DATA_STREAMS: dict[int, tuple[str, ...]] = {
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS", "GPS_RAW_INT"),
    mavlink.MAV_DATA_STREAM_POSITION: ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),
    mavlink.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE",),
    mavlink.MAV_DATA_STREAM_EXTRA2: ("VFR_HUD",),
}
MIN_INTERVAL_S = 0.02  # streams are serviced once per physics step (50 Hz)

SETPOINT_FRAMES_LOCAL = (
    mavlink.MAV_FRAME_LOCAL_NED,
    mavlink.MAV_FRAME_LOCAL_OFFSET_NED,
    mavlink.MAV_FRAME_BODY_NED,
    mavlink.MAV_FRAME_BODY_OFFSET_NED,
)
SETPOINT_FRAMES_GLOBAL = (
    mavlink.MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    mavlink.MAV_FRAME_GLOBAL_INT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
)


@dataclass
class Counters:
    """What the stats file reports (counts since start)."""

    rx_messages: int = 0  # valid messages received (all endpoints)
    tx_messages: int = 0
    garbage: int = 0  # bytes that do not start a frame, malformed headers
    bad_crc: int = 0
    truncated: int = 0  # a datagram ending inside a frame
    unknown_msg: int = 0  # valid framing, message id not in the dialect
    nan_fields: int = 0  # NaN or infinite values in fields that are read
    unsigned_rejected: int = 0  # signing on: unsigned frames dropped
    bad_signature: int = 0  # signing on: signed with another key (or forged)
    replayed: int = 0  # signing on: our key's signature with an old timestamp (a replay)
    wrong_target: int = 0  # commands/setpoints for another system or component, ignored
    commands: int = 0  # COMMAND_LONG/COMMAND_INT/SET_MODE handled
    setpoints_accepted: int = 0
    setpoints_ignored: int = 0  # not armed in GUIDED, unsupported mask/frame, NaN
    setpoint_timeouts: int = 0
    handler_errors: int = 0  # exceptions while handling a valid message (a bug; first one on stderr)


class Tlog:
    """A MAVLink telemetry log: each record is a big-endian uint64 time in µs since the Unix
    epoch followed by the raw frame (what MAVProxy writes and ``mavlogdump.py`` reads).

    Time stamps are wall start + emulated time, so with ``--speedup`` they stay consistent with
    ``time_boot_ms``. Flushed at least every ``flush_every_s`` wall seconds, so ``kill -9``
    loses at most that much."""

    def __init__(self, path: str | Path, wall_start_s: float, flush_every_s: float = 0.25) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f: IO[bytes] = open(self.path, "wb")
        self._t0 = wall_start_s
        self._flush_every = flush_every_s
        self._last_flush = time.monotonic()
        self.records = 0

    def write(self, frame: bytes, t_s: float) -> None:
        usec = int((self._t0 + t_s) * 1e6) & ~3  # MAVProxy clears the low bits too
        self._f.write(struct.pack(">Q", usec) + bytes(frame))
        self.records += 1

    def maybe_flush(self) -> None:
        now = time.monotonic()
        if now - self._last_flush >= self._flush_every:
            self._f.flush()
            self._last_flush = now

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            self._f.close()


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


class Endpoint:
    """One MAVLink UDP endpoint of the boat, with its own stream intervals (like Rover's SRn_*)."""

    def __init__(self, conn_str: str, sysid: int, counters: Counters, tlog: Tlog | None, peer_timeout_s: float = 5.0) -> None:
        self.kind, host, _ = parse_connection(conn_str)
        self.conn = open_connection(conn_str, sysid, COMP_AUTOPILOT, udp_timeout_s=peer_timeout_s)
        self.mav: mavlink.MAVLink = self.conn.mav
        if self.kind == "udpin":
            h, port = local_address(self.conn)
            self.address = f"udpin:{h}:{port}"
        else:
            self.address = conn_str
        self.counters = counters
        self.tlog = tlog
        self.interval_s: dict[str, float | None] = {name: 1.0 / hz for name, hz in DEFAULT_RATES_HZ.items()}
        self.next_due: dict[str, float] = {name: 0.0 for name in DEFAULT_RATES_HZ}
        self.aligned = False  # stream schedule not yet started (no peer so far)

    def fileno(self) -> int:
        return self.conn.port.fileno()

    @property
    def has_peer(self) -> bool:
        """udpin sends only once someone has talked to it; udpout always has its destination."""
        return self.kind == "udpout" or bool(self.conn.clients)

    def close(self) -> None:
        try:
            self.conn.close()
        except OSError:
            pass

    # ---- sending -----------------------------------------------------------------------------
    def send(self, msg: mavlink.MAVLink_message, t_s: float) -> None:
        if not self.has_peer:
            return
        self.mav.send(msg)
        self.counters.tx_messages += 1
        if self.tlog is not None:
            self.tlog.write(msg.get_msgbuf(), t_s)

    # ---- receiving ---------------------------------------------------------------------------
    def receive(self, t_s: float, max_datagrams: int = 256) -> list[mavlink.MAVLink_message]:
        """Every valid message in the datagrams waiting now (bounded, non-blocking)."""
        out: list[mavlink.MAVLink_message] = []
        for _ in range(max_datagrams):
            try:
                data = self.conn.recv()
            except OSError:
                break
            if not data:
                break
            out.extend(self._parse(bytes(data), t_s))
        return out

    def _parse(self, data: bytes, t_s: float) -> list[mavlink.MAVLink_message]:
        mav, c = self.mav, self.counters
        try:
            msgs = mav.parse_buffer(data) or []
        except Exception:  # the robust parser should not raise; a crash here would kill the boat
            c.garbage += 1
            msgs = []
        if mav.buf_len() > 0:
            # a datagram is a whole number of frames: leftovers are a truncated frame, and
            # keeping them would corrupt the next datagram's first frame
            c.truncated += 1
        mav.buf, mav.buf_index, mav.expected_length = bytearray(), 0, mavlink.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False
        good = []
        for m in msgs:
            kind = m.get_type()
            if kind == "BAD_DATA":
                reason = str(getattr(m, "reason", ""))
                if "signature" in reason:
                    raw = bytes(m.data)
                    signed = len(raw) > 2 and raw[0] == mavlink.PROTOCOL_MARKER_V2 and raw[2] & mavlink.MAVLINK_IFLAG_SIGNED
                    if signed and mav.signing.secret_key and signature_matches(raw, mav.signing.secret_key):
                        c.replayed += 1  # our key's signature, an old timestamp: a recording played back
                    elif signed:
                        c.bad_signature += 1
                    else:
                        c.unsigned_rejected += 1
                elif "CRC" in reason:
                    c.bad_crc += 1
                else:
                    c.garbage += 1
            elif kind == "UNKNOWN" or m.get_msgId() < 0 or isinstance(m, mavlink.MAVLink_unknown):
                c.unknown_msg += 1
            else:
                c.rx_messages += 1
                if self.tlog is not None:
                    self.tlog.write(m.get_msgbuf(), t_s)
                good.append(m)
        return good


class MavlinkVehicle:
    """The boat as its MAVLink peers see it: telemetry out, commands and setpoints in."""

    def __init__(
        self,
        sysid: int,
        autopilot: Autopilot,
        plant: Plant,
        home: Home,
        endpoints: list[Endpoint],
        counters: Counters,
    ) -> None:
        self.sysid = sysid
        self.ap = autopilot
        self.plant = plant
        self.home = home
        self.endpoints = endpoints
        self.c = counters
        self._geo_k = -1
        self._geo = (home.lat, home.lon, home.alt_m)
        # set by a process holding several boats: fills set_geodetic() of all of them at once
        self.geodetic_hook: Callable[[], None] | None = None
        self._last_ref = (0.0, plant.heading_rad)
        self._timeouts_seen = 0

    # ---- state --------------------------------------------------------------------------------
    def control(self, t_s: float) -> tuple[float, float]:
        """The autopilot's references for the next physics step (called by the loop)."""
        pos, psi = self.plant.position_ne, self.plant.heading_rad
        self.ap.tick(t_s, pos, psi)
        self._last_ref = self.ap.references(t_s, pos, psi)
        self.c.setpoints_accepted, self.c.setpoints_ignored = self.ap.setpoints_accepted, self.ap.setpoints_ignored
        return self._last_ref

    def set_geodetic(self, k: int, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        """The boat's position at physics step ``k`` as latitude, longitude, altitude."""
        self._geo, self._geo_k = (lat_deg, lon_deg, alt_m), k

    def _lat_lon_alt(self) -> tuple[float, float, float]:
        if self._geo_k != self.plant.k and self.geodetic_hook is not None:
            self.geodetic_hook()  # the boats of a process: one pymap3d call for all (vehicle_sim.multi)
        if self._geo_k != self.plant.k:
            x, y = self.plant.position_ne
            lat, lon, alt = pymap3d.ned2geodetic(x, y, 0.0, self.home.lat, self.home.lon, self.home.alt_m)
            self._geo, self._geo_k = (float(lat), float(lon), float(alt)), self.plant.k
        return self._geo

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
            lat, lon, alt = self._lat_lon_alt()
            return mav.global_position_int_encode(
                ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)), 0,
                _cms(s.vn_mps), _cms(s.ve_mps), 0, _cdeg(self.plant.heading_rad),
            )
        if name == "GPS_RAW_INT":
            lat, lon, alt = self._lat_lon_alt()
            vn, ve = float(s.vn_mps), float(s.ve_mps)
            return mav.gps_raw_int_encode(
                int(round(t_s * 1e6)), mavlink.GPS_FIX_TYPE_3D_FIX, int(round(lat * 1e7)), int(round(lon * 1e7)),
                int(round(alt * 1000)), 100, 100, int(round(math.hypot(vn, ve) * 100)), _cdeg(math.atan2(ve, vn)), 12,
            )
        if name == "ATTITUDE":
            return mav.attitude_encode(ms, 0.0, 0.0, self.plant.heading_rad, 0.0, 0.0, float(s.r_rps))
        if name == "LOCAL_POSITION_NED":
            return mav.local_position_ned_encode(ms, float(s.x_m), float(s.y_m), 0.0, float(s.vn_mps), float(s.ve_mps), 0.0)
        if name == "VFR_HUD":
            vn, ve = float(s.vn_mps), float(s.ve_mps)
            throttle = int(round(100 * min(1.0, max(0.0, float(s.u_mps) / self.plant.p.max_speed_mps))))
            hdg = int(round(math.degrees(self.plant.heading_rad))) % 360
            return mav.vfr_hud_encode(float(s.u_mps), math.hypot(vn, ve), hdg, throttle, self.home.alt_m, 0.0)
        if name == "SYS_STATUS":
            sensors = (
                mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_GPS
                | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink.MAV_SYS_STATUS_AHRS
            )
            errors = min(65535, self.c.garbage + self.c.bad_crc + self.c.truncated)
            return mav.sys_status_encode(sensors, sensors, sensors, 100, 12600, -1, -1, 0, errors, 0, 0, 0, 0)
        return None

    def service_streams(self, t_s: float) -> None:
        """Send every stream message that fell due at emulated time ``t_s`` (called each step)."""
        for ev in self.ap.pop_events():
            if "not received" in ev.text:
                self.c.setpoint_timeouts += 1
            self.statustext(ev.severity, ev.text, t_s)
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

    def statustext(self, severity: int, text: str, t_s: float) -> None:
        for ep in self.endpoints:
            ep.send(ep.mav.statustext_encode(severity, text.encode()[:50]), t_s)

    # ---- receiving ----------------------------------------------------------------------------
    def handle_readable(self, t_s: float, fds: set[int] | None = None) -> None:
        for ep in self.endpoints:
            if fds is not None and ep.fileno() not in fds:
                continue
            for msg in ep.receive(t_s):
                try:
                    self.handle(msg, ep, t_s)
                except (ValueError, OverflowError, TypeError, struct.error):
                    self.c.garbage += 1  # a field we could not use (out of range for a reply...)
                except Exception as exc:  # a bug must not sink the boat: count it, say it once
                    self.c.handler_errors += 1
                    if self.c.handler_errors == 1:
                        print(f"vehicle-sim: warning: {msg.get_type()} not handled: {exc!r}", file=sys.stderr, flush=True)

    def _for_us(self, msg: mavlink.MAVLink_message) -> bool:
        ok = msg.target_system in (0, self.sysid) and getattr(msg, "target_component", 0) in (0, COMP_AUTOPILOT)
        if not ok:
            self.c.wrong_target += 1
        return ok

    def handle(self, msg: mavlink.MAVLink_message, ep: Endpoint, t_s: float) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            # the GCS failsafe watches ground stations and onboard computers (Rover: SYSID_MYGCS)
            if msg.type in (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER) or msg.get_srcSystem() == GCS_SYSID or (
                msg.get_srcSystem() == self.sysid and msg.get_srcComponent() == COMP_ONBOARD
            ):
                self.ap.gcs_heartbeat(t_s)
            return
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            if not self._for_us(msg):
                return
            self.c.commands += 1
            if kind == "COMMAND_LONG":
                params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            else:
                params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
            result = self.command(msg.command, params, ep, t_s)
            ep.send(ep.mav.command_ack_encode(msg.command, int(result), 0, 0, msg.get_srcSystem(), msg.get_srcComponent()), t_s)
            return
        if kind == "SET_MODE":
            if msg.target_system != self.sysid:  # SET_MODE has no target component
                self.c.wrong_target += 1
                return
            self.c.commands += 1
            if msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                result = self.ap.set_mode(msg.custom_mode, t_s, self.plant.position_ne, self.plant.heading_rad)
            else:
                result = Result.UNSUPPORTED
            # ArduPilot answers SET_MODE with a COMMAND_ACK whose command is the message id (11)
            ep.send(ep.mav.command_ack_encode(mavlink.MAVLINK_MSG_ID_SET_MODE, int(result), 0, 0, msg.get_srcSystem(), msg.get_srcComponent()), t_s)
            return
        if kind in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"):
            if not self._for_us(msg):
                return
            self.setpoint(msg, t_s)
            return
        if kind == "REQUEST_DATA_STREAM":
            if not self._for_us(msg):
                return
            self.request_data_stream(msg.req_stream_id, msg.req_message_rate, msg.start_stop, ep, t_s)
            return
        if kind == "SETUP_SIGNING":
            if not self._for_us(msg):
                return
            key = bytes(msg.secret_key)
            for e in self.endpoints:
                if any(key):
                    setup_signing(e.conn, key, initial_timestamp=msg.initial_timestamp or None)
                else:
                    e.conn.disable_signing()  # an all-zero key turns signing off (MAVLink spec)
            self.statustext(6, "Signing on" if any(key) else "Signing off", t_s)
            return

    # ---- commands -------------------------------------------------------------------------------
    def command(self, cmd: int, p: tuple[float, ...], ep: Endpoint, t_s: float) -> Result:
        pos, psi = self.plant.position_ne, self.plant.heading_rad
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if not _finite(p[0]):
                self.c.nan_fields += 1
                return Result.FAILED
            if p[0] == 1.0:
                return self.ap.arm(True, t_s)
            if p[0] == 0.0:
                return self.ap.arm(False, t_s)
            return Result.UNSUPPORTED
        if cmd == mavlink.MAV_CMD_DO_SET_MODE:
            if not _finite(p[0], p[1]):
                self.c.nan_fields += 1
                return Result.FAILED
            if not int(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return Result.UNSUPPORTED
            return self.ap.set_mode(int(p[1]), t_s, pos, psi)
        if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            if not _finite(p[0], p[1]):
                self.c.nan_fields += 1
                return Result.FAILED
            return self.set_interval(int(p[0]), p[1], ep, t_s)
        if cmd == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            if not _finite(p[0]):
                self.c.nan_fields += 1
                return Result.FAILED
            name = STREAMS.get(int(p[0]))
            if name is None:
                return Result.UNSUPPORTED
            iv = ep.interval_s[name]
            ep.send(ep.mav.message_interval_encode(int(p[0]), -1 if iv is None else int(round(iv * 1e6))), t_s)
            return Result.ACCEPTED
        if cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            if not _finite(p[0]):
                self.c.nan_fields += 1
                return Result.FAILED
            msg = self.one_off(int(p[0]), ep, t_s)
            if msg is None:
                return Result.UNSUPPORTED
            ep.send(msg, t_s)
            return Result.ACCEPTED
        if cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            ep.send(self.one_off(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, ep, t_s), t_s)  # type: ignore[arg-type]
            return Result.ACCEPTED
        return Result.UNSUPPORTED

    def one_off(self, msg_id: int, ep: Endpoint, t_s: float) -> mavlink.MAVLink_message | None:
        """A message sent once on request (MAV_CMD_REQUEST_MESSAGE)."""
        if msg_id in STREAMS:
            return self._build(STREAMS[msg_id], ep, t_s)
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = (
                mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            )
            return ep.mav.autopilot_version_encode(caps, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, self.sysid)
        if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            h = self.home
            return ep.mav.home_position_encode(
                int(round(h.lat * 1e7)), int(round(h.lon * 1e7)), int(round(h.alt_m * 1000)), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0
            )
        return None

    def set_interval(self, msg_id: int, interval_us: float, ep: Endpoint, t_s: float) -> Result:
        """MAV_CMD_SET_MESSAGE_INTERVAL: −1 stops, 0 restores the default, > 0 sets µs."""
        name = STREAMS.get(msg_id)
        if name is None:
            return Result.UNSUPPORTED
        if interval_us == -1:
            ep.interval_s[name] = None
        elif interval_us == 0:
            ep.interval_s[name] = 1.0 / DEFAULT_RATES_HZ[name]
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

    # ---- setpoints ------------------------------------------------------------------------------
    def setpoint(self, msg: mavlink.MAVLink_message, t_s: float) -> None:
        """Frame conversion to local NED (Rover's rules), then the type_mask decoder."""
        pos, psi = self.plant.position_ne, self.plant.heading_rad
        frame, mask = msg.coordinate_frame, msg.type_mask
        vn, ve, yaw = float(msg.vx), float(msg.vy), float(msg.yaw)
        if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            if frame not in SETPOINT_FRAMES_LOCAL:
                self.ap.reject_setpoint()
                return
            x, y = float(msg.x), float(msg.y)
            if frame in (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED):
                c, s = math.cos(psi), math.sin(psi)
                vn, ve = vn * c - ve * s, vn * s + ve * c  # body forward/right → North/East
                yaw = yaw + psi  # Rover: yaw in body frames is relative to the current heading
                if frame == mavlink.MAV_FRAME_BODY_OFFSET_NED:
                    x, y = pos[0] + x * c - y * s, pos[1] + x * s + y * c
            if frame == mavlink.MAV_FRAME_LOCAL_OFFSET_NED:
                x, y = pos[0] + x, pos[1] + y
        else:
            if frame not in SETPOINT_FRAMES_GLOBAL:
                self.ap.reject_setpoint()
                return
            x = y = 0.0
            if not mask & 3:  # position used: degE7 → local NED about home (pymap3d, not by hand)
                lat, lon = msg.lat_int * 1e-7, msg.lon_int * 1e-7
                if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                    self.ap.reject_setpoint()
                    return
                n, e, _ = pymap3d.geodetic2ned(lat, lon, self.home.alt_m, self.home.lat, self.home.lon, self.home.alt_m)
                x, y = float(n), float(e)
        sp = decode_type_mask(mask, x, y, vn, ve, yaw, float(msg.yaw_rate))
        if isinstance(sp, str):
            if sp == "non-finite field":
                self.c.nan_fields += 1
            elif sp.startswith("acceleration"):
                self.statustext(4, "Guided: acceleration setpoints not supported", t_s)
            self.ap.reject_setpoint()
            return
        self.ap.setpoint(sp, t_s, psi)

    # ---- the stats file -----------------------------------------------------------------------
    def stats(self, t_s: float, extra: dict | None = None) -> dict:
        self.c.setpoints_accepted, self.c.setpoints_ignored = self.ap.setpoints_accepted, self.ap.setpoints_ignored
        d = {"sysid": self.sysid, "t_emulated_s": round(t_s, 3), "mode": self.ap.mode.name, "armed": self.ap.armed}
        d.update(asdict(self.c))
        if extra:
            d.update(extra)
        return d


def write_json_atomic(path: str | Path, data: dict) -> None:
    """Write JSON so a reader never sees half a file (write aside, then rename)."""
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, p)


def _cms(v: float) -> int:
    """m/s → cm/s, clamped to int16."""
    return max(-32768, min(32767, int(round(float(v) * 100))))


def _cdeg(a_rad: float) -> int:
    """Angle → centidegrees in 0..35999."""
    return int(round(math.degrees(a_rad) * 100)) % 36000
