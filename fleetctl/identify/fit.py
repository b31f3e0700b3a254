"""The closed loops of a boat from its logs: eq. 5's σ, ωn, eq. 7's pole, the speed and turn-rate
limits, each fit judged on segments it did not see (docs/identification.md).

1. **Steered segments**: where setpoints arrive at least every ``GAP_S`` (a companion computer
   steering the boat), on a uniform grid of ``DT_S``; the reference is each setpoint held until
   the next (as the autopilot holds it), the measurement interpolated.
2. **Excitation**: refused, with the reason, when the steered time is short or a setpoint never
   moved enough for its loop to show its dynamics (:data:`MIN_SPEED_STEP_MPS`, :data:`MIN_HEADING_STEP_RAD`).
3. **Fit**: the segments are cut into chunks of about ``CHUNK_S``; every other chunk fits, the
   rest are held out. The model is the closed loop the mission file can write (eq. 5:
   ω0²/(s² + 2σs + ω0²), ω0² = σ² + ωn²; eq. 7: p³/(s + p)³), simulated from each chunk's measured
   initial state (scipy.signal.lsim) and fitted by output error with scipy.optimize.least_squares.
4. **Judgement**: variance accounted for (VAF = 1 − var(residual)/var(measured)) and the residual
   RMS on the held-out chunks, each parameter's standard error, each loop's −3 dB bandwidth.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import optimize, signal

from fleetctl.guidance.boat_loops import Loop, first_order, heading_loop, speed_loop
from missionfile import BoatParams

from .logs import FlightLog, Series

__all__ = ["Identification", "IdentifyError", "identify", "steered_segments"]

# the grid: half GLOBAL_POSITION_INT's usual 0.1 s, so a setpoint is held from within 0.05 s of
# its arrival (a lag here is a bias: 0.05 s of it moved ωn by −12 % on the emulator's log; with
# 0.05 s the fit's residual was a third of that at 0.1 s, docs/identification.md)
DT_S = 0.05
GAP_S = 1.0  # a setpoint gap longer than this ends a steered segment (Rover's GUID_TIMEOUT is 3 s)
MIN_SEGMENT_S = 5.0  # shorter steered stretches are dropped
MIN_STEERED_S = 30.0  # less steered time in all than this: refused
CHUNK_S = 20.0  # the fit / held-out chunks
MIN_SPEED_STEP_MPS = 0.15  # the speed setpoint must move at least this much within a chunk somewhere
MIN_HEADING_STEP_RAD = math.radians(10.0)  # and the heading setpoint this much
SATURATION_MARGIN = 0.05  # a setpoint this far above what the boat reaches, held, marks a limit reached (fraction)


class IdentifyError(ValueError):
    """A log that cannot be identified from, and why (one line)."""


@dataclass(frozen=True)
class LoopFit:
    """One loop's fit: parameters with standard errors, and how well it predicts."""

    params: dict[str, float]
    stderr: dict[str, float]
    vaf_fit: float  # on the fitting chunks, 0..1
    vaf_held_out: float  # on the held-out chunks, 0..1
    rms_fit: float  # residual RMS (m/s or rad)
    rms_held_out: float
    bandwidth_rad_s: float  # −3 dB of the fitted loop
    chunks_fit: int
    chunks_held_out: int
    form: str = ""  # "eq. 5", "eq. 7" or "first-order lag": the structure that predicted the held-out chunks best
    rejected: str = ""  # the other structure tried, and its held-out VAF


@dataclass(frozen=True)
class Identification:
    speed: LoopFit  # σ [1/s], ωn [rad/s]
    heading: LoopFit  # pole [rad/s]
    max_speed_mps: float
    max_speed_reached: bool  # False: the boat tracked every speed asked (a lower bound)
    max_turn_rate_rps: float
    max_turn_rate_reached: bool  # False: the largest turn rate seen (a lower bound)
    steered_s: float
    segments: int
    sources: tuple[str, ...]
    notes: tuple[str, ...] = field(default=())

    def vehicle(self, base: BoatParams | None = None) -> dict[str, float | str]:
        """The mission file's ``vehicle:`` block: the loops as transfer functions (what was
        identified: eqs 5, 7 or first-order lags), the speed limit, and the yaw-moment limit that
        gives the turn-rate limit on ``base``'s yaw drag (BoatParams.max_yaw_rate_rps)."""
        b = base or BoatParams()
        r = self.max_turn_rate_rps
        moment = -b.yaw_linear_drag_nmsprad * r - b.yaw_quadratic_drag_nms2prad2 * r * r  # eq. 3 at rest: N = −k_r r − k_r|r| r²
        out: dict[str, float | str] = {"model": "transfer_function"}
        for key, value in {**self.speed.params, **self.heading.params}.items():
            out[_BLOCK_KEYS[key]] = round(value, 4)
        out["max_speed_mps"] = round(self.max_speed_mps, 3)
        out["max_yaw_moment_nm"] = round(moment, 2)
        return out


