"""What the supervisor believes of a boat's telemetry once its MAC verified (docs/security.md,
"Telemetry"): bounds a real boat of this mission cannot leave, and a rate it cannot exceed.

A tag proves who sent a message, not that it is true: a boat's computer that misbehaves (or a
key that leaked) could still claim a position 1000 km away, a speed of a jet, a target s past
the path's end or a neighbour that does not exist, and at any rate it likes. Such a sample is
refused and counted (``implausible``, ``over_rate``), never recorded, so that neither the
verdicts (lost, path done, flying blind) nor the recorder's memory follow it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from fleetctl.fleet_protocol import PHASES, Telemetry

__all__ = ["MAX_TELEMETRY_BYTES", "TelemetryBounds"]

MAX_TELEMETRY_BYTES = 256 * 1024  # one message (a group of 64 boats with their link statistics is ≈ 100 kB)
SPEED_MARGIN = 3.0  # × the fastest boat's max_speed_mps, plus the current: GPS noise, a wave
MAX_HEARD = 1024  # neighbours in one report
RATE_MARGIN = 2.0  # × guidance.rate_hz: an agent ticks at most every 0.75 periods (fleetctl/onboard/loop.py)


@dataclass(frozen=True)
class TelemetryBounds:
    """``n`` boats; positions within ``reach_m`` of the local origin [m]; speeds up to
    ``max_speed_mps``; a target s up to ``max_s_m`` [m]; at most ``max_rate_hz`` samples a boat
    a second (emulated, on average: fleetctl.ground.inbox's token bucket)."""

    n: int
    reach_m: float
    max_speed_mps: float
    max_s_m: float
    max_rate_hz: float

    @staticmethod
    def of(mission, path_length_m: float) -> TelemetryBounds:
        """The bounds of a mission: reach = the path's length, the start area and the distance
        the fastest boat covers in the mission's duration (a boat cannot be further than that)."""
        top = max(mission.boat(i).max_speed_mps for i in range(1, mission.count + 1)) + mission.disturbance.current.speed_mps
        reach = 1000.0 + path_length_m + top * mission.duration_s * 2.0
        return TelemetryBounds(
            n=mission.count, reach_m=reach, max_speed_mps=SPEED_MARGIN * top + 1.0,
            max_s_m=path_length_m * 1.05 + 10.0, max_rate_hz=RATE_MARGIN * mission.guidance.rate_hz,
        )

    def implausible(self, t: Telemetry) -> str | None:
        """Why ``t`` cannot be a real boat's report of this mission (None: it can)."""
        if t.phase not in PHASES:
            return f"phase {t.phase!r}"
        for name in ("x_m", "y_m"):
            v = getattr(t, name)
            if math.isfinite(v) and abs(v) > self.reach_m:
                return f"{name} {v:g}"
        for name in ("vn_mps", "ve_mps", "speed_ref_mps", "s_dot_mps"):
            v = getattr(t, name)
            if math.isfinite(v) and abs(v) > self.max_speed_mps:
                return f"{name} {v:g}"
        if math.isfinite(t.s_m) and not -self.max_s_m <= t.s_m <= self.max_s_m:
            return f"s_m {t.s_m:g}"
        # what it hears may hold a boat that is not in the fleet (a stranger's fake boat, believed by an
        # open fleet): reported as heard; only a list no radio can hold is not a boat's
        if len(t.heard) > MAX_HEARD or any(not 0 < j < 2**16 for j in t.heard) or len(set(t.heard)) != len(t.heard):
            return "heard"
        if t.autopilot_age_s < 0 or t.setpoints_sent < 0:
            return "counters"
        return None
