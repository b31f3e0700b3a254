"""The geofence, enforced as Rover does (libraries/AC_Fence, Rover/fence.cpp; docs/emulator.md,
docs/operating-area.md).

A ground station (or the boat's agent, fleetctl/onboard/fence_upload.py) uploads the fence with the
mission protocol's FENCE type (vehicle_sim/mavlink/missions.py stores the items):
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION / _EXCLUSION items, param1 the polygon's vertex
count, x/y its vertices in degE7; MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION / _EXCLUSION, param1 the
radius. The boat must be inside every inclusion zone and outside every exclusion zone.

At 10 Hz (Rover::fence_checks_async), with FENCE_ENABLE set, the position the autopilot
believes is checked. A *new* breach (AC_Fence::check_fence_polygon: only the transition from
inside to outside counts) of an armed boat takes FENCE_ACTION (Rover::fence_check):
0 report only, 1 RTL (HOLD if RTL cannot be entered), 2 HOLD, 3 SmartRTL and 4 SmartRTL or
HOLD (no SmartRTL here: RTL then HOLD, and HOLD, as Rover falls back); more than
AC_FENCE_GIVE_UP_DISTANCE (100 m) outside: HOLD. Inside but nearer the edge than FENCE_MARGIN
is a margin breach: reported, no action (AC_Fence::record_margin_breach).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import shapely
from shapely.geometry import Point, Polygon

from .autopilot import MissionItem, Mode

__all__ = ["FENCE_ACTION_HOLD", "FENCE_ACTION_NONE", "FENCE_ACTION_RTL", "Fence"]

MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION = 5003
MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION = 5004
FENCE_ACTION_NONE, FENCE_ACTION_RTL, FENCE_ACTION_HOLD, FENCE_ACTION_SMARTRTL, FENCE_ACTION_SMARTRTL_HOLD = 0, 1, 2, 3, 4
AC_FENCE_GIVE_UP_DISTANCE_M = 100.0
CHECK_PERIOD_S = 0.1  # Rover::fence_checks_async: 10 Hz

ToLocal = Callable[[int, int], "tuple[float, float] | None"]


@dataclass(frozen=True)
class _Zones:
    inclusions: tuple[shapely.Geometry, ...]
    exclusions: tuple[shapely.Geometry, ...]


def parse_fence(items: Sequence[MissionItem], to_local: ToLocal) -> tuple[_Zones | None, str | None]:
    """Fence items → zones in local NED metres; (None, why) for a malformed fence
    (AC_PolyFence_loader refuses it too: the fence is then not valid and cannot breach)."""
    inc: list[shapely.Geometry] = []
    exc: list[shapely.Geometry] = []
    i = 0
    while i < len(items):
        it = items[i]
        local = to_local(it.lat_e7, it.lon_e7)
        if local is None:
            return None, f"item {i}: position out of range"
        if it.command in (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION):
            count = int(it.params[0])
            if count < 3 or i + count > len(items):
                return None, f"item {i}: a polygon of {count} vertices"
            ring = []
            for k in range(i, i + count):
                v = items[k]
                if v.command != it.command or int(v.params[0]) != count:
                    return None, f"item {k}: not a vertex of the polygon starting at item {i}"
                p = to_local(v.lat_e7, v.lon_e7)
                if p is None:
                    return None, f"item {k}: position out of range"
                ring.append(p)
            poly = shapely.make_valid(Polygon(ring))
            (inc if it.command == MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION else exc).append(poly)
            i += count
        elif it.command in (MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION):
            if not it.params[0] > 0:
                return None, f"item {i}: a circle of radius {it.params[0]:g} m"
            disc = Point(local).buffer(float(it.params[0]), quad_segs=32)
            (inc if it.command == MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION else exc).append(disc)
            i += 1
        else:
            i += 1  # a return point (5000) or anything else: not a zone
    for g in inc + exc:
        shapely.prepare(g)
    return _Zones(tuple(inc), tuple(exc)), None


class Fence:
    """The autopilot's fence: zones from the stored FENCE items (re-read when they change) and
    the breach state. ``check`` returns the mode to enter (None: nothing to do)."""

    def __init__(self) -> None:
        self._items: object = None  # the stored list the zones were built from (identity)
        self.zones: _Zones | None = None
        self.invalid: str | None = None
        self.breached = False
        self.margin_breached = False
        self.breaches = 0  # SYS_STATUS / FENCE_STATUS breach_count
        self.next_check_s = 0.0

    def load(self, items: list[MissionItem], to_local: ToLocal) -> None:
        if items is self._items:
            return
        self._items = items
        self.zones, self.invalid = parse_fence(items, to_local) if items else (None, None)
        self.breached = self.margin_breached = False

    def distance_outside_m(self, pos_ne: tuple[float, float]) -> float:
        """> 0: how far outside the fence (the farthest zone breached); ≤ 0: minus the distance
        to the nearest edge from inside."""
        z = self.zones
        if z is None:
            return -float("inf")
        p = Point(pos_ne)
        out = [g.exterior.distance(p) if not g.contains(p) else -g.boundary.distance(p) for g in z.inclusions
               if isinstance(g, Polygon)] + [-g.boundary.distance(p) if not g.contains(p) else g.boundary.distance(p)
                                             for g in z.exclusions if isinstance(g, Polygon)]
        out += [g.boundary.distance(p) * (-1 if g.contains(p) else 1) for g in z.inclusions if not isinstance(g, Polygon)]
        out += [g.boundary.distance(p) * (1 if g.contains(p) else -1) for g in z.exclusions if not isinstance(g, Polygon)]
        return max(out) if out else -float("inf")

    def check(self, t_s: float, pos_ne: tuple[float, float], *, enabled: bool, armed: bool, action: int, margin_m: float,
              home_set: bool, say: Callable[[int, str], None]) -> Mode | None:
        """Rover::fence_check at 10 Hz: the mode a new breach of an armed boat asks for."""
        if t_s < self.next_check_s:
            return None
        self.next_check_s = t_s + CHECK_PERIOD_S
        if not enabled or self.zones is None:
            self.breached = self.margin_breached = False
            return None
        d = self.distance_outside_m(pos_ne)
        if d <= 0:
            if self.breached:
                say(6, "Fence breach cleared")
            self.breached = False
            margin = -d < margin_m
            if margin and not self.margin_breached:
                say(4, f"Fence margin breached: {-d:.1f} m from the edge")
            self.margin_breached = margin
            return None
        if self.breached:
            return None  # not a new breach
        self.breached, self.margin_breached = True, False
        self.breaches += 1
        say(2, f"Fence breached: {d:.1f} m outside")
        if not armed or action == FENCE_ACTION_NONE:
            return None
        if d > AC_FENCE_GIVE_UP_DISTANCE_M:
            return Mode.HOLD
        if action in (FENCE_ACTION_RTL, FENCE_ACTION_SMARTRTL):
            return Mode.RTL if home_set else Mode.HOLD
        return Mode.HOLD