_BLOCK_KEYS = {"sigma_ps": "speed_loop_sigma_ps", "omega_n_rps": "speed_loop_omega_n_rps", "pole_rps": "heading_loop_pole_rps",
               "speed_lag_ps": "speed_loop_lag_ps", "heading_lag_ps": "heading_loop_lag_ps"}


@dataclass(frozen=True)
class _Segment:
    """One steered segment on the grid: reference and measurement, and each sample's chunk."""

    t: np.ndarray  # (k,) s from the segment's start
    u_ref: np.ndarray
    u: np.ndarray
    psi_ref: np.ndarray  # unwrapped, on the boat's turn at the start
    psi: np.ndarray  # unwrapped
    chunk: np.ndarray  # (k,) int: the chunk (numbered over every segment of every log)


def steered_segments(log: FlightLog, gap_s: float = GAP_S, min_s: float = MIN_SEGMENT_S) -> list[tuple[float, float]]:
    """(start, end) times where setpoints came at least every ``gap_s`` and the boat was measured."""
    t = np.union1d(log.speed_ref.t_s, log.heading_ref.t_s)
    if len(t) < 2:
        return []
    breaks = np.flatnonzero(np.diff(t) > gap_s)
    starts, ends = np.r_[t[0], t[breaks + 1]], np.r_[t[breaks], t[-1]]
    lo = max(log.speed.t_s[0], log.heading.t_s[0])
    hi = min(log.speed.t_s[-1], log.heading.t_s[-1])
    out = []
    for a, b in zip(np.maximum(starts, lo), np.minimum(ends + gap_s, hi)):
        if b - a >= min_s:
            out.append((float(a), float(b)))
    return out


def _hold(s: Series, t: np.ndarray) -> np.ndarray:
    """Zero-order hold of ``s`` at ``t`` (the last sample at or before each t; the first before it)."""
    i = np.clip(np.searchsorted(s.t_s, t, side="right") - 1, 0, len(s) - 1)
    return s.value[i]


def _segments(logs: Sequence[FlightLog], chunk_s: float) -> tuple[list[_Segment], float, int]:
    """The steered segments of every log on the grid, cut into chunks of about ``chunk_s``;
    also the steered time and the number of chunks."""
    out, steered, chunks = [], 0.0, 0
    for log in logs:
        if not len(log.speed_ref) or not len(log.heading_ref):
            continue
        psi_all = np.unwrap(log.heading.value)
        for a, b in steered_segments(log):
            t = np.arange(a, b, DT_S)
            if len(t) < 20:
                continue
            steered += b - a
            pieces = max(1, int(round((b - a) / chunk_s)))
            chunk = chunks + np.minimum(((t - a) / (b - a) * pieces).astype(int), pieces - 1)
            chunks += pieces
            psi = np.interp(t, log.heading.t_s, psi_all)
            ref = np.unwrap(_hold(log.heading_ref, t))
            ref += 2 * math.pi * np.round((psi[0] - ref[0]) / (2 * math.pi))  # the same turn as the boat
            out.append(_Segment(t - a, _hold(log.speed_ref, t), np.interp(t, log.speed.t_s, log.speed.value), ref, psi, chunk))
    return out, steered, chunks


def _simulate(loop: Loop, seg: _Segment, which: str, u_cap: float) -> np.ndarray:
    """The loop's output over the whole segment from the boat's state at its start (at rest or
    steady: derivatives 0), driven by the held setpoints: a free run, nothing measured fed back."""
    ref, y = (np.minimum(seg.u_ref, u_cap), seg.u) if which == "speed" else (seg.psi_ref, seg.psi)
    x0 = np.zeros(loop.order)
    x0[0] = y[0]
    sys = (loop.a, loop.b[:, None], loop.c[None, :], np.zeros((1, 1)))
    _, out, _ = signal.lsim(sys, ref, seg.t, X0=x0)
    return np.asarray(out).reshape(-1) - y


def _speed_boat(x: np.ndarray) -> BoatParams:
    return BoatParams(speed_loop_sigma_ps=float(x[0]), speed_loop_omega_n_rps=float(x[1]))


