"""Formation safety before sailing: the swarm law's equilibrium, its stiffness against the boat's
loops, and the verdict (docs/formation-safety.md, "The analysis").

Three questions, each answered from the mission alone:

1. **Equilibrium spacing.** Where does the swarm term leave the fleet at rest (relative to the
   common guidance velocity ug)? A gradient flow ẋ_i = us_i(x) (+ uc_i for the lattice law)
   from seeded random starts; the nearest pair's distance and its margin to 2η.
2. **Stiffness against the boat.** Linearised at that equilibrium, the formation's modes decay
   at the rates λ_k, the eigenvalues of −∂u/∂x (2n × 2n, 1/s), if the boats followed their
   commands at once. They do not: each follows the velocity command through its loops,
   ω0²/(s² + 2σs + ω0²) along its track (eq. 5) and, across it, the heading loop p³/(s + p)³
   (eq. 7; v⊥ = u* δψ), behind the guidance's hold (half a period). The closed loop of the
   whole fleet (9 states a boat) is linear: its poles say whether the formation settles.
3. **Verdict**: ``settles`` (every pole in the left half-plane, damping ζ ≥ 0.1), ``lightly
   damped`` (ζ < 0.1), ``limit cycle`` (a pole in the right half-plane: the formation
   oscillates, bounded by the saturation of eq. 14), ``enters 2η`` (the equilibrium itself is
   inside 2η). The limit cycle and entering 2η cannot be safe.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from missionfile import BoatParams, Mission, SwarmParams
from missionfile.start import random_disc

from .boat_loops import Loop, boat_loops, fleet_poles, slowest
from .swarm import cohesion_velocity, nearest_and_slide_stop_m, pairwise, swarm_velocity

LIGHT_DAMPING = 0.1  # ζ below which a mode rings for many periods (≈ 70 % overshoot)
UNSTABLE_PS = 1e-3  # a pole this far right grows (slower ones are the free modes' rounding)


@dataclass(frozen=True)
class FormationCheck:
    count: int
    law: str
    spacing_min_m: float  # the nearest pair at equilibrium (min over the seeded starts)
    spacing_margin_m: float  # spacing_min_m − 2η
    stiffness_max_ps: float  # the fastest formation mode λ_max of −∂u/∂x [1/s]
    growth_ps: float  # the closed loop's rightmost pole (real part, 1/s): > 0 unstable
    damping: float  # the least damping ratio ζ of its oscillatory poles
    boat_bandwidth_rps: float  # the slower loop's −3 dB frequency
    delay_s: float
    verdict: str  # settles | lightly damped | limit cycle | enters 2η
    slowest_boat: int = 1  # id of the boat whose slower loop is the fleet's slowest (boat_bandwidth_rps is its)

    @property
    def safe(self) -> bool:
        return self.verdict in ("settles", "lightly damped")


def formation_velocity(positions_m: np.ndarray, p: SwarmParams) -> np.ndarray:
    """The swarm part of the law at rest relative to ug, ``(..., n, 2)`` m/s: us (eq. 14) and, for
    the lattice law, the cohesion uc (eq. L2) about the fleet's centroid."""
    u = swarm_velocity(positions_m, p)
    if p.law == "lattice":
        n = positions_m.shape[-2]
        count = np.full(positions_m.shape[:-2], n)
        nearest, stop = nearest_and_slide_stop_m(positions_m, p)
        u = u + cohesion_velocity(positions_m, positions_m.mean(-2), count, p, nearest, u, stop)
    return u


SHAPE_WINDOW_STEPS = 250  # steps between two looks at the formation's shape (50 s of flow for the lattice law)


