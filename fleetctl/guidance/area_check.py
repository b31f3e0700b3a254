"""The operating area checked before sailing (docs/operating-area.md, "The check").

The path, swept by the formation, must lie on the allowed water (keep_in less every keep_out)
with ``area.margin_m`` to spare: every point of the path at least margin + R from the edge, R
the formation's footprint (the radius about its centroid of the equilibrium that `fleetctl
check`'s formation analysis finds, fleetctl.guidance.formation.equilibrium, the largest over
its seeded starts). Every boat's start, and every real boat's position at `go`, must be at
least the margin inside. The first point that is not is named, with by how much.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon

from fleetctl.guidance.area import area_shape, signed_distance
from fleetctl.guidance.paths import Path
from missionfile import Area, Mission
from missionfile.geo import to_deg

SAMPLE_STEP_M = 0.5  # the path is checked every this many metres of arc length


@dataclass(frozen=True)
class AreaCheck:
    footprint_m: float  # R: the formation's radius about its centroid
    footprint_source: str  # how R was found
    path_clearance_m: float  # min over the path of h − (margin + R): < 0 fails
    start_clearance_m: float  # min over the starts of h − margin
    problem: str | None  # the first point that fails, in words (None: the area holds)

    @property
    def ok(self) -> bool:
        return self.problem is None


def footprint_m(mission: Mission) -> tuple[float, str]:
    """R and its source: the equilibrium of the formation analysis (4 seeded starts), or 0 for a single boat."""
    from fleetctl.guidance.formation import equilibrium, random_starts

    if mission.count < 2:
        return 0.0, "a single boat"
    eq = equilibrium(random_starts(mission.count, mission.swarm, 4, mission.seed), mission.swarm)
    r = float(np.linalg.norm(eq - eq.mean(-2, keepdims=True), axis=-1).max())
    return r, f"the {mission.swarm.law} law's equilibrium radius for {mission.count} boats (fleetctl.guidance.formation)"


def _which(area: Area, point_m: np.ndarray) -> str:
    """The polygon whose edge is nearest ``point_m``: 'keep_in' or 'keep_out[k]'."""
    p = shapely.Point(float(point_m[0]), float(point_m[1]))
    best, name = math.inf, "keep_in"
    if area.keep_in_m:
        best = Polygon(area.keep_in_m).exterior.distance(p)
    for k, ring in enumerate(area.keep_out_m):
        d = Polygon(ring).exterior.distance(p)
        if d < best:
            best, name = d, f"keep_out[{k}]"
    return name


def _where(mission: Mission, p: np.ndarray) -> str:
    lat, lon = to_deg(p[None], mission.home.lat, mission.home.lon, mission.home.alt_m)[0]
    return f"({p[0]:.1f} m N, {p[1]:.1f} m E; {lat:.6f}, {lon:.6f})"


def check_area(mission: Mission, path: Path, positions_m: np.ndarray | None = None) -> AreaCheck | None:
    """The check of the module doc; None without an area. ``positions_m (n, 2)``: the boats'
    positions to check instead of the mission's starts (the supervisor at `go`)."""
    from missionfile.start import initial_poses

    area = mission.area
    if area is None:
        return None
    shape = area_shape(area)
    r, source = footprint_m(mission)
    need = area.margin_m + r
    problem = None
    if path.kind == "course":
        s = np.zeros(1)  # a course has no path to sweep: only the starts count
    else:
        s = np.linspace(0.0, path.length_m, max(2, int(math.ceil(path.length_m / SAMPLE_STEP_M)) + 1))
    pts = np.asarray(path.position(s), float).reshape(-1, 2) if path.kind != "course" else np.zeros((0, 2))
    path_clear = math.inf
    if len(pts):
        h, _ = signed_distance(pts, shape)
        short = h - need
        path_clear = float(short.min())
        bad = np.flatnonzero(short < 0)
        if len(bad):
            k, w = int(bad[0]), int(np.argmin(short))  # the first point short, and the worst
            s_first = float(s[k])
            if k > 0:  # the first point short, to a centimetre: bisect between the last good sample and it
                lo, hi = float(s[k - 1]), float(s[k])
                for _ in range(12):
                    mid = 0.5 * (lo + hi)
                    hm, _ = signed_distance(np.asarray(path.position(mid), float).reshape(1, 2), shape)
                    lo, hi = (mid, hi) if hm[0] >= need else (lo, mid)
                s_first = hi
            first = np.asarray(path.position(s_first), float).reshape(2)
            at = "outside the area" if h[w] < 0 else f"{h[w]:.2f} m from the edge"
            problem = (f"path at s = {s_first:.1f} m {_where(mission, first)} comes within margin {area.margin_m:g} m + formation "
                       f"footprint {r:.2f} m ({source}) of {_which(area, pts[w])}: {-short[w]:.2f} m short at worst "
                       f"(s = {s[w]:.1f} m, {at})")
    if positions_m is None:
        starts, _ = initial_poses(mission, np.array([mission.seed]))
        starts, what = starts[0], "fleet.start: boat"
    else:
        starts, what = np.asarray(positions_m, float), "boat"
    h, _ = signed_distance(starts, shape)
    start_clear = float((h - area.margin_m).min())
    if problem is None:
        bad = np.flatnonzero(h < area.margin_m)
        if len(bad):
            k = int(bad[0])
            where = "outside the area" if h[k] < 0 else f"{h[k]:.2f} m from the edge"
            problem = (f"{what} {k + 1} starts at {_where(mission, starts[k])}, {where} of {_which(area, starts[k])}: "
                       f"{area.margin_m - h[k]:.2f} m short of the margin {area.margin_m:g} m")
    return AreaCheck(r, source, path_clear, start_clear, problem)


def new_breaches(mission: Mission, positions: dict[int, tuple[float, float]], seen: set[int]) -> list[tuple[int, str]]:
    """The supervisor's ``area_breach`` events: boats ``{id: (N, E) m}`` off the area now and not
    already reported (``seen`` is updated; a boat back on the water may be reported again)."""
    from fleetctl.guidance.area import breached

    if mission.area is None or not positions:
        return []
    ids = sorted(positions)
    off = breached(np.array([positions[v] for v in ids], float), mission.area)
    h, _ = signed_distance(np.array([positions[v] for v in ids], float), area_shape(mission.area))
    out = []
    for v, o, d in zip(ids, off, h):
        if o and v not in seen:
            seen.add(v)
            out.append((v, f"{-d:.2f} m off the area at {_where(mission, np.array(positions[v]))}; the agent holds (failsafe)"))
        elif not o:
            seen.discard(v)
    return out


def check_positions_at_go(mission: Mission, path: Path, positions: dict[int, tuple[float, float]]) -> str | None:
    """Why the fleet may not go: a boat's position (the real one, at `go`) not inside the area by the margin."""
    if mission.area is None or not positions:
        return None
    ids = sorted(positions)
    shape = area_shape(mission.area)
    h, _ = signed_distance(np.array([positions[v] for v in ids], float), shape)
    for v, d in zip(ids, h):
        if d < mission.area.margin_m:
            where = "outside the area" if d < 0 else f"{d:.2f} m from the edge"
            return f"boat {v} at {_where(mission, np.array(positions[v]))} is {where}: {mission.area.margin_m - d:.2f} m short of the margin"
    return None
