"""Each boat's closed loops as linear state-space models, and the fleet's closed loop with every
boat's own loops in it (docs/formation-safety.md, "The analysis"; mixed fleets).

A loop is y/r = C (sI − A)⁻¹ B, SISO: the along-track velocity answering the commanded speed
(eq. 5: ω0²/(s² + 2σs + ω0²)) and the cross-track one answering the commanded direction (eq. 7:
p³/(s + p)³, v⊥ = u* δψ). Any other loop (an identified boat whose loops are first-order lags,
:func:`first_order`) enters the same way, so the formation's verdict can be asked of the boat as
it is, not only as the mission file writes it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from missionfile import BoatParams

HALF_POWER = 1.0 / math.sqrt(2.0)  # −3 dB


@dataclass(frozen=True, eq=False)
class Loop:
    """ẋ = A x + B r, y = C x: ``a (k, k)``, ``b (k,)``, ``c (k,)``; unit DC gain for a loop that tracks."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray

    @property
    def order(self) -> int:
        return self.a.shape[0]

    def response(self, w_rps: np.ndarray) -> np.ndarray:
        """G(jω), ``w.shape`` complex."""
        w = np.atleast_1d(np.asarray(w_rps, float))
        eye = np.eye(self.order)
        g = np.array([self.c @ np.linalg.solve(1j * wk * eye - self.a, self.b) for wk in w])
        return g.reshape(np.shape(w_rps))

    def bandwidth_rps(self) -> float:
        """The −3 dB frequency: the lowest ω with |G(jω)| < 1/√2 (rad/s), on a log grid refined by bisection."""
        w = np.logspace(-4, 3, 1400)
        mag = np.abs(self.response(w))
        k = int(np.argmax(mag < HALF_POWER))
        if mag[k] >= HALF_POWER:
            return math.inf
        lo, hi = (w[k - 1] if k else 0.0), w[k]
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if abs(self.response(np.array([mid]))[0]) >= HALF_POWER else (lo, mid)
        return 0.5 * (lo + hi)


def speed_loop(boat: BoatParams) -> Loop:
    """Eq. 5: u/u* = ω0²/(s² + 2σs + ω0²), ω0² = σ² + ωn²."""
    sig = boat.speed_loop_sigma_ps
    w0sq = sig**2 + boat.speed_loop_omega_n_rps**2
    return Loop(np.array([[0.0, 1.0], [-w0sq, -2.0 * sig]]), np.array([0.0, w0sq]), np.array([1.0, 0.0]))


def heading_loop(boat: BoatParams) -> Loop:
    """Eq. 7 with a triple pole p: ψ/ψ* = p³/(s + p)³."""
    p = boat.heading_loop_pole_rps
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-p**3, -3.0 * p**2, -3.0 * p]])
    return Loop(a, np.array([0.0, 0.0, p**3]), np.array([1.0, 0.0, 0.0]))


def first_order(rate_ps: float) -> Loop:
    """a/(s + a): a first-order lag with bandwidth a."""
    return Loop(np.array([[-rate_ps]]), np.array([rate_ps]), np.array([1.0]))


def boat_loops(boat: BoatParams) -> tuple[Loop, Loop]:
    """(along-track, cross-track) loops of a boat as the mission file writes it: eqs 5 and 7, or
    a first-order lag where ``speed_loop_lag_ps`` / ``heading_loop_lag_ps`` is set."""
    along = speed_loop(boat) if boat.speed_loop_lag_ps is None else first_order(boat.speed_loop_lag_ps)
    across = heading_loop(boat) if boat.heading_loop_lag_ps is None else first_order(boat.heading_loop_lag_ps)
    return along, across


def fleet_poles(jac: np.ndarray, loops: Sequence[tuple[Loop, Loop]], delay_s: float, course_rad: float) -> np.ndarray:
    """Poles of the formation flying course ``course_rad`` with boat i's own loops ``loops[i]``.

    The closed loop of fleetctl.guidance.formation.closed_loop_poles, each boat with its own
    along- and cross-track loops: per boat its position (2), the command behind a first-order lag
    of ``delay_s`` (the guidance's hold; 2) and its loops' states; the command is ``jac`` (``(2n,
    2n)``, rotated into the course's frame) times the positions. Returns the eigenvalues."""
    n = jac.shape[0] // 2
    c, s_ = math.cos(course_rad), math.sin(course_rad)
    rot = np.kron(np.eye(n), np.array([[c, s_], [-s_, c]]))  # NE → (along, across)
    j = rot @ jac @ rot.T
    X, C = 0, 2 * n
    offsets, at = [], 4 * n
    for along, across in loops:
        offsets.append((at, at + along.order))
        at += along.order + across.order
    a = np.zeros((at, at))
    a[C:C + 2 * n, X:X + 2 * n] = j / delay_s  # the command lag: dc/dt = (J x − c)/T
    a[C:C + 2 * n, C:C + 2 * n] -= np.eye(2 * n) / delay_s
    for i, ((along, across), (oa, oc)) in enumerate(zip(loops, offsets)):
        for loop, o, axis in ((along, oa, 0), (across, oc, 1)):
            k = loop.order
            a[o:o + k, o:o + k] = loop.a
            a[o:o + k, C + 2 * i + axis] = loop.b  # the loop's reference: the command on that axis
            a[X + 2 * i + axis, o:o + k] = loop.c  # the position integrates the loop's output
    return np.linalg.eigvals(a)


def slowest(loops: Sequence[tuple[Loop, Loop]]) -> tuple[int, float]:
    """(index, −3 dB bandwidth rad/s) of the boat whose slower loop is the slowest of the fleet;
    distinct loop pairs are evaluated once."""
    seen: dict[int, float] = {}
    best, bw = 0, math.inf
    for i, pair in enumerate(loops):
        key = id(pair)
        if key not in seen:
            seen[key] = min(pair[0].bandwidth_rps(), pair[1].bandwidth_rps())
        if seen[key] < bw:
            best, bw = i, seen[key]
    return best, bw
