"""The run folder (docs/conventions.md): summary.json, telemetry.csv and the plots a person looks at first.

Writers take plain numpy arrays so that the batch simulator and the HIL mission (which records
what its agents and emulators report) fill the same folder the same way.
"""

from __future__ import annotations

import csv
import dataclasses
import datetime as dt
import math
import platform
import sys
from importlib import metadata
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from missionfile import Mission
from missionfile.files import atomic_path, write_json_atomic


def default_out_dir(mission: Mission, root: str = "runs") -> FsPath:
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return FsPath(root) / f"{mission.name}-{stamp}"


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in ("usvfleet", "numpy", "pymavlink", "eclipse-zenoh", "pymap3d", "matplotlib"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return out


def _jsonable(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def resolved_mission(mission: Mission) -> dict[str, Any]:
    """The mission with every default filled in (angles stay in radians, as the fields say)."""
    return _jsonable(mission)


def write_summary(out: FsPath, figures: dict[str, Any], mission: Mission, *, command: str, wall_time_s: float, extra: dict[str, Any] | None = None) -> FsPath:
    doc = {
        **figures,
        **(extra or {}),
        "mission_name": mission.name,
        "mission_file": mission.source,
        "command": command,
        "seed": mission.seed,
        "wall_time_s": round(wall_time_s, 3),
        "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "versions": versions(),
        "argv": sys.argv,
        "mission": resolved_mission(mission),
    }
    path = out / "summary.json"
    return write_json_atomic(path, _jsonable(doc), indent=2)  # never a half-written summary (disk full: none at all)


TELEMETRY_COLUMNS = ("t_s", "vehicle", "x_m", "y_m", "speed_mps", "heading_deg", "speed_ref_mps", "heading_ref_deg")


def write_telemetry(
    out: FsPath,
    t_s: np.ndarray,
    positions_m: np.ndarray,
    speed_mps: np.ndarray,
    heading_rad: np.ndarray,
    speed_ref_mps: np.ndarray,
    heading_ref_rad: np.ndarray,
    vehicle_ids: list[int] | None = None,
) -> FsPath:
    """telemetry.csv, one row per boat per sample. Arrays ``(T, n[, 2])``; NaN rows are skipped."""
    T, n = speed_mps.shape
    ids = vehicle_ids or list(range(1, n + 1))
    path = out / "telemetry.csv"
    with atomic_path(path) as tmp:  # whole or not at all (disk full mid-write)
        _write_telemetry_rows(tmp, t_s, positions_m, speed_mps, heading_rad, speed_ref_mps, heading_ref_rad, ids)
    return path


def _write_telemetry_rows(path: FsPath, t_s: np.ndarray, positions_m: np.ndarray, speed_mps: np.ndarray, heading_rad: np.ndarray,
                          speed_ref_mps: np.ndarray, heading_ref_rad: np.ndarray, ids: list[int]) -> None:
    T, n = speed_mps.shape
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(TELEMETRY_COLUMNS)
        hd = np.degrees(heading_rad)
        hr = np.degrees(heading_ref_rad)
        for k in range(T):
            for i in range(n):
                if not np.isfinite(positions_m[k, i, 0]):
                    continue
                w.writerow(
                    (
                        f"{t_s[k]:.3f}",
                        ids[i],
                        f"{positions_m[k, i, 0]:.3f}",
                        f"{positions_m[k, i, 1]:.3f}",
                        f"{speed_mps[k, i]:.4f}",
                        f"{hd[k, i]:.2f}",
                        f"{speed_ref_mps[k, i]:.4f}",
                        f"{hr[k, i]:.2f}",
                    )
                )
