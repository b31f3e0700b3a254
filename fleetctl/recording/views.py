"""A run's views from arrays: ``fleet.mcap`` and ``report.html`` for ``fleetctl simulate``, and
``fleetctl export RUN_DIR --mcap`` for an older run folder (from its telemetry.csv).
"""

from __future__ import annotations

import csv
import datetime as dt
import json
import math
import time
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from fleetctl.guidance.paths import Path
from missionfile import ConfigError, Mission, load_mission

from .html_report import write_report_html
from .mcap_writer import MCAP_NAME, FleetRecorder


def record_arrays(
    out: FsPath, mission: Mission, path: Path, t_s: np.ndarray, positions_m: np.ndarray, speed_mps: np.ndarray,
    heading_rad: np.ndarray, speed_ref_mps: np.ndarray, heading_ref_rad: np.ndarray, s_m: np.ndarray | None = None,
    events: list[dict[str, Any]] | None = None, epoch_wall_s: float | None = None,
) -> FsPath:
    """fleet.mcap of a recorded fleet: ``t_s (T,)`` mission time, ``positions_m (T, n, 2)``,
    the rest ``(T, n)``, ``s_m`` the virtual target, ``(T,)`` shared or ``(T, n)`` each boat's
    own; NaN where a boat was not in the fleet."""
    epoch = time.time() if epoch_wall_s is None else epoch_wall_s
    s = np.full(len(t_s), np.nan) if s_m is None else np.asarray(s_m, float)
    with FleetRecorder(out, mission, path, epoch_wall_s=epoch) as rec:
        ev = sorted(events or [], key=lambda e: -math.inf if e.get("t_s") is None else e["t_s"])
        k_ev = 0
        for k in range(len(t_s)):
            while k_ev < len(ev) and (ev[k_ev].get("t_s") is None or ev[k_ev]["t_s"] <= t_s[k]):
                e = ev[k_ev]
                rec.event(e.get("t_s"), str(e.get("kind", "event")), e.get("boat"), str(e.get("detail", "")))
                k_ev += 1
            rec.boats(float(t_s[k]), positions_m[k, :, 0], positions_m[k, :, 1], speed_mps[k], heading_rad[k],
                      speed_ref_mps[k], heading_ref_rad[k], s[k])
        for e in ev[k_ev:]:
            rec.event(e.get("t_s"), str(e.get("kind", "event")), e.get("boat"), str(e.get("detail", "")))
    return out / MCAP_NAME


def write_views(
    out: FsPath, mission: Mission, path: Path, t_s: np.ndarray, positions_m: np.ndarray, speed_mps: np.ndarray,
    heading_rad: np.ndarray, speed_ref_mps: np.ndarray, heading_ref_rad: np.ndarray, s_m: np.ndarray | None = None,
) -> tuple[FsPath, FsPath]:
    """``fleet.mcap`` and ``report.html`` of a simulated run (arrays as :func:`record_arrays`),
    after its summary.json (whose failures end the event log)."""
    t_end = float(t_s[-1]) if len(t_s) else 0.0
    events = [{"t_s": 0.0, "kind": "go", "detail": f"{mission.count} boats (simulate)"}]
    try:
        failures = json.loads((out / "summary.json").read_text()).get("failures", [])
    except (OSError, ValueError):
        failures = []
    events += [{"t_s": t_end, "kind": "failed", "detail": str(f)} for f in failures]
    events.append({"t_s": t_end, "kind": "end", "detail": f"{t_end:.1f} s simulated"})
    mcap = record_arrays(out, mission, path, t_s, positions_m, speed_mps, heading_rad, speed_ref_mps, heading_ref_rad, s_m, events)
    return mcap, write_report_html(out)


