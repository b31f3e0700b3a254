"""The channels of a fleet recording and the messages on them (Foxglove's well-known schemas).

One table of topics serves the MCAP file, the live WebSocket server, the Foxglove layout in
docs/ and the tests. Foxglove shows the well-known schemas (``foxglove.LocationFix``,
``foxglove.SceneUpdate``, ``foxglove.FrameTransforms``, ``foxglove.Odometry``, ``foxglove.Log``,
protobuf-encoded by the SDK) without any configuration; the numbers people plot (the paper's
Figs 6/8, λ2, the link matrix) go on JSON channels with a JSON schema, which Foxglove's Plot,
Table and Raw Messages panels read field by field.

Frames: ``ned`` is the mission's local plane (x North, y East, z down, metres, from ``home``);
``map`` is the same origin with z up (x East, y North), what the 3D panel looks at from above.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CylinderPrimitive,
    Duration,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    LocationFix,
    Log,
    LogLevel,
    Odometry,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)

NED, MAP, CENTROID, TARGET = "ned", "map", "centroid", "target"

# topics: {id} is the boat's id (MAVLink system id)
BOAT_FIX = "/boat/{id}/fix"  # foxglove.LocationFix: the map panel
BOAT_ODOMETRY = "/boat/{id}/odometry"  # foxglove.Odometry: pose and velocity in ned
BOAT_STATE = "/boat/{id}/state"  # JSON: speed/heading and their references (Figs 6/8), target s
TF = "/tf"  # foxglove.FrameTransforms: map → ned, ned → boat_{id}
SCENE = "/fleet/scene"  # foxglove.SceneUpdate: boats, 2η circles, centroid, target, links
PATH = "/fleet/path"  # foxglove.SceneUpdate: the path (repeated every few seconds for late joiners)
FLEET_STATE = "/fleet/state"  # JSON: centroid, target, cross-track, min distance, λ2
LINKS = "/fleet/links"  # JSON: the directed link matrix
EVENTS = "/events"  # foxglove.Log: go, faults, lost/rejoined, end, failures

# the boats' colours, shared with report.html (matplotlib's tab10, whose order plots.py uses)
BOAT_COLOURS_HEX = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#bcbd22", "#17becf", "#7f7f7f")


def boat_colour_hex(vid: int) -> str:
    return BOAT_COLOURS_HEX[(vid - 1) % len(BOAT_COLOURS_HEX)]


def _rgb(hex_: str, a: float = 1.0) -> Color:
    return Color(r=int(hex_[1:3], 16) / 255, g=int(hex_[3:5], 16) / 255, b=int(hex_[5:7], 16) / 255, a=a)


@dataclass(frozen=True)
class StateField:
    """One field of ``usvfleet.BoatState``: its JSON type, the decimals it is written with (None:
    an integer or the phase string) and its meaning. The schema and mcap_writer's formats of the
    record both come from :data:`BOAT_STATE_FIELDS`, in this order."""

    name: str
    kind: str  # "number", "integer" or "string"
    decimals: int | None = None
    description: str = ""


BOAT_STATE_FIELDS: tuple[StateField, ...] = (
    StateField("t_s", "number", 3, "mission time [emulated s]"),
    StateField("vehicle", "integer"),
    StateField("phase", "string"),
    StateField("x_m", "number", 3, "North [m]"),
    StateField("y_m", "number", 3, "East [m]"),
    StateField("speed_mps", "number", 4),
    StateField("speed_ref_mps", "number", 4),
    StateField("heading_deg", "number", 2, "from North towards East"),
    StateField("heading_ref_deg", "number", 2),
    StateField("s_m", "number", 3, "the virtual target's arc length this boat holds"),
    StateField("heard", "integer", None, "how many fresh neighbours it used this tick (who: /fleet/state.heard)"),
)


def _json_type(f: StateField) -> dict[str, Any]:
    t: dict[str, Any] = {"type": ["number", "null"] if f.kind == "number" else f.kind}
    return t | ({"description": f.description} if f.description else {})


BOAT_STATE_SCHEMA: dict[str, Any] = {
    "title": "usvfleet.BoatState",
    "type": "object",
    "properties": {f.name: _json_type(f) for f in BOAT_STATE_FIELDS},
}

FLEET_STATE_SCHEMA: dict[str, Any] = {
    "title": "usvfleet.FleetState",
    "type": "object",
    "properties": {
        "t_s": {"type": ["number", "null"]},
        "boats": {"type": "integer", "description": "boats in the fleet now"},
        "centroid_x_m": {"type": ["number", "null"]},
        "centroid_y_m": {"type": ["number", "null"]},
        "target_s_m": {"type": ["number", "null"], "description": "virtual target (eq. 27), furthest any boat holds"},
        "target_x_m": {"type": ["number", "null"]},
        "target_y_m": {"type": ["number", "null"]},
        "rho_m": {"type": ["number", "null"], "description": "centroid's along-track offset ρ from the target (eq. 23)"},
        "nu_m": {"type": ["number", "null"], "description": "centroid's cross-track offset ν from the target's tangent (eq. 23)"},
        "min_distance_m": {"type": ["number", "null"], "description": "closest pair (collision at 2η)"},
        "lambda2": {"type": ["number", "null"], "description": "algebraic connectivity of the heard graph (§III)"},
        "heard_share": {"type": ["number", "null"], "description": "mean share of the other boats each boat heard"},
        "heard": {"type": "object", "additionalProperties": {"type": "array", "items": {"type": "integer"}},
                  "description": "per boat id: the neighbours it used at its latest tick"},
    },
}

LINKS_SCHEMA: dict[str, Any] = {
    "title": "usvfleet.Links",
    "type": "object",
    "properties": {
        "t_s": {"type": ["number", "null"]},
        "ids": {"type": "array", "items": {"type": "integer"}},
        "silent_s": {
            "type": "array", "items": {"type": "array", "items": {"type": ["number", "null"]}},
            "description": "silent_s[i][j]: emulated s since boat ids[i] last used a fresh state of ids[j] (0 while fresh; null never)",
        },
        "delivery_share": {
            "type": "array", "items": {"type": "array", "items": {"type": ["number", "null"]}},
            "description": "delivery_share[i][j]: share of ids[j]'s states delivered to ids[i] (the agents' link statistics)",
        },
    },
}

_LEVELS = {"info": LogLevel.Info, "warning": LogLevel.Warning, "error": LogLevel.Error}
WARNING_EVENTS = frozenset({"lost", "kill_vehicle", "kill_agent", "hold_not_confirmed", "held", "interrupted", "killed"})
ERROR_EVENTS = frozenset({"error", "failed"})


def event_level(kind: str) -> str:
    return "error" if kind in ERROR_EVENTS else "warning" if kind in WARNING_EVENTS else "info"


def stamp(ns: int) -> Timestamp:
    return Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def yaw_quaternion(psi_rad: float) -> Quaternion:
    """A rotation by ψ about ned's z (down): heading from North towards East (none where ψ is
    not known)."""
    h = 0.5 * psi_rad if math.isfinite(psi_rad) else 0.0
    return Quaternion(x=0.0, y=0.0, z=math.sin(h), w=math.cos(h))


# map (x East, y North, z up) ← ned: a half turn about (x + y)/√2 swaps x and y and flips z
MAP_FROM_NED = Quaternion(x=math.sqrt(0.5), y=math.sqrt(0.5), z=0.0, w=0.0)


class LocalGeodetic:
    """ned (x North, y East, 0) → latitude, longitude [deg] near ``home``: pymap3d's conversion
    fitted by a cubic in (x, y) over ±``radius_m`` (within 5e-6 m of pymap3d over 500 m, 3e-4 m
    at 2 km: tests/recording/test_mcap.py), so a fix costs a few multiplications instead of pymap3d's
    iterative conversion per call; points further out go through pymap3d itself."""

    def __init__(self, lat: float, lon: float, alt_m: float, radius_m: float = 2000.0) -> None:
        import pymap3d

        self.home = (lat, lon, alt_m)
        self.radius_m = radius_m
        g = np.linspace(-radius_m, radius_m, 13)
        gx, gy = (a.ravel() for a in np.meshgrid(g, g))
        la, lo, _ = pymap3d.ned2geodetic(gx, gy, np.zeros_like(gx), lat, lon, alt_m)
        basis = self._basis(gx, gy)
        # (10, 2): the basis' coefficients of lat and lon, each fitted on its own
        self._c = np.stack([np.linalg.lstsq(basis, d, rcond=None)[0] for d in (la - lat, lo - lon)], axis=1)

    @staticmethod
    def _basis(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.stack([np.ones_like(x), x, y, x * x, x * y, y * y, x**3, x * x * y, x * y * y, y**3], axis=-1)

    def __call__(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``x, y (m,)`` [m] → ``lat, lon (m,)`` [deg]."""
        c = self._c  # the basis' coefficients (1, x, y, x², xy, y², x³, x²y, xy², y³) of lat and lon
        xc, yc = x[:, None], y[:, None]
        # Horner's form, both at once (a handful of points: numpy's per-call cost is the cost)
        d = c[0] + xc * (c[1] + xc * (c[3] + c[6] * xc + c[7] * yc) + yc * (c[4] + c[8] * yc)) + yc * (c[2] + yc * (c[5] + c[9] * yc))
        lat, lon = self.home[0] + d[:, 0], self.home[1] + d[:, 1]
        far = (x * x + y * y) > self.radius_m**2
        if far.any():
            import pymap3d

            lat[far], lon[far], _ = pymap3d.ned2geodetic(x[far], y[far], np.zeros(int(far.sum())), *self.home)
        return lat, lon


