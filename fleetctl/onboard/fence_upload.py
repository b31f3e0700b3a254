"""The operating area uploaded to a boat's autopilot as its geofence (docs/operating-area.md), so
the boat stops at the edge even when its agent is gone.

The mission protocol with mission_type MAV_MISSION_TYPE_FENCE, as a ground station uploads a
fence to Rover: MISSION_COUNT, then one MISSION_ITEM_INT for each MISSION_REQUEST_INT, then
MISSION_ACK. The keep-in is a MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION polygon, each keep-out
a _VERTEX_EXCLUSION one (param1: the polygon's vertex count; x, y: degE7). Then FENCE_MARGIN =
area.margin_m, FENCE_ACTION = 2 (HOLD: the boat stops where it breaches; RTL would drive it home
across whatever lies between) and FENCE_ENABLE = 1, each PARAM_SET until its PARAM_VALUE echoes.
"""

from __future__ import annotations

import time
from typing import Any

from fleetctl.onboard.autopilot_link import AutopilotLink, CommandFailed
from missionfile import Area

__all__ = ["FENCE_ACTION_HOLD", "fence_items", "upload_fence"]

MAV_MISSION_TYPE_FENCE = 1
MAV_FRAME_GLOBAL = 0
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
MAV_MISSION_ACCEPTED = 0
FENCE_ACTION_HOLD = 2
COMP_AUTOPILOT = 1


def fence_items(area: Area) -> list[tuple[int, int, int, int]]:
    """(command, vertex count, lat degE7, lon degE7) of every FENCE item, in upload order."""
    out = []
    for cmd, ring in [(MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, area.keep_in_deg)] + [
            (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, r) for r in area.keep_out_deg]:
        for lat, lon in ring:
            out.append((cmd, len(ring), int(round(lat * 1e7)), int(round(lon * 1e7))))
    return out


def _wait(ap: AutopilotLink, got: list[Any], pred, timeout_wall_s: float) -> Any:
    end = time.time() + timeout_wall_s
    while time.time() < end:
        ap.pump()
        for m in got:
            if pred(m):
                got.remove(m)
                return m
        time.sleep(0.002)
    return None


def upload_fence(ap: AutopilotLink, area: Area, *, timeout_wall_s: float = 3.0, retries: int = 3) -> int:
    """Upload ``area`` as boat ``ap.sysid``'s fence and enable it; the item count. CommandFailed
    when the autopilot does not take it."""
    items = fence_items(area)
    got: list[Any] = []
    wanted = {"MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "PARAM_VALUE"}
    ap.listener = lambda m: got.append(m) if m.get_type() in wanted else None
    mav = ap.mav.mav
    try:
        for _ in range(retries):
            got.clear()
            mav.mission_count_send(ap.sysid, COMP_AUTOPILOT, len(items), MAV_MISSION_TYPE_FENCE)
            done = None
            while True:
                m = _wait(ap, got, lambda m: getattr(m, "mission_type", 0) == MAV_MISSION_TYPE_FENCE, timeout_wall_s)
                if m is None:
                    break
                if m.get_type() == "MISSION_ACK":
                    done = m.type
                    break
                seq = int(m.seq)
                if 0 <= seq < len(items):
                    cmd, count, lat, lon = items[seq]
                    mav.mission_item_int_send(ap.sysid, COMP_AUTOPILOT, seq, MAV_FRAME_GLOBAL, cmd, 0, 1,
                                              float(count), 0.0, 0.0, 0.0, lat, lon, 0.0, MAV_MISSION_TYPE_FENCE)
            if done == MAV_MISSION_ACCEPTED:
                break
        else:
            raise CommandFailed(f"boat {ap.sysid}: fence upload of {len(items)} items not accepted")
        for name, value in (("FENCE_MARGIN", area.margin_m), ("FENCE_ACTION", FENCE_ACTION_HOLD), ("FENCE_ENABLE", 1)):
            for _ in range(retries):
                got.clear()
                mav.param_set_send(ap.sysid, COMP_AUTOPILOT, name.encode(), float(value), 9 if name == "FENCE_MARGIN" else 2)
                pv = _wait(ap, got, lambda m, n=name: m.get_type() == "PARAM_VALUE" and str(m.param_id).rstrip("\x00") == n, timeout_wall_s)
                if pv is not None and abs(pv.param_value - float(value)) < 1e-3:
                    break
            else:
                raise CommandFailed(f"boat {ap.sysid}: {name} = {value:g} not taken")
    finally:
        ap.listener = None
    return len(items)