def read_telemetry_csv(file: FsPath) -> dict[str, Any]:
    """telemetry.csv → arrays on its own time grid: ``t_s (T,)``, ``ids``, ``positions_m (T, n, 2)``,
    ``speed_mps``, ``heading_rad``, ``speed_ref_mps``, ``heading_ref_rad`` ``(T, n)`` (NaN: no row)."""
    rows = []
    with open(file, newline="") as fh:
        for k, r in enumerate(csv.DictReader(fh)):
            try:
                rows.append((float(r["t_s"]), int(r["vehicle"]), float(r["x_m"]), float(r["y_m"]), float(r["speed_mps"]),
                             float(r["heading_deg"]), float(r["speed_ref_mps"]), float(r["heading_ref_deg"])))
            except (KeyError, TypeError, ValueError):
                raise ValueError(f"{file}: row {k + 2}: expected the columns of telemetry.csv with numbers") from None
    if not rows:
        raise ValueError(f"{file}: no telemetry rows")
    a = np.array(rows)
    times, ti = np.unique(np.round(a[:, 0], 3), return_inverse=True)
    ids = sorted({int(v) for v in a[:, 1]})
    col = {v: i for i, v in enumerate(ids)}
    ci = np.array([col[int(v)] for v in a[:, 1]])
    grid = np.full((len(times), len(ids), 6), np.nan)
    grid[ti, ci] = a[:, 2:8]
    return {
        "t_s": times, "ids": ids, "positions_m": grid[..., 0:2], "speed_mps": grid[..., 2],
        "heading_rad": np.radians(grid[..., 3]), "speed_ref_mps": grid[..., 4], "heading_ref_rad": np.radians(grid[..., 5]),
    }


def _created_epoch(summary: dict[str, Any]) -> float | None:
    try:
        return dt.datetime.fromisoformat(summary["created"]).timestamp() - float(summary.get("wall_time_s", 0.0))
    except (KeyError, TypeError, ValueError):
        return None


def export_run(run_dir: FsPath, mission_file: str | None = None) -> tuple[FsPath, FsPath]:
    """Rebuild ``fleet.mcap`` (and ``report.html``) of a run folder from its telemetry.csv, the
    events of its summary.json and its mission file. No virtual target (telemetry.csv has none)."""
    from fleetctl.sim.batch import path_for

    run_dir = FsPath(run_dir)
    summary_file = run_dir / "summary.json"
    summary: dict[str, Any] = {}
    if summary_file.exists():
        try:
            summary = json.loads(summary_file.read_text())
        except ValueError:
            raise ConfigError(str(summary_file), "(file)", "not valid JSON") from None
    src = mission_file or summary.get("mission_file")
    if not src:
        raise ConfigError(str(summary_file), "mission_file", "missing: give the mission with --mission FILE")
    if not FsPath(src).exists():
        raise ConfigError(str(summary_file), "mission_file", f"{src} not found: give the mission with --mission FILE")
    mission = load_mission(src)
    if "seed" in summary and isinstance(summary["seed"], int):
        mission = mission.with_seed(summary["seed"])
    tel_file = run_dir / "telemetry.csv"
    if not tel_file.exists():
        raise ConfigError(str(run_dir), "telemetry.csv", "not found: not a run folder")
    try:
        tel = read_telemetry_csv(tel_file)
    except ValueError as exc:
        raise ConfigError(str(tel_file), "(rows)", str(exc).split(": ", 1)[-1]) from None
    n = mission.count
    if max(tel["ids"]) > n:
        raise ConfigError(str(tel_file), "vehicle", f"boat {max(tel['ids'])} but the mission {src} has {n} boats")
    T = len(tel["t_s"])
    full = {k: np.full((T, n), np.nan) for k in ("speed_mps", "heading_rad", "speed_ref_mps", "heading_ref_rad")}
    pos = np.full((T, n, 2), np.nan)
    cols = [v - 1 for v in tel["ids"]]
    pos[:, cols] = tel["positions_m"]
    for k in full:
        full[k][:, cols] = tel[k]
    mcap = record_arrays(
        run_dir, mission, path_for(mission), tel["t_s"], pos, full["speed_mps"], full["heading_rad"], full["speed_ref_mps"],
        full["heading_ref_rad"], None, events=summary.get("events"), epoch_wall_s=_created_epoch(summary),
    )
    return mcap, write_report_html(run_dir)
