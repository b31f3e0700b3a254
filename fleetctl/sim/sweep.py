"""Monte Carlo sweeps over any mission key (`fleetctl sweep`, docs/link-degradation.md).

    fleetctl sweep M.yaml --set network.dropout=0,0.3,0.5 --set network.latency_ms=0,150 --runs 1000 --out DIR

A sweep is a grid of **cells**, the cartesian product of every ``--set KEY=V1,V2,...``; KEY is
a dotted path into the mission's YAML mapping (``network.dropout``, ``fleet.count``,
``swarm.k_mps``, ``disturbance.current.speed_mps``, ``network.partitions[0].to_s``), each value
read as YAML. Every cell is a mission file of its own, validated by the one parser
(:func:`missionfile.parse_mission`), so a bad value is a one-line ``FILE: key: what`` error
before anything runs. A cell flies N runs with the seeds of runs 0..N−1 of its mission
(the same seeds in every cell: common random numbers, so cells differ by the swept key and not
by their draws), in one batch dimension of :func:`fleetctl.sim.batch.simulate`, own views or
full information as ``information`` says (default ``auto``: own views when the network loses or
delays anything).

Work is split into **units** of at most ``chunk_runs`` runs of one cell (a fixed size, so the
result never depends on the number of workers) and the units go to a process pool of every
local core by default, or to a Dask distributed cluster (``--scheduler tcp://HOST:PORT``,
the optional extra ``distributed``: :func:`run_units_dask`). Table I is a sweep with its own protocol (per-run current and σd,
:mod:`fleetctl.sim.montecarlo`), through the same units and pool.

Per run: collisions (pair entries into 2η, every physics step), closest approach, whether and
when the path was done, the centroid's cross-track RMS over the run's second half, the
convergence time (|cross-track| < 1 m from then to the end) and, with own views, the share of
state messages delivered. Per cell: each metric's mean with a 95 % confidence interval (normal
approximation, mean ± 1.96 s/√N; Wilson's interval for shares).
"""

from __future__ import annotations

import copy
import itertools
import math
import multiprocessing
import os
import re
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import yaml

from comms.degradation import passes_all
from fleetctl.evaluation.metrics import CONVERGED_M
from fleetctl.validate import check_mission
from missionfile import ConfigError, Mission, parse_mission

from .batch import resolve_information, run_seeds_for, simulate

CHUNK_BOATS = 4096  # boats per unit of work (runs × n), as the Monte Carlo's chunks
Z95 = 1.959963984540054  # two-sided 95 % quantile of N(0, 1)


# --------------------------------------------------------------------------------------------
# The grid
# --------------------------------------------------------------------------------------------
def split_values(text: str) -> list[str]:
    """``"0,0.3,[1,2]"`` → ``["0", "0.3", "[1,2]"]``: commas inside brackets or braces stay."""
    out, depth, cur = [], 0, ""
    for ch in text:
        if ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        if ch == "," and depth == 0:
            out.append(cur)
            cur = ""
        else:
            cur += ch
    out.append(cur)
    return [v.strip() for v in out]


def parse_set(arg: str) -> tuple[str, list[Any]]:
    """``KEY=V1,V2,...`` → (KEY, [values read as YAML]). Raises ValueError with what is wrong."""
    if "=" not in arg:
        raise ValueError(f"expected KEY=V1,V2,... got {arg!r}")
    key, _, vals = arg.partition("=")
    key = key.strip()
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*(\[\d+\])*(\.[A-Za-z_][A-Za-z0-9_]*(\[\d+\])*)*", key):
        raise ValueError(f"{key!r} is not a dotted key path (like network.dropout or network.partitions[0].to_s)")
    texts = split_values(vals)
    if any(t == "" for t in texts):
        raise ValueError(f"{key}: empty value in {vals!r}")
    try:
        values = [yaml.safe_load(t) for t in texts]
    except yaml.YAMLError as exc:
        raise ValueError(f"{key}: unreadable value: {str(exc).splitlines()[0]}") from None
    if len({yaml.safe_dump(v) for v in values}) != len(values):
        raise ValueError(f"{key}: values must be distinct, got {vals!r}")
    return key, values