_COLOURS: dict[int, Color] = {}


def boat_colour(vid: int) -> Color:
    c = _COLOURS.get(vid)
    if c is None:
        c = _COLOURS[vid] = _rgb(boat_colour_hex(vid))
    return c


_FRAMES: dict[int, str] = {}


def boat_frame(vid: int) -> str:
    """``boat_{id}``, the boat's frame (made once per boat)."""
    f = _FRAMES.get(vid)
    if f is None:
        f = _FRAMES[vid] = f"boat_{vid}"
    return f


def location_fix(ts: Timestamp, vid: int, lat: float, lon: float, alt: float, heading_rad: float) -> LocationFix:
    """A boat's fix and heading (its velocity is on /boat/{id}/odometry)."""
    return LocationFix(
        timestamp=ts, frame_id=boat_frame(vid), latitude=lat, longitude=lon, altitude=alt,
        heading=_finite(math.degrees(heading_rad) % 360.0), color=boat_colour(vid),
    )


def odometry(ts: Timestamp, vid: int, x: float, y: float, heading_rad: float, vn: float, ve: float) -> Odometry:
    return Odometry(
        timestamp=ts, frame_id=NED, body_frame_id=boat_frame(vid),
        pose=Pose(position=Vector3(x=x, y=y, z=0.0), orientation=yaw_quaternion(heading_rad)),
        linear_velocity=Vector3(x=vn if math.isfinite(vn) else 0.0, y=ve if math.isfinite(ve) else 0.0, z=0.0),
    )