def equilibrium(starts_m: np.ndarray, p: SwarmParams, *, max_steps: int = 20000, tol_mps: float = 1e-4,
                up_to_rotation: bool = False) -> np.ndarray:
    """Gradient flow of :func:`formation_velocity` from ``starts_m (B, n, 2)`` until every
    formation is at rest (or ``max_steps``); ``(B, n, 2)``. The step keeps dt·λ ≤ 0.1 for the
    law's stiffness (paper: up to ≈ 40 1/s; lattice: ≤ 0.5 1/s).

    At rest: every boat moves slower than ``tol_mps``, or the formation relative to its centroid
    (``up_to_rotation``: every pair's distance) changed by less than ``tol_mps`` times the time
    over the last SHAPE_WINDOW_STEPS. The second is a rest too: the law's switches (a boat's
    nearest neighbour, the dead band's edge, eq. L2''s cap) can leave a formation chattering a
    few millimetres about its rest or drifting as a whole at a centimetre a second for as long as
    it is flown, and a chain that does not gather turns about its middle — while what the checks
    read of it (spacings, radius, connectivity; the Jacobian there, for which the rotation
    counts) no longer changes."""
    dt_s = 0.2 if p.law == "lattice" else 0.01
    x = np.array(starts_m, float)

    def shape(x: np.ndarray) -> np.ndarray:
        if up_to_rotation:
            return np.linalg.norm(x[..., :, None, :] - x[..., None, :, :], axis=-1)
        return x - x.mean(-2, keepdims=True)

    last = shape(x)
    for k in range(1, max_steps + 1):
        u = formation_velocity(x, p)
        x = x + u * dt_s  # explicit Euler; dt·stiffness ≪ 1 for either law at its spacing
        if np.max(np.abs(u)) < tol_mps:
            break
        if k % SHAPE_WINDOW_STEPS == 0:
            now = shape(x)
            if np.max(np.abs(now - last)) < tol_mps * SHAPE_WINDOW_STEPS * dt_s:
                break
            last = now
    return x


