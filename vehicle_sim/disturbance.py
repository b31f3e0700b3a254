"""Random disturbances of the boat (paper §IX): Gaussian noise on speed and heading, and the
per-draw position perturbation of Table I, drawn every ``noise_period_s`` and held between.

Draws come from a counter-based generator (SplitMix64 finaliser + Box–Muller) keyed by
(run seed, boat) and indexed by the draw number: the numbers a boat sees depend only on its
key and the time, never on how many other runs are stepped beside it. So one run simulated
alone and the same run inside a batch of thousands are identical to the last bit, and an
emulator process and the batch simulator can share a seed.
"""

from __future__ import annotations

from typing import Any

import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)

CHANNEL_SPEED, CHANNEL_HEADING, CHANNEL_POS_N, CHANNEL_POS_E = 0, 1, 2, 3


def _mix(z: Any) -> Any:  # an ndarray or a numpy scalar of uint64, the same kind back
    """SplitMix64's finaliser: a bijective avalanche on uint64 (wrapping arithmetic)."""
    with np.errstate(over="ignore"):
        z = (z ^ (z >> np.uint64(30))) * _M1
        z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


def boat_keys(run_seeds: np.ndarray | int, n: int) -> np.ndarray:
    """Keys ``(..., n)`` uint64 for boats 1..n of runs with the given seeds ``(...)``."""
    seeds = np.asarray(run_seeds, dtype=np.uint64)[..., None]
    boats = np.arange(1, n + 1, dtype=np.uint64)
    with np.errstate(over="ignore"):
        return _mix(_mix(seeds * _GOLDEN + np.uint64(0x632BE59BD9B4E019)) ^ (boats * _GOLDEN))


def gaussian(keys: np.ndarray, draw: int, channel: int) -> np.ndarray:
    """Standard normal numbers of the shape of ``keys``, for draw number ``draw`` on ``channel``."""
    with np.errstate(over="ignore"):
        base = _mix(keys ^ _mix(np.uint64(draw) * _GOLDEN + np.uint64(channel) * _M2))
        z1 = _mix(base + _GOLDEN)
        z2 = _mix(base + _GOLDEN + _GOLDEN)
    u1 = ((z1 >> np.uint64(11)).astype(np.float64) + 1.0) * (1.0 / 9007199254740992.0)  # (0, 1]
    u2 = (z2 >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)  # [0, 1)
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)


def draw_disturbance(
    keys: np.ndarray,
    draw: int,
    speed_sigma_mps: np.ndarray | float,
    heading_sigma_rad: np.ndarray | float,
    position_sigma_m: np.ndarray | float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Speed noise, heading noise ``(...)`` and position kick ``(..., 2)`` for draw ``draw``.

    Sigmas may be scalars or arrays broadcasting against ``keys`` (Monte Carlo sets)."""
    zero = np.zeros(keys.shape)
    speed = gaussian(keys, draw, CHANNEL_SPEED) * speed_sigma_mps if np.any(speed_sigma_mps) else zero
    head = gaussian(keys, draw, CHANNEL_HEADING) * heading_sigma_rad if np.any(heading_sigma_rad) else zero
    if np.any(position_sigma_m):
        sig = np.asarray(position_sigma_m, float)[..., None]
        kick = np.stack([gaussian(keys, draw, CHANNEL_POS_N), gaussian(keys, draw, CHANNEL_POS_E)], axis=-1) * sig
    else:
        kick = np.zeros(keys.shape + (2,))
    return speed, head, kick