_PART = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)")


def set_key(raw: dict, dotted: str, value: Any) -> None:
    """Set ``dotted`` (``a.b[0].c``) in the YAML mapping ``raw`` in place; missing mappings on
    the way are created (so ``network.dropout`` works on a mission without ``network:``), a
    missing list item is an error (ValueError)."""
    parts = dotted.split(".")
    node: Any = raw
    for depth, part in enumerate(parts):
        name, idx = _PART.fullmatch(part).groups()  # type: ignore[union-attr]
        indices = [int(i) for i in re.findall(r"\d+", idx)]
        last = depth == len(parts) - 1
        if not isinstance(node, dict):
            raise ValueError(f"{'.'.join(parts[:depth])} is not a mapping")
        if last and not indices:
            node[name] = value
            return
        if name not in node or node[name] is None:
            if indices:
                raise ValueError(f"{'.'.join(parts[:depth + 1])}: no such list in the mission")
            node[name] = {}
        node = node[name]
        for k, i in enumerate(indices):
            if not isinstance(node, list) or i >= len(node):
                raise ValueError(f"{'.'.join(parts[:depth])}{'.' if depth else ''}{name}{''.join(f'[{j}]' for j in indices[:k + 1])}: no such item")
            if last and k == len(indices) - 1:
                node[i] = value
                return
            node = node[i]


@dataclass(frozen=True)
class Cell:
    """One point of the grid: the swept keys' values and the mission they make."""

    values: dict[str, Any]
    mission: Mission


def grid(raw: dict, file: str, sets: Sequence[tuple[str, list[Any]]], *, seed: int | None = None) -> list[Cell]:
    """Every cell of the sweep, each validated by the mission parser (ConfigError names the
    file and the key). ``raw``: the mission file's YAML mapping; ``sets``: (key, values)."""
    keys = [k for k, _ in sets]
    if len(set(keys)) != len(keys):
        raise ValueError(f"a key is swept twice: {keys}")
    cells = []
    for combo in itertools.product(*(v for _, v in sets)):
        doc = copy.deepcopy(raw)
        for key, value in zip(keys, combo):
            try:
                set_key(doc, key, value)
            except ValueError as exc:
                raise ConfigError(file, key, str(exc)) from None
        if seed is not None:
            doc["seed"] = seed
        mission = parse_mission(doc, file)
        check_mission(mission)  # what every command checks (eq. 30's band on every boat, the path)
        cells.append(Cell(dict(zip(keys, combo)), mission))
    return cells


# --------------------------------------------------------------------------------------------
# Units of work and per-run metrics
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Unit:
    """Runs ``lo..hi−1`` of cell ``cell``: what one worker simulates in one batch."""

    cell: int
    lo: int
    hi: int
    mission: Mission
    run_seeds: np.ndarray  # (R,)
    information: str = "auto"
    current_ne_mps: np.ndarray | None = None  # (R, 2) Table I's protocol
    position_sigma_m: np.ndarray | None = None  # (R,)
    track: bool = True  # the centroid's cross-track metrics (off for Table I: it needs none)


