"""Swarm aggregation: attraction/repulsion potentials with saturation (paper §VI and §IX).

All functions are pure numpy and vectorised over leading batch dimensions: positions are
``(..., n, 2)`` (North, East in metres), neighbour masks ``(..., n, n)`` with ``mask[..., i, j]``
True when boat i hears boat j. Nothing here knows about sockets or clocks.

Why this module is long: it is the one swarm law, the paper's (eqs 9–12) and the lattice law's
terms (L1–L3; the cohesion L2 with its yield L2', its slide L2'' and its shared band L2''', issue
28), each one function over one shared neighbour geometry (`pairwise`, `_offsets_to_others`);
split, a term and the geometry it needs would live apart. The neighbour search is its own module
(neighbours.py).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from missionfile import SwarmParams

from .neighbours import pairs_within

_D_MIN_M = 1e-9  # below this two boats are coincident: the direction is undefined, g = 0
# From this many boats, with a visibility range set, interaction_sum finds the neighbours with a
# cell list (interaction_sum_pairs) instead of forming all n × n offsets. The cell list's fixed
# cost (a few dozen numpy calls) loses below this for one fleet with a few neighbours per boat
# (the crossover measured by bench/bench_neighbours.py: docs/benchmarks.md, "Neighbour search
# (cell list)"). Batches of runs amortise the fixed cost and cross over earlier; the threshold
# is on n only.
CELL_LIST_MIN_N = 96


def pairwise(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Offsets y_ij = x_i − x_j ``(..., n, n, 2)`` and distances d_ij = ‖y_ij‖ ``(..., n, n)``."""
    y = positions[..., :, None, :] - positions[..., None, :, :]
    return y, np.sqrt(np.einsum("...k,...k->...", y, y))


def interaction_gain(d: np.ndarray, p: SwarmParams) -> np.ndarray:
    """The scalar bracket of g: ga(d) − gr(d) − gca(d), so that g(y) = −y · gain (eqs 9, 33, 34).

    ``paper``: gr = β/(d − 2η) only for d > 2η (eq. 33 as written); inside 2η only ga and the
    collision term act. ``barrier``: gr = β/max(d − 2η, ε_r) for every d > 0, plus gca.
    Returns 0 at d = 0 (coincident boats) so that nothing becomes NaN. Shape as ``d``.
    """
    two_eta = 2.0 * p.eta_m
    safe_d = np.maximum(d, _D_MIN_M)
    ga = p.alpha  # eq. 33
    inside = d <= two_eta
    # eq. 34: collision term, enabled for 0 < d ≤ 2η
    gca = np.where(inside, (two_eta - safe_d) / (safe_d * safe_d), 0.0)
    if p.inner == "paper":
        gap = np.where(inside, 1.0, safe_d - two_eta)  # placeholder inside 2η, masked below
        gr = np.where(inside, 0.0, p.beta / gap)  # eq. 33
    else:
        gr = p.beta / np.maximum(safe_d - two_eta, p.epsilon_r_m)  # eq. 33 with a finite barrier
    gain = ga - gr - gca  # eq. 9 with the collision term of §IX
    if p.law == "lattice":
        # the lattice law (docs/formation-safety.md, eq. L1): γ g(d) ρ(d), soft enough for the
        # boat's loops and silent beyond r, so that only nearest neighbours interact
        gain = p.lattice_gain * gain * lattice_cutoff(d, p)
    return np.where(d > _D_MIN_M, gain, 0.0)


def lattice_cutoff(d: np.ndarray, p: SwarmParams) -> np.ndarray:
    """ρ(d) of the lattice law (eq. L1): 1 up to d_eq, a half cosine down to 0 at r = f·d_eq, 0
    beyond; shape as ``d``. Smooth (C¹), so the formation's stiffness has no jump.

    Why r < √3 d_eq (f = 1.6 by default): in a triangular lattice of spacing d_eq the second
    neighbours sit at √3 d_eq, so a boat feels only its first ring and the spacing cannot shrink
    as the fleet grows (the paper's attraction grows with distance and sums over every boat:
    its nearest pairs close towards 2η as n grows, docs/formation-safety.md)."""
    d_eq = p.d_eq_m
    r = p.lattice_range_factor * d_eq
    z = np.clip((d - d_eq) / (r - d_eq), 0.0, 1.0)
    return 0.5 * (1.0 + np.cos(np.pi * z))


