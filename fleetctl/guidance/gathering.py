"""Does the swarm law gather the fleet from any start? (docs/formation-safety.md, "Gathering")

A fleet is *gathered* when it is one compact formation (issue 28's criteria):

- every boat's nearest neighbour within ±10 % of d_eq;
- the graph of the pairs within 1.3 d_eq connected (one formation, not islands);
- the formation's radius (the farthest boat from the centroid) at most 15 % above the compact
  equilibrium's, d_eq · :func:`fleetctl.guidance.swarm.compact_lattice_radius` (n). Only above:
  the law also rests in shapes a little more compact than the lattice patch (4 boats in a
  slightly squeezed square: 0.78 of the rhombus' radius), which are no loose cloud.

:func:`gathered` tests positions against these (the Monte Carlo of bench/bench_gathering.py uses
it at every sample); :func:`check_gathering` flies the law's gradient flow (the relative motion
of full information: every boat gets the same ug) from a family of sparse starts and says
whether every one of them gathers. Pure numpy; no clocks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from missionfile import Mission, SwarmParams
from missionfile.start import random_disc

from .formation import equilibrium
from .swarm import compact_lattice_radius, pairwise

NN_TOLERANCE = 0.10  # nearest neighbour within ±10 % of d_eq
LINK_FACTOR = 1.3  # pairs within 1.3 d_eq make the formation's graph
RADIUS_TOLERANCE = 0.15  # radius at most 15 % above the compact equilibrium's
DISC_RADII_M = (15.0, 30.0, 60.0)  # the starts `check` tries (issue 28's targets)
LINE_GAPS_M = (20.0, 40.0)


@dataclass(frozen=True)
class Gathered:
    """The criteria for positions ``(..., n, 2)``; every field ``(...)``."""

    nearest_min_m: np.ndarray  # the closest nearest neighbour of any boat
    nearest_max_m: np.ndarray  # the farthest nearest neighbour of any boat
    connected: np.ndarray  # bool: the graph of pairs within 1.3 d_eq is connected
    radius_m: np.ndarray  # the farthest boat from the centroid
    ok: np.ndarray  # bool: all three criteria


def compact_radius_m(count: int, p: SwarmParams) -> float:
    """The compact equilibrium's radius for ``count`` boats [m] (the farthest boat from the centroid)."""
    return p.d_eq_m * compact_lattice_radius(int(count))


def connected(adjacency: np.ndarray) -> np.ndarray:
    """Whether each undirected graph ``(..., n, n)`` bool is connected, ``(...)`` bool: boat 0's
    reach by repeated squaring of (A + I), ⌈log2 n⌉ boolean products."""
    n = adjacency.shape[-1]
    reach = (adjacency | adjacency.swapaxes(-1, -2) | np.eye(n, dtype=bool)).astype(np.float32)
    for _ in range(max(1, math.ceil(math.log2(max(n, 2))))):
        reach = np.minimum(reach @ reach, 1.0)
    return reach[..., 0, :].min(axis=-1) > 0.5


def gathered(positions_m: np.ndarray, p: SwarmParams) -> Gathered:
    """The three criteria of the module doc for positions ``(..., n, 2)`` (n ≥ 2)."""
    n = positions_m.shape[-2]
    _, d = pairwise(positions_m)
    d = d + np.where(np.eye(n, dtype=bool), np.inf, 0.0)
    nearest = d.min(axis=-1)  # (..., n)
    link = connected(d <= LINK_FACTOR * p.d_eq_m)
    radius = np.sqrt(((positions_m - positions_m.mean(axis=-2, keepdims=True)) ** 2).sum(-1)).max(-1)
    d_eq, r_c = p.d_eq_m, compact_radius_m(n, p)
    ok = (
        (np.abs(nearest / d_eq - 1.0) <= NN_TOLERANCE).all(axis=-1)
        & link
        & (radius <= (1.0 + RADIUS_TOLERANCE) * r_c)
    )
    return Gathered(nearest.min(-1), nearest.max(-1), link, radius, ok)


