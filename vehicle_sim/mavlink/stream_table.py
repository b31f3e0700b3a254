"""The telemetry streams a Rover sends, their default rates and ArduPilot's REQUEST_DATA_STREAM
groups: one table for the endpoints (each starts from these rates) and the stream service."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"  # MAVLink 2 framing: before pymavlink is imported

from pymavlink.dialects.v20 import ardupilotmega as mavlink

__all__ = ["DATA_STREAMS", "DEFAULT_RATES_HZ", "MIN_INTERVAL_S", "STREAMS"]

# Streams and their default rates: GLOBAL_POSITION_INT at 10 Hz (what agents read), the rest at
# Rover-like SRx rates (SITL's SR0_* are 1-10 Hz). Each is settable per endpoint. None: off
# until asked for (SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM): every message sent costs the
# boat a sendto, most of its CPU at 1× (docs/benchmarks.md, "vehicle_sim (emulator)")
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