_ORIGIN, _IDENTITY = Vector3(), Quaternion(w=1.0)  # (immutable: shared by every message)


def transforms(ts: Timestamp, boats: list, centroid: tuple[float, float], target: tuple[float, float] | None) -> FrameTransforms:
    """map → ned (fixed), ned → boat_{id} for the boats given (telemetry items), ned → centroid
    and ned → target."""
    sin, cos, isfinite = math.sin, math.cos, math.isfinite
    out = [FrameTransform(timestamp=ts, parent_frame_id=MAP, child_frame_id=NED, translation=_ORIGIN, rotation=MAP_FROM_NED)]
    for it in boats:
        h = it.heading_rad * 0.5 if isfinite(it.heading_rad) else 0.0  # yaw_quaternion inline (n boats at 5 Hz)
        out.append(FrameTransform(timestamp=ts, parent_frame_id=NED, child_frame_id=boat_frame(it.vehicle_id),
                                  translation=Vector3(x=it.x_m, y=it.y_m, z=0.0), rotation=Quaternion(x=0.0, y=0.0, z=sin(h), w=cos(h))))
    out.append(FrameTransform(timestamp=ts, parent_frame_id=NED, child_frame_id=CENTROID,
                              translation=Vector3(x=centroid[0], y=centroid[1], z=0.0), rotation=_IDENTITY))
    if target is not None:
        out.append(FrameTransform(timestamp=ts, parent_frame_id=NED, child_frame_id=TARGET,
                                  translation=Vector3(x=target[0], y=target[1], z=0.0), rotation=_IDENTITY))
    return FrameTransforms(transforms=out)


