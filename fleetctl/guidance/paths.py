"""Reference paths, all parametrised by arc length s (paper §VII).

Every path is a parametric curve p(τ), τ ∈ [0, 1], with analytic first and second derivatives;
one class turns it into an arc-length parametrisation by numeric tables (Gauss–Legendre
quadrature of ‖p'(τ)‖ over a fine grid), so polynomials, lines, arcs and rounded waypoint
polylines share every method: position, tangent angle ψf and curvature cc at s, the
Serret–Frenet errors (ρ, ν) of a point (eq. 23), and the closest point.

Frame: local NED plane, x = North, y = East; angles from North towards East. Positive
curvature turns the tangent from North towards East (clockwise seen from above).
Vectorised: ``s`` of any shape ``(...)``; points ``(..., 2)``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from missionfile import Mission, PathSpec

Curve = Callable[[np.ndarray], np.ndarray]  # τ (...) → (..., 2)

_TABLE_SIZE = 4097
_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(5)


@dataclass(frozen=True)
class Frenet:
    """Serret–Frenet errors of a point w.r.t. the target at s (eq. 23): along-track ρ, cross-track ν."""

    rho_m: np.ndarray
    nu_m: np.ndarray


class Path:
    """An arc-length parametrised path built from a parametric curve and its derivatives."""

    def __init__(self, pos: Curve, d1: Curve, d2: Curve, kind: str, breaks: np.ndarray | None = None) -> None:
        self.kind = kind
        self._pos, self._d1, self._d2 = pos, d1, d2
        # τ grid, refined at the given breakpoints (segment joints of waypoint paths) so that
        # no quadrature interval straddles a discontinuity of the curvature
        tau = np.linspace(0.0, 1.0, _TABLE_SIZE)
        if breaks is not None and len(breaks):
            tau = np.unique(np.concatenate([tau, np.asarray(breaks, float)]))
        a, b = tau[:-1], tau[1:]
        half = 0.5 * (b - a)
        nodes = 0.5 * (a + b)[:, None] + half[:, None] * _GAUSS_X[None, :]
        speed = np.linalg.norm(d1(nodes), axis=-1)
        seg = (speed * _GAUSS_W[None, :]).sum(axis=1) * half
        self._tau = tau
        self._s = np.concatenate([[0.0], np.cumsum(seg)])
        self.length_m = float(self._s[-1])
        if not self.length_m > 0:
            raise ValueError("path has zero length")
        self.max_curvature_per_m = float(np.max(np.abs(self.curvature(np.linspace(0, self.length_m, 8193)))))

    # -- evaluation at arc length s ------------------------------------------------------------
    def tau(self, s: np.ndarray | float) -> np.ndarray:
        """Curve parameter τ at arc length s (clamped to the path)."""
        return np.interp(np.clip(s, 0.0, self.length_m), self._s, self._tau)

    def position(self, s: np.ndarray | float) -> np.ndarray:
        """p(s), ``(..., 2)`` metres."""
        return self._pos(self.tau(s))

    def tangent_angle(self, s: np.ndarray | float) -> np.ndarray:
        """ψf(s), radians from North towards East."""
        d = self._d1(self.tau(s))
        return np.arctan2(d[..., 1], d[..., 0])

    def curvature(self, s: np.ndarray | float) -> np.ndarray:
        """cc(s) = dψf/ds = (x'y'' − y'x'') / ‖p'‖³, 1/m."""
        t = self.tau(s)
        d1, d2 = self._d1(t), self._d2(t)
        cross = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
        return cross / np.maximum(np.linalg.norm(d1, axis=-1), 1e-12) ** 3

    def frame(self, s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position ``(..., 2)``, tangent angle, curvature and curve speed ‖dp/dτ‖ at s."""
        t = self.tau(s)
        p, d1, d2 = self._pos(t), self._d1(t), self._d2(t)
        speed = np.maximum(np.linalg.norm(d1, axis=-1), 1e-12)
        cross = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
        return p, np.arctan2(d1[..., 1], d1[..., 0]), cross / speed**3, speed

    def frenet(self, points: np.ndarray, s: np.ndarray | float) -> Frenet:
        """ρ, ν of ``points (..., 2)`` in the Serret–Frenet frame of the target at s (eq. 23)."""
        p = self.position(s)
        psi = self.tangent_angle(s)
        e = points - p
        c, sn = np.cos(psi), np.sin(psi)
        return Frenet(rho_m=e[..., 0] * c + e[..., 1] * sn, nu_m=-e[..., 0] * sn + e[..., 1] * c)

    @functools.cached_property
    def _closest_table(self) -> tuple[np.ndarray, np.ndarray]:
        """The coarse table of :meth:`closest_s`: arc lengths every ≈ 0.5 m and their points
        (made once: an agent looks for its closest point every tick)."""
        grid = np.linspace(0.0, self.length_m, max(int(self.length_m / 0.5), 64) + 1)
        return grid, self.position(grid)  # (K,), (K, 2)

    def closest_s(self, points: np.ndarray) -> np.ndarray:
        """Arc length of the closest path point to each of ``points (..., 2)`` (coarse table, then
        two Newton steps on the along-track error)."""
        grid, gp = self._closest_table
        flat = points.reshape(-1, 2)
        best = np.empty(len(flat))
        for start in range(0, len(flat), 4096):  # bounded memory: (4096, K)
            chunk = flat[start : start + 4096]
            d2 = ((chunk[:, None, :] - gp[None, :, :]) ** 2).sum(-1)
            best[start : start + 4096] = grid[np.argmin(d2, axis=1)]
        s = best
        for _ in range(2):
            f = self.frenet(flat, s)
            k = self.curvature(s)
            s = np.clip(s + f.rho_m / np.maximum(1.0 - k * f.nu_m, 0.2), 0.0, self.length_m)
        return s.reshape(points.shape[:-1])

    def cross_track(self, points: np.ndarray) -> np.ndarray:
        """Signed distance to the closest path point (positive to the right of the tangent), ``(...)``."""
        return self.frenet(points, self.closest_s(points)).nu_m


# ---------------------------------------------------------------------------------------------
# The kinds
# ---------------------------------------------------------------------------------------------
def polynomial(cx: tuple[float, ...], cy: tuple[float, ...]) -> Path:
    """x(τ) = Σ cx_k τ^k, y(τ) = Σ cy_k τ^k, τ ∈ [0, 1] (the paper's 6th-order quasi-sinusoid)."""
    px = np.polynomial.Polynomial(cx)
    py = np.polynomial.Polynomial(cy)
    dx, dy = px.deriv(), py.deriv()
    ddx, ddy = dx.deriv(), dy.deriv()

    def stack(fx: np.polynomial.Polynomial, fy: np.polynomial.Polynomial) -> Curve:
        # domain = window = [−1, 1] (the default): fx(t) is polyval(t, fx.coef) exactly, without
        # the domain map's two array operations per call (the batch evaluates this every tick)
        assert all(np.array_equal(f.domain, f.window) for f in (fx, fy))
        ax, ay = fx.coef, fy.coef
        return lambda t: np.stack([np.polynomial.polynomial.polyval(t, ax), np.polynomial.polynomial.polyval(t, ay)], axis=-1)

    return Path(stack(px, py), stack(dx, dy), stack(ddx, ddy), "polynomial")


def line(start: tuple[float, float], end: tuple[float, float]) -> Path:
    a, b = np.asarray(start, float), np.asarray(end, float)
    d = b - a
    return Path(
        lambda t: a + np.asarray(t)[..., None] * d,
        lambda t: np.broadcast_to(d, np.shape(t) + (2,)).copy(),
        lambda t: np.zeros(np.shape(t) + (2,)),
        "line",
    )


def arc(center: tuple[float, float], radius_m: float, start_rad: float, sweep_rad: float) -> Path:
    """Points c + R (cos φ, sin φ), φ = start + τ·sweep; sweep > 0 is clockwise seen from above."""
    c = np.asarray(center, float)

    def pos(t: np.ndarray) -> np.ndarray:
        ph = start_rad + np.asarray(t) * sweep_rad
        return c + radius_m * np.stack([np.cos(ph), np.sin(ph)], axis=-1)

    def d1(t: np.ndarray) -> np.ndarray:
        ph = start_rad + np.asarray(t) * sweep_rad
        return radius_m * sweep_rad * np.stack([-np.sin(ph), np.cos(ph)], axis=-1)

    def d2(t: np.ndarray) -> np.ndarray:
        ph = start_rad + np.asarray(t) * sweep_rad
        return -radius_m * sweep_rad**2 * np.stack([np.cos(ph), np.sin(ph)], axis=-1)

    return Path(pos, d1, d2, "arc")


def waypoints(points: tuple[tuple[float, float], ...], turn_radius_m: float) -> Path:
    """A polyline whose corners are rounded by arcs of ``turn_radius_m`` tangent to both legs.

    Raises ValueError when a corner's arc does not fit between its neighbours' arcs.
    """
    pts = np.asarray(points, float)
    legs = np.diff(pts, axis=0)
    leg_len = np.linalg.norm(legs, axis=1)
    u = legs / leg_len[:, None]
    # per interior corner: turn angle θ (signed), tangent length r·tan(|θ|/2)
    cross = u[:-1, 0] * u[1:, 1] - u[:-1, 1] * u[1:, 0]
    dot = np.clip((u[:-1] * u[1:]).sum(1), -1, 1)
    theta = np.arctan2(cross, dot)
    if np.any(np.abs(theta) > math.radians(179)):
        raise ValueError("a waypoint path turns back on itself (a corner of ~180°)")
    tlen = turn_radius_m * np.tan(np.abs(theta) / 2)
    room = np.concatenate([[0.0], tlen]) + np.concatenate([tlen, [0.0]])
    if np.any(room > leg_len + 1e-9):
        i = int(np.argmax(room - leg_len))
        raise ValueError(
            f"turn_radius_m {turn_radius_m:g} does not fit: the arcs at the ends of leg {i + 1} need "
            f"{room[i]:.2f} m, the leg is {leg_len[i]:.2f} m"
        )
    # segments as (kind, data, length)
    segs: list[tuple[str, tuple, float]] = []
    cursor = pts[0]
    for i in range(len(legs)):
        end_line = pts[i + 1] - (tlen[i] * u[i] if i < len(tlen) else 0.0)
        seg_len = float(np.linalg.norm(end_line - cursor))
        if seg_len > 1e-9:
            segs.append(("line", (cursor.copy(), u[i].copy()), seg_len))
        if i < len(tlen) and tlen[i] > 0 and turn_radius_m > 0:
            sign = math.copysign(1.0, theta[i])
            normal = sign * np.array([-u[i, 1], u[i, 0]])
            centre = end_line + turn_radius_m * normal
            phi0 = math.atan2(end_line[1] - centre[1], end_line[0] - centre[0])
            sweep = float(theta[i])
            segs.append(("arc", (centre, phi0, sweep), turn_radius_m * abs(sweep)))
            cursor = pts[i + 1] + tlen[i] * u[i + 1]
        else:
            cursor = end_line
    lengths = np.array([s[2] for s in segs])
    total = float(lengths.sum())
    bounds = np.concatenate([[0.0], np.cumsum(lengths) / total])

    def locate(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(t, float)
        k = np.clip(np.searchsorted(bounds, t, side="right") - 1, 0, len(segs) - 1)
        return k, t

    def evaluate(t: np.ndarray, order: int) -> np.ndarray:
        k, t = locate(t)
        out = np.zeros(t.shape + (2,))
        for idx, (kind, data, _seg_len) in enumerate(segs):
            sel = k == idx
            if not np.any(sel):
                continue
            local = (t[sel] - bounds[idx]) * total  # arc length inside the segment
            scale = total  # ds/dτ
            if kind == "line":
                p0, d = data
                if order == 0:
                    out[sel] = p0 + local[:, None] * d
                elif order == 1:
                    out[sel] = scale * d
            else:
                centre, phi0, sweep = data
                sgn = math.copysign(1.0, sweep)
                ph = phi0 + sgn * local / turn_radius_m
                cs = np.stack([np.cos(ph), np.sin(ph)], axis=-1)
                if order == 0:
                    out[sel] = centre + turn_radius_m * cs
                elif order == 1:
                    out[sel] = scale * sgn * np.stack([-np.sin(ph), np.cos(ph)], axis=-1)
                else:
                    out[sel] = -(scale**2) / turn_radius_m * cs
        return out

    return Path(lambda t: evaluate(t, 0), lambda t: evaluate(t, 1), lambda t: evaluate(t, 2), "waypoints", breaks=bounds)


def from_spec(spec: PathSpec, *, origin_m: tuple[float, float] = (0.0, 0.0), course_length_m: float = 1000.0) -> Path:
    """Build the path of a mission. A ``course`` (experiment 1: constant ug, no path following)
    becomes the straight line from ``origin_m`` (the fleet's initial centroid) along the course,
    so that cross-track and progress mean the same for every kind."""
    if spec.kind == "polynomial":
        return polynomial(spec.x, spec.y)
    if spec.kind == "line":
        return line(spec.start_m, spec.end_m)
    if spec.kind == "arc":
        return arc(spec.center_m, spec.radius_m, spec.start_rad, spec.sweep_rad)
    if spec.kind == "waypoints":
        return waypoints(spec.points_m, spec.turn_radius_m)
    if spec.kind == "course":
        o = np.asarray(origin_m, float)
        d = np.array([math.cos(spec.course_rad), math.sin(spec.course_rad)])
        p = line(tuple(o), tuple(o + course_length_m * d))
        p.kind = "course"
        return p
    raise ValueError(f"unknown path kind {spec.kind!r}")


def path_for(mission: Mission) -> Path:
    """The mission's path; a ``course`` starts at the fleet's start centre and is long enough
    (1.5 × the distance at u* over the mission, + 10 m). One function for the simulator, the
    supervisor and every agent, so all three follow the same path."""
    st = mission.start
    origin = tuple(np.mean(st.positions_m, axis=0)) if st.kind == "explicit" else st.center_m
    length = mission.guidance.speed_mps * mission.duration_s * 1.5 + 10.0
    return from_spec(mission.path, origin_m=origin, course_length_m=length)
