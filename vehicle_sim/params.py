"""The boat's parameters: a fixed table with ArduPilot Rover's names, defaults and meanings
(Rover/Parameters.cpp, libraries/AR_WPNav, GCS_MAVLink's SYSID_*), for what the emulator has.

The table is what PARAM_REQUEST_LIST lists (same order, same indices every time, as a ground
station caches them) and what the autopilot state machine reads on every use, so a PARAM_SET
changes the behaviour at once. A few ``SIM_*`` entries, named like ArduPilot SITL's, drive the
emulated sensors (GPS noise, fix loss).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["ParamSpec", "ParamTable", "PARAM_SPECS", "MAV_PARAM_TYPE_INT8", "MAV_PARAM_TYPE_INT16", "MAV_PARAM_TYPE_INT32", "MAV_PARAM_TYPE_REAL32"]

MAV_PARAM_TYPE_INT8, MAV_PARAM_TYPE_INT16, MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32 = 2, 4, 6, 9


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: Rover's name (≤ 16 characters), default, MAV_PARAM_TYPE, allowed range."""

    name: str
    default: float
    kind: int = MAV_PARAM_TYPE_REAL32
    low: float = -math.inf
    high: float = math.inf
    doc: str = ""


# Order matters: it gives each parameter its PARAM_VALUE index.
PARAM_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("SYSID_THISMAV", 1, MAV_PARAM_TYPE_INT16, 1, 255, "this boat's MAVLink system id (takes effect after a reboot, as on Rover)"),
    ParamSpec("SYSID_MYGCS", 255, MAV_PARAM_TYPE_INT16, 1, 255, "the ground station whose HEARTBEATs feed the GCS failsafe"),
    ParamSpec("FRAME_CLASS", 2, MAV_PARAM_TYPE_INT8, 0, 3, "2 = boat (read only here)"),
    ParamSpec("INITIAL_MODE", 4, MAV_PARAM_TYPE_INT8, 0, 16, "mode after start-up (Rover's default is MANUAL 0; a boat idles safer in HOLD 4)"),
    ParamSpec("ARMING_CHECK", 1, MAV_PARAM_TYPE_INT32, 0, 2**31 - 1, "0: no pre-arm checks"),
    ParamSpec("CRUISE_SPEED", 1.0, low=0, high=100, doc="m/s; the speed used when WP_SPEED is 0"),
    ParamSpec("CRUISE_THROTTLE", 50, MAV_PARAM_TYPE_INT8, 0, 100, "% (informational)"),
    ParamSpec("WP_SPEED", 1.5, low=0, high=100, doc="m/s; AUTO, GUIDED go-to, RTL speed and the cap on GUIDED velocity setpoints"),
    ParamSpec("WP_RADIUS", 2.0, low=0.1, high=100, doc="m; a waypoint is reached within this distance"),
    ParamSpec("WP_ACCEL", 1.0, low=0.05, high=100, doc="m/s²; gives the stopping point the boat loiters at"),
    ParamSpec("RTL_SPEED", 0.0, low=0, high=100, doc="m/s; 0: WP_SPEED"),
    ParamSpec("LOIT_TYPE", 0, MAV_PARAM_TYPE_INT8, 0, 1, "0: forward or reverse to the point (Rover's default), 1: always bow to it"),
    ParamSpec("LOIT_RADIUS", 2.0, low=0.5, high=100, doc="m; LOITER (and GUIDED/RTL at rest) drive back when pushed beyond it"),
    ParamSpec("LOIT_SPEED_GAIN", 0.5, low=0, high=5, doc="1/s; speed = gain × (distance − LOIT_RADIUS), at most WP_SPEED"),
    ParamSpec("MIS_DONE_BEHAVE", 0, MAV_PARAM_TYPE_INT8, 0, 0, "0: HOLD when AUTO ends"),
    ParamSpec("FS_ACTION", 2, MAV_PARAM_TYPE_INT8, 0, 5,
              "failsafe action: 0 nothing, 1 RTL, 2 HOLD, 3 SmartRTL (here RTL), 4 SmartRTL or Hold (here Hold), 5 Terminate (disarm)"),
    ParamSpec("FS_TIMEOUT", 1.5, low=0, high=100, doc="s a failsafe condition must last before FS_ACTION"),
    ParamSpec("FS_GCS_ENABLE", 0, MAV_PARAM_TYPE_INT8, 0, 2, "1: GCS failsafe on, 2: on but AUTO continues"),
    ParamSpec("FS_GCS_TIMEOUT", 5.0, low=2, high=120, doc="s without a SYSID_MYGCS heartbeat"),
    ParamSpec("FENCE_ENABLE", 0, MAV_PARAM_TYPE_INT8, 0, 1, "1: the uploaded fence is enforced (vehicle_sim/fence.py)"),
    ParamSpec("GUID_OPTIONS", 0, MAV_PARAM_TYPE_INT32, 0, 2**31 - 1, "informational"),
    # RC input (Rover/Parameters.cpp, RC_Channel): RC_CHANNELS_OVERRIDE drives these channels
    ParamSpec("MODE_CH", 8, MAV_PARAM_TYPE_INT8, 0, 16, "RC channel of the mode switch (0: none); six PWM bands select MODE1..MODE6"),
    ParamSpec("MODE1", 0, MAV_PARAM_TYPE_INT8, 0, 16, "mode of switch position 1 (PWM 901-1230); Rover's default MANUAL"),
    ParamSpec("MODE2", 0, MAV_PARAM_TYPE_INT8, 0, 16, "mode of switch position 2 (1231-1360)"),
    ParamSpec("MODE3", 0, MAV_PARAM_TYPE_INT8, 0, 16, "mode of switch position 3 (1361-1490)"),
    ParamSpec("MODE4", 0, MAV_PARAM_TYPE_INT8, 0, 16, "mode of switch position 4 (1491-1620)"),
    ParamSpec("MODE5", 0, MAV_PARAM_TYPE_INT8, 0, 16, "mode of switch position 5 (1621-1749)"),
    ParamSpec("MODE6", 0, MAV_PARAM_TYPE_INT8, 0, 16, "mode of switch position 6 (1750-2199)"),
    ParamSpec("RCMAP_ROLL", 1, MAV_PARAM_TYPE_INT8, 1, 16, "RC channel of the steering"),
    ParamSpec("RCMAP_THROTTLE", 3, MAV_PARAM_TYPE_INT8, 1, 16, "RC channel of the throttle (centred: 1500 stop, above ahead, below astern)"),
    ParamSpec("RC_OVERRIDE_TIME", 3.0, low=-1, high=120, doc="s an RC_CHANNELS_OVERRIDE value lasts without a new one (−1: for ever)"),
    # the battery monitor (libraries/AP_BattMonitor, BATT_*); the pack itself is the mission's vehicle.battery_*
    ParamSpec("BATT_MONITOR", 4, MAV_PARAM_TYPE_INT8, 0, 4, "4: analog voltage and current (read only here)"),
    ParamSpec("BATT_CAPACITY", 10000, MAV_PARAM_TYPE_INT32, 0, 10**7, "mAh of the full pack (set from vehicle.battery_capacity_mah)"),
    ParamSpec("BATT_LOW_VOLT", 14.0, low=0, high=100,
              doc="V; below it for BATT_LOW_TIMER s → low failsafe (0: off; Rover's default 0, a 4S pack's 3.5 V/cell here)"),
    ParamSpec("BATT_CRT_VOLT", 13.6, low=0, high=100, doc="V; below it for BATT_LOW_TIMER s → critical failsafe (0: off; Rover's default 0, 3.4 V/cell here)"),
    ParamSpec("BATT_LOW_MAH", 0, MAV_PARAM_TYPE_INT32, 0, 10**7, "mAh remaining below which the low failsafe trips (0: off)"),
    ParamSpec("BATT_CRT_MAH", 0, MAV_PARAM_TYPE_INT32, 0, 10**7, "mAh remaining below which the critical failsafe trips (0: off)"),
    ParamSpec("BATT_LOW_TIMER", 10, MAV_PARAM_TYPE_INT8, 0, 120, "s the voltage must stay low (0: no voltage failsafe)"),
    ParamSpec("BATT_FS_VOLTSRC", 0, MAV_PARAM_TYPE_INT8, 0, 1, "0: raw voltage (under load), 1: sag-compensated (resting) voltage"),
    ParamSpec("BATT_FS_LOW_ACT", 1, MAV_PARAM_TYPE_INT8, 0, 5, "low: 0 none, 1 RTL, 2 Hold, 3 SmartRTL, 4 SmartRTL or Hold, 5 Terminate (Rover's default 0)"),
    ParamSpec("BATT_FS_CRT_ACT", 2, MAV_PARAM_TYPE_INT8, 0, 5, "critical: as BATT_FS_LOW_ACT (Rover's default 0)"),
    ParamSpec("SIM_GPS_DISABLE", 0, MAV_PARAM_TYPE_INT8, 0, 1, "1: the GPS loses its fix"),
    ParamSpec("SIM_GPS_NOISE", 0.0, low=0, high=100, doc="m; white position noise (1σ per axis) of the GPS"),
    ParamSpec("SIM_GPS_BIAS", 0.0, low=0, high=100, doc="m; 1σ of the slowly drifting position bias"),
    # appended (indices above unchanged): AC_Fence's action and margin (vehicle_sim/fence.py)
    ParamSpec("FENCE_ACTION", 1, MAV_PARAM_TYPE_INT8, 0, 4, "on a new breach: 0 report, 1 RTL (else HOLD), 2 HOLD, 3/4 SmartRTL → RTL/HOLD"),
    ParamSpec("FENCE_MARGIN", 2.0, low=1, high=10, doc="m; nearer the edge than this (inside) is a margin breach: reported only"),
)


class ParamTable:
    """Values of :data:`PARAM_SPECS`; ``table["WP_SPEED"]`` reads, :meth:`set` writes (clamped)."""

    def __init__(self, overrides: dict[str, float] | None = None) -> None:
        self.specs = PARAM_SPECS
        self.index = {s.name: i for i, s in enumerate(self.specs)}
        self.values = {s.name: float(s.default) for s in self.specs}  # read at every physics step: one dict lookup
        for name, value in (overrides or {}).items():
            if self.set(name, value) is None:
                raise KeyError(name)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def __len__(self) -> int:
        return len(self.specs)

    def set(self, name: str, value: float) -> float | None:
        """Set ``name`` (clamped to its range, rounded for integer types); the stored value, or
        None for an unknown name or a non-finite value (ArduPilot refuses those too)."""
        i = self.index.get(name)
        if i is None or not math.isfinite(value):
            return None
        s = self.specs[i]
        v = min(max(float(value), s.low), s.high)
        if s.kind != MAV_PARAM_TYPE_REAL32:
            v = float(round(v))
        self.values[name] = v
        return v

    def item(self, i: int) -> tuple[str, float, int]:
        s = self.specs[i]
        return s.name, self.values[s.name], s.kind