def run_metrics(mission: Mission, r, track: bool = True) -> dict[str, np.ndarray]:
    """Per-run figures ``(R,)`` of a batch result (module doc). Each run ends when its fleet
    did the path (else at the batch's end): its second half and convergence are its own."""
    out: dict[str, np.ndarray] = {
        "collisions": np.asarray(r.collisions, np.int64),
        "min_pair_distance_m": np.asarray(r.min_pair_distance_m, float),
        "done_s": np.asarray(r.done_s, float),
    }
    if r.sent is not None:
        out["delivered_share"] = r.delivered / np.maximum(r.sent, 1)
    else:  # full information: everything when the network passes everything, else not counted
        out["delivered_share"] = np.full(len(r.collisions), 1.0 if passes_all(mission.network) else np.nan)
    if track and r.centroid_m is not None:
        t = r.t_s  # (T,)
        xt = r.path.cross_track(r.centroid_m)  # (T, R)
        end = np.where(np.isfinite(r.done_s), r.done_s, t[-1])  # (R,)
        valid = t[:, None] <= end[None, :] + 1e-9
        half = valid & (t[:, None] >= t[0] + (end[None, :] - t[0]) / 2)
        out["cross_track_rms_m"] = np.sqrt(np.where(half, xt**2, 0.0).sum(0) / np.maximum(half.sum(0), 1))
        out["cross_track_max_m"] = np.where(half, np.abs(xt), 0.0).max(0)
        bad = valid & ~(np.abs(xt) < CONVERGED_M)
        T = len(t)
        last_bad = np.where(bad.any(0), T - 1 - np.argmax(bad[::-1], axis=0), -1)  # (R,)
        last_valid = valid.sum(0) - 1
        converged = last_bad < last_valid  # on the path at its last sample
        out["convergence_time_s"] = np.where(converged, t[np.clip(last_bad + 1, 0, T - 1)], np.nan)
    return out


def run_unit(u: Unit) -> tuple[int, int, int, dict[str, np.ndarray], float]:
    """Simulate one unit (in a worker process): (cell, lo, hi, per-run metrics, wall s)."""
    t0 = time.perf_counter()
    r = simulate(
        u.mission, len(u.run_seeds), run_seeds=u.run_seeds, current_ne_mps=u.current_ne_mps,
        position_sigma_m=u.position_sigma_m, record=False, information=u.information,
    )
    return u.cell, u.lo, u.hi, run_metrics(u.mission, r, u.track), time.perf_counter() - t0