class PathScene:
    """What is drawn once: the path (black strip, ``path_xy (P, 2)`` in ned); the centroid
    (black) and the virtual target (red) in their frames; each boat's marks in its frame
    ``boat_{id}``: an arrow along its heading, its id, its 2η circle (diameter 2η: two circles
    touch at the collision distance). Frame-locked: they move with /tf. The primitives are made
    once (the path's P points, the boats' marks); a call makes the entities of one stamp."""

    def __init__(self, path_xy: np.ndarray, ids: list[int], eta_m: float) -> None:
        pts = [Point3(x=a, y=b, z=0.0) for a, b in np.asarray(path_xy, float).tolist()]
        ident = Quaternion(w=1.0)
        # (frame, id, frame_locked, primitives as SceneEntity keywords)
        self._parts: list[tuple[str, str, bool, dict[str, Any]]] = [
            (NED, "path", False, {"lines": [LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=2.0, scale_invariant=True,
                                                          points=pts, color=Color(r=0, g=0, b=0, a=0.8))]})]
        for frame, size, col in ((CENTROID, 0.8, Color(r=0, g=0, b=0, a=1)), (TARGET, 1.0, Color(r=0.85, g=0.1, b=0.1, a=1))):
            self._parts.append((frame, frame, True, {"spheres": [
                SpherePrimitive(pose=Pose(position=Vector3(), orientation=ident), size=Vector3(x=size, y=size, z=size), color=col)]}))
        for vid in ids:
            c = boat_colour_hex(vid)
            self._parts.append((boat_frame(vid), boat_frame(vid), True, {
                "arrows": [ArrowPrimitive(pose=Pose(position=Vector3(), orientation=ident), shaft_length=1.6, shaft_diameter=0.5,
                                          head_length=1.0, head_diameter=1.2, color=_rgb(c))],
                "cylinders": [CylinderPrimitive(pose=Pose(position=Vector3(z=0.05), orientation=ident),
                                                size=Vector3(x=2 * eta_m, y=2 * eta_m, z=0.02), bottom_scale=1.0, top_scale=1.0, color=_rgb(c, 0.18))],
                "texts": [TextPrimitive(pose=Pose(position=Vector3(z=-1.5), orientation=ident), billboard=True, font_size=14.0,
                                        scale_invariant=True, color=_rgb(c), text=str(vid))],
            }))

    def __call__(self, ts: Timestamp) -> SceneUpdate:
        return SceneUpdate(entities=[SceneEntity(timestamp=ts, frame_id=f, id=i, frame_locked=lk, **prims) for f, i, lk, prims in self._parts])


LINK_BUCKETS = ((0.9, Color(r=0.15, g=0.7, b=0.2, a=0.8)), (0.5, Color(r=0.9, g=0.7, b=0.1, a=0.7)), (0.0, Color(r=0.85, g=0.1, b=0.1, a=0.6)))


def link_buckets(pairs: np.ndarray, quality: np.ndarray) -> list[tuple[Color, list[int]]]:
    """The links heard, ``pairs (L, 2)`` indices into the boats' positions, by the delivery share
    of their worse direction ``quality (L,)``: green (≥ 0.9), amber (≥ 0.5) or red; per colour
    the pairs' indices flat (LinePrimitive.indices). Made once per graph (links_scene per call)."""
    out = []
    placed = np.zeros(len(quality), bool)
    for lo, col in LINK_BUCKETS:
        sel = ~placed & (quality >= lo)
        placed |= sel
        if sel.any():
            out.append((col, pairs[sel].ravel().tolist()))
    return out


def links_scene(ts: Timestamp, positions: np.ndarray, buckets: list[tuple[Color, list[int]]], lifetime_s: float) -> SceneUpdate:
    """The links heard (:func:`link_buckets`) between the boats' ``positions (m, 2)`` (ned): each
    boat's point once, the lines by index (m points instead of 2L: at 16 boats, 16 instead of
    up to 240)."""
    lines = []
    if buckets:
        pts = [Point3(x=a, y=b, z=0.0) for a, b in positions.tolist()]
        lines = [LinePrimitive(type=LinePrimitiveLineType.LineList, thickness=1.5, scale_invariant=True, points=pts,
                               indices=ind, color=col) for col, ind in buckets]
    return SceneUpdate(entities=[SceneEntity(timestamp=ts, frame_id=NED, id="links", lifetime=Duration.from_secs(lifetime_s), lines=lines)])


def log(ts: Timestamp, kind: str, message: str) -> Log:
    return Log(timestamp=ts, level=_LEVELS[event_level(kind)], message=message, name="fleetctl")


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def num(v: float, nd: int = 3) -> float | None:
    """A JSON number (rounded) or null."""
    return round(float(v), nd) if v is not None and math.isfinite(v) else None
