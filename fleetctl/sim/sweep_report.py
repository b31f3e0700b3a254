"""A sweep's folder: sweep.json (every cell's summary, per-run arrays), sweep.md (the table) and
one figure per swept key (``sweep_<key>.png``: the metrics against that key, one line per
combination of the other keys' values, 95 % intervals as error bars)."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path as FsPath
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .sweep import METRICS, Sweep  # noqa: E402

FIGURE_METRICS = ("p_collision", "cross_track_rms_m", "convergence_time_s", "delivered_share")


def _num(v: Any) -> Any:
    if isinstance(v, float):
        return round(v, 6) if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _num(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_num(x) for x in v]
    return v


def sweep_doc(sw: Sweep, *, mission_file: str, command: str, per_run: bool = True) -> dict[str, Any]:
    doc: dict[str, Any] = {
        "mission_file": mission_file,
        "keys": sw.keys,
        "runs_per_cell": sw.runs,
        "cells": [],
        "wall_time_s": round(sw.wall_time_s, 3),
        "workers": sw.workers,
        "scheduler": sw.scheduler,
        "units": sw.units,
        "cpu_s": round(sum(sw.unit_wall_s), 3),
        "command": command,
    }
    for cell, info, summ, runs in zip(sw.cells, sw.information, sw.summary, sw.per_run):
        entry = {"values": cell.values, "information": info, "mission_name": cell.mission.name, "seed": cell.mission.seed, "metrics": _num(summ)}
        if per_run:
            entry["per_run"] = {k: _num(v.tolist()) for k, v in runs.items()}
        doc["cells"].append(entry)
    return doc


def _cell_fmt(m: dict | None, unit: str) -> str:
    if m is None or m["mean"] is None:
        return "—"
    lo, hi = m["ci95"]
    nd = 3 if unit != "s" else 1
    if lo is None:
        return f"{m['mean']:.{nd}f}"
    return f"{m['mean']:.{nd}f} [{lo:.{nd}f}, {hi:.{nd}f}]"


def sweep_markdown(sw: Sweep, mission_file: str) -> str:
    cols = [(k, label, unit) for k, label, unit in METRICS if any(k in s for s in sw.summary)]
    head = "| " + " | ".join(sw.keys) + " | view | " + " | ".join(f"{label}{f' [{u}]' if u else ''}" for _, label, u in cols) + " |"
    lines = [
        f"Sweep of {mission_file}: {len(sw.cells)} cells × {sw.runs} runs, {sw.workers} workers, {sw.wall_time_s:.1f} s. "
        "Each figure: mean [95 % interval] over the runs (Wilson's interval for probabilities; "
        "convergence time over the runs that converged).",
        "",
        head,
        "|" + "---:|" * (len(sw.keys) + 1 + len(cols)),
    ]
    for cell, info, summ in zip(sw.cells, sw.information, sw.summary):
        vals = " | ".join(str(v) for v in cell.values.values())
        lines.append(f"| {vals} | {info} | " + " | ".join(_cell_fmt(summ.get(k), u) for k, _, u in cols) + " |")
    return "\n".join(lines) + "\n"


def _x(v: Any) -> float | None:
    if isinstance(v, bool):
        return float(v)
    if isinstance(v, (int, float)):
        return float(v)
    return None


def plot_key(out: FsPath, sw: Sweep, key: str) -> FsPath:
    """The metrics against one swept key; the other keys' combinations as separate lines."""
    others = [k for k in sw.keys if k != key]
    groups: dict[tuple, list[int]] = {}
    for c, cell in enumerate(sw.cells):
        groups.setdefault(tuple(str(cell.values[k]) for k in others), []).append(c)
    labels = {k: (label, unit) for k, label, unit in METRICS}
    metrics = [m for m in FIGURE_METRICS if any(sw.summary[c].get(m, {}).get("mean") is not None for c in range(len(sw.cells)))]
    fig, axes = plt.subplots(1, max(1, len(metrics)), figsize=(4.2 * max(1, len(metrics)), 3.6), squeeze=False)
    values = [sw.cells[c].values[key] for c in range(len(sw.cells))]
    numeric = all(_x(v) is not None for v in values)
    cats = list(dict.fromkeys(str(v) for v in values))
    for ax, m in zip(axes[0], metrics):
        for g, idx in groups.items():
            xs = [(_x(sw.cells[c].values[key]) if numeric else cats.index(str(sw.cells[c].values[key]))) for c in idx]
            s = [sw.summary[c].get(m) for c in idx]
            mean = np.array([np.nan if v is None or v["mean"] is None else v["mean"] for v in s])
            lo = np.array([np.nan if v is None or v["ci95"][0] is None else v["ci95"][0] for v in s])
            hi = np.array([np.nan if v is None or v["ci95"][1] is None else v["ci95"][1] for v in s])
            order = np.argsort(np.asarray(xs, float))
            xs_a = np.asarray(xs, float)[order]
            label = ", ".join(f"{k}={v}" for k, v in zip(others, g)) or None
            # (an interval's end can sit a rounding below its mean: matplotlib wants no negative bar)
            yerr = [np.maximum(np.nan_to_num(mean - lo), 0.0)[order], np.maximum(np.nan_to_num(hi - mean), 0.0)[order]]
            ax.errorbar(xs_a, mean[order], yerr=yerr, fmt="o-", capsize=3, label=label)
        name, unit = labels[m]
        ax.set_title(name + (f" [{unit}]" if unit else ""), fontsize=10)
        ax.set_xlabel(key)
        if not numeric:
            ax.set_xticks(range(len(cats)), cats, rotation=20)
        ax.grid(alpha=0.3)
    if len(groups) > 1:
        axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"sweep over {key}: {sw.runs} runs per cell, mean and 95 % interval", fontsize=10)
    fig.tight_layout()
    dest = out / f"sweep_{re.sub(r'[^A-Za-z0-9_.-]+', '_', key)}.png"
    fig.savefig(dest, dpi=100)
    plt.close(fig)
    return dest