def line_start(rng: np.random.Generator, count: int, gap_lo_m: float, gap_hi_m: float, across_m: float = 0.0) -> np.ndarray:
    """``(n, 2)``: boats on a line of random direction through 0, each gap uniform in [lo, hi] m,
    each boat off the line by up to ``across_m`` (uniform)."""
    gaps = rng.uniform(gap_lo_m, gap_hi_m, count - 1)
    along = np.concatenate([[0.0], np.cumsum(gaps)])
    along -= along.mean()
    off = rng.uniform(-across_m, across_m, count)
    th = rng.uniform(0.0, math.pi)
    c, s = math.cos(th), math.sin(th)
    return along[:, None] * np.array([c, s]) + off[:, None] * np.array([-s, c])


def sparse_starts(count: int, p: SwarmParams, seed: int, per_kind: int = 4) -> tuple[list[str], np.ndarray]:
    """The starts :func:`check_gathering` tries: ``per_kind`` seeded random discs of each radius of
    :data:`DISC_RADII_M` that holds the fleet (boats ≥ 2η + 1 m apart), and lines with the gaps of
    :data:`LINE_GAPS_M`. Returns a label per kind and the starts ``(K·per_kind, n, 2)``."""
    rng = np.random.default_rng([seed, 0x6A7E])
    labels, starts = [], []
    for radius in DISC_RADII_M:
        try:
            starts += [random_disc(rng, count, radius, 2 * p.eta_m + 1.0) for _ in range(per_kind)]
        except ValueError:
            continue  # the disc does not hold the fleet
        labels.append(f"disc {radius:g} m")
    for gap in LINE_GAPS_M:
        # a metre off the line: an exact line is a rest of any central pull (every force along
        # it), unstable; no fleet at sea starts on one (the batch runs' boat loops break it too)
        starts += [line_start(rng, count, gap, gap, across_m=1.0) for _ in range(per_kind)]
        labels.append(f"line {gap:g} m apart")
    return labels, np.stack(starts)


@dataclass(frozen=True)
class GatheringCheck:
    count: int
    compact_radius_m: float  # the compact equilibrium's radius d_eq · compact_lattice_radius(n)
    starts: int  # how many starts were flown
    gathered: int  # how many of them gathered
    radius_min_m: float  # the radius reached, least and greatest over the starts
    radius_max_m: float
    failed: tuple[str, ...]  # the kinds of start that did not all gather

    @property
    def every_start(self) -> bool:
        return self.gathered == self.starts


def check_gathering(mission: Mission, *, per_kind: int = 4) -> GatheringCheck | None:
    """The law's gradient flow (``formation.equilibrium``) from :func:`sparse_starts`; None for a
    single boat. Full information: a range-limited radio (``swarm.range_m``) is not modelled here."""
    p, n = mission.swarm, mission.count
    if n < 2:
        return None
    labels, starts = sparse_starts(n, p, mission.seed, per_kind)
    g = gathered(equilibrium(starts, p, max_steps=40000, up_to_rotation=True), p)  # the criteria are the shape's
    ok = g.ok.reshape(len(labels), per_kind)
    failed = tuple(f"{label}: {_why(g, k, per_kind, p)}" for k, label in enumerate(labels) if not ok[k].all())
    return GatheringCheck(
        n, compact_radius_m(n, p), int(ok.size), int(ok.sum()), float(g.radius_m.min()), float(g.radius_m.max()), failed
    )


def _why(g: Gathered, kind: int, per_kind: int, p: SwarmParams) -> str:
    """What kept the starts of one kind from gathering: islands, spacing or radius."""
    rows = slice(kind * per_kind, (kind + 1) * per_kind)
    if not g.connected[rows].all():
        return "islands"
    lo, hi = float(g.nearest_min_m[rows].min()), float(g.nearest_max_m[rows].max())
    if lo < (1 - NN_TOLERANCE) * p.d_eq_m or hi > (1 + NN_TOLERANCE) * p.d_eq_m:
        return f"nearest neighbours {lo:.1f}–{hi:.1f} m"
    return f"radius {float(g.radius_m[rows].min()):.1f}–{float(g.radius_m[rows].max()):.1f} m"
