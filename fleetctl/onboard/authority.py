"""Who may command a boat, and in what order (docs/agent.md, "Who commands a boat").

    the safety pilot (RC mode switch, a ground station) > the autopilot's own failsafes
    (GCS, battery, fence, EKF) > the operator's abort (`fleetctl abort`) > the agent

An agent steers its boat only while the autopilot is armed in GUIDED because the agent asked
for it. A mode change or a disarm it did not ask for is somebody above it taking the boat:
the agent yields (stops steering at once, never re-arms, never re-enters GUIDED by itself) and
says who, as far as the autopilot says: Rover announces its failsafes in STATUSTEXT ("GCS
Failsafe", "Battery failsafe", "EKF failsafe", "Fence Breached") but not a pilot's or a ground
station's mode change (Rover/mode.cpp, set_mode: only a failed change is announced). An
autopilot that restarted (its boot clock went back) comes up disarmed in its INITIAL_MODE:
yielded the same way. Rejoining is the operator's decision (``rejoin``), refused while the
boat is disarmed or in a mode somebody else chose since.

Pure functions over what the agent knows; no sockets.
"""

from __future__ import annotations

from fleetctl.fleet_protocol import held_by_failsafe
from fleetctl.onboard.autopilot_link import MODE_GUIDED, mode_name

# STATUSTEXT words by which Rover names the failsafe (or the pilot) that changed its mode
# (Rover/failsafe.cpp, AP_BattMonitor, AC_Fence, AP_NavEKF failsafe, RC_Channel mode switch)
_WHO_WORDS = ("failsafe", "battery", "fence", "ekf", "radio", "rc ", "throttle", "mode change")


def taken_over(armed: bool, mode: int) -> bool:
    """The autopilot is not armed in GUIDED: an agent that believed it was has been overruled."""
    return not (armed and mode == MODE_GUIDED)


def who_took(texts: list[str], restarted: bool) -> str:
    """Who took the boat, from the autopilot's recent STATUSTEXTs (oldest first)."""
    if restarted:
        return "autopilot restarted"
    for t in reversed(texts):
        low = t.lower()
        if any(w in low for w in _WHO_WORDS) and not low.startswith(("mode ", "arming", "disarming")):
            return f"autopilot: {t.strip()}"
    return "not the agent: a pilot or a ground station (the autopilot does not say)"


def yield_detail(armed: bool, mode: int, texts: list[str], restarted: bool) -> str:
    """``"<new mode>, <who>"`` for the ``yielded`` event (``"<mode> disarmed, ..."`` when disarmed)."""
    state = mode_name(mode) + ("" if armed else " disarmed")
    return f"{state}, {who_took(texts, restarted)}"


def rejoin_refusal(boat: int, armed: bool, mode: int, own_mode: int | None) -> str | None:
    """Why a yielded or aborted boat may not rejoin now (None: it may). It may when armed and
    in GUIDED (the pilot handed it back) or still in the mode its agent itself set (an
    operator's abort); not when disarmed or in a mode somebody else chose since."""
    if not armed:
        return f"boat {boat}: disarmed; arm it in GUIDED (the pilot) before a rejoin"
    if mode != MODE_GUIDED and mode != own_mode:
        return f"boat {boat}: in {mode_name(mode)}, a mode its pilot or autopilot chose; refused"
    return None


def out_of_formation(phase: str, fell_behind: bool, failsafe_detail: str) -> bool:
    """Whether the boat's published state says it is out of the formation (FLAG_OUT_OF_FORMATION:
    its neighbours avoid it where it is and leave it out of their centroid and target, eq. L3's
    exact obstacles, fleetctl/guidance/decision.py): yielded to its pilot or autopilot, aborted,
    fallen behind, or stopped by its own agent's failsafe (fleetctl.fleet_protocol.held_by_failsafe).
    A boat the end of the mission holds (no reason) is still one of the fleet."""
    return phase in ("yielded", "aborted") or fell_behind or held_by_failsafe(phase, failsafe_detail)
