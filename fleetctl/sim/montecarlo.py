"""The Monte Carlo of the paper's Table I (§IX-A): collisions per run against the sea state σd.

Protocol (§IX-A): every run tracks the mission's path; at the start of a run a sea current is
drawn, direction U[0, π/2] and intensity |N(0, σd)|, constant for the whole run; during the run
every boat's position is perturbed by N(0, σd) on each axis at every draw (one draw every
``disturbance.noise_period_s``, the choice the paper leaves open: docs/reproduction.md). A
collision is a pair entering d ≤ 2η, counted at every physics step. Per set of runs: mean μc,
standard deviation σc and maximum of the collisions per run, and the share of runs with any.

All the runs of all the sets are one batch dimension B = sets × runs (in chunks of a few
thousand boats, the fastest size) of :func:`fleetctl.sim.batch.simulate`: the same laws and boat as every other run,
no second simulator. It is a sweep over σd with its own protocol: the chunks are the units of
:mod:`fleetctl.sim.sweep`, spread over a process pool (``fleetctl montecarlo``: every core).
Each run's seed depends only on (mission seed, σd, run index), so a row
is the same whichever other sets are computed beside it and however the batch is chunked.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from missionfile import Mission

DEFAULT_SIGMAS: tuple[float, ...] = (0.025, 0.08, 0.14, 0.20, 0.25)  # Table I's five sets
PAPER_RUNS = 1000  # simulations per set in Table I
# Table I of the paper: σd → (μc, σc) collisions per run
PAPER_TABLE1: dict[float, tuple[float, float]] = {
    0.025: (0.0, 0.0),
    0.08: (0.0, 0.0),
    0.14: (0.1370, 0.6298),
    0.20: (2.5990, 2.9204),
    0.25: (8.8600, 6.0326),
}
# at most this many boats per batch.simulate call, B·n. A batch drops its runs as they finish
# (fleetctl.sim.batch), so a fleet that cannot finish the path against a strong current no longer
# holds a whole chunk to duration_s, and bigger batches spread numpy's per-call cost thinner:
# 11.0 s CPU for the table in chunks of 2501 runs against 12.1 s in chunks of 1024
# (docs/benchmarks.md). The chunks are as equal as the workers need (one each, or more)
CHUNK_BOATS = 16384

Progress = Callable[[float], None]  # share of the work done, 0..1


@dataclass(frozen=True)
class Plan:
    """Every run of a Monte Carlo, flattened along one batch axis B."""

    sigma_d: np.ndarray  # (B,) σd of the run's set [m per draw, m/s of current]
    set_index: np.ndarray  # (B,) index into the sigmas
    run_seeds: np.ndarray  # (B,) int64, the run's start and noise
    current_ne_mps: np.ndarray  # (B, 2) the run's sea current, North and East


@dataclass(frozen=True)
class Row:
    """One set of Table I."""

    sigma_d: float
    runs: int
    mean_collisions: float  # μc
    std_collisions: float  # σc (sample standard deviation, ddof = 1)
    max_collisions: int
    share_with_collision: float  # runs with at least one collision / runs
    mean_min_pair_distance_m: float  # the closest approach, averaged over the set's runs
    share_path_done: float  # runs whose fleet finished the path within duration_s

    def as_dict(self) -> dict[str, float | int]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class Table:
    rows: list[Row]
    collisions: np.ndarray  # (sets, runs) collisions of every run
    min_pair_distance_m: np.ndarray  # (sets, runs)
    wall_time_s: float
    chunk_runs: int  # runs per batch.simulate call


def run_seed(mission_seed: int, sigma_d: float, run: int) -> int:
    """The seed of run ``run`` of the set ``sigma_d``: a hash of the three, in [0, 2⁶³)."""
    key = [int(mission_seed), int(round(sigma_d * 1e6)), int(run)]  # σd in µm: exact for any table
    return int(np.random.SeedSequence(key).generate_state(1, np.uint64)[0] >> np.uint64(1))


def draw_current(seed: int, sigma_d: float) -> tuple[float, float]:
    """The run's sea current (North, East) m/s: direction U[0, π/2], intensity |N(0, σd)| (§IX-A).

    Directions are measured from North towards East (docs/conventions.md), which maps the paper's angle from
    its x axis unchanged. Drawn from the run's own generator, so a run alone or in a batch gets
    the same current."""
    rng = np.random.default_rng([seed, 0xC022E7])
    direction = rng.uniform(0.0, math.pi / 2)
    speed = abs(rng.normal(0.0, sigma_d))
    return speed * math.cos(direction), speed * math.sin(direction)


def plan(mission: Mission, sigmas: Sequence[float], runs: int) -> Plan:
    """Seeds and currents of ``runs`` runs for each σd in ``sigmas``; B = len(sigmas) · runs,
    set-major (run r of set k at index k · runs + r)."""
    if runs < 1:
        raise ValueError(f"runs must be >= 1, got {runs}")
    sig = np.repeat(np.asarray(sigmas, float), runs)
    sets = np.repeat(np.arange(len(sigmas)), runs)
    seeds = np.array([run_seed(mission.seed, s, r) for s in sigmas for r in range(runs)], dtype=np.int64)
    current = np.array([draw_current(int(sd), float(s)) for sd, s in zip(seeds, sig)]).reshape(-1, 2)
    return Plan(sigma_d=sig, set_index=sets, run_seeds=seeds, current_ne_mps=current)


def default_chunk(mission: Mission, runs: int | None = None, workers: int = 1) -> int:
    """Runs per batch.simulate call for this fleet size (see CHUNK_BOATS): at most CHUNK_BOATS
    boats, and with ``runs`` in all, equal chunks, as many as a multiple of ``workers``."""
    cap = max(1, CHUNK_BOATS // mission.count)
    if runs is None:
        return cap
    units = max(1, math.ceil(runs / cap))
    units = math.ceil(units / workers) * workers
    return max(1, math.ceil(runs / units))


def simulate_plan(
    mission: Mission, p: Plan, *, chunk_runs: int | None = None, progress: Progress | None = None, workers: int | None = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Collisions ``(B,)``, closest approach ``(B,)`` and done_s ``(B,)`` of every run of a plan:
    Table I as a sweep with its own protocol, in units of ``chunk_runs`` runs
    (:func:`fleetctl.sim.sweep.run_units`) on ``workers`` processes (None: every core)."""
    from .sweep import Unit, run_units

    B = len(p.run_seeds)
    if workers is None:
        from .sweep import default_workers

        workers = default_workers()
    chunk = chunk_runs or default_chunk(mission, B, workers)
    units = [
        Unit(int(p.set_index[lo]), lo, min(lo + chunk, B), mission, p.run_seeds[lo : lo + chunk], "full",
             p.current_ne_mps[lo : lo + chunk], p.sigma_d[lo : lo + chunk], track=False)
        for lo in range(0, B, chunk)
    ]
    done = [0]

    def unit_done(runs: int) -> None:
        done[0] += runs
        if progress is not None:
            progress(done[0] / B)

    collisions = np.zeros(B, dtype=np.int64)
    min_d = np.zeros(B)
    done_s = np.zeros(B)
    for _cell, lo, hi, m, _wall in run_units(units, workers, unit_done):
        collisions[lo:hi], min_d[lo:hi], done_s[lo:hi] = m["collisions"], m["min_pair_distance_m"], m["done_s"]
    if progress is not None:
        progress(1.0)
    return collisions, min_d, done_s


