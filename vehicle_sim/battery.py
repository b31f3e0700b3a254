"""The boat's battery and its monitor, imitating ArduPilot's AP_BattMonitor (analog voltage and
current, BATT_MONITOR 4): a pack that drains with the motors' current, its voltage under load,
and the low / critical failsafes with Rover's parameters and texts.

- :class:`BatteryPack` — the pack, from the mission's ``vehicle.battery_*`` keys
  (docs/mission-file.md): capacity, cells, internal resistance, the current it gives.
- :class:`Battery` — its state on emulated time: consumed mAh, current, resting and loaded
  voltage, and the failsafe level (AP_BattMonitor_Backend::update_failsafes and
  AP_BattMonitor::check_failsafes: a voltage below BATT_LOW_VOLT / BATT_CRT_VOLT for
  BATT_LOW_TIMER s, or fewer than BATT_LOW_MAH / BATT_CRT_MAH left; checked only while armed,
  the level only ever rises, an action runs when its priority is at least the last one's).

The load model is ours (docs/emulator.md): current = idle + full-throttle motor current ·
(|u| / max speed)³, the cube of the through-water speed standing for the propulsive power of
eq. 3's drag; resting voltage from a LiPo cell's open-circuit curve against the charge left;
voltage under load = resting − current · resistance (a simple internal-resistance model).
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass

from .params import ParamTable

__all__ = ["FAILSAFE_CRITICAL", "FAILSAFE_LOW", "FAILSAFE_NONE", "FAILSAFE_PRIORITIES", "Battery", "BatteryPack"]

FAILSAFE_NONE, FAILSAFE_LOW, FAILSAFE_CRITICAL = 0, 1, 2  # AP_BattMonitor::Failsafe
# Rover's FailsafeAction numbers in priority order (Rover.h _failsafe_priorities): a later
# battery event runs its action only if it ranks at least as high as the last one run
FAILSAFE_PRIORITIES = (5, 2, 1, 4, 3, 0)  # Terminate, Hold, RTL, SmartRTL_Hold, SmartRTL, None

# LiPo open-circuit voltage per cell against the state of charge (a typical discharge curve)
_SOC = (0.0, 0.05, 0.10, 0.20, 0.50, 0.80, 1.0)
_CELL_V = (3.30, 3.50, 3.60, 3.70, 3.80, 3.95, 4.20)
CHECK_PERIOD_S = 0.1  # AP_BattMonitor::read runs at 10 Hz on Rover (read_battery)


def cell_voltage(soc: float) -> float:
    """The open-circuit cell voltage at a state of charge 0..1 (piecewise linear in the table;
    a scalar twin of numpy.interp, called at every physics step of every boat)."""
    soc = min(max(soc, 0.0), 1.0)
    i = min(bisect_right(_SOC, soc), len(_SOC) - 1)
    s0, s1, v0, v1 = _SOC[i - 1], _SOC[i], _CELL_V[i - 1], _CELL_V[i]
    return v0 + (v1 - v0) * (soc - s0) / (s1 - s0)


@dataclass(frozen=True)
class BatteryPack:
    """The pack: capacity [mAh], series cells, internal resistance [Ω], currents [A]."""

    capacity_mah: float = 10000.0
    cells: int = 4
    resistance_ohm: float = 0.02
    idle_current_a: float = 0.5  # electronics, motors stopped
    full_throttle_current_a: float = 20.0  # the motors' extra current at the boat's top speed


class Battery:
    """The pack's state, stepped with the boat (:meth:`update` every physics step)."""

    def __init__(self, pack: BatteryPack, params: ParamTable) -> None:
        self.pack = pack
        self.params = params
        self.consumed_mah = 0.0
        self.consumed_wh = 0.0
        self.current_a = pack.idle_current_a
        self.failsafe = FAILSAFE_NONE  # the highest level reached (never goes down, as AP_BattMonitor)
        self._low_since: float | None = None
        self._crit_since: float | None = None
        self._priority = len(FAILSAFE_PRIORITIES)  # no action run yet
        self._checked_s = -CHECK_PERIOD_S

    # ---- the pack -----------------------------------------------------------------------------
    @property
    def capacity_mah(self) -> float:
        """BATT_CAPACITY (set from the pack; a PARAM_SET changes what the monitor believes)."""
        return self.params["BATT_CAPACITY"]

    @property
    def state_of_charge(self) -> float:
        """The true charge left, 0..1, of the physical pack."""
        return min(max(1.0 - self.consumed_mah / self.pack.capacity_mah, 0.0), 1.0)

    @property
    def resting_voltage_v(self) -> float:
        """Open-circuit voltage: the cells' curve at the charge left (AP's voltage_resting_estimate)."""
        return self.pack.cells * cell_voltage(self.state_of_charge)

    @property
    def voltage_v(self) -> float:
        """The voltage the monitor reads: resting − current × internal resistance (the sag)."""
        return self.resting_voltage_v - self.current_a * self.pack.resistance_ohm

    @property
    def remaining_pct(self) -> int:
        """BATTERY_STATUS / SYS_STATUS battery_remaining: 100 · (1 − consumed / BATT_CAPACITY)."""
        cap = self.capacity_mah
        if cap <= 0:
            return -1
        return round(100.0 * min(max(1.0 - self.consumed_mah / cap, 0.0), 1.0))

    def update(self, dt_s: float, u_mps: float, max_speed_mps: float, motors_on: bool) -> None:
        """Drain the pack over ``dt_s`` at the speed through the water ``u_mps``."""
        p = self.pack
        load = min(abs(u_mps) / max_speed_mps, 1.0) ** 3 if motors_on else 0.0
        self.current_a = p.idle_current_a + p.full_throttle_current_a * load
        self.consumed_mah += self.current_a * dt_s / 3.6  # A·s → mAh
        self.consumed_wh += self.current_a * self.voltage_v * dt_s / 3600.0

    # ---- the monitor's failsafes ----------------------------------------------------------------
    def _level(self, t_s: float) -> int:
        """AP_BattMonitor_Backend::update_failsafes: the failsafe the readings call for now."""
        p = self.params
        volts = self.voltage_v if p["BATT_FS_VOLTSRC"] == 0 else self.resting_voltage_v
        left = self.capacity_mah - self.consumed_mah
        timer = p["BATT_LOW_TIMER"]

        def timed(below: bool, since: float | None) -> tuple[bool, float | None]:
            if not below:
                return False, None
            if since is None:
                return False, t_s
            return timer > 0 and t_s - since > timer, since

        crit_v, self._crit_since = timed(0 < p["BATT_CRT_VOLT"] and volts < p["BATT_CRT_VOLT"], self._crit_since)
        if crit_v or (p["BATT_CRT_MAH"] > 0 and left < p["BATT_CRT_MAH"]):
            return FAILSAFE_CRITICAL
        low_v, self._low_since = timed(0 < p["BATT_LOW_VOLT"] and volts < p["BATT_LOW_VOLT"], self._low_since)
        if low_v or (p["BATT_LOW_MAH"] > 0 and left < p["BATT_LOW_MAH"]):
            return FAILSAFE_LOW
        return FAILSAFE_NONE

    def check_failsafes(self, t_s: float, armed: bool) -> tuple[str, int, str] | None:
        """AP_BattMonitor::check_failsafes (only while armed): on a new, higher level, its type
        ("low" / "critical"), the action to run (BATT_FS_LOW_ACT / BATT_FS_CRT_ACT, or −1 when a
        higher-priority action already ran) and Rover's STATUSTEXT; else None."""
        if not armed or t_s - self._checked_s < CHECK_PERIOD_S - 1e-9:
            return None
        self._checked_s = t_s
        level = self._level(t_s)
        if level <= self.failsafe:
            return None
        self.failsafe = level
        kind = "low" if level == FAILSAFE_LOW else "critical"
        action = int(self.params["BATT_FS_LOW_ACT" if level == FAILSAFE_LOW else "BATT_FS_CRT_ACT"])
        text = f"Battery 1 is {kind} {self.voltage_v:.2f}V used {self.consumed_mah:.0f} mAh"
        prio = FAILSAFE_PRIORITIES.index(action) if action in FAILSAFE_PRIORITIES else len(FAILSAFE_PRIORITIES)
        if prio <= self._priority:
            self._priority = prio
            return kind, action, text
        return kind, -1, text

    @property
    def charge_state(self) -> int:
        """MAV_BATTERY_CHARGE_STATE: OK 1, LOW 2, CRITICAL 3 (AP's get_mavlink_charge_state)."""
        return {FAILSAFE_NONE: 1, FAILSAFE_LOW: 2, FAILSAFE_CRITICAL: 3}[self.failsafe]
