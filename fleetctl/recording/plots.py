"""The plots of a run folder: trajectory.png (the paper's Figs 5/7) and profiles.png (Figs 6/8).

Drawn the way the paper draws them: East (y) to the right, North (x) up, metres, equal aspect.
"""

from __future__ import annotations

import warnings
from pathlib import Path as FsPath

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from fleetctl.guidance.paths import Path  # noqa: E402
from missionfile import Area  # noqa: E402

LINES_MAX_BOATS = 8  # above this many boats a figure shows the fleet's spread, not a line per boat
COLOURS = ["tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange", "tab:brown", "tab:pink", "tab:olive"]


def _colour(i: int) -> str:
    return COLOURS[i % len(COLOURS)]


def plot_trajectory(out: FsPath, positions_m: np.ndarray, path: Path, title: str, vehicle_ids: list[int] | None = None,
                    area: Area | None = None) -> FsPath:
    """Boats' tracks, the centroid (dotted), the path (dashed), start (o) and end (▲) markers,
    the operating area's keep_in (blue) and keep_out (red) polygons behind them.
    ``positions_m (T, n, 2)``, NaN where a boat was not in the fleet."""
    T, n = positions_m.shape[:2]
    ids = vehicle_ids or list(range(1, n + 1))
    fig, ax = plt.subplots(figsize=(8, 6.5))
    if area is not None:
        draw_area(ax, area)
    sp = path.position(np.linspace(0, path.length_m, 600))
    ax.plot(sp[:, 1], sp[:, 0], "k--", lw=1.2, label="path")
    for i in range(n):
        tr = positions_m[:, i]
        ok = np.isfinite(tr[:, 0])
        if not ok.any():
            continue
        label = f"boat {ids[i]}" if n <= LINES_MAX_BOATS else (f"{n} boats" if i == 0 else "_nolegend_")
        ax.plot(tr[ok, 1], tr[ok, 0], color=_colour(i), lw=1.0, label=label)
        first, last = tr[ok][0], tr[ok][-1]
        ax.plot(first[1], first[0], "o", color=_colour(i), ms=6)
        ax.plot(last[1], last[0], "^", color=_colour(i), ms=7)
    with np.errstate(invalid="ignore"):
        c = np.nanmean(positions_m, axis=1)
    ax.plot(c[:, 1], c[:, 0], "k:", lw=1.6, label="centroid")
    ax.set_xlabel("y (East) [m]")
    ax.set_ylabel("x (North) [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.set_title(title)
    ax.legend(loc="best", fontsize=8)
    return _save(fig, out / "trajectory.png", dpi=110)


def draw_area(ax: plt.Axes, area: Area) -> None:
    """keep_in filled light blue, keep_outs red, East right and North up (the plots' axes)."""
    if area.keep_in_m:
        r = np.array(area.keep_in_m + area.keep_in_m[:1])
        ax.fill(r[:, 1], r[:, 0], color="#d8ecf7", zorder=0, label="keep_in")
    for k, ring in enumerate(area.keep_out_m):
        r = np.array(ring + ring[:1])
        ax.fill(r[:, 1], r[:, 0], color="#e8a0a0", zorder=0, label="keep_out" if k == 0 else "_nolegend_")


def plot_profiles(
    out: FsPath,
    t_s: np.ndarray,
    speed_mps: np.ndarray,
    heading_rad: np.ndarray,
    speed_ref_mps: np.ndarray,
    heading_ref_rad: np.ndarray,
    title: str,
    vehicle_ids: list[int] | None = None,
) -> FsPath:
    """Speed and heading of each boat (blue) against their references (red), ``(T, n)``."""
    T, n = speed_mps.shape
    ids = vehicle_ids or list(range(1, n + 1))
    rows = min(n, 8)
    fig, axes = plt.subplots(rows, 2, figsize=(11, 1.7 * rows + 1), sharex=True, squeeze=False)
    for i in range(rows):
        a_u, a_p = axes[i]
        a_u.plot(t_s, speed_ref_mps[:, i], color="tab:red", lw=0.9, label="reference")
        a_u.plot(t_s, speed_mps[:, i], color="tab:blue", lw=1.0, label="actual")
        a_u.set_ylabel(f"u{ids[i]} [m/s]")
        a_u.grid(True, alpha=0.3)
        href = np.degrees(_unwrap_nan(heading_ref_rad[:, i]))
        hact = np.degrees(_unwrap_nan(heading_rad[:, i]))
        a_p.plot(t_s, href, color="tab:red", lw=0.9)
        a_p.plot(t_s, hact, color="tab:blue", lw=1.0)
        a_p.set_ylabel(f"ψ{ids[i]} [deg]")
        a_p.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="lower right", fontsize=8)
    axes[-1, 0].set_xlabel("time [s]")
    axes[-1, 1].set_xlabel("time [s]")
    if n > rows:
        axes[0, 1].set_title(f"(first {rows} of {n} boats)", fontsize=8)
    fig.suptitle(title)
    return _save(fig, out / "profiles.png")


def _save(fig: plt.Figure, dest: FsPath, dpi: int = 100) -> FsPath:
    fig.tight_layout()
    fig.savefig(dest, dpi=dpi)
    plt.close(fig)
    return dest


def _unwrap_nan(a: np.ndarray) -> np.ndarray:
    out = np.full_like(a, np.nan)
    ok = np.isfinite(a)
    if ok.any():
        out[ok] = np.unwrap(a[ok])
    return out


def plot_network(
    out: FsPath, t_s: np.ndarray, heard_fraction: np.ndarray, lambda2: np.ndarray, title: str, vehicle_ids: list[int] | None = None
) -> FsPath:
    """Link quality (share of the other boats each agent heard, ``(T, n)``) and the algebraic
    connectivity λ2 of the communication graph (§III), ``(T,)``, over time."""
    T, n = heard_fraction.shape
    ids = vehicle_ids or list(range(1, n + 1))
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 5.5), sharex=True)
    if n <= LINES_MAX_BOATS:
        for i in range(n):
            a1.plot(t_s, heard_fraction[:, i], color=_colour(i), lw=0.9, label=f"boat {ids[i]}")
    else:
        # a line per boat is unreadable for a big fleet: the spread, and the boat that heard least
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # samples where no boat flew are all NaN
            lo, hi, mean = np.nanmin(heard_fraction, 1), np.nanmax(heard_fraction, 1), np.nanmean(heard_fraction, 1)
            per_boat = np.nanmean(heard_fraction, 0)
        worst = int(np.nanargmin(per_boat)) if np.isfinite(per_boat).any() else 0
        a1.fill_between(t_s, lo, hi, color="tab:blue", alpha=0.2, lw=0, label=f"range over the {n} boats")
        a1.plot(t_s, mean, color="tab:blue", lw=1.0, label="mean")
        a1.plot(t_s, heard_fraction[:, worst], color="tab:red", lw=0.8, label=f"boat {ids[worst]} (least heard on average)")
    a1.set_ylabel("neighbours heard [share]")
    a1.set_ylim(-0.05, 1.05)
    a1.grid(True, alpha=0.3)
    a1.legend(loc="lower right", fontsize=8, ncol=min(n, 4))
    a2.plot(t_s, lambda2, color="k", lw=1.0)
    a2.axhline(0.0, color="tab:red", lw=0.8, ls="--")
    a2.set_ylabel("λ2 (algebraic connectivity)")
    a2.set_xlabel("time [s]")
    a2.grid(True, alpha=0.3)
    fig.suptitle(title)
    return _save(fig, out / "network.png")
