"""Mission files of the tools users plan with, read into waypoints and an operating area, and
the mission written back for QGroundControl (docs/operating-area.md).

Read (``path: {file: F}`` in a mission, and `fleetctl import F`):

- QGroundControl ``.plan`` (JSON): the ``mission.items`` whose command is MAV_CMD_NAV_WAYPOINT
  (16) make the path, in order; a takeoff, every DO_ command (a mount, a servo, a speed
  change...), any other non-navigation item and any ComplexItem (survey, corridor scan) are
  skipped with a note. ``mission.plannedHomePosition`` is home; ``geoFence.polygons`` become
  the area (inclusion → keep_in, exclusion → keep_out).
- Mission Planner ``.waypoints`` ("QGC WPL 110", tab separated): item 0 is home, the
  NAV_WAYPOINT items after it the path; others skipped with a note.
- GeoJSON: a LineString is the path; a Polygon (or each part of a MultiPolygon) is an area, a
  keep-out when its Feature's properties say ``"area": "keep_out"``, else the keep-in (at most
  one); a keep-in's holes are keep-outs. Coordinates are [lon, lat] (RFC 7946).
- KML: a Placemark's LineString is the path; a Polygon an area, a keep-out when the Placemark's
  name contains "keep_out" / "keep-out" / "exclusion"; a keep-in's innerBoundaryIs keep-outs.

Every reader returns :class:`PlanData` in degrees (lat, lon) or raises :class:`PlanFileError`
naming what is wrong (the mission parser adds the file and key).
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["FORMATS", "PlanData", "PlanFileError", "mission_yaml", "plan_json", "read_plan_file"]

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_FRAME_GLOBAL = 0
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_FRAME_GLOBAL_TERRAIN_ALT = 10
MAV_FRAME_GLOBAL_TERRAIN_ALT_INT = 11
GLOBAL_FRAMES = {0, 3, 5, 6, 10, 11}
MAV_TYPE_SURFACE_BOAT = 11
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAX_PLAN_BYTES = 4 << 20  # a plan of thousands of waypoints is < 1 MiB
MAX_POINTS = 1000  # as path.points_m
FORMATS = (".plan", ".waypoints", ".geojson", ".json", ".kml")
# names of a few commands for the notes (the rest print as their number)
_CMD_NAMES = {22: "NAV_TAKEOFF", 20: "NAV_RETURN_TO_LAUNCH", 21: "NAV_LAND", 17: "NAV_LOITER_UNLIM", 19: "NAV_LOITER_TIME",
              82: "NAV_SPLINE_WAYPOINT", 177: "DO_JUMP", 178: "DO_CHANGE_SPEED", 183: "DO_SET_SERVO", 201: "DO_SET_ROI",
              203: "DO_DIGICAM_CONTROL", 205: "DO_MOUNT_CONTROL", 206: "DO_SET_CAM_TRIGG_DIST", 530: "SET_CAMERA_MODE",
              2000: "IMAGE_START_CAPTURE", 1000: "DO_GIMBAL_MANAGER_PITCHYAW"}

LatLon = tuple[float, float]


class PlanFileError(ValueError):
    """What is wrong with a plan file, in one line (the caller names the file)."""


@dataclass(frozen=True)
class PlanData:
    """What a plan file says, in degrees: [lat, lon] pairs."""

    points_deg: tuple[LatLon, ...] = ()  # the path's waypoints, in order
    home_deg: tuple[float, float, float] | None = None  # lat, lon [deg], alt [m]
    keep_in_deg: tuple[LatLon, ...] = ()  # one polygon (open ring: last vertex ≠ first)
    keep_out_deg: tuple[tuple[LatLon, ...], ...] = ()
    notes: tuple[str, ...] = ()  # items skipped, and why


def _latlon(lat: Any, lon: Any, where: str) -> LatLon:
    if isinstance(lat, bool) or isinstance(lon, bool) or not isinstance(lat, (int, float)) or not isinstance(lon, (int, float)):
        raise PlanFileError(f"{where}: latitude and longitude must be numbers, got {str(lat)[:20]!r}, {str(lon)[:20]!r}")
    lat, lon = float(lat), float(lon)
    if not (math.isfinite(lat) and math.isfinite(lon) and -90 <= lat <= 90 and -180 <= lon <= 180):
        raise PlanFileError(f"{where}: latitude {lat:g}, longitude {lon:g} is not a place on Earth")
    return lat, lon


def _ring(points: Sequence[LatLon], where: str) -> tuple[LatLon, ...]:
    """A polygon's vertices as an open ring (a closing vertex equal to the first dropped)."""
    pts = list(points)
    if len(pts) >= 2 and pts[0] == pts[-1]:
        pts = pts[:-1]
    if len(pts) < 3:
        raise PlanFileError(f"{where}: a polygon needs at least 3 vertices, got {len(pts)}")
    return tuple(pts)


