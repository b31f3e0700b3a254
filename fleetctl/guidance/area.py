"""The operating area in the law (docs/operating-area.md): the signed distance of every boat to
the area's edge and the barrier that keeps it inside, eq. A1.

The allowed water is the keep-in polygon less every keep-out (shapely); its edge is a set of
segments, and a boat's signed distance ``h`` is its distance to the nearest of them, positive
inside. Within the margin the boat is pushed along the edge's inward normal n̂:

    ua_i = k_a tanh(½ (m / max(h_i, ε) − 1)) n̂_i   for h_i < m, else 0      (eq. A1)

— a barrier in the spirit of eq. 9's gr = β/(d − 2η) on the distance to the edge instead of a
neighbour (β = k_a m / 2 here, so the profile does not depend on the margin's size: half of
k_a at m/2, 0.9 k_a at m/4), saturated at k_a like eq. 14's k. ``m`` is ``area.margin_m``,
k_a ``area.repulsion_mps``, ε the swarm's ε_r floor (5 cm). A boat outside (h < 0) gets the
full k_a back towards the water; the breach itself is h < 0 (:func:`breached`).

Pure functions over numpy arrays; the polygons are built once per area (cached).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon, box
from shapely.ops import unary_union

from missionfile import Area

EPSILON_M = 0.05  # ε of eq. A1: the swarm's ε_r default (swarm.epsilon_r_m)
OPEN_WATER_M = 1.0e6  # no keep-in: the water is this box about home less the keep-outs


@dataclass(frozen=True)
class AreaShape:
    """The allowed water of an area in the local plane (North, East m)."""

    allowed: shapely.Geometry  # keep_in − ∪ keep_out
    edges_m: np.ndarray  # (m, 2, 2) its boundary's segments [start, end] × [N, E]
    margin_m: float
    repulsion_mps: float


@functools.lru_cache(maxsize=32)
def area_shape(area: Area) -> AreaShape:
    """The shapely region and edge segments of ``area`` (cached: an Area is frozen)."""
    water = Polygon(area.keep_in_m) if area.keep_in_m else box(-OPEN_WATER_M, -OPEN_WATER_M, OPEN_WATER_M, OPEN_WATER_M)
    if area.keep_out_m:
        water = water.difference(unary_union([Polygon(r) for r in area.keep_out_m]))
    water = shapely.make_valid(water)
    segs = []
    for ring in _rings(water):
        c = np.asarray(ring.coords, float)
        segs.append(np.stack([c[:-1], c[1:]], axis=1))
    edges = np.concatenate(segs) if segs else np.zeros((0, 2, 2))
    shapely.prepare(water)
    return AreaShape(water, edges, area.margin_m, area.repulsion_mps)


def _rings(geom: shapely.Geometry) -> list[shapely.LinearRing]:
    out = []
    for g in getattr(geom, "geoms", [geom]):
        if isinstance(g, Polygon):
            out.append(g.exterior)
            out.extend(g.interiors)
    return out


def signed_distance(points_m: np.ndarray, shape: AreaShape) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance ``h (...)`` [m] of points ``(..., 2)`` to the area's edge (> 0 on the
    allowed water) and the unit inward normal ``n̂ (..., 2)`` there (the gradient of h; 0 on the
    edge itself)."""
    p = np.asarray(points_m, float)
    a, b = shape.edges_m[:, 0], shape.edges_m[:, 1]  # (m, 2)
    ab = b - a
    t = np.einsum("...mk,mk->...m", p[..., None, :] - a, ab) / np.maximum(np.einsum("mk,mk->m", ab, ab), 1e-12)
    q = a + np.clip(t, 0.0, 1.0)[..., None] * ab  # (..., m, 2) nearest point of each edge
    off = p[..., None, :] - q
    d2 = np.einsum("...mk,...mk->...m", off, off)
    k = np.argmin(d2, axis=-1)
    near = np.take_along_axis(off, k[..., None, None], axis=-2)[..., 0, :]
    dist = np.sqrt(np.take_along_axis(d2, k[..., None], axis=-1)[..., 0])
    inside = shapely.contains_xy(shape.allowed, p[..., 0], p[..., 1])
    sign = np.where(inside, 1.0, -1.0)
    normal = sign[..., None] * near / np.maximum(dist, 1e-12)[..., None]
    return sign * dist, np.where(dist[..., None] > 1e-12, normal, 0.0)


def area_velocity(points_m: np.ndarray, area: Area) -> np.ndarray:
    """ua_i of eq. A1 for boats ``(..., m, 2)``: ``(..., m, 2)`` m/s, ‖ua_i‖ < k_a."""
    shape = area_shape(area)
    h, normal = signed_distance(points_m, shape)
    m = shape.margin_m
    mag = shape.repulsion_mps * np.tanh(0.5 * (m / np.maximum(h, EPSILON_M) - 1.0))  # eq. A1
    return np.where((h < m)[..., None], mag[..., None] * normal, 0.0)


def breached(points_m: np.ndarray, area: Area) -> np.ndarray:
    """``(...)`` bool: points ``(..., 2)`` off the allowed water (outside keep_in or in a keep_out)."""
    shape = area_shape(area)
    p = np.asarray(points_m, float)
    return ~shapely.contains_xy(shape.allowed, p[..., 0], p[..., 1])
