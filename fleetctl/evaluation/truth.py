"""Collisions of a mission counted from the emulators' own records, not from agent telemetry.

The supervisor's recordings are what the agents *report*: a sample lost on the way, an agent
killed or a stalled process leaves a gap, and a near-miss inside a gap is never seen. Every
emulator fleetctl launches writes a tlog of every message it sends, on its own side of the
link, so its GLOBAL_POSITION_INT stream (requested at the guidance rate) is complete for as
long as the boat exists. The emulators run the ideal GPS (``vehicle-sim --gps ideal``, the
launcher's choice): that position *is* the boat's true position, to the 1e-7° (≈ 1 cm) of the
message. The emulators fleetctl launches also write their true position at every physics step
beside the tlog (``vehicle-sim --truth``: ``vehicle_<i>.truth``, vehicle_sim.recordings.TruthTrack):
when every boat has one, collisions are counted at the physics rate, as the batch simulator
counts them; otherwise from every fix of every boat (0.1 s apart: a pair closing at ≤ 3 m/s
moves < 0.3 m between two), on one clock.

The clock: a tlog record is stamped with the emulator's wall start plus its emulated time, and
GLOBAL_POSITION_INT carries that emulated time (``time_boot_ms``); their difference is the
emulator's wall start, so the fleet clock of a fix is ``(wall start − epoch) × speedup +
time_boot`` (fleet.json has epoch and speedup). A restarted emulator writes
``vehicle_<i>.restart<k>.tlog``: its fixes continue the boat's.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pymap3d

from fleetctl.evaluation.metrics import count_collisions
from fleetctl.guidance.swarm import pairs_entered
from missionfile import Mission
from vehicle_sim.recordings import read_truth

__all__ = ["tlog_fixes", "truth_track", "true_pair_figures"]

_GPI = 33  # GLOBAL_POSITION_INT
_GPI_LEN = 28  # its payload; MAVLink 2 trims trailing zero bytes
_GAP_FIXES = 3.0  # a boat with no fix for this many fix periods is not interpolated across
_CHUNK_ROWS = 512


def tlog_fixes(path: Path, sysid: int) -> np.ndarray:
    """``(K, 4)``: [tlog stamp s, time_boot s, lat deg, lon deg] of the GLOBAL_POSITION_INT that
    autopilot ``sysid`` (component 1) sent, in file order. Stops at a truncated last record (a
    process killed mid-write) or at bytes that are no record."""
    data = path.read_bytes()
    out: list[tuple[float, float, float, float]] = []
    i, n = 0, len(data)
    while i + 8 + 8 <= n:
        stamp = int.from_bytes(data[i : i + 8], "big") * 1e-6
        j = i + 8
        if data[j] == 0xFD:  # MAVLink 2: len, incompat, compat, seq, sys, comp, msgid (3 bytes)
            ln, signed = data[j + 1], data[j + 2] & 0x01
            src, comp, msgid, hdr = data[j + 5], data[j + 6], int.from_bytes(data[j + 7 : j + 10], "little"), 10
            size = hdr + ln + 2 + (13 if signed else 0)
        elif data[j] == 0xFE:  # MAVLink 1: len, seq, sys, comp, msgid
            ln = data[j + 1]
            src, comp, msgid, hdr = data[j + 3], data[j + 4], data[j + 5], 6
            size = hdr + ln + 2
        else:
            break
        if j + size > n:
            break
        if msgid == _GPI and src == sysid and comp == 1:
            boot_ms, lat, lon = struct.unpack_from("<Iii", data[j + hdr : j + hdr + ln].ljust(_GPI_LEN, b"\0"))
            out.append((stamp, boot_ms * 1e-3, lat * 1e-7, lon * 1e-7))
        i = j + size
    return np.array(out, float).reshape(-1, 4)


def truth_track(path: Path) -> tuple[float, np.ndarray] | None:
    """(wall start [Unix s], ``(K, 3)`` [emulated s, North m, East m]) of a ``.truth`` file
    (vehicle_sim.recordings.TruthTrack); a record cut short by ``kill -9`` is dropped. None when
    the file is not one."""
    return read_truth(path.read_bytes())  # the format's one definition is the writer's


def _process_files(out: Path, vid: int, ext: str) -> list[Path]:
    """Boat ``vid``'s files of one kind (``tlog`` or ``truth``), one an emulator process: its
    first, then every restart's."""
    files = [out / f"vehicle_{vid}.{ext}"] + sorted(out.glob(f"vehicle_{vid}.restart*.{ext}"))
    return [f for f in files if f.exists()]


def _merged(ts: list[np.ndarray], xy: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray] | None:
    """A boat's pieces (its first emulator, then each restart) as one track in time order."""
    if not ts:
        return None
    t, p = np.concatenate(ts), np.concatenate(xy)
    order = np.argsort(t, kind="stable")
    return t[order], p[order]