def _path_points(points: list[LatLon], where: str) -> tuple[LatLon, ...]:
    if len(points) > MAX_POINTS:
        raise PlanFileError(f"{where}: at most {MAX_POINTS} waypoints, got {len(points)}")
    return tuple(points)


# ------------------------------------------------------------------------------------------ QGC .plan
def read_qgc_plan(text: str) -> PlanData:
    try:
        doc = json.loads(text)
    except ValueError as exc:
        raise PlanFileError(f"not JSON: {exc}") from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise PlanFileError('not a QGroundControl plan (no "fileType": "Plan")')
    mission = doc.get("mission") or {}
    if not isinstance(mission, dict):
        raise PlanFileError("mission: must be an object")
    notes: list[str] = []
    points: list[LatLon] = []
    items = mission.get("items") or []
    if not isinstance(items, list):
        raise PlanFileError("mission.items: must be a list")
    for i, it in enumerate(items):
        where = f"mission.items[{i}]"
        if not isinstance(it, dict):
            raise PlanFileError(f"{where}: must be an object")
        if it.get("type") != "SimpleItem":
            notes.append(f"{where}: {it.get('complexItemType', it.get('type'))} skipped (only simple waypoints make the path)")
            continue
        cmd = it.get("command")
        if cmd != MAV_CMD_NAV_WAYPOINT:
            notes.append(f"{where}: {_CMD_NAMES.get(int(cmd or 0), f'command {cmd}')} skipped (not a waypoint)")
            continue
        if it.get("frame") not in GLOBAL_FRAMES:
            raise PlanFileError(f"{where}: frame {it.get('frame')!r} is not a global (lat/lon) frame")
        params = it.get("params")
        if not isinstance(params, list) or len(params) < 7:
            raise PlanFileError(f"{where}.params: must be a list of 7 numbers")
        points.append(_latlon(params[4], params[5], f"{where}.params"))
    home = None
    hp = mission.get("plannedHomePosition")
    if hp is not None:
        if not isinstance(hp, list) or len(hp) < 2:
            raise PlanFileError("mission.plannedHomePosition: must be [lat, lon, alt]")
        lat, lon = _latlon(hp[0], hp[1], "mission.plannedHomePosition")
        alt = hp[2] if len(hp) > 2 and isinstance(hp[2], (int, float)) and not isinstance(hp[2], bool) else 0.0
        home = (lat, lon, float(alt))
    keep_in: tuple[LatLon, ...] = ()
    keep_out: list[tuple[LatLon, ...]] = []
    fence = doc.get("geoFence") or {}
    for i, poly in enumerate(fence.get("polygons") or [] if isinstance(fence, dict) else []):
        where = f"geoFence.polygons[{i}]"
        if not isinstance(poly, dict) or not isinstance(poly.get("polygon"), list):
            raise PlanFileError(f"{where}: must be an object with a polygon")
        verts = []
        for k, v in enumerate(poly["polygon"]):
            if not isinstance(v, list) or len(v) < 2:
                raise PlanFileError(f"{where}.polygon[{k}]: a vertex is [lat, lon]")
            verts.append(_latlon(v[0], v[1], f"{where}.polygon[{k}]"))
        ring = _ring(verts, where)
        if poly.get("inclusion", True):
            if keep_in:
                raise PlanFileError(f"{where}: a second inclusion polygon (the area has one keep-in)")
            keep_in = ring
        else:
            keep_out.append(ring)
    if isinstance(fence, dict) and fence.get("circles"):
        notes.append(f"geoFence.circles: {len(fence['circles'])} circle(s) skipped (polygons only)")
    return PlanData(_path_points(points, "mission.items"), home, keep_in, tuple(keep_out), tuple(notes))