def summarise(sigma_d: float, collisions: np.ndarray, min_d: np.ndarray, done_s: np.ndarray) -> Row:
    """Table I's statistics of one set from its runs' collisions ``(R,)``."""
    c = np.asarray(collisions)
    return Row(
        sigma_d=float(sigma_d),
        runs=int(c.size),
        mean_collisions=float(c.mean()),
        std_collisions=float(c.std(ddof=1)) if c.size > 1 else 0.0,
        max_collisions=int(c.max()),
        share_with_collision=float(np.mean(c > 0)),
        mean_min_pair_distance_m=float(np.mean(min_d)),
        share_path_done=float(np.mean(np.isfinite(done_s))),
    )


def protocol_mission(mission: Mission) -> Mission:
    """The mission as Table I runs it: the current and σd come from the protocol per run, so the
    mission's own current and position σ are cleared (its speed/heading noise stays)."""
    d = replace(mission.disturbance, position_sigma_m=0.0, current=replace(mission.disturbance.current, speed_mps=0.0))
    return replace(mission, disturbance=d)


def run_table(
    mission: Mission,
    sigmas: Sequence[float] = DEFAULT_SIGMAS,
    runs: int = PAPER_RUNS,
    *,
    chunk_runs: int | None = None,
    progress: Progress | None = None,
    workers: int | None = 1,
) -> Table:
    """Table I for ``mission``: ``runs`` runs for each σd, all in one batch axis (chunked), on
    ``workers`` processes (None: every core; the result does not depend on it)."""
    t0 = time.perf_counter()
    if workers is None:
        from .sweep import default_workers

        workers = default_workers()
    m = protocol_mission(mission)
    p = plan(m, sigmas, runs)
    collisions, min_d, done_s = simulate_plan(m, p, chunk_runs=chunk_runs, progress=progress, workers=workers)
    shape = (len(sigmas), runs)
    c, d, done = collisions.reshape(shape), min_d.reshape(shape), done_s.reshape(shape)
    rows = [summarise(s, c[k], d[k], done[k]) for k, s in enumerate(sigmas)]
    return Table(
        rows=rows,
        collisions=c,
        min_pair_distance_m=d,
        wall_time_s=time.perf_counter() - t0,
        chunk_runs=chunk_runs or default_chunk(m, len(p.run_seeds), workers),
    )


def paper_row(sigma_d: float) -> tuple[float, float] | None:
    """The paper's (μc, σc) for this σd, or None if Table I has no such set."""
    for s, v in PAPER_TABLE1.items():
        if abs(s - sigma_d) < 1e-9:
            return v
    return None