def default_workers() -> int:
    """Every core this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def start_method() -> str:
    """How workers start: ``fork`` while this process has no other thread (cheap, and no re-import
    of the caller's main module), else ``forkserver`` (a fork with threads running, e.g. a
    progress bar's, may inherit a held lock), ``spawn`` where neither exists."""
    methods = multiprocessing.get_all_start_methods()
    if "fork" in methods and threading.active_count() == 1:
        return "fork"
    return "forkserver" if "forkserver" in methods else "spawn"


def run_units(
    units: Sequence[Unit], workers: int | None = None, progress: Callable[[int], None] | None = None,
    scheduler: str | None = None,
) -> list[tuple[int, int, int, dict[str, np.ndarray], float]]:
    """Every unit, on a process pool of ``workers`` (default: every core; 1: in this process),
    or on the Dask cluster whose scheduler is at ``scheduler`` (``tcp://HOST:PORT``; the optional
    extra ``distributed``). ``progress(runs)`` after each unit. Results in the order of ``units``."""
    if scheduler is not None:
        return run_units_dask(units, scheduler, progress)
    workers = default_workers() if workers is None else workers
    if workers <= 1 or len(units) <= 1:
        out = []
        for u in units:
            out.append(run_unit(u))
            if progress is not None:
                progress(u.hi - u.lo)
        return out
    # the biggest units first: the last to finish should be small (fewer idle cores at the end)
    order = sorted(range(len(units)), key=lambda i: -(units[i].hi - units[i].lo) * units[i].mission.count)
    ctx = multiprocessing.get_context(start_method())
    if ctx.get_start_method() == "forkserver":
        # the server imports the simulator once and forks every worker from it (else each worker
        # imports numpy, pymap3d and the package itself: ≈ 3 s more for Table I on 2 workers)
        ctx.set_forkserver_preload(["fleetctl.sim.sweep"])
    results: list[Any] = [None] * len(units)
    with ProcessPoolExecutor(max_workers=min(workers, len(units)), mp_context=ctx) as pool:
        futures: dict[Future, int] = {pool.submit(run_unit, units[i]): i for i in order}
        from concurrent.futures import as_completed

        for f in as_completed(futures):
            i = futures[f]
            results[i] = f.result()
            if progress is not None:
                progress(units[i].hi - units[i].lo)
    return results


def run_units_dask(
    units: Sequence[Unit], scheduler: str, progress: Callable[[int], None] | None = None
) -> list[tuple[int, int, int, dict[str, np.ndarray], float]]:
    """The units as tasks of a Dask distributed cluster (its workers need usvfleet installed, the
    same version). Dask, not Ray: a pure-Python wheel that speaks concurrent.futures (submit,
    as_completed), whose scheduler and workers are two commands on any machine with SSH or a
    batch system (dask-scheduler, dask-worker; dask-jobqueue for SLURM/PBS), and that starts a
    local cluster in a second; Ray brings a 100 MB binary, its own object store and daemons for a
    workload that is a bag of independent tasks of a few MB each."""
    try:
        from dask.distributed import Client, as_completed
    except ImportError:
        raise RuntimeError("the Dask engine needs the optional extra: pip install 'usvfleet[distributed]'") from None
    order = sorted(range(len(units)), key=lambda i: -(units[i].hi - units[i].lo) * units[i].mission.count)
    results: list[Any] = [None] * len(units)
    with Client(scheduler, timeout=30) as client:
        futures = {client.submit(run_unit, units[i], pure=False): i for i in order}
        for f in as_completed(list(futures)):
            i = futures[f]
            results[i] = f.result()
            if progress is not None:
                progress(units[i].hi - units[i].lo)
    return results


def chunk_runs_for(mission: Mission) -> int:
    """Runs per unit for this fleet size: CHUNK_BOATS boats."""
    return max(1, CHUNK_BOATS // mission.count)


def sweep_units(cells: Sequence[Cell], runs: int, information: str = "auto", chunk_runs: int | None = None) -> list[Unit]:
    """The units of ``runs`` runs per cell (seeds of runs 0..runs−1 of each cell's mission)."""
    units = []
    for c, cell in enumerate(cells):
        seeds = run_seeds_for(cell.mission, runs)
        size = chunk_runs or chunk_runs_for(cell.mission)
        for lo in range(0, runs, size):
            hi = min(runs, lo + size)
            units.append(Unit(c, lo, hi, cell.mission, seeds[lo:hi], information))
    return units


def gather(results, cells: int, runs: int) -> list[dict[str, np.ndarray]]:
    """Per cell, every metric over its runs ``(runs,)``, from unit results."""
    out: list[dict[str, np.ndarray]] = [{} for _ in range(cells)]
    for c, lo, hi, metrics, _wall in results:
        for k, v in metrics.items():
            if k not in out[c]:
                out[c][k] = np.full(runs, np.nan) if v.dtype.kind == "f" else np.zeros(runs, v.dtype)
            out[c][k][lo:hi] = v
    return out


# --------------------------------------------------------------------------------------------
# Statistics
# --------------------------------------------------------------------------------------------
def mean_ci(x: np.ndarray, ge: float | None = None) -> dict[str, Any]:
    """Mean of the finite values with a 95 % interval (mean ± 1.96 s/√N), and N; ``ge``: a bound
    the values cannot pass (0 for counts), which the interval does not pass either."""
    v = np.asarray(x, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"mean": None, "ci95": [None, None], "n": 0}
    m = float(v.mean())
    half = Z95 * float(v.std(ddof=1)) / math.sqrt(v.size) if v.size > 1 else math.nan
    if not math.isfinite(half):
        return {"mean": m, "ci95": [None, None], "n": int(v.size)}
    lo = m - half if ge is None else max(ge, m - half)
    return {"mean": m, "ci95": [lo, m + half], "n": int(v.size)}


def share_ci(hits: np.ndarray) -> dict[str, Any]:
    """A share with Wilson's 95 % interval (sound at 0 and 1, unlike the normal one)."""
    h = np.asarray(hits, bool)
    n = h.size
    if n == 0:
        return {"mean": None, "ci95": [None, None], "n": 0}
    p = float(h.mean())
    z2 = Z95**2
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = Z95 * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return {"mean": p, "ci95": [max(0.0, centre - half), min(1.0, centre + half)], "n": int(n)}


# the sweep table's columns: (name, label, unit, kind) — kind "share" uses Wilson's interval
METRICS: tuple[tuple[str, str, str], ...] = (
    ("p_collision", "P(any entry into 2η)", ""),
    ("collisions", "collisions per run", ""),
    ("min_pair_distance_m", "closest approach", "m"),
    ("cross_track_rms_m", "cross-track RMS", "m"),
    ("convergence_time_s", "convergence time", "s"),
    ("p_converged", "P(converged)", ""),
    ("p_path_done", "P(path done)", ""),
    ("delivered_share", "delivered share", ""),
)


def summarise_cell(m: dict[str, np.ndarray]) -> dict[str, dict]:
    """Each metric of a cell over its runs: mean with its 95 % interval."""
    out = {
        "p_collision": share_ci(m["collisions"] > 0),
        "collisions": mean_ci(m["collisions"], ge=0.0),
        "min_pair_distance_m": mean_ci(m["min_pair_distance_m"], ge=0.0),
        "p_path_done": share_ci(np.isfinite(m["done_s"])),
        "delivered_share": mean_ci(m["delivered_share"], ge=0.0),
    }
    if "cross_track_rms_m" in m:
        out["cross_track_rms_m"] = mean_ci(m["cross_track_rms_m"], ge=0.0)
        out["convergence_time_s"] = mean_ci(m["convergence_time_s"], ge=0.0)  # over the runs that converged
        out["p_converged"] = share_ci(np.isfinite(m["convergence_time_s"]))
    return out


@dataclass
class Sweep:
    """A finished sweep: the cells, their per-run metrics and summaries, the timing."""

    cells: list[Cell]
    keys: list[str]
    runs: int
    information: list[str]  # per cell: "full" or "own"
    per_run: list[dict[str, np.ndarray]]
    summary: list[dict[str, dict]]
    wall_time_s: float
    workers: int
    units: int
    unit_wall_s: list[float] = field(default_factory=list)
    scheduler: str | None = None  # the Dask scheduler the units ran on (None: the local pool)


def run_sweep(
    cells: Sequence[Cell],
    runs: int,
    *,
    information: str = "auto",
    workers: int | None = None,
    chunk_runs: int | None = None,
    progress: Callable[[int], None] | None = None,
    scheduler: str | None = None,
) -> Sweep:
    """``runs`` runs of every cell (module doc)."""
    if runs < 1:
        raise ValueError(f"runs must be >= 1, got {runs}")
    t0 = time.perf_counter()
    units = sweep_units(cells, runs, information, chunk_runs)
    w = default_workers() if workers is None else workers
    results = run_units(units, w, progress, scheduler)
    per_run = gather(results, len(cells), runs)
    return Sweep(
        cells=list(cells), keys=list(cells[0].values) if cells else [], runs=runs,
        information=[resolve_information(c.mission, information) for c in cells], per_run=per_run,
        summary=[summarise_cell(m) for m in per_run], wall_time_s=time.perf_counter() - t0, workers=w,
        units=len(units), unit_wall_s=[r[4] for r in results], scheduler=scheduler,
    )


def load_raw(path: str) -> dict:
    """The mission file's YAML mapping (the parser reports what is wrong with it)."""
    from missionfile import load_mission

    load_mission(path)  # a bad file fails here, with the parser's own message
    with open(path, encoding="utf-8") as fh:
        return yaml.safe_load(fh)