def plan_json(points_deg: Sequence[LatLon], home: tuple[float, float, float], keep_in_deg: Sequence[LatLon] = (),
              keep_out_deg: Sequence[Sequence[LatLon]] = (), speed_mps: float = 1.0) -> dict[str, Any]:
    """A QGroundControl plan (the dict to json.dump) of these waypoints, home and area, as QGC
    writes one for a boat: NAV_WAYPOINT items in MAV_FRAME_GLOBAL_RELATIVE_ALT at altitude 0,
    the area as geoFence inclusion / exclusion polygons."""
    items = [
        {"AMSLAltAboveTerrain": None, "Altitude": 0, "AltitudeMode": 1, "autoContinue": True, "command": MAV_CMD_NAV_WAYPOINT,
         "doJumpId": k + 1, "frame": MAV_FRAME_GLOBAL_RELATIVE_ALT, "params": [0, 0, 0, None, float(lat), float(lon), 0],
         "type": "SimpleItem"}
        for k, (lat, lon) in enumerate(points_deg)
    ]
    polygons = [{"inclusion": True, "polygon": [[float(a), float(b)] for a, b in keep_in_deg], "version": 1}] if len(keep_in_deg) else []
    polygons += [{"inclusion": False, "polygon": [[float(a), float(b)] for a, b in ring], "version": 1} for ring in keep_out_deg]
    return {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": polygons, "version": 2},
        "groundStation": "QGroundControl",
        "mission": {"cruiseSpeed": speed_mps, "firmwareType": MAV_AUTOPILOT_ARDUPILOTMEGA, "globalPlanAltitudeMode": 1,
                    "hoverSpeed": speed_mps, "items": items, "plannedHomePosition": [home[0], home[1], home[2]],
                    "vehicleType": MAV_TYPE_SURFACE_BOAT, "version": 2},
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }


# ------------------------------------------------------------------------------- QGC WPL 110
def read_waypoints(text: str) -> PlanData:
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines or not lines[0].strip().startswith("QGC WPL 110"):
        raise PlanFileError('not a Mission Planner waypoint file (first line is not "QGC WPL 110")')
    notes: list[str] = []
    points: list[LatLon] = []
    home = None
    for k, ln in enumerate(lines[1:], start=2):
        f = ln.split("\t") if "\t" in ln else ln.split()
        if len(f) != 12:
            raise PlanFileError(f"line {k}: expected 12 tab-separated fields, got {len(f)}")
        try:
            seq, frame, cmd = int(f[0]), int(f[2]), int(f[3])
            lat, lon, alt = float(f[8]), float(f[9]), float(f[10])
        except ValueError:
            raise PlanFileError(f"line {k}: not numbers: {ln[:60]!r}") from None
        if seq == 0:  # Mission Planner writes home as item 0
            home = (*_latlon(lat, lon, f"line {k} (home)"), alt)
            continue
        if cmd != MAV_CMD_NAV_WAYPOINT:
            notes.append(f"line {k}: {_CMD_NAMES.get(cmd, f'command {cmd}')} skipped (not a waypoint)")
            continue
        if frame not in GLOBAL_FRAMES:
            raise PlanFileError(f"line {k}: frame {frame} is not a global (lat/lon) frame")
        points.append(_latlon(lat, lon, f"line {k}"))
    return PlanData(_path_points(points, "items"), home, (), (), tuple(notes))