def write_sweep(out: FsPath, sw: Sweep, *, mission_file: str, command: str) -> dict[str, Any]:
    """sweep.json, sweep.md and a figure per key in ``out``; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "sweep.json").write_text(json.dumps(sweep_doc(sw, mission_file=mission_file, command=command), indent=1) + "\n")
    (out / "sweep.md").write_text(sweep_markdown(sw, mission_file))
    figs = [plot_key(out, sw, k) for k in sw.keys]
    page = sweep_index(out, sw, mission_file, command, figs)
    return {"json": out / "sweep.json", "md": out / "sweep.md", "figures": figs, "html": page}


def sweep_index(out: FsPath, sw: Sweep, mission_file: str, command: str, figures: list[FsPath]) -> FsPath:
    """``out/index.html``: the sweep's table and figures in one self-contained page (the run
    folders' report.html for a folder of many runs)."""
    from fleetctl.recording.html_report import write_index_html

    cols = [(k, label, unit) for k, label, unit in METRICS if any(k in s for s in sw.summary)]
    columns = list(sw.keys) + ["view"] + [f"{label}{f' [{u}]' if u else ''}" for _, label, u in cols]
    rows = [
        [*(str(v) for v in cell.values.values()), info, *(_cell_fmt(summ.get(k), u) for k, _, u in cols)]
        for cell, info, summ in zip(sw.cells, sw.information, sw.summary)
    ]
    notes = [
        f"{mission_file}: {len(sw.cells)} cells × {sw.runs} runs, {sw.workers} workers, {sw.wall_time_s:.1f} s.",
        "Each figure: mean [95 % interval] over the runs (Wilson's interval for probabilities).",
        f"Made by: {command}",
    ]
    return write_index_html(out, f"Sweep of {mission_file}", columns, rows, figures, notes)