def _heading_boat(x: np.ndarray) -> BoatParams:
    return BoatParams(heading_loop_pole_rps=float(x[0]))


def _lag(x: np.ndarray) -> float:
    return float(x[0])


# each loop's candidate structures: (make parameters, the Loop of them)
_LOOPS: dict[str, tuple[Callable[..., Any], Callable[..., Any]]] = {
    "speed": (_speed_boat, speed_loop), "heading": (_heading_boat, heading_loop), "lag": (_lag, first_order),
}


def _residuals(x: np.ndarray, which: str, segs: list[_Segment], chunks: set[int], u_cap: float,
               form: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Residuals (simulated − measured) on the samples of ``chunks``, and the measured there;
    ``form``: the structure (default: eq. 5 for speed, eq. 7 for heading; "lag")."""
    make, loop_of = _LOOPS[form or which]
    loop = loop_of(make(x))
    res, ys = [], []
    for seg in segs:
        sel = np.isin(seg.chunk, list(chunks))
        if sel.any():
            res.append(_simulate(loop, seg, which, u_cap)[sel])
            ys.append((seg.u if which == "speed" else seg.psi)[sel])
    return np.concatenate(res), np.concatenate(ys)


def _vaf(res: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    var = float(np.var(y))
    return (1.0 - float(np.var(res)) / var if var > 0 else 0.0), float(np.sqrt(np.mean(res**2)))


def _fit_form(which: str, form: str | None, x0: list[float], lo: list[float], hi: list[float], names: list[str],
              segs: list[_Segment], fit: set[int], held: set[int], u_cap: float) -> LoopFit:
    r = optimize.least_squares(lambda x: _residuals(x, which, segs, fit, u_cap, form)[0], x0, bounds=(lo, hi), x_scale="jac")
    dof = max(1, len(r.fun) - len(r.x))
    try:  # standard errors from the Jacobian at the optimum: cov ≈ s² (JᵀJ)⁻¹ (white residuals assumed)
        cov = np.linalg.inv(r.jac.T @ r.jac) * float(r.fun @ r.fun) / dof
        se = np.sqrt(np.abs(np.diag(cov)))
    except np.linalg.LinAlgError:
        se = np.full(len(r.x), math.inf)
    vaf_fit, rms_fit = _vaf(*_residuals(r.x, which, segs, fit, u_cap, form))
    vaf_held, rms_held = _vaf(*_residuals(r.x, which, segs, held, u_cap, form)) if held else (math.nan, math.nan)
    make, loop_of = _LOOPS[form or which]
    name = "first-order lag" if form == "lag" else ("eq. 5" if which == "speed" else "eq. 7")
    return LoopFit(dict(zip(names, map(float, r.x))), dict(zip(names, map(float, se))), vaf_fit, vaf_held, rms_fit, rms_held,
                   loop_of(make(r.x)).bandwidth_rps(), len(fit), len(held), name)


def _fit(which: str, x0: list[float], lo: list[float], hi: list[float], names: list[str], segs: list[_Segment],
         fit: set[int], held: set[int], u_cap: float) -> LoopFit:
    """The loop's eq. 5 / eq. 7 form and a first-order lag a/(s + a), each fitted; the one that
    predicts the held-out chunks better (the fitting ones when nothing is held out) is kept."""
    paper = _fit_form(which, None, x0, lo, hi, names, segs, fit, held, u_cap)
    lag = _fit_form(which, "lag", [x0[0]], [lo[0]], [hi[0]], [f"{which}_lag_ps"], segs, fit, held, u_cap)
    score = (lambda f: f.vaf_held_out) if held else (lambda f: f.vaf_fit)
    best, other = (lag, paper) if score(lag) > score(paper) else (paper, lag)
    return dataclasses.replace(best, rejected=f"{other.form}: held-out VAF {100 * score(other):.1f} %")


def _move(ref: np.ndarray, y: np.ndarray) -> float:
    """How far a chunk asks its loop to move: the setpoint's own range, or its distance from
    the boat at the chunk's start (a step from rest)."""
    return max(float(np.ptp(ref)), abs(float(ref[0] - y[0])))


def _moves(segs: list[_Segment], which: str) -> dict[int, float]:
    """Each chunk's :func:`_move` for the loop ``which``."""
    out = {}
    for seg in segs:
        ref, y = (seg.u_ref, seg.u) if which == "speed" else (seg.psi_ref, seg.psi)
        for c in np.unique(seg.chunk):
            sel = seg.chunk == c
            out[int(c)] = _move(ref[sel], y[sel])
    return out


def _split(moves: dict[int, float], step: float) -> tuple[set[int], set[int]]:
    """Fit and held-out chunks, alternating among those that excite the loop (only a chunk whose
    setpoint moved says anything about its dynamics); every chunk when fewer than two do."""
    moved = sorted(c for c, m in moves.items() if m >= step) or sorted(moves)
    if len(moved) < 2:
        return set(moved), set()
    return set(moved[0::2]), set(moved[1::2])


def _speed_limit(segs: list[_Segment]) -> tuple[float, bool]:
    """The top of the speed the boat reached (98th percentile), and whether it fell short of a
    setpoint held above it (the limit reached) or tracked every one (a lower bound)."""
    u = np.concatenate([s.u for s in segs])
    ref = np.concatenate([s.u_ref for s in segs])
    top = float(np.percentile(u, 98))
    reached = float(np.mean(ref > top * (1 + SATURATION_MARGIN))) > 0.05  # held above it > 5 % of the time
    return (top if reached else max(top, float(ref.max()))), bool(reached)


def _turn_rates(segs: list[_Segment], loop: Loop | None) -> np.ndarray:
    """|ψ̇| measured, or as the fitted linear heading ``loop`` would turn."""
    out = []
    for seg in segs:
        psi = seg.psi if loop is None else _simulate(loop, seg, "heading", math.inf) + seg.psi
        out.append(np.abs(np.gradient(psi, DT_S)))
    return np.concatenate(out)


def identify(logs: Sequence[FlightLog], *, chunk_s: float = CHUNK_S) -> Identification:
    """Fit the boat's loops from ``logs`` (module doc); IdentifyError when there is too little to fit."""
    segs, steered, nchunks = _segments(logs, chunk_s)
    names = ", ".join(sorted({log.source for log in logs}))
    if steered < MIN_STEERED_S or nchunks < 2:
        raise IdentifyError(f"{names}: only {steered:.1f} s steered by setpoints in {len(segs)} segment(s); "
                            f"need at least {MIN_STEERED_S:g} s (fly `fleetctl identify --plan`)")
    moves = {"speed": _moves(segs, "speed"), "heading": _moves(segs, "heading")}
    du, dpsi = max(moves["speed"].values()), max(moves["heading"].values())
    if du < MIN_SPEED_STEP_MPS:
        raise IdentifyError(f"{names}: too little excitation of the speed loop: the speed setpoint never moved more than "
                            f"{du:.3f} m/s within {chunk_s:g} s (need {MIN_SPEED_STEP_MPS:g}: fly speed steps, `fleetctl identify --plan`)")
    if dpsi < MIN_HEADING_STEP_RAD:
        raise IdentifyError(f"{names}: too little excitation of the heading loop: the heading setpoint never moved more than "
                            f"{math.degrees(dpsi):.1f}° within {chunk_s:g} s (need {math.degrees(MIN_HEADING_STEP_RAD):g}°: fly a zig-zag, "
                            f"`fleetctl identify --plan`)")
    u_max, u_reached = _speed_limit(segs)
    notes = []
    fits = {}
    for which, x0, lo, hi, names_, step in (
        ("speed", [1.0, 0.5], [1e-3, 0.0], [20.0, 20.0], ["sigma_ps", "omega_n_rps"], MIN_SPEED_STEP_MPS),
        ("heading", [1.0], [1e-3], [20.0], ["pole_rps"], MIN_HEADING_STEP_RAD),
    ):
        fit, held = _split(moves[which], step)
        if not held:
            notes.append(f"{which}: only one chunk excites it, nothing held out: fly more steps (fleetctl identify --plan)")
        fits[which] = _fit(which, x0, lo, hi, names_, segs, fit, held, u_max)
        if held and fits[which].vaf_held_out < 0.8:
            notes.append(f"{which}: held-out VAF {100 * fits[which].vaf_held_out:.0f} % < 80 %: a poor fit (docs/identification.md)")
    rates = _turn_rates(segs, None)
    r_max = float(np.percentile(rates, 99))
    # the rate limit is reached where the linear loop would have turned faster than the boat did
    h = fits["heading"]
    linear = first_order(h.params["heading_lag_ps"]) if "heading_lag_ps" in h.params else heading_loop(_heading_boat(np.array([h.params["pole_rps"]])))
    r_reached = float(np.percentile(_turn_rates(segs, linear), 99)) > 1.2 * r_max
    return Identification(fits["speed"], fits["heading"], u_max, u_reached, r_max, bool(r_reached), steered, len(segs),
                          tuple(sorted({log.source for log in logs})), tuple(notes))