def formation_radius_m(count: np.ndarray, p: SwarmParams) -> np.ndarray:
    """R_f(n) of the cohesion term (eq. L2): the radius a fleet of ``count (...)`` boats at
    spacing d_eq needs, plus half a spacing. A triangular packing gives each boat an area
    (√3/2) d_eq², so n boats fill a disc of radius d_eq √(n √3 / (2π)) ≈ 0.525 d_eq √n."""
    return p.d_eq_m * (_PACKING * np.sqrt(np.asarray(count, float)) + 0.5)


_PACKING = math.sqrt(math.sqrt(3.0) / (2.0 * math.pi))  # 0.525


@functools.lru_cache(maxsize=4096)
def compact_lattice_radius(n: int) -> float:
    """The radius, in units of d_eq, of the compact formation of ``n`` boats: the ``n`` sites of
    a triangular lattice of unit spacing nearest to some point (45 points over a fundamental
    triangle tried, the smallest kept), measured as the farthest site from their centroid.
    0.5 for n = 2, 1/√3 for 3, √3/2 for 4, 1 for 7 (a hexagon and its centre).

    Every interior pair of such a patch sits at d_eq and every second neighbour at ≥ √3 d_eq,
    beyond the lattice law's cut-off r, so the patch is at rest under L1 (docs/formation-safety.md)."""
    if n < 2:
        return 0.0
    k = math.ceil(math.sqrt(n)) + 2
    i, j = np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1))
    sites = np.stack([i + 0.5 * j, j * (math.sqrt(3.0) / 2.0)], axis=-1).reshape(-1, 2)
    best = math.inf
    # centres over the lattice's fundamental triangle (a site, an edge's midpoint, a triangle's
    # centre and points between): ties among equidistant sites then fall every way
    a, b = np.meshgrid(np.linspace(0.0, 1.0, 9), np.linspace(0.0, 1.0, 9))
    keep = a + b <= 1.0
    centres = np.stack([a[keep] + 0.5 * b[keep], b[keep] * (math.sqrt(3.0) / 2.0)], axis=-1)
    for centre in centres:
        near = sites[np.argsort(np.hypot(*(sites - centre).T), kind="stable")[:n]]
        best = min(best, float(np.hypot(*(near - near.mean(axis=0)).T).max()))
    return best


def cohesion_radius_m(count: np.ndarray, p: SwarmParams) -> np.ndarray:
    """Where the cohesion of eq. L2 starts pulling, ``count.shape`` m, for a fleet of ``count (...)``
    boats: ``cohesion_band: compact`` (default) the compact formation's radius
    d_eq·:func:`compact_lattice_radius` plus ``cohesion_margin_m``; ``packing`` the bound R_f of
    :func:`formation_radius_m`."""
    if p.cohesion_band == "packing":
        return formation_radius_m(count, p)
    c = np.asarray(count, float)
    values, where = np.unique(np.rint(c).astype(np.int64), return_inverse=True)
    radii = np.array([compact_lattice_radius(int(v)) for v in values])
    return (p.d_eq_m * radii + p.cohesion_margin_m)[where].reshape(c.shape)


def _offsets_to_others(
    positions_m: np.ndarray,
    p: SwarmParams,
    mask: np.ndarray | None,
    rows: np.ndarray | None,
    obstacles: Obstacles | None,
) -> tuple[np.ndarray, np.ndarray]:
    """x_j − x_i ``(..., m, n + k, 2)`` and distances ``(..., m, n + k)`` (inf: not heard, nor
    remembered) from boats ``rows`` to every boat they hear and every obstacle they remember."""
    own = positions_m if rows is None else positions_m[..., rows, :]
    y = positions_m[..., None, :, :] - own[..., :, None, :]  # (..., m, n, 2) x_j − x_i
    d = np.sqrt(np.einsum("...k,...k->...", y, y))
    d = np.where(neighbour_mask(d, p.range_m, mask, rows), d, np.inf)
    if obstacles is not None:
        yo = obstacles.position_m[..., None, :, :] - own[..., :, None, :]  # (..., m, k, 2)
        do = np.where(obstacles.mask[..., None, :], np.sqrt(np.einsum("...k,...k->...", yo, yo)), np.inf)
        y, d = np.concatenate([y, np.broadcast_to(yo, d.shape[:-1] + yo.shape[-2:])], axis=-2), np.concatenate(
            [d, np.broadcast_to(do, d.shape[:-1] + do.shape[-1:])], axis=-1
        )
    return y, d