def _truth_tracks(out: Path, vid: int, epoch_wall_s: float, speedup: float) -> tuple[np.ndarray, np.ndarray] | None:
    """(fleet-clock times, NED positions) of boat ``vid`` from its physics-rate ``.truth`` files,
    or None when it has none."""
    ts, xy = [], []
    for f in _process_files(out, vid, "truth"):
        tr = truth_track(f)
        if tr is None or len(tr[1]) == 0:
            continue
        wall_start, rows = tr
        ts.append((wall_start - epoch_wall_s) * speedup + rows[:, 0])
        xy.append(rows[:, 1:3])
    return _merged(ts, xy)


def _boat_track(out: Path, vid: int, mission: Mission, epoch_wall_s: float, speedup: float) -> tuple[np.ndarray, np.ndarray] | None:
    """(fleet-clock times ``(K,)``, NED positions ``(K, 2)``) of boat ``vid`` over its tlogs."""
    h = mission.home
    ts, xy = [], []
    for f in _process_files(out, vid, "tlog"):
        fx = tlog_fixes(f, vid)
        if len(fx) == 0:
            continue
        wall_start = float(np.median(fx[:, 0] - fx[:, 1]))  # one per emulator process
        north, east, _ = pymap3d.geodetic2ned(fx[:, 2], fx[:, 3], h.alt_m, h.lat, h.lon, h.alt_m)
        ts.append((wall_start - epoch_wall_s) * speedup + fx[:, 1])
        xy.append(np.stack([north, east], axis=1))
    return _merged(ts, xy)


def true_pair_figures(out: Path, mission: Mission, t0_s: float, t_end_s: float) -> dict | None:
    """``collisions`` (entries of a pair into d ≤ 2η: fleetctl.evaluation.metrics.count_collisions) and
    ``min_pair_distance_m`` over mission time [0, ``t_end_s``] from every boat's tlogs, with
    ``fix_rate_hz`` (emulated) and ``step_s`` of the common grid. None when some boat has no
    tlog in ``out`` (not launched by us: its truth is not ours to read) or fleet.json is missing."""
    try:
        fleet = json.loads((out / "fleet.json").read_text())
        epoch, speedup = float(fleet["epoch_wall_s"]), float(fleet["speedup"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    n = mission.count
    # the physics-rate true tracks when every emulator wrote one (launched with --truth), else
    # the tlogs' fixes at the guidance rate
    tracks = [_truth_tracks(out, vid, epoch, speedup) for vid in range(1, n + 1)]
    physics = all(tr is not None for tr in tracks)
    if not physics:
        tracks = [_boat_track(out, vid, mission, epoch, speedup) for vid in range(1, n + 1)]
    if n < 2 or any(tr is None for tr in tracks):
        return None
    periods = [float(np.median(np.diff(t))) for t, _ in tracks if len(t) > 1]  # type: ignore[misc]
    if not periods:
        return None
    period = max(min(periods), 1e-3)
    # fixes: two grid points per fix, so the closest approach between fixes is sampled; truth:
    # the physics step itself (the emulators' steps are not aligned: each is interpolated)
    step = period if physics else period / 2
    grid = t0_s + np.arange(0.0, max(t_end_s, step) + 1e-9, step)
    pos = np.full((len(grid), n, 2), np.nan)
    for k, (t, p) in enumerate(tracks):  # type: ignore[misc]
        if len(t) < 2:
            continue
        idx = np.clip(np.searchsorted(t, grid), 1, len(t) - 1)
        ok = (grid >= t[0]) & (grid <= t[-1]) & (t[idx] - t[idx - 1] <= _GAP_FIXES * period)
        for c in range(2):
            pos[:, k, c] = np.where(ok, np.interp(grid, t, p[:, c]), np.nan)
    # pair distances in chunks of grid rows: (T, P) for 64 boats over a long mission would not
    # fit; each chunk after the first counts its entries from the last row of the one before
    iu = np.triu_indices(n, 1)
    eta = mission.swarm.eta_m
    collisions, dmin, samples, prev = 0, np.inf, 0, None
    for c in range(0, len(grid), _CHUNK_ROWS):
        y = pos[c : c + _CHUNK_ROWS, iu[0]] - pos[c : c + _CHUNK_ROWS, iu[1]]
        dp = np.hypot(y[..., 0], y[..., 1])
        dp = np.where(np.isfinite(dp), dp, np.inf)  # a pair with a boat not there is no pair
        if prev is None:
            collisions += count_collisions(dp, eta)  # inside at the start counts once
        else:
            collisions += int(pairs_entered(np.concatenate([prev[None], dp[:-1]]), dp, eta).sum())
        dmin = min(dmin, float(dp.min()))
        samples += int(np.isfinite(dp).any(axis=1).sum())
        prev = dp[-1]
    return {
        "collisions": collisions,
        "min_pair_distance_m": round(dmin, 6) if np.isfinite(dmin) else None,
        "source": "truth tracks (every physics step)" if physics else "tlog fixes",
        "fix_rate_hz": round(1.0 / period, 3),
        "step_s": round(step, 4),
        "samples": samples,
    }
