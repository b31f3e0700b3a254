"""The boat's MAVLink side, imitating ArduPilot Rover (boat frame): endpoints, telemetry
streams with per-message intervals, commands and their COMMAND_ACKs, setpoints, the parameter
and mission protocols, signing and the .tlog. docs/emulator.md lists the contract message by
message, with the ArduPilot source of each rule.

- :class:`Endpoint` — one pymavlink UDP connection (``udpin`` answers whoever talks to it,
  ``udpout`` pushes to a listener). Each datagram is parsed on its own
  (``comms.mavlink.parse_datagram``) and whatever does not make a valid frame (garbage,
  truncated frames, bad CRC, failed signature) is counted and dropped, never raised.
- :class:`Tlog` — every valid message in and out, stamped with wall start + emulated time; a
  write failure (disk full) is one line on stderr and the recording stops, not the boat.
- :class:`MavlinkVehicle` — the glue between the endpoints, the :class:`~.autopilot.Autopilot`
  state machine, the :class:`~.gps.Gps` and the :class:`~.sim_loop.Plant`; no loop and no
  clock of its own: every call takes the emulated time.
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
    local_address,
    open_connection,
    parse_connection,
    parse_datagram,
    setup_signing,
    signature_matches,
)
from missionfile import Home

from .autopilot import (
    FORCE_ARM_MAGIC,
    MAV_CMD_NAV_WAYPOINT,
    Autopilot,
    MissionItem,
    Mode,
    Result,
    decode_attitude_target,
    decode_position_target,
)
from .gcs_protocols import MissionProtocol, ParamProtocol, ftp_reply
from .gps import Gps
from .params import ParamTable
from .sim_loop import Plant

__all__ = ["Counters", "DEFAULT_RATES_HZ", "Endpoint", "MavlinkVehicle", "Tlog", "STREAMS"]

# Streams and their default rates: GLOBAL_POSITION_INT at 10 Hz (what agents read), the rest at
# Rover-like SRx rates (SITL's SR0_* are 1-10 Hz). Each is settable per endpoint. None: off
# until asked for (SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM): every message sent costs the
# boat a sendto (≈ 0.4 ms of a loaded core each, most of its CPU at 1×: docs/benchmarks.md)
DEFAULT_RATES_HZ: dict[str, float | None] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "GPS_RAW_INT": 5.0,
    "ATTITUDE": 10.0,
    "LOCAL_POSITION_NED": 5.0,
    "GLOBAL_POSITION_INT": 10.0,
    "VFR_HUD": 4.0,
    "EKF_STATUS_REPORT": None,  # EXTRA3: DroneKit asks for it, the agents too (fix health)
    "MISSION_CURRENT": None,  # EXTENDED_STATUS; also sent when the current item changes
    "BATTERY_STATUS": None,  # EXTRA3 (SYS_STATUS carries the voltage and the charge left at 1 Hz)
}
STREAMS: dict[int, str] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: "HEARTBEAT",
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: "SYS_STATUS",
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: "GPS_RAW_INT",
    mavlink.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE",
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "LOCAL_POSITION_NED",
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: "GLOBAL_POSITION_INT",
    mavlink.MAVLINK_MSG_ID_VFR_HUD: "VFR_HUD",
    mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: "EKF_STATUS_REPORT",
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: "MISSION_CURRENT",
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: "BATTERY_STATUS",
}
# REQUEST_DATA_STREAM groups, as ArduPilot maps them (GCS_Common.cpp, STREAM_* tables)
DATA_STREAMS: dict[int, tuple[str, ...]] = {
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS", "GPS_RAW_INT", "MISSION_CURRENT"),
    mavlink.MAV_DATA_STREAM_POSITION: ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),
    mavlink.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE",),
    mavlink.MAV_DATA_STREAM_EXTRA2: ("VFR_HUD",),
    mavlink.MAV_DATA_STREAM_EXTRA3: ("EKF_STATUS_REPORT", "BATTERY_STATUS"),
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
SWELL_AMPLITUDE_M, SWELL_PERIOD_S = 0.05, 6.0  # the reported altitude heaves a little, as a GPS/EKF altitude does
SEA_OFFSET_M = 0.08  # ... about a level a little above home (never exactly 0 mm: DroneKit waits for a non-zero alt)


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
    setpoints_ignored: int = 0  # not in GUIDED, no EKF origin, unsupported mask/frame, NaN
    setpoints_astern: int = 0  # accepted setpoints that drive the boat backwards (speed_dir −1)
    setpoint_timeouts: int = 0
    handler_errors: int = 0  # exceptions while handling a valid message (a bug; first one on stderr)


class Tlog:
    """A MAVLink telemetry log: each record is a big-endian uint64 time in µs since the Unix
    epoch followed by the raw frame (what MAVProxy writes and ``mavlogdump.py`` reads).

    Time stamps are wall start + emulated time, so with ``--speedup`` they stay consistent with
    ``time_boot_ms``. Flushed at least every ``flush_every_s`` wall seconds, so ``kill -9``
    loses at most that much. A failing write or flush (ENOSPC, EIO) prints one line on stderr
    and stops the recording; the boat goes on obeying its link."""

    def __init__(self, path: str | Path, wall_start_s: float, flush_every_s: float = 0.25) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f: IO[bytes] = open(self.path, "wb")
        self.truth: TruthTrack | None = None  # the true track beside it (``--truth``), flushed with it
        self._t0 = wall_start_s
        self._flush_every = flush_every_s
        self._last_flush = time.monotonic()
        self.records = 0
        self.failed: str | None = None
        self.errors = 0

    def _fail(self, exc: OSError) -> None:
        self.errors += 1
        if self.failed is None:
            self.failed = exc.strerror or str(exc)
            print(f"vehicle-sim: error: tlog {self.path}: {self.failed}; recording stopped, the boat goes on", file=sys.stderr, flush=True)

    def write(self, frame: bytes, t_s: float) -> None:
        if self.failed is not None:
            return
        usec = int((self._t0 + t_s) * 1e6) & ~3  # MAVProxy clears the low bits too
        try:
            self._f.write(struct.pack(">Q", usec) + bytes(frame))
        except OSError as exc:
            self._fail(exc)
            return
        self.records += 1

    def maybe_flush(self) -> None:
        now = time.monotonic()
        if now - self._last_flush >= self._flush_every:
            self._last_flush = now
            self.flush()
            if self.truth is not None:
                self.truth.flush()

    def flush(self) -> None:
        if self.failed is None and not self._f.closed:
            try:
                self._f.flush()
            except OSError as exc:
                self._fail(exc)

    def close(self) -> None:
        if self.truth is not None:
            self.truth.close()
        if self._f.closed:
            return
        self.flush()
        try:
            self._f.close()
        except OSError as exc:  # the buffer could not be written: already said, if at all
            if self.failed is None:
                self._fail(exc)


class TruthTrack:
    """The boat's true position at every physics step, beside its tlog (``vehicle_<i>.truth``):
    what a fleet's collisions are counted from (fleetctl/truth.py), at the physics rate the
    batch simulator checks, where the tlog's fixes come at the guidance rate.

    Layout: the 8 bytes ``USVTRUTH``, the wall start [Unix s, float64 little-endian] (the tlog's
    stamps are wall start + emulated time), then one record a step: emulated time [s], North,
    East [m], three float64 little-endian (24 bytes; 1.2 kB/s at 50 Hz). Written in blocks with
    the tlog's flushes, so ``kill -9`` keeps all but the last quarter second; a failed write
    stops it with one line, like the tlog."""

    MAGIC = b"USVTRUTH"

    def __init__(self, path: str | Path, wall_start_s: float) -> None:
        self.path = Path(path)
        self._rows: list[tuple[float, float, float]] = []
        self.failed: str | None = None
        try:
            self._f: IO[bytes] | None = open(self.path, "wb")
            self._f.write(self.MAGIC + struct.pack("<d", wall_start_s))
        except OSError as exc:
            self._f = None
            self._fail(exc)

    def _fail(self, exc: OSError) -> None:
        if self.failed is None:
            self.failed = exc.strerror or str(exc)
            print(f"vehicle-sim: error: truth track {self.path}: {self.failed}; recording stopped, the boat goes on", file=sys.stderr, flush=True)
        self._rows.clear()

    def add(self, t_s: float, north_m: float, east_m: float) -> None:
        if self.failed is None:
            self._rows.append((t_s, north_m, east_m))

    def flush(self) -> None:
        if self._f is None or self.failed is not None or not self._rows:
            return
        rows, self._rows = self._rows, []
        try:
            self._f.write(struct.pack(f"<{3 * len(rows)}d", *(v for row in rows for v in row)))
            self._f.flush()
        except OSError as exc:
            self._fail(exc)

    def close(self) -> None:
        if self._f is None or self._f.closed:
            return
        self.flush()
        try:
            self._f.close()
        except OSError as exc:
            self._fail(exc)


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
        self.interval_s: dict[str, float | None] = {name: None if hz is None else 1.0 / hz for name, hz in DEFAULT_RATES_HZ.items()}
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
        msgs, truncated = parse_datagram(mav, data)
        if truncated:
            c.truncated += 1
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
        params: ParamTable | None = None,
        gps: Gps | None = None,
    ) -> None:
        self.sysid = sysid
        self.ap = autopilot
        self.plant = plant
        self.origin = home  # the EKF origin: LOCAL_NED's (0, 0), fixed for the run
        self.home = home  # HOME_POSITION, where RTL goes (MAV_CMD_DO_SET_HOME moves it)
        self.endpoints = endpoints
        self.c = counters
        self.params = params if params is not None else autopilot.params
        self.gps = gps if gps is not None else Gps(self.params)
        self.params_proto = ParamProtocol(self)
        self.missions = MissionProtocol(self)
        self._geo_k = -1
        self._geo = (home.lat, home.lon, home.alt_m)
        # set by a process holding several boats: fills set_geodetic() of all of them at once
        self.geodetic_hook: Callable[[], None] | None = None
        self._last_ref = (0.0, plant.heading_rad)
        self.nav_ne = plant.position_ne  # the position the autopilot believes (GPS/EKF estimate)
        self.truth: TruthTrack | None = None  # set by the command line (--truth): the physics-rate true track
        self._home_announced = False
        self._home_version = 0

    # ---- state --------------------------------------------------------------------------------
    @property
    def nav_position_ne(self) -> tuple[float, float]:
        """The position the autopilot believes now: the truth plus the GPS error; without a fix
        the EKF holds its last position (constant-position mode)."""
        gps = self.gps
        if gps.has_fix:
            x, y = self.plant.position_ne
            en, ee = gps.error(self.plant.t_s)
            self.nav_ne = (x + en, y + ee)
        return self.nav_ne

    def control(self, t_s: float) -> tuple[float, float]:
        """The autopilot's references for the next physics step (called by the loop)."""
        s = self.plant.state
        ap = self.ap
        ap.position_ok = self.gps.has_fix
        ap.observe(self.nav_position_ne, self.plant.heading_rad, (float(s.vn_mps), float(s.ve_mps)))
        ap.battery.update(self.plant.dt_s, float(s.u_mps), self.plant.p.max_speed_mps, ap.armed)
        ap.tick(t_s)
        self._last_ref = ap.references(t_s)
        self.plant.speed_over_ground = None if ap.speed_loop_closed else False  # HOLD/MANUAL/disarmed: no speed loop
        self.c.setpoints_accepted, self.c.setpoints_ignored = ap.setpoints_accepted, ap.setpoints_ignored
        return self._last_ref

    def set_geodetic(self, k: int, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        """The boat's (estimated) position at physics step ``k`` as latitude, longitude, altitude."""
        self._geo, self._geo_k = (lat_deg, lon_deg, alt_m), k

    def _lat_lon_alt(self) -> tuple[float, float, float]:
        if self._geo_k != self.plant.k and self.geodetic_hook is not None:
            self.geodetic_hook()  # the boats of a process: one pymap3d call for all (vehicle_sim.multi)
        if self._geo_k != self.plant.k:
            x, y = self.nav_position_ne
            o = self.origin
            lat, lon, alt = pymap3d.ned2geodetic(x, y, 0.0, o.lat, o.lon, o.alt_m)
            self._geo, self._geo_k = (float(lat), float(lon), float(alt)), self.plant.k
        return self._geo

    def to_local(self, lat_e7: int, lon_e7: int) -> tuple[float, float] | None:
        """degE7 → local NED metres about the EKF origin (pymap3d); None if out of range."""
        lat, lon = lat_e7 * 1e-7, lon_e7 * 1e-7
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            return None
        o = self.origin
        n, e, _ = pymap3d.geodetic2ned(lat, lon, o.alt_m, o.lat, o.lon, o.alt_m)
        return float(n), float(e)

    def _alt_m(self, t_s: float) -> float:
        """Altitude AMSL as a boat's EKF reports it: the sea surface with a little swell (never
        exactly the same value twice: DroneKit, for one, waits for a non-zero altitude)."""
        return self.home.alt_m + SEA_OFFSET_M + SWELL_AMPLITUDE_M * math.sin(2.0 * math.pi * t_s / SWELL_PERIOD_S)

    def hold_before_exit(self, t_s: float) -> None:
        """The emulator is about to end with its launcher (``--die-with-parent``): the boat stops
        in HOLD, as Rover's failsafe would leave it, and says so in a heartbeat on every link, so
        the tlog ends in HOLD and a ground station sees the last mode."""
        self.ap.set_mode(int(Mode.HOLD), t_s, reason="exit")
        for ep in self.endpoints:
            hb = self._build("HEARTBEAT", ep, t_s)
            if hb is not None:
                ep.send(hb, t_s)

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

    def statustext(self, severity: int, text: str, t_s: float) -> None:
        for ep in self.endpoints:
            ep.send(ep.mav.statustext_encode(severity, text.encode()[:50]), t_s)

    def send_mission_current(self, t_s: float) -> None:
        for ep in self.endpoints:
            ep.send(ep.mav.mission_current_encode(self._mission_seq(), len(self.ap.mission) + 1), t_s)

    # ---- what the protocols ask of the vehicle ---------------------------------------------------
    def home_item(self) -> MissionItem:
        """Mission item 0: home (frame GLOBAL, NAV_WAYPOINT), as ArduPilot lists it."""
        h = self.home
        return MissionItem(0, mavlink.MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, (0.0, 0.0, 0.0, 0.0),
                           int(round(h.lat * 1e7)), int(round(h.lon * 1e7)), h.alt_m)

    def set_mission(self, items: list[MissionItem]) -> None:
        """A new waypoint plan (items 1..n) with each point in local NED."""
        plan = []
        for it in items:
            local = self.to_local(it.lat_e7, it.lon_e7) if (it.lat_e7 or it.lon_e7) else None
            x, y = local if local is not None else (0.0, 0.0)
            plan.append(MissionItem(it.seq, it.frame, it.command, it.params, it.lat_e7, it.lon_e7, it.alt_m, it.autocontinue, x, y))
        self.ap.mission = plan
        self.ap.mission_current = 1

    def guided_go_to(self, lat_e7: int, lon_e7: int, t_s: float, speed_mps: float | None = None) -> bool:
        local = self.to_local(lat_e7, lon_e7)
        return local is not None and self.ap.go_to(local[0], local[1], t_s, speed_mps)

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

    TARGETED = frozenset({
        "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET", "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT",
        "MISSION_REQUEST", "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT",
        "MISSION_ACK", "REQUEST_DATA_STREAM", "SETUP_SIGNING", "SET_ATTITUDE_TARGET",
        "SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT", "COMMAND_LONG", "COMMAND_INT",
        "RC_CHANNELS_OVERRIDE",
    })

    def handle(self, msg: mavlink.MAVLink_message, ep: Endpoint, t_s: float) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            # Rover's GCS failsafe counts only SYSID_MYGCS's heartbeats (GCS_Common: sysid_myggcs_seen)
            if msg.get_srcSystem() == int(self.params["SYSID_MYGCS"]):
                self.ap.gcs_heartbeat(t_s)
            return
        if kind == "TIMESYNC":
            if msg.tc1 == 0:  # a request: answer with our time (ns), echoing theirs
                ep.send(ep.mav.timesync_encode(int(t_s * 1e9) + 1, msg.ts1), t_s)
            return
        if kind == "FILE_TRANSFER_PROTOCOL":
            if msg.target_system in (0, self.sysid):
                ep.send(ftp_reply(msg, ep), t_s)
            return
        if kind in self.TARGETED and not self._for_us(msg):
            return
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self.c.commands += 1
            if kind == "COMMAND_LONG":
                params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
                lat_lon = (int(round(msg.param5 * 1e7)), int(round(msg.param6 * 1e7))) if _finite(msg.param5, msg.param6) else None
            else:
                params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
                lat_lon = (int(msg.x), int(msg.y))
            result = self.command(msg.command, params, lat_lon, ep, t_s)
            ep.send(ep.mav.command_ack_encode(msg.command, int(result), 0, 0, msg.get_srcSystem(), msg.get_srcComponent()), t_s)
            return
        if kind == "SET_MODE":
            if msg.target_system != self.sysid:  # SET_MODE has no target component
                self.c.wrong_target += 1
                return
            self.c.commands += 1
            if msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                result = self.ap.set_mode(msg.custom_mode, t_s)
            else:
                result = Result.UNSUPPORTED
            # ArduPilot answers SET_MODE with a COMMAND_ACK whose command is the message id (11)
            ep.send(ep.mav.command_ack_encode(mavlink.MAVLINK_MSG_ID_SET_MODE, int(result), 0, 0, msg.get_srcSystem(), msg.get_srcComponent()), t_s)
            return
        if kind in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"):
            self.setpoint(msg, t_s)
            return
        if kind == "RC_CHANNELS_OVERRIDE":  # handle_rc_channels_override: only from SYSID_MYGCS (vehicle_sim/rc.py)
            if msg.get_srcSystem() == int(self.params["SYSID_MYGCS"]):
                self.ap.rc_override([getattr(msg, f"chan{i}_raw") for i in range(1, 19)], t_s)
            return
        if kind == "SET_ATTITUDE_TARGET":
            if self.ap.mode != Mode.GUIDED:
                self.ap.reject_setpoint()
                return
            target = decode_attitude_target(msg.type_mask, tuple(msg.q), msg.body_yaw_rate, msg.thrust, self.ap.speed_default_mps)
            if target is None:
                self.ap.reject_setpoint()
                return
            self._take(target, t_s)
            return
        if kind == "REQUEST_DATA_STREAM":
            self.request_data_stream(msg.req_stream_id, msg.req_message_rate, msg.start_stop, ep, t_s)
            return
        if kind == "SETUP_SIGNING":
            key = bytes(msg.secret_key)
            for e in self.endpoints:
                if any(key):
                    setup_signing(e.conn, key, initial_timestamp=msg.initial_timestamp or None)
                else:
                    e.conn.disable_signing()  # an all-zero key turns signing off (MAVLink spec)
            self.statustext(6, "Signing on" if any(key) else "Signing off", t_s)
            return
        if self.params_proto.handle(msg, ep, t_s):
            return
        self.missions.handle(msg, ep, t_s)

    # ---- commands -------------------------------------------------------------------------------
    def command(self, cmd: int, p: tuple[float, ...], lat_lon: tuple[int, int] | None, ep: Endpoint, t_s: float) -> Result:
        ap = self.ap
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if not _finite(p[0]):
                self.c.nan_fields += 1
                return Result.FAILED
            force = _finite(p[1]) and int(p[1]) == FORCE_ARM_MAGIC
            if p[0] == 1.0:
                return ap.arm(True, t_s, force=force)
            if p[0] == 0.0:
                return ap.arm(False, t_s, force=force)
            return Result.UNSUPPORTED
        if cmd == mavlink.MAV_CMD_DO_SET_MODE:
            if not _finite(p[0], p[1]):
                self.c.nan_fields += 1
                return Result.FAILED
            if not int(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return Result.UNSUPPORTED
            return ap.set_mode(int(p[1]), t_s)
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
        if cmd == mavlink.MAV_CMD_GET_HOME_POSITION:
            if not ap.home_set:
                return Result.FAILED
            ep.send(self._home_position(ep, t_s), t_s)
            return Result.ACCEPTED
        if cmd == mavlink.MAV_CMD_DO_REPOSITION:
            return self.do_reposition(p, lat_lon, t_s)
        if cmd == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            if not _finite(p[0], p[1]):
                self.c.nan_fields += 1
                return Result.FAILED
            if int(p[0]) in (mavlink.SPEED_TYPE_CLIMB_SPEED, mavlink.SPEED_TYPE_DESCENT_SPEED) or int(p[0]) > 3:
                return Result.DENIED
            return Result.ACCEPTED if ap.set_desired_speed(p[1]) else Result.FAILED
        if cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return Result.ACCEPTED if ap.set_mode(Mode.RTL, t_s) == Result.ACCEPTED else Result.FAILED
        if cmd == mavlink.MAV_CMD_MISSION_START:
            if _finite(p[0], p[1]) and (p[0] != 0 or p[1] != 0):
                return Result.DENIED  # first/last item not supported (Rover)
            return Result.ACCEPTED if ap.set_mode(Mode.AUTO, t_s) == Result.ACCEPTED else Result.FAILED
        if cmd == mavlink.MAV_CMD_DO_SET_HOME:
            return self.do_set_home(p, lat_lon, t_s)
        return Result.UNSUPPORTED

    def do_reposition(self, p: tuple[float, ...], lat_lon: tuple[int, int] | None, t_s: float) -> Result:
        """GCS_MAVLINK_Rover::handle_command_int_do_reposition: DENIED out of GUIDED without the
        CHANGE_MODE flag or at (0, 0); GUIDED entered if asked; param1 > 0 sets the speed."""
        ap = self.ap
        change = _finite(p[1]) and int(p[1]) & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
        if ap.mode != Mode.GUIDED and not change:
            return Result.DENIED
        if lat_lon is None or lat_lon == (0, 0):
            return Result.DENIED
        local = self.to_local(*lat_lon)
        if local is None:
            return Result.DENIED
        if ap.mode != Mode.GUIDED and ap.set_mode(Mode.GUIDED, t_s) != Result.ACCEPTED:
            return Result.FAILED
        speed = p[0] if _finite(p[0]) and p[0] > 0 else None
        return Result.ACCEPTED if ap.go_to(local[0], local[1], t_s, speed) else Result.FAILED

    def do_set_home(self, p: tuple[float, ...], lat_lon: tuple[int, int] | None, t_s: float) -> Result:
        """MAV_CMD_DO_SET_HOME: param1 1 = here, else the given point. The EKF origin stays."""
        if _finite(p[0]) and int(p[0]) == 1:
            x, y = self.nav_ne
            lat, lon, _ = pymap3d.ned2geodetic(x, y, 0.0, self.origin.lat, self.origin.lon, self.origin.alt_m)
        elif lat_lon is not None and lat_lon != (0, 0) and self.to_local(*lat_lon) is not None:
            lat, lon = lat_lon[0] * 1e-7, lat_lon[1] * 1e-7
        else:
            return Result.FAILED
        self.home = Home(lat=float(lat), lon=float(lon), alt_m=self.home.alt_m)
        local = self.to_local(int(round(lat * 1e7)), int(round(lon * 1e7)))
        assert local is not None
        self.ap.set_home(local, lock=True)  # Rover's set_home(loc, lock=true)
        self._home_version = self.ap.home_version
        self._home_announced = False  # HOME_POSITION goes out again
        return Result.ACCEPTED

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

    # ---- setpoints ------------------------------------------------------------------------------
    def setpoint(self, msg: mavlink.MAVLink_message, t_s: float) -> None:
        """GCS_MAVLINK_Rover::handle_set_position_target_*: GUIDED only (armed or not), LOCAL_NED
        only once the EKF origin is set, the supported frames, then Rover's type_mask rules."""
        ap = self.ap
        if ap.mode != Mode.GUIDED:
            ap.reject_setpoint()
            return
        pos, psi = self.nav_ne, self.plant.heading_rad
        frame, mask = msg.coordinate_frame, msg.type_mask
        body = False
        local_ned = msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
        if local_ned:
            if not ap.ekf_origin_set or frame not in SETPOINT_FRAMES_LOCAL:
                ap.reject_setpoint()
                return
            x, y = float(msg.x), float(msg.y)
            if frame in (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED):
                body = True
                c, s = math.cos(psi), math.sin(psi)
                x, y = pos[0] + x * c - y * s, pos[1] + x * s + y * c  # Rover: both body frames offset from here
            elif frame == mavlink.MAV_FRAME_LOCAL_OFFSET_NED:
                x, y = pos[0] + x, pos[1] + y
        else:
            if frame not in SETPOINT_FRAMES_GLOBAL:
                ap.reject_setpoint()
                return
            x = y = 0.0
            if not mask & 3:  # position used: degE7 → local NED about the origin (pymap3d, not by hand)
                local = self.to_local(msg.lat_int, msg.lon_int)
                if local is None:
                    ap.reject_setpoint()
                    return
                x, y = local
        target = decode_position_target(
            mask, body, psi, x, y, float(msg.vx), float(msg.vy), float(msg.yaw), float(msg.yaw_rate), ap.speed_default_mps
        )
        if target is None or isinstance(target, str):
            if target == "non-finite field":
                self.c.nan_fields += 1
            elif target == "acceleration":
                name = "SET_POSITION_TARGET_LOCAL_NED" if local_ned else "SET_POSITION_TARGET_GLOBAL_INT"
                self.statustext(6, f"Ignoring {name}; set ACC_IGNORE in mask", t_s)
            ap.reject_setpoint()
            return
        self._take(target, t_s)

    def _take(self, target, t_s: float) -> None:  # noqa: ANN001 - a GuidedTarget
        if target.speed_mps < 0:
            self.c.setpoints_astern += 1
        self.ap.guided_setpoint(target, t_s)

    # ---- the stats file -----------------------------------------------------------------------
    def stats(self, t_s: float, extra: dict | None = None) -> dict:
        self.c.setpoints_accepted, self.c.setpoints_ignored = self.ap.setpoints_accepted, self.ap.setpoints_ignored
        b = self.ap.battery
        d = {"sysid": self.sysid, "t_emulated_s": round(t_s, 3), "mode": self.ap.mode.name, "armed": self.ap.armed,
             "mode_reason": self.ap.mode_reason, "battery_v": round(b.voltage_v, 3), "battery_used_mah": round(b.consumed_mah, 1)}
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