def nearest_offset_m(
    positions_m: np.ndarray,
    p: SwarmParams,
    mask: np.ndarray | None = None,
    rows: np.ndarray | None = None,
    obstacles: Obstacles | None = None,
) -> np.ndarray:
    """x_j − x_i to the nearest boat j that boat i (of ``rows``, default all) hears (N_i of §III:
    within R, and-ed with ``mask (..., n, n)``) or remembers (``obstacles``, eq. L3), ``(..., m, 2)``
    m; inf when there is none. From positions ``(..., n, 2)``. Dense: the gate of eq. L2' needs
    it only for the boats nearer than d_eq."""
    return _nearest_of(*_offsets_to_others(positions_m, p, mask, rows, obstacles))


def _nearest_of(y: np.ndarray, d: np.ndarray) -> np.ndarray:
    """The offset to the nearest of :func:`_offsets_to_others`' ``y``, ``d`` (inf: none)."""
    j = np.argmin(d, axis=-1)[..., None]  # (..., m, 1)
    near = np.take_along_axis(y, j[..., None], axis=-2)[..., 0, :]
    return np.where(np.isfinite(np.take_along_axis(d, j, axis=-1)), near, np.inf)


# eq. L2'': which boat's coming within r stops a boat's slide (the second nearest for `ends`: a
# chain's end slides; the third for `chains`: every boat of a chain, not one with three neighbours)
SLIDE_STOP_RANK = {"ends": 2, "chains": 3}