def loop_response(boat: BoatParams, w_rps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """G(jω) of the along-track (speed loop, eq. 5) and cross-track (heading loop, eq. 7)
    responses to a velocity command, each ``w.shape`` complex."""
    s = 1j * np.asarray(w_rps, float)
    sig = boat.speed_loop_sigma_ps
    w0sq = sig**2 + boat.speed_loop_omega_n_rps**2
    g_u = w0sq / (s * s + 2 * sig * s + w0sq)
    pole = boat.heading_loop_pole_rps
    g_psi = pole**3 / (s + pole) ** 3
    return g_u, g_psi


def bandwidth_rps(boat: BoatParams) -> float:
    """The slower loop's −3 dB frequency (rad/s)."""
    w = np.logspace(-3, 3, 4000)
    g_u, g_psi = loop_response(boat, w)
    worst = np.minimum(np.abs(g_u), np.abs(g_psi))
    return float(w[np.argmax(worst < 1 / math.sqrt(2))])


def random_starts(count: int, p: SwarmParams, runs: int, seed: int) -> np.ndarray:
    """``runs`` seeded random starts ``(runs, n, 2)``: a disc scaled with √n, boats ≥ 2η + 1 m
    apart (the gradient flow then finds the equilibrium the fleet would find)."""
    rng = np.random.default_rng([seed, 0xF0A7])
    radius = p.d_eq_m * (0.9 * math.sqrt(count) + 1.0)
    return np.stack([random_disc(rng, count, radius, 2 * p.eta_m + 1.0) for _ in range(runs)])


def jacobian(x_m: np.ndarray, p: SwarmParams, h_m: float = 1e-4) -> np.ndarray:
    """∂u/∂x of :func:`formation_velocity` at positions ``(n, 2)``, ``(2n, 2n)`` (central differences)."""
    n = x_m.shape[0]
    flat = x_m.reshape(-1)
    cols = []
    for k in range(2 * n):
        e = np.zeros(2 * n)
        e[k] = h_m
        up = formation_velocity((flat + e).reshape(n, 2), p)
        dn = formation_velocity((flat - e).reshape(n, 2), p)
        cols.append((up - dn).reshape(-1) / (2 * h_m))
    return np.stack(cols, axis=1)


def closed_loop_poles(jac: np.ndarray, boat: BoatParams, delay_s: float, course_rad: float) -> np.ndarray:
    """Poles of the formation flying course ``course_rad`` with its boats' loops in the loop.

    Per boat, in the frame of the course: position (2), the command behind a first-order lag of
    ``delay_s`` (the guidance's hold; 2), the speed loop of eq. 5 on the along-track velocity
    (2 states) and the heading loop of eq. 7 on the cross-track one (v⊥ = u* δψ, a triple pole:
    3 states). The command is ``jac`` (rotated into that frame) times the positions.
    Returns the ``9n`` eigenvalues."""
    n = jac.shape[0] // 2
    c, s_ = math.cos(course_rad), math.sin(course_rad)
    rot = np.kron(np.eye(n), np.array([[c, s_], [-s_, c]]))  # NE → (along, across)
    j = rot @ jac @ rot.T
    sig = boat.speed_loop_sigma_ps
    w0sq = sig**2 + boat.speed_loop_omega_n_rps**2
    pole = boat.heading_loop_pole_rps
    # state: [x (2n) | cmd (2n) | va, va' (2n) | vc, vc', vc'' (3n)]
    size = 9 * n
    a = np.zeros((size, size))
    X, C, VA, VC = 0, 2 * n, 4 * n, 6 * n
    idx = np.arange(n)
    a[X + 2 * idx, VA + 2 * idx] = 1.0  # along-track position from the speed loop's output
    a[X + 2 * idx + 1, VC + 3 * idx] = 1.0  # cross-track position from the heading loop's
    a[C:C + 2 * n, X:X + 2 * n] = j / delay_s  # the command lag: dc/dt = (J x − c)/T
    a[C:C + 2 * n, C:C + 2 * n] -= np.eye(2 * n) / delay_s
    # eq. 5: va'' = ω0² (c_along − va) − 2σ va'
    a[VA + 2 * idx, VA + 2 * idx + 1] = 1.0
    a[VA + 2 * idx + 1, C + 2 * idx] = w0sq
    a[VA + 2 * idx + 1, VA + 2 * idx] = -w0sq
    a[VA + 2 * idx + 1, VA + 2 * idx + 1] = -2 * sig
    # eq. 7: the third derivative of vc = p^3 (c_across − vc) − 3p^2 vc'' − 3p vc'
    a[VC + 3 * idx, VC + 3 * idx + 1] = 1.0
    a[VC + 3 * idx + 1, VC + 3 * idx + 2] = 1.0
    a[VC + 3 * idx + 2, C + 2 * idx + 1] = pole**3
    a[VC + 3 * idx + 2, VC + 3 * idx] = -pole**3
    a[VC + 3 * idx + 2, VC + 3 * idx + 1] = -3 * pole**2
    a[VC + 3 * idx + 2, VC + 3 * idx + 2] = -3 * pole
    return np.linalg.eigvals(a)


def check_formation(mission: Mission, *, runs: int = 4, courses: int = 4, loops: Sequence[tuple[Loop, Loop]] | None = None) -> FormationCheck:
    """The three answers of the module doc for the mission's fleet size, law and boats: the
    equilibrium from ``runs`` seeded starts, the closed loop at ``courses`` headings (the
    formation is not isotropic), the worst pole of all. Each boat flies its own loops (its
    ``vehicles[].boat`` or ``vehicle``; ``loops``: boat i's (along, across) loops instead, e.g. a
    boat's true response); the slowest boat is named."""
    p, n = mission.swarm, mission.count
    delay = 0.5 / mission.guidance.rate_hz  # zero-order hold: half a period (ticks follow positions)
    if loops is None:
        distinct: dict[BoatParams, tuple[Loop, Loop]] = {}
        loops = [distinct.setdefault(b, boat_loops(b)) for b in (mission.boat(i) for i in range(1, n + 1))]
    slow, bw = slowest(loops)
    if n < 2:
        return FormationCheck(n, p.law, math.inf, math.inf, 0.0, -math.inf, 1.0, bw, delay, "settles", slow + 1)
    eq = equilibrium(random_starts(n, p, runs, mission.seed), p)
    _, d = pairwise(eq)
    d = d + np.where(np.eye(n, dtype=bool), np.inf, 0.0)
    spacing = float(d.min())
    lam, worst, zeta = 0.0, -math.inf, 1.0
    for x in eq:
        jac = jacobian(x, p)
        lam = max(lam, float(np.linalg.eigvals(-jac).real.max()))
        for th in np.arange(courses) * math.pi / courses:
            poles = fleet_poles(jac, loops, delay, float(th))  # each boat's own loops (boat_loops.py)
            # the formation's free modes (translation, rotation: λ = 0) sit at 0: not a fault
            moving = poles[np.abs(poles) > 1e-6]
            worst = max(worst, float(moving.real.max()))
            osc = moving[np.abs(moving.imag) > 1e-9]
            if len(osc):
                zeta = min(zeta, float(np.min(-osc.real / np.abs(osc))))
    if spacing <= 2 * p.eta_m:
        verdict = "enters 2η"
    elif worst > UNSTABLE_PS:
        verdict = "limit cycle"
    elif zeta < LIGHT_DAMPING:
        verdict = "lightly damped"
    else:
        verdict = "settles"
    return FormationCheck(n, p.law, spacing, spacing - 2 * p.eta_m, lam, worst, zeta, bw, delay, verdict, slow + 1)
