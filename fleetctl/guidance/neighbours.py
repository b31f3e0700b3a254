"""Range-limited neighbour search without the n × n offsets: a uniform-grid cell list.

With a visibility radius R (paper §III) every boat interacts with the few boats within R, but
forming all x_i − x_j costs O(n²) memory and time per fleet. Binning the boats into square cells
of side R means that a boat's neighbours lie in its own cell or one of the 8 around it, so only
those candidates are tested: O(n + candidates) per fleet, with candidates ≈ (9/π)·(neighbours + 1)
per boat when the fleet is spread evenly.

Pure numpy, no Python loop over boats or batches: every leading batch dimension is flattened
into one list of boats, the cells get one integer key each (the batch is folded into the key,
so boats of different runs never meet), and the keys are sorted once; the 9 cells around each
boat are then looked up with ``np.searchsorted`` (as 3 strips of 3 cells) and expanded into
candidate pairs with ``np.repeat``. No I/O, no clocks.
"""

from __future__ import annotations

import numpy as np

# the columns of the 3 × 3 block of cells around a boat's own, in cells
_DX = np.array([-1, 0, 1], dtype=np.int64)
_EPS = np.finfo(np.float64).eps
# cell indices (times the number of runs, see vx below) are computed in float64 and then
# converted: keep them inside the integers float64 represents exactly, far from int64's limit
_MAX_CELLS = 2.0**52


def pairs_within(positions: np.ndarray, range_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All ordered pairs (i, j), i ≠ j, of boats of the same run with ‖x_i − x_j‖ ≤ ``range_m``.

    ``positions (..., n, 2)``: North, East in metres, finite (no NaN or inf). The leading batch
    dimensions are flattened in C order (``np.ravel_multi_index`` of the batch index).

    Returns ``(batch, i, j)``, three 1-D ``int64`` arrays of the same length P (the number of
    ordered pairs in range: each unordered pair appears twice, as (i, j) and (j, i)); ``batch``
    indexes the flattened batch (0 when there are no batch dimensions). Pairs come grouped by
    (batch, i), both ascending; within a boat, j is in cell order, not sorted.

    The distance test is the one of ``swarm.pairwise`` and ``swarm.neighbour_mask``
    (``sqrt(y·y) <= range_m`` on y = x_i − x_j), so the pair set is the dense mask's, boats
    exactly at range and coincident boats included.
    """
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim < 2 or positions.shape[-1] != 2:
        raise ValueError(f"positions must be (..., n, 2), got {positions.shape}")
    range_m = float(range_m)
    if not range_m > 0.0:
        raise ValueError(f"range_m must be > 0, got {range_m}")
    n = positions.shape[-2]
    B = int(np.prod(positions.shape[:-2], dtype=np.int64))  # explicit: reshape(-1, 0, 2) is ambiguous
    flat = positions.reshape(B, n, 2)
    if B == 0 or n < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64)
    if not np.all(np.isfinite(flat)):
        raise ValueError("positions must be finite for the cell list (NaN or inf found)")

    # cell coordinates from each run's own lower-left corner, so they start at 0 whatever the
    # coordinates and boats of different runs can share one key space below
    origin = flat.min(axis=1, keepdims=True)  # (B, 1, 2)
    rel = flat - origin  # ≥ 0 exactly: rounding is monotonic
    extent = float(rel.max()) / range_m  # the widest run's extent, in cells
    if (extent + 3.0) * B > _MAX_CELLS:
        raise ValueError(f"fleet spans {extent:.3g} cells of {range_m} m: too many for int64 cell keys")
    # cells a hair larger than R: two boats exactly R apart must land in the same or adjacent
    # cells, but the subtraction and division above round (relative error ≈ ε per boat, i.e.
    # ε·extent cells absolute), so floor could otherwise put them two cells apart and miss the pair
    side = range_m * (1.0 + 1e-9 + 16.0 * _EPS * extent)
    cell = np.floor(rel / side).astype(np.int64).reshape(-1, 2)  # (N, 2), N = B n boats
    N = cell.shape[0]
    batch_of = np.repeat(np.arange(B, dtype=np.int64), n)  # (N,)

    # one integer key per cell: x folds the run in (each run gets its own block of columns, with
    # a free column either side so that x ± 1 never reaches the next run), then both axes are
    # ranked among the occupied values and their ± 1 neighbours; because those are all in the
    # ranked set, rank(v ± 1) = rank(v) ± 1, the ranks stay below 3N and the key x·ny + y below
    # 9N², whatever the fleet's extent (boats far apart cannot overflow int64)
    span_x = int(cell[:, 0].max()) + 3
    vx = batch_of * span_x + cell[:, 0] + 1
    vy = cell[:, 1] + 1
    rx, _ = _rank_with_neighbours(vx)
    ry, uy = _rank_with_neighbours(vy)
    ny = np.int64(len(uy))
    key = rx * ny + ry  # (N,)
    order = np.argsort(key, kind="stable")  # boats grouped by cell
    sorted_key = key[order]

    # for every boat, the 3 × 3 cells around it as 3 strips: with key = x·ny + y, the cells
    # (x + dx, y − 1), (x + dx, y), (x + dx, y + 1) have consecutive keys, so each strip is one
    # run [lo, hi) of the sorted list (2 binary searches per strip instead of 2 per cell); y ± 1
    # are ranks in [0, ny) (see above), so a strip never runs into the next column
    strip = (rx[:, None] + _DX) * ny + ry[:, None]  # (N, 3) key of each strip's middle cell
    lo = np.searchsorted(sorted_key, strip - 1, side="left")
    hi = np.searchsorted(sorted_key, strip + 1, side="right")
    count = (hi - lo).ravel()  # (3N,) candidates per (boat, strip)

    # expand into candidate pairs without a loop: boat f repeated once per candidate, and the
    # candidate's place in the sorted list = its strip's lo + its place within the strip, i.e.
    # its place among all candidates minus where its strip's candidates start
    total = int(count.sum())
    start = np.cumsum(count) - count  # (3N,)
    slot = np.arange(total, dtype=np.int64) + np.repeat(lo.ravel() - start, count)  # (total,)
    cand_i = np.repeat(np.arange(N, dtype=np.int64), count.reshape(N, -1).sum(axis=1))  # flat boat f
    cand_j = order[slot]

    # the exact test, with the dense path's arithmetic (offset, then sqrt of the dot product)
    pts = flat.reshape(-1, 2)
    y = pts[cand_i] - pts[cand_j]
    d = np.sqrt(np.einsum("...k,...k->...", y, y))
    keep = (cand_i != cand_j) & (d <= range_m)
    fi, fj = cand_i[keep], cand_j[keep]
    return fi // n, fi % n, fj % n


def _rank_with_neighbours(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ranks ``(N,)`` of integer values ``v (N,)`` among the sorted set ``u`` of all v − 1, v,
    v + 1 (returned too), so that rank(v ± 1) = rank(v) ± 1 and every rank fits in [0, 3N)."""
    u = np.unique(np.concatenate((v - 1, v, v + 1)))
    return np.searchsorted(u, v).astype(np.int64), u