# ------------------------------------------------------------------------------------- GeoJSON
def read_geojson(text: str) -> PlanData:
    try:
        doc = json.loads(text)
    except ValueError as exc:
        raise PlanFileError(f"not JSON: {exc}") from None
    features: list[tuple[dict[str, Any], dict[str, Any], str]] = []  # (geometry, properties, where)

    def collect(obj: Any, where: str) -> None:
        if not isinstance(obj, dict):
            raise PlanFileError(f"{where}: must be a GeoJSON object")
        t = obj.get("type")
        if t == "FeatureCollection":
            for i, f in enumerate(obj.get("features") or []):
                collect(f, f"features[{i}]")
        elif t == "Feature":
            g = obj.get("geometry")
            if g is not None:
                features.append((g, obj.get("properties") or {}, where))
        elif t in ("LineString", "Polygon", "MultiPolygon", "Point", "MultiLineString", "MultiPoint", "GeometryCollection"):
            features.append((obj, {}, where))
        else:
            raise PlanFileError(f"{where}: not a GeoJSON object (type {str(t)[:30]!r})")

    collect(doc, "(top)")

    def pos(c: Any, where: str) -> LatLon:
        if not isinstance(c, list) or len(c) < 2:
            raise PlanFileError(f"{where}: a position is [lon, lat]")
        return _latlon(c[1], c[0], where)

    points: list[LatLon] = []
    keep_in: tuple[LatLon, ...] = ()
    keep_out: list[tuple[LatLon, ...]] = []
    notes: list[str] = []

    def area(rings: Any, props: dict[str, Any], where: str) -> None:
        nonlocal keep_in
        if not isinstance(rings, list) or not rings:
            raise PlanFileError(f"{where}: a Polygon's coordinates are a list of rings")
        outer = _ring([pos(c, f"{where}[0][{k}]") for k, c in enumerate(rings[0])], where)
        holes = [_ring([pos(c, f"{where}[{r}][{k}]") for k, c in enumerate(ring)], f"{where}[{r}]") for r, ring in enumerate(rings[1:], 1)]
        if str(props.get("area", "")).replace("-", "_") == "keep_out":
            keep_out.append(outer)
            if holes:
                notes.append(f"{where}: the holes of a keep-out skipped")
            return
        if keep_in:
            raise PlanFileError(f"{where}: a second keep-in polygon (mark keep-outs with \"area\": \"keep_out\")")
        keep_in = outer
        keep_out.extend(holes)

    for g, props, where in features:
        t = g.get("type") if isinstance(g, dict) else None
        c = g.get("coordinates") if isinstance(g, dict) else None
        if t == "LineString":
            if points:
                raise PlanFileError(f"{where}: a second LineString (the path is one line)")
            if not isinstance(c, list):
                raise PlanFileError(f"{where}: a LineString's coordinates are a list of positions")
            points = [pos(p, f"{where}.coordinates[{k}]") for k, p in enumerate(c)]
        elif t == "Polygon":
            area(c, props, f"{where}.coordinates")
        elif t == "MultiPolygon":
            if not isinstance(c, list):
                raise PlanFileError(f"{where}: a MultiPolygon's coordinates are a list of polygons")
            for k, poly in enumerate(c):
                area(poly, props, f"{where}.coordinates[{k}]")
        else:
            notes.append(f"{where}: a {t} skipped (a LineString is the path; Polygons are areas)")
    return PlanData(_path_points(points, "LineString"), None, keep_in, tuple(keep_out), tuple(notes))


