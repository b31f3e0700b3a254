"""The mission in latitude and longitude: plan files (missionfile.planfiles) and points in
degrees converted about home (missionfile.geo, pymap3d), home required where a default one would
put the fleet elsewhere silently, and the operating area (docs/operating-area.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .fields import read_fields
from .reader import Section, _check_number
from .schema import MAX_RANGE_M, Area, Home

__all__ = ["area_section", "deg_point", "deg_points", "plan_file", "require_home"]


def plan_file(top: Section, file: str) -> Any:
    """``path: {file: F}``: the plan file read (missionfile.planfiles.PlanData), F relative to the
    mission file; None without one."""
    raw = top.raw.get("path")
    if not isinstance(raw, dict) or raw.get("file") is None:
        return None
    from .planfiles import PlanFileError, read_plan_file

    s = Section(raw, "path", file)
    f = s.str("file")
    base = Path(file).parent if file != "<memory>" else Path.cwd()
    try:
        plan = read_plan_file(base / Path(f).expanduser())
    except PlanFileError as exc:
        raise s.error("file", f"{f}: {exc}") from None
    if len(plan.points_deg) < 2:
        raise s.error("file", f"{f}: the path needs at least 2 waypoints, the file has {len(plan.points_deg)}")
    return plan


def _geographic_keys(top: Section) -> str | None:
    """The first key of the mission given in degrees (a point that needs home), or None."""
    path, fleet = top.raw.get("path"), top.raw.get("fleet")
    for where, sec in (("path", path), ("fleet.start", fleet.get("start") if isinstance(fleet, dict) else None)):
        if isinstance(sec, dict):
            for k in ("file", "points_deg", "center_deg"):
                if sec.get(k) is not None:
                    return f"{where}.{k}"
    if top.raw.get("area") is not None:
        return "area"
    return None  # a real autopilot without home: fleetctl/validate.py, once its connection string is known good


def require_home(top: Section, home_known: bool) -> None:
    """A mission with points in degrees, or flown against real boats, needs a home of its own:
    the default one (Genoa harbour) would put them somewhere else silently."""
    key = _geographic_keys(top)
    if key is not None and not home_known:
        raise top.error("home", f"is required: {key} is in degrees and no file gives a home (the default home is Genoa harbour)")


def deg_points(s: Section, name: str, home: Home, min_len: int) -> tuple[tuple[float, float], ...]:
    """``name: [[lat, lon], ...]`` → points about home [m North, m East] (pymap3d, missionfile.geo)."""
    from .geo import to_local_m

    pts = s.points(name, min_len=min_len)
    for i, (lat, lon) in enumerate(pts):
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise s.error(f"{name}[{i}]", f"[{lat:g}, {lon:g}] is not a latitude, longitude")
    return tuple((float(n), float(e)) for n, e in to_local_m(pts, home.lat, home.lon, home.alt_m))


def deg_point(s: Section, name: str, home: Home) -> tuple[float, float]:
    """``name: [lat, lon]`` → the point about home [m North, m East]."""
    from .geo import to_local_m

    lat, lon = s.floats(name, length=2)
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise s.error(name, f"[{lat:g}, {lon:g}] is not a latitude, longitude")
    n, e = to_local_m([(lat, lon)], home.lat, home.lon, home.alt_m)[0]
    return float(n), float(e)


def area_section(s: Section, home: Home, plan: Any, file: str) -> Area:
    """``area: {keep_in: [[lat, lon], ...] | {file: F}, keep_out: [[[lat, lon], ...], ...], margin_m}``;
    without ``area:`` (or without its polygons) those of the path file (a plan's geoFence)."""
    from .geo import to_local_m
    from .planfiles import PlanFileError, read_plan_file

    def ring(key: str, raw: Any) -> tuple[tuple[float, float], ...]:
        if not isinstance(raw, list) or len(raw) < 3:
            raise s.error(key, "must be a polygon: a list of at least 3 [lat, lon] vertices")
        pts = []
        for i, v in enumerate(raw):
            if not isinstance(v, list) or len(v) != 2:
                raise s.error(f"{key}[{i}]", "must be a [lat, lon] pair")
            pts.append((_check_number(s, f"{key}[{i}][0]", v[0]), _check_number(s, f"{key}[{i}][1]", v[1])))
        if len(pts) >= 4 and pts[0] == pts[-1]:
            pts = pts[:-1]
        if len(pts) < 3:
            raise s.error(key, "a polygon needs at least 3 vertices")
        for i, (lat, lon) in enumerate(pts):
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                raise s.error(f"{key}[{i}]", f"[{lat:g}, {lon:g}] is not a latitude, longitude")
        return tuple(pts)

    keep_in: tuple[tuple[float, float], ...] = plan.keep_in_deg if plan is not None else ()
    keep_out: tuple[tuple[tuple[float, float], ...], ...] = plan.keep_out_deg if plan is not None else ()
    raw_in = s._get("keep_in", None)
    if isinstance(raw_in, dict):
        f = Section(raw_in, s.key("keep_in"), file)
        name = f.str("file")
        f.done()
        base = Path(file).parent if file != "<memory>" else Path.cwd()
        try:
            other = read_plan_file(base / Path(name).expanduser())
        except PlanFileError as exc:
            raise s.error("keep_in.file", f"{name}: {exc}") from None
        if not other.keep_in_deg:
            raise s.error("keep_in.file", f"{name}: no keep-in polygon in it")
        keep_in, keep_out = other.keep_in_deg, keep_out + other.keep_out_deg
    elif raw_in is not None:
        keep_in = ring("keep_in", raw_in)
    raw_out = s.list("keep_out")
    if raw_out:
        keep_out = tuple(ring(f"keep_out[{i}]", r) for i, r in enumerate(raw_out))
    if not keep_in and not keep_out:
        raise s.error("keep_in", "an area needs a keep_in polygon or keep_out polygons")

    def local(r: tuple[tuple[float, float], ...]) -> tuple[tuple[float, float], ...]:
        return tuple((float(n), float(e)) for n, e in to_local_m(r, home.lat, home.lon, home.alt_m))

    a = Area(
        keep_in_deg=keep_in, keep_out_deg=keep_out, keep_in_m=local(keep_in) if keep_in else (),
        keep_out_m=tuple(local(r) for r in keep_out),
        **read_fields(Area, s),
    )
    for where, r in [("keep_in", a.keep_in_m)] + [(f"keep_out[{i}]", r) for i, r in enumerate(a.keep_out_m)]:
        far = max((abs(v) for pt in r for v in pt), default=0.0)
        if far > MAX_RANGE_M:
            raise s.error(where, f"reaches {far / 1000:.4g} km from home: keep within {MAX_RANGE_M / 1000:g} km")
    s.done()
    return a
