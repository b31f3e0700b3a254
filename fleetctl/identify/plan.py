"""The manoeuvre to fly for identification (docs/identification.md): speed steps and a heading
zig-zag, as ship manoeuvring trials do (a zig-zag of ±A about a mean course, IMO's 10°/10° and
20°/20° tests), written as mission files the agent flies on one boat.

The agent holds u* for a whole mission, so the speed steps are one mission per speed level:
each starts from rest (a step 0 → u*), and the zig-zag's corners step the heading setpoint by
2A at every leg. :func:`schedule` is the same manoeuvre as setpoints in time, for a boat driven
over MAVLink directly (speed steps between the levels inside one run).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

__all__ = ["Manoeuvre", "schedule", "write_plan"]


@dataclass(frozen=True)
class Manoeuvre:
    speeds_mps: tuple[float, ...] = (0.7, 1.0, 1.3)  # the speed levels (inside the default band 0.5..1.5)
    amplitude_deg: float = 20.0  # the zig-zag: legs at course ± A
    course_deg: float = 0.0  # the mean course, from North towards East
    leg_m: float = 20.0  # each leg's length (the agent's missions)
    legs: int = 6
    turn_radius_m: float = 6.0  # the corners' arcs (a feasible path: 1/r below the boat's r_max/u*)
    hold_s: float = 20.0  # schedule: each speed level held this long
    zig_s: float = 10.0  # schedule: each heading held this long

    def waypoints(self) -> list[list[float]]:
        """The zig-zag's corners, North/East m, from (0, 0)."""
        pts, x, y = [[0.0, 0.0]], 0.0, 0.0
        for k in range(self.legs):
            h = math.radians(self.course_deg + (self.amplitude_deg if k % 2 == 0 else -self.amplitude_deg))
            x, y = x + self.leg_m * math.cos(h), y + self.leg_m * math.sin(h)
            pts.append([round(x, 3), round(y, 3)])
        return pts


def schedule(m: Manoeuvre, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The manoeuvre as setpoints at times ``t_s (k,)`` from its start: speed (m/s) stepping
    through the levels and back (each ``hold_s``), heading (rad) switching between course ± A every
    ``zig_s``, its switches half a period off the speed steps (so each loop's step stands alone)."""
    t = np.asarray(t_s, float)
    levels = np.array(m.speeds_mps + m.speeds_mps[-2::-1])
    speed = levels[np.minimum((t // m.hold_s).astype(int), len(levels) - 1)]
    sign = np.where(((t + 0.5 * m.zig_s) // m.zig_s).astype(int) % 2 == 0, 1.0, -1.0)
    heading = np.radians(m.course_deg + sign * m.amplitude_deg)
    return speed, np.arctan2(np.sin(heading), np.cos(heading))


def schedule_duration_s(m: Manoeuvre) -> float:
    return m.hold_s * (2 * len(m.speeds_mps) - 1)


def write_plan(out_dir: Path, m: Manoeuvre, base: dict[str, Any] | None = None, boat: int = 1) -> list[Path]:
    """One mission file per speed level in ``out_dir``: one boat (id 1) flying the zig-zag at that
    u*. ``base``: a mission file's YAML mapping whose ``home``, ``vehicle``, ``security`` and the
    ``vehicles`` entry of boat ``boat`` (its ``mavlink``: the real boat) are kept."""
    out_dir.mkdir(parents=True, exist_ok=True)
    base = base or {}
    pts = m.waypoints()
    length = m.leg_m * m.legs
    files = []
    for u in m.speeds_mps:
        doc: dict[str, Any] = {
            "name": f"identify-u{u:g}".replace(".", "_"),
            "duration_s": round(length / u * 1.3 + 20.0, 1),
            "fleet": {"count": 1, "start": {"kind": "explicit", "positions_m": [[0.0, 0.0]],
                                              "headings_deg": [m.course_deg + m.amplitude_deg]}},
            "path": {"kind": "waypoints", "points_m": pts, "turn_radius_m": m.turn_radius_m},
            "guidance": {"speed_mps": u},
        }
        for key in ("home", "vehicle", "security"):
            if key in base:
                doc[key] = base[key]
        own = [dict(v, id=1) for v in base.get("vehicles", []) or [] if isinstance(v, dict) and v.get("id") == boat]
        if own:
            doc["vehicles"] = own
        path = out_dir / f"{doc['name']}.yaml"
        head = (f"# fleetctl identify --plan: the zig-zag ±{m.amplitude_deg:g}° about {m.course_deg:g}° at u* = {u:g} m/s\n"
                f"# fly it: fleetctl mission {path}   then: fleetctl identify RUN/vehicle_1.tlog ... (every speed's)\n")
        path.write_text(head + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None), encoding="utf-8")
        files.append(path)
    return files