# ------------------------------------------------------------------------------------------ KML
def read_kml(text: str) -> PlanData:
    if "<!ENTITY" in text or "<!DOCTYPE" in text:
        raise PlanFileError("a KML file with a DOCTYPE or entities is refused (not what Google Earth writes)")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise PlanFileError(f"not XML: {exc}") from None

    def local(tag: str) -> str:
        return tag.rsplit("}", 1)[-1]

    def coords(el: ET.Element | None, where: str) -> list[LatLon]:
        if el is None or not (el.text or "").strip():
            raise PlanFileError(f"{where}: no <coordinates>")
        out = []
        for k, tup in enumerate(el.text.split()):  # type: ignore[union-attr]
            f = tup.split(",")
            try:
                out.append(_latlon(float(f[1]), float(f[0]), f"{where}[{k}]"))
            except (ValueError, IndexError):
                raise PlanFileError(f"{where}[{k}]: {tup[:40]!r} is not lon,lat[,alt]") from None
        return out

    def find(el: ET.Element, *names: str) -> ET.Element | None:
        for child in el.iter():
            if local(child.tag) == names[0]:
                return find(child, *names[1:]) if len(names) > 1 else child
        return None

    points: list[LatLon] = []
    keep_in: tuple[LatLon, ...] = ()
    keep_out: list[tuple[LatLon, ...]] = []
    for pi, pm in enumerate(e for e in root.iter() if local(e.tag) == "Placemark"):
        name_el = next((c for c in pm if local(c.tag) == "name"), None)
        name = (name_el.text or "").strip() if name_el is not None else f"Placemark {pi + 1}"
        lowered = name.lower().replace("-", "_")
        for geom in (e for e in pm.iter() if local(e.tag) in ("LineString", "Polygon")):
            where = f"Placemark {name[:40]!r}"
            if local(geom.tag) == "LineString":
                if points:
                    raise PlanFileError(f"{where}: a second LineString (the path is one line)")
                points = coords(find(geom, "coordinates"), where)
                continue
            outer_el = find(geom, "outerBoundaryIs")
            outer = _ring(coords(find(outer_el, "coordinates") if outer_el is not None else None, where), where)
            holes = [_ring(coords(find(ib, "coordinates"), f"{where} inner"), f"{where} inner")
                     for ib in geom.iter() if local(ib.tag) == "innerBoundaryIs"]
            if "keep_out" in lowered or "exclusion" in lowered:
                keep_out.append(outer)
            else:
                if keep_in:
                    raise PlanFileError(f"{where}: a second keep-in polygon (name keep-outs \"keep_out ...\")")
                keep_in = outer
                keep_out.extend(holes)
    return PlanData(_path_points(points, "LineString"), None, keep_in, tuple(keep_out), ())


def read_plan_file(path: str | Path) -> PlanData:
    """Read any of the formats of the module doc, by its suffix (``.waypoints`` / ``.txt`` by
    its first line). Raises :class:`PlanFileError` (also for a file that cannot be read)."""
    p = Path(path)
    try:
        if p.stat().st_size > MAX_PLAN_BYTES:
            raise PlanFileError(f"larger than {MAX_PLAN_BYTES >> 20} MiB: not a plan")
        text = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise PlanFileError("no such file") from None
    except UnicodeDecodeError:
        raise PlanFileError("not UTF-8 text") from None
    except OSError as exc:
        raise PlanFileError(f"cannot read: {exc.strerror or exc}") from None
    suffix = p.suffix.lower()
    if suffix == ".plan":
        return read_qgc_plan(text)
    if suffix in (".waypoints", ".txt") or text.lstrip().startswith("QGC WPL"):
        return read_waypoints(text)
    if suffix in (".geojson", ".json"):
        return read_geojson(text)
    if suffix == ".kml":
        return read_kml(text)
    raise PlanFileError(f"unknown format {suffix or '(no suffix)'!r}: one of {', '.join(FORMATS)}")


def mission_yaml(plan: PlanData, name: str, count: int, source: str) -> str:
    """An editable mission (YAML text) from a plan file's contents: home, the path in degrees,
    the area; the fleet and every other section at their defaults (docs/mission-file.md)."""
    import yaml

    if len(plan.points_deg) < 2:
        raise PlanFileError(f"the path needs at least 2 waypoints, the file has {len(plan.points_deg)}")
    raw: dict[str, Any] = {"name": name}
    if plan.home_deg is not None:
        raw["home"] = {"lat": plan.home_deg[0], "lon": plan.home_deg[1], "alt_m": plan.home_deg[2]}
    else:  # a GIS file has no home: its first waypoint
        raw["home"] = {"lat": plan.points_deg[0][0], "lon": plan.points_deg[0][1]}
    raw["fleet"] = {"count": count}
    raw["path"] = {"kind": "waypoints", "points_deg": [[lat, lon] for lat, lon in plan.points_deg]}
    if plan.keep_in_deg or plan.keep_out_deg:
        area: dict[str, Any] = {}
        if plan.keep_in_deg:
            area["keep_in"] = [[lat, lon] for lat, lon in plan.keep_in_deg]
        if plan.keep_out_deg:
            area["keep_out"] = [[[lat, lon] for lat, lon in r] for r in plan.keep_out_deg]
        area["margin_m"] = 3.0
        raw["area"] = area
    head = f"# imported from {source} by `fleetctl import`\n" + "".join(f"# {n}\n" for n in plan.notes)
    return head + yaml.safe_dump(raw, sort_keys=False, default_flow_style=None)
