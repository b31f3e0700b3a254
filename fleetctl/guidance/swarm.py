"""Swarm aggregation: attraction/repulsion potentials with saturation (paper §VI and §IX).

All functions are pure numpy and vectorised over leading batch dimensions: positions are
``(..., n, 2)`` (North, East in metres), neighbour masks ``(..., n, n)`` with ``mask[..., i, j]``
True when boat i hears boat j. Nothing here knows about sockets or clocks.
"""

from __future__ import annotations

import numpy as np

from missionfile import SwarmParams

_D_MIN_M = 1e-9  # below this two boats are coincident: the direction is undefined, g = 0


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
    return np.where(d > _D_MIN_M, gain, 0.0)


def neighbour_mask(d: np.ndarray, range_m: float | None, adjacency: np.ndarray | None = None) -> np.ndarray:
    """Who hears whom, ``(..., n, n)`` bool: within visibility range R (§III), never oneself,
    and-ed with any given adjacency (dropout, partitions, a network model's delivery mask)."""
    n = d.shape[-1]
    mask = ~np.eye(n, dtype=bool)
    if range_m is not None:
        mask = mask & (d <= range_m)
    else:
        mask = np.broadcast_to(mask, d.shape)
    if adjacency is not None:
        mask = mask & adjacency
    return mask


def interaction_sum(positions: np.ndarray, p: SwarmParams, mask: np.ndarray | None = None) -> np.ndarray:
    """S_i = Σ_{j∈N_i} g(x_i − x_j), ``(..., n, 2)`` (eqs 9, 12)."""
    y, d = pairwise(positions)
    m = neighbour_mask(d, p.range_m, mask)
    gain = np.where(m, interaction_gain(d, p), 0.0)
    return -np.einsum("...ijk,...ij->...ik", y, gain)  # g(y) = −y [ga − gr − gca]


def saturate(s: np.ndarray, k_mps: float) -> np.ndarray:
    """us_i = k S_i / (1 + ‖S_i‖), so that ‖us_i‖ < k always (eq. 14). ``(..., n, 2)``."""
    norm = np.sqrt(np.einsum("...k,...k->...", s, s))
    return k_mps * s / (1.0 + norm)[..., None]


def swarm_velocity(positions: np.ndarray, p: SwarmParams, mask: np.ndarray | None = None) -> np.ndarray:
    """The aggregation term us_i of eq. 14 for every boat, ``(..., n, 2)`` m/s."""
    return saturate(interaction_sum(positions, p, mask), p.k_mps)


def pair_distances(x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
    """Distances of the pairs i < j, ``(..., n(n−1)/2)`` in ``np.triu_indices`` order, from the
    North and East coordinates ``(..., n)``. The cheap form of :func:`pairwise` for checks at
    every physics step (a sixth of the work for n = 4: no offsets, no diagonal, no lower half)."""
    i, j = np.triu_indices(x_m.shape[-1], 1)
    dx, dy = x_m[..., i] - x_m[..., j], y_m[..., i] - y_m[..., j]
    return np.sqrt(dx * dx + dy * dy)


def pairs_entered(d_prev: np.ndarray, d_now: np.ndarray, eta_m: float) -> np.ndarray:
    """Pairs that entered d ≤ 2η between two samples (Table I's collision), ``(...,)`` int, from
    pair distances ``(..., P)`` (:func:`pair_distances`)."""
    two_eta = 2.0 * eta_m
    return ((d_now <= two_eta) & (d_prev > two_eta)).sum(axis=-1)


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