def nearest_and_slide_stop_m(
    positions_m: np.ndarray,
    p: SwarmParams,
    mask: np.ndarray | None = None,
    rows: np.ndarray | None = None,
    obstacles: Obstacles | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """What eqs L2' and L2'' need each tick, from one pass over the pairs (its O(n²) part):
    :func:`nearest_offset_m`, and the distance to the boat whose coming within r stops the slide,
    ``(..., m)`` m (the ``SLIDE_STOP_RANK``-th nearest heard or remembered, inf: fewer; None for
    ``cohesion_slide`` `all` and `none`), :func:`cohesion_velocity`'s ``stop_m``."""
    y, d = _offsets_to_others(positions_m, p, mask, rows, obstacles)
    k = SLIDE_STOP_RANK.get(p.cohesion_slide)
    if k is None:
        return _nearest_of(y, d), None
    stop = np.full(d.shape[:-1], np.inf) if d.shape[-1] < k else np.partition(d, k - 1, axis=-1)[..., k - 1]
    return _nearest_of(y, d), stop


def smoothstep(x: np.ndarray, start: float, width: float) -> np.ndarray:
    """0 up to ``start``, 1 from ``start + width``, 3z² − 2z³ between (z the share of the way),
    same shape as ``x (...)``: the fade of the cohesion's gate, slide and shared band."""
    z = np.clip((np.asarray(x, float) - start) / width, 0.0, 1.0)
    return z * z * (3.0 - 2.0 * z)


def cohesion_gate(nearest_m: np.ndarray, p: SwarmParams) -> np.ndarray:
    """The yield of eq. L2' for the nearest boat at ``nearest_m`` m, same shape: 1 at d_eq or
    farther, 0 at ``cohesion_gate_factor`` · d_eq or nearer, a smoothstep between."""
    lo = p.cohesion_gate_factor * p.d_eq_m
    return smoothstep(nearest_m, lo, p.d_eq_m - lo)


def share_weight(distance_m: np.ndarray, p: SwarmParams) -> np.ndarray:
    """σ of eq. L2''' for a distance ``distance_m (...)`` m (to the nearest boat, inf: none; or how
    far a boat is beyond the dead band), same shape: 0 up to the lattice's cut-off r = f d_eq (next
    to another boat L1 may need all of k), a smoothstep to 1 at r + ``cohesion_share_ramp_m``
    (nobody within L1's reach: us = 0 from L1 there)."""
    return smoothstep(distance_m, p.lattice_range_factor * p.d_eq_m, p.cohesion_share_ramp_m)


def far_out_weight(excess_m: np.ndarray, p: SwarmParams) -> np.ndarray:
    """The slide's weight of eq. L2'' far out for a boat ``excess_m (...)`` m beyond the dead
    band, same shape: 0 up to ``cohesion_slide_far_m``, a smoothstep to 1 over
    ``cohesion_slide_far_ramp_m``. The dead band is the compact formation's radius, so no boat of
    a compact formation is beyond it: a boat far out is on the rim of a shape that is not compact
    (a strip, a folded chain), which only a slide compacts (docs/formation-safety.md)."""
    if p.cohesion_slide_far_m is None:  # off (the default: docs/formation-safety.md says why)
        return np.zeros(np.shape(excess_m))
    return smoothstep(excess_m, p.cohesion_slide_far_m, p.cohesion_slide_far_ramp_m)


def cohesion_velocity(
    positions_m: np.ndarray,
    centroid_m: np.ndarray,
    count: np.ndarray,
    p: SwarmParams,
    nearest_m: np.ndarray | None = None,
    swarm_mps: np.ndarray | None = None,
    stop_m: np.ndarray | None = None,
) -> np.ndarray:
    """uc_i of the lattice law (eq. L2), ``(..., m, 2)`` m/s, for boats ``(..., m, 2)`` around the
    centroid ``(..., 2)`` of ``count (...)`` boats:

        uc_i = −c tanh(max(‖x_i − x̄‖ − R_c(n), 0) / w) (x_i − x̄)/‖x_i − x̄‖

    Zero inside the dead band R_c (:func:`cohesion_radius_m`), so it never squeezes a formed
    lattice (a pull towards the centroid everywhere compresses the fleet as the paper's attraction
    does); up to c outside it, so boats beyond the lattice's range r still gather. ‖uc_i‖ < c
    (< c_eff ≤ k + c with eq. L2''').

    ``nearest_m (..., m, 2)``: x_j − x_i to each boat's nearest boat (:func:`nearest_offset_m`, inf:
    none). With it (``cohesion_band: compact``):

    - eq. L2': the part of uc_i towards j yields to j (:func:`cohesion_gate`);
    - eq. L2'' (``cohesion_slide``): that yielded part β turns into a slide across j, on the side
      the centroid lies (the across part of uc_i, biased by ``cohesion_slide_bias`` ‖uc_i‖ towards
      ``cohesion_slide_side_deg`` to break a straight line's tie), the result no longer than uc_i;
      ``all``: every blocked boat; ``ends`` / ``chains``: times :func:`share_weight` of
      ``stop_m (..., m)``, the distance to the second / third nearest boat (:func:`nearest_and_slide_stop_m`;
      None: inf), so only a boat with one neighbour within r (a chain's end) / at most two (any
      boat of a chain, not the rim of a formed fleet, which has three or more) slides; and, with
      ``cohesion_slide_far_m`` set (opt-in), any boat that far beyond the dead band
      (:func:`far_out_weight`: the rim of a strip or a folded chain);
    - eq. L2''' (``cohesion_share``): c becomes c_eff = min(c + k σ, k + c − ‖us_i‖), σ =
      :func:`share_weight` of the nearest boat's distance (``lone``), or the larger of that and of
      the distance beyond the dead band (``far``); ``swarm_mps (..., m, 2)`` = us_i, the
      repulsion's own use of the band (None: taken as 0), so ‖us_i + uc_i‖ < k + c (eq. 30) holds."""
    e = positions_m - centroid_m[..., None, :]
    dist = np.sqrt(np.einsum("...k,...k->...", e, e))
    excess = np.maximum(dist - cohesion_radius_m(count, p)[..., None], 0.0)
    compact = nearest_m is not None and p.cohesion_band == "compact"
    c: np.ndarray | float = p.cohesion_mps
    if nearest_m is not None and compact and p.cohesion_share != "none":
        dn_all = np.sqrt(np.einsum("...k,...k->...", nearest_m, nearest_m))  # inf: nobody near
        # eq. L2''': lone (nobody within r), or with `far` also far out (more than r beyond the band:
        # a piece of the fleet still on its way in), the pull may take what the repulsion leaves of the band
        sigma = share_weight(dn_all, p)
        if p.cohesion_share == "far":
            sigma = np.maximum(sigma, share_weight(excess, p))
        c = p.cohesion_mps + p.k_mps * sigma
        if swarm_mps is not None:
            us_norm = np.sqrt(np.einsum("...k,...k->...", swarm_mps, swarm_mps))
            c = np.minimum(c, np.maximum(p.k_mps + p.cohesion_mps - us_norm, 0.0))
    mag = c * np.tanh(excess / p.cohesion_ramp_m)
    uc = -(mag / np.maximum(dist, _D_MIN_M))[..., None] * e
    if nearest_m is None or not compact:
        return uc
    # eq. L2': the part of the pull towards the nearest boat yields to it; the part across stays
    dn = np.sqrt(np.einsum("...k,...k->...", nearest_m, nearest_m))  # inf: nobody near
    close = np.isfinite(dn) & (dn > _D_MIN_M)
    u_n = np.where(close[..., None], nearest_m, 0.0) / np.where(close, dn, 1.0)[..., None]
    toward = np.maximum(np.einsum("...k,...k->...", uc, u_n), 0.0)
    if p.cohesion_share == "far":
        # eq. L2''' (far): the shared pull closes on a nearest boat within r at no more than a
        # lone boat's c + k σ(d_n) (c next to it): a file of boats on its way in does not run
        # into the one ahead at k + c, only across it (measured without: 6.12 m, 16 boats in a line)
        cap = p.cohesion_mps + p.k_mps * share_weight(np.where(close, dn, np.inf), p)
        over = np.maximum(toward - cap, 0.0)
        uc = uc - over[..., None] * u_n
        toward = toward - over
    blocked = (1.0 - cohesion_gate(np.where(close, dn, np.inf), p)) * toward  # β ≥ 0
    out = uc - blocked[..., None] * u_n
    if p.cohesion_slide == "none":
        return out
    if p.cohesion_slide in SLIDE_STOP_RANK and stop_m is not None:
        slide = share_weight(stop_m, p)  # eq. L2'' (ends, chains): few neighbours within r
        if p.cohesion_slide_far_m is not None:  # or far out (opt-in): a strip's end, not a formed rim
            slide = np.maximum(slide, far_out_weight(excess, p))
        blocked = blocked * slide
    # eq. L2'': β turns into a slide across j, on the centroid's side of the line i–j
    t0 = np.stack([-u_n[..., 1], u_n[..., 0]], axis=-1)  # u_n turned a quarter
    w = np.array([math.cos(p.cohesion_slide_side_rad), math.sin(p.cohesion_slide_side_rad)])
    side_w = np.where(np.einsum("...k,k->...", t0, w) >= 0.0, 1.0, -1.0)  # the same for i–j and j–i
    norm = np.sqrt(np.einsum("...k,...k->...", uc, uc))
    across = np.einsum("...k,...k->...", uc, t0) + p.cohesion_slide_bias * norm * side_w
    side = np.where(across >= 0.0, 1.0, -1.0)
    out = out + (side * blocked)[..., None] * t0
    # no longer than the pull itself: ‖uc_i‖ < c_eff stays the bound of eq. 30's band
    out_norm = np.sqrt(np.einsum("...k,...k->...", out, out))
    return out * np.minimum(1.0, norm / np.maximum(out_norm, _D_MIN_M))[..., None]


def neighbour_mask(
    d: np.ndarray, range_m: float | None, adjacency: np.ndarray | None = None, rows: np.ndarray | None = None
) -> np.ndarray:
    """Who hears whom, ``(..., m, n)`` bool: within visibility range R (§III), never oneself,
    and-ed with any given adjacency (dropout, partitions, a network model's delivery mask).

    ``d (..., m, n)``: distances from the boats ``rows`` (default all: m = n) to every boat;
    ``adjacency`` is ``(..., n, n)`` (its ``rows`` are taken) or already ``(..., m, n)``.
    """
    m, n = d.shape[-2:]
    rows_ = np.arange(n) if rows is None else np.asarray(rows)
    mask = rows_[:, None] != np.arange(n)[None, :]
    if range_m is not None:
        mask = mask & (d <= range_m)
    else:
        mask = np.broadcast_to(mask, d.shape)
    if adjacency is not None:
        if rows is not None and adjacency.shape[-2] != m:
            adjacency = adjacency[..., rows_, :]
        mask = mask & adjacency
    return mask


def interaction_sum(
    positions: np.ndarray, p: SwarmParams, mask: np.ndarray | None = None, rows: np.ndarray | None = None
) -> np.ndarray:
    """S_i = Σ_{j∈N_i} g(x_i − x_j) for the boats i in ``rows`` (default all), ``(..., m, 2)``
    (eqs 9, 12), from positions ``(..., n, 2)``.

    ``rows``: an index array ``(m,)``. An agent needs only its own row: one row costs O(n)
    instead of the O(n²) of the whole fleet, with the same arithmetic per pair.

    The whole fleet (``rows`` None) of at least :data:`CELL_LIST_MIN_N` boats with a range R set
    goes through :func:`interaction_sum_pairs` (a cell list: O(n + pairs in range)); the result
    is the same to rounding (only the order of the additions differs).
    """
    if (
        rows is None
        and p.interaction_range_m is not None
        and np.shape(positions)[-2] >= CELL_LIST_MIN_N
        and np.isfinite(positions).all()  # the cell list needs finite positions; dense keeps NaN
    ):
        return interaction_sum_pairs(positions, p, mask)
    positions = np.asarray(positions, dtype=np.float64)
    n = positions.shape[-2]
    batch = positions.shape[:-2] if mask is None else np.broadcast_shapes(positions.shape[:-2], np.shape(mask)[:-2])
    # batch-last layout: the run axis innermost, (n, B) per coordinate. numpy's loops then run
    # along the B runs instead of along 2 coordinates or n boats (a (B, n, n, 2) offset array
    # costs ≈ 5× more per element); the arithmetic per pair and the sequential sum over j are
    # those of the (..., n, n, 2) form's einsum: the same bits below 8 boats (Table I), 1e-16
    # relative from 8, where einsum sums j in blocks of 8 (tests/guidance/test_swarm.py)
    runs = int(np.prod(batch, dtype=np.int64))
    flat = np.broadcast_to(positions, batch + (n, 2)).reshape(runs, n, 2)
    x, y = flat[..., 0].T, flat[..., 1].T  # (n, B)
    rows_ = np.arange(n) if rows is None else np.asarray(rows)
    dx = x[rows_, None, :] - x[None, :, :]  # (m, n, B)  y_ij = x_i − x_j, North
    dy = y[rows_, None, :] - y[None, :, :]  # East
    d = np.sqrt(dx * dx + dy * dy)
    adj = None if mask is None else np.broadcast_to(mask, batch + np.shape(mask)[-2:]).reshape((runs,) + np.shape(mask)[-2:])
    # N_i (§III) by its one definition, on (B, m, n) views of the batch-last arrays
    heard = np.moveaxis(neighbour_mask(np.moveaxis(d, -1, 0), p.range_m, adj, rows), 0, -1)  # (m, n, B)
    gain = np.where(heard, interaction_gain(d, p), 0.0)
    sx, sy = (dx * gain).sum(axis=1), (dy * gain).sum(axis=1)  # (m, B), j summed in order
    return -np.stack([sx.T, sy.T], axis=-1).reshape(batch + (len(rows_), 2))  # g(y) = −y [ga − gr − gca]


def interaction_sum_pairs(positions: np.ndarray, p: SwarmParams, mask: np.ndarray | None = None) -> np.ndarray:
    """S_i = Σ_{j∈N_i} g(x_i − x_j) for every boat, ``(..., n, 2)`` (eqs 9, 12): the sparse form
    of :func:`interaction_sum`, over the pairs within the range R only.

    ``positions (..., n, 2)``, finite; ``p.range_m`` must be set (without a range every boat is
    a neighbour and the dense path is the right one). ``mask (..., n, n)``: the adjacency of
    :func:`neighbour_mask`, broadcast against the positions' batch dimensions like the dense
    path does; only its entries for the pairs in range are read.

    N_i(t) = {j ≠ i : ‖x_i − x_j‖ ≤ R, mask[i, j]}: the pairs come from the cell list
    (:func:`fleetctl.guidance.neighbours.pairs_within`, the dense path's distance test), g is
    the same :func:`interaction_gain`, and the sum is accumulated per boat with ``np.bincount``.
    O(n + pairs in range) memory and time per fleet instead of O(n²).
    """
    reach = p.interaction_range_m  # R, or the lattice law's cut-off r when nearer: g = 0 beyond
    if reach is None:
        raise ValueError("interaction_sum_pairs needs swarm.range_m or the lattice law (without either every pair interacts)")
    positions = np.asarray(positions, dtype=np.float64)
    n = positions.shape[-2]
    batch = positions.shape[:-2]
    if mask is not None:
        mask = np.asarray(mask)
        # the dense path broadcasts the mask against the positions: so do we (no copy)
        batch = np.broadcast_shapes(batch, mask.shape[:-2])
        positions = np.broadcast_to(positions, batch + (n, 2))
    b, i, j = pairs_within(positions, reach)  # b indexes the flattened batch
    if mask is not None:
        at = (np.unravel_index(b, batch) if batch else ()) + (i, j)
        heard = np.broadcast_to(mask, batch + (n, n))[at].astype(bool)  # mask[b, i, j] per pair
        b, i, j = b[heard], i[heard], j[heard]
    runs = int(np.prod(batch, dtype=np.int64))
    flat = positions.reshape(runs, n, 2)
    y = flat[b, i] - flat[b, j]  # (P, 2) the dense path's offsets and distances, pair by pair
    d = np.sqrt(np.einsum("...k,...k->...", y, y))
    minus_gain = -interaction_gain(d, p)  # g(y) = −y [ga − gr − gca]
    row = b * n + i  # boat i of run b in the flattened (B n) list
    size = runs * n
    # bincount, not np.add.at: both accumulate repeated indices, bincount is the fast one
    s = np.stack([np.bincount(row, weights=y[:, k] * minus_gain, minlength=size) for k in (0, 1)], axis=-1)
    return s.astype(np.float64, copy=False).reshape(batch + (n, 2))  # empty bincount is int


def saturate(s: np.ndarray, k_mps: float) -> np.ndarray:
    """us_i = k S_i / (1 + ‖S_i‖), so that ‖us_i‖ < k always (eq. 14). ``(..., n, 2)``."""
    norm = np.sqrt(np.einsum("...k,...k->...", s, s))
    return k_mps * s / (1.0 + norm)[..., None]


@dataclass(frozen=True)
class Obstacles:
    """Boats a boat remembers but no longer hears (eq. L3), ``k`` slots for a batch ``(...)``."""

    position_m: np.ndarray  # (..., k, 2) dead-reckoned to now
    shrink_m: np.ndarray  # (..., k) the uncertainty: the distance is taken this much shorter
    mask: np.ndarray  # (..., k) bool: the slot is a remembered obstacle
    # (..., k) bool: the slot is a boat heard where it is (out of the formation: yielded,
    # aborted, fell behind, or no fix with its disc in shrink_m), not a guess: it repels as a
    # boat at the disc's edge would, down to the barrier, not bounded at the floor. None: none such
    exact: np.ndarray | None = None


def obstacle_floor_m(p: SwarmParams) -> float:
    """The nearest distance an obstacle's repulsion is evaluated at (eq. L3): (2η + d_eq)/2."""
    return 0.5 * (2.0 * p.eta_m + p.d_eq_m)


def obstacle_sum(own_m: np.ndarray, obs: Obstacles, p: SwarmParams) -> np.ndarray:
    """The repulsion of remembered obstacles on boats ``own_m (..., m, 2)``, ``(..., m, 2)`` (eq. L3):

        S_i += Σ_o −y_io min(gain(max(d_io − δ_o, (2η + d_eq)/2)), 0)

    the law's own pair function (eq. 9, and L1 for the lattice law) at the distance shortened by
    the obstacle's uncertainty δ_o, repulsive part only: an obstacle never attracts (it is not in
    the centroid either), and its repulsion grows as its dead-reckoned position gets less sure."""
    y = own_m[..., :, None, :] - obs.position_m[..., None, :, :]  # (..., m, k, 2)
    d = np.sqrt(np.einsum("...k,...k->...", y, y))
    # an obstacle's position is a guess: its push is bounded by that of a boat halfway between 2η
    # and d_eq, never the barrier's singular one (measured: without the bound, remembered boats
    # placed wrongly by a 20 s partition squeezed boats that hear each other into 2η)
    if obs.exact is None:
        near = np.maximum(d - obs.shrink_m[..., None, :], obstacle_floor_m(p))
    else:
        exact = obs.exact[..., None, :]
        near = np.maximum(d - obs.shrink_m[..., None, :], np.where(exact, _D_MIN_M, obstacle_floor_m(p)))
    # a boat dead-reckoned onto this one has no direction: no push (its age grows the margin)
    gain = np.where(obs.mask[..., None, :] & (d > _D_MIN_M), np.minimum(interaction_gain(near, p), 0.0), 0.0)
    if obs.exact is not None:
        # an exact obstacle pushes as a boat at the disc's edge would: the pair function's term
        # −y g(‖y‖) with y shortened to the edge's distance (a far disc's long y would drown the
        # pair terms inside the saturation: measured, a 30 m disc squeezed two boats to 0.3 m)
        gain = gain * np.where(exact, near / np.maximum(d, _D_MIN_M), 1.0)
    return -np.einsum("...ijk,...ij->...ik", y, gain)


def swarm_velocity(
    positions: np.ndarray,
    p: SwarmParams,
    mask: np.ndarray | None = None,
    rows: np.ndarray | None = None,
    obstacles: Obstacles | None = None,
) -> np.ndarray:
    """The aggregation term us_i of eq. 14 for every boat (or the boats ``rows``), ``(..., m, 2)``
    m/s; ``obstacles`` adds the remembered boats' repulsion (eq. L3) inside the saturation."""
    s = interaction_sum(positions, p, mask, rows)
    if obstacles is not None:
        own = positions if rows is None else positions[..., rows, :]
        s = s + obstacle_sum(own, obstacles, p)
    return saturate(s, p.k_mps)


def pair_distances(x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
    """Distances of the pairs i < j, ``(..., n(n−1)/2)`` in ``np.triu_indices`` order, from the
    North and East coordinates ``(..., n)``. The cheap form of :func:`pairwise` for checks at
    every physics step (a sixth of the work for n = 4: no offsets, no diagonal, no lower half;
    the pairs' indices cached per n, the arithmetic in place: half the time of a big batch)."""
    i, j = upper_pairs(x_m.shape[-1])
    dx, dy = x_m[..., i], y_m[..., i]  # (fancy indexing: new arrays, safe to work in)
    dx -= x_m[..., j]
    dy -= y_m[..., j]
    dx *= dx
    dy *= dy
    dx += dy
    return np.sqrt(dx, out=dx)


@functools.lru_cache(maxsize=64)
def upper_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``np.triu_indices(n, 1)``, made once per fleet size (read-only: shared by every caller)."""
    i, j = np.triu_indices(n, 1)
    i.flags.writeable = j.flags.writeable = False
    return i, j


def pairs_entered(d_prev: np.ndarray, d_now: np.ndarray, eta_m: float) -> np.ndarray:
    """Pairs that entered d ≤ 2η between two samples (Table I's collision), ``(...,)`` int, from
    pair distances ``(..., P)`` (:func:`pair_distances`)."""
    two_eta = 2.0 * eta_m
    entered = (d_now <= two_eta) & (d_prev > two_eta)
    if not entered.any():  # nearly every physics step: the sum per run is most of the cost
        return np.zeros(entered.shape[:-1], dtype=np.intp)
    return entered.sum(axis=-1)


def collisions_entered(d_prev: np.ndarray, d_now: np.ndarray, eta_m: float) -> np.ndarray:
    """Pairs (i < j) that entered d ≤ 2η between two samples (Table I's collision), ``(...,)`` int,
    from distance matrices ``(..., n, n)``."""
    n = d_now.shape[-1]
    iu = np.triu_indices(n, 1)
    return pairs_entered(d_prev[..., iu[0], iu[1]], d_now[..., iu[0], iu[1]], eta_m)


def algebraic_connectivity(mask: np.ndarray) -> np.ndarray:
    """λ2 of the Laplacian L = Δ − A of the (symmetrised) communication graph (§III), ``(...,)``."""
    a = (mask | np.swapaxes(mask, -1, -2)).astype(float)
    lap = np.einsum("...ij->...i", a)[..., None] * np.eye(a.shape[-1]) - a
    w = np.linalg.eigvalsh(lap)
    return w[..., 1] if a.shape[-1] > 1 else np.zeros(a.shape[:-2])
