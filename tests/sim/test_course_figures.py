"""A course has no path: its summary says what a course means, not distances to a carrier line
(issue 27, "Honest figures"; docs/conventions.md).

Experiment 1 (four boats gather and hold 90° at 1 m/s) through `fleetctl simulate`, the paper's
boats and the Otter-class ones; experiment 2 keeps its path figures.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from _support import CONFIGS, PYTHON, REPO, cli_env

PATH_KEYS = ("centroid_cross_track_rms_m", "centroid_cross_track_max_m", "convergence_time_s", "path_progress", "path_done")
COURSE_KEYS = ("course_error_rms_deg", "heading_spread_deg", "centroid_speed_mps", "speed_spread_mps")


def _simulate(cfg: Path, out: Path) -> tuple[subprocess.CompletedProcess, dict]:
    r = subprocess.run([PYTHON, "-m", "fleetctl", "simulate", str(cfg), "--out", str(out)], capture_output=True, text=True,
                       timeout=180, cwd=REPO, env=cli_env())
    return r, json.loads((out / "summary.json").read_text())


def test_a_course_reports_agreement_and_spacing_not_a_path(tmp_path: Path) -> None:
    r, s = _simulate(CONFIGS / "paper" / "exp1_aggregation.yaml", tmp_path / "paper")
    assert r.returncode == 0, r.stderr
    assert not any(k in s for k in PATH_KEYS) and s["path_length_m"] is None, {k: s.get(k) for k in PATH_KEYS}
    assert "cross-track" not in r.stdout and "progress" not in r.stdout and "course error RMS" in r.stdout
    # the paper's boats: every one on 90° at 1 m/s, in the 7.3 m square the law predicts
    assert s["course_error_rms_deg"] < 0.01 and s["heading_spread_deg"] < 0.01
    assert s["centroid_speed_mps"] == pytest.approx(1.0, abs=1e-3) and s["speed_spread_mps"] < 1e-3
    assert s["final_mean_neighbour_distance_m"] == pytest.approx(7.30, abs=0.01) and s["collisions"] == 0
    # the Otter-class boats: the same course, but they weave about it (measured 1.58° and 15.0°, 0.085 m/s)
    r, o = _simulate(CONFIGS / "otter" / "exp1_aggregation.yaml", tmp_path / "otter")
    assert r.returncode == 0, r.stderr
    assert 0.5 < o["course_error_rms_deg"] < 3.0 and 10.0 < o["heading_spread_deg"] < 20.0 and 0.05 < o["speed_spread_mps"] < 0.12


def test_course_figures_of_a_known_track() -> None:
    """Boats on 90° at 1 m/s but one 10° off and 10 % faster: the figures say it."""
    from fleetctl.evaluation.metrics import course_figures

    t = np.arange(0.0, 20.0, 0.1)
    heads = np.radians([90.0, 90.0, 90.0, 100.0])
    speeds = np.array([1.0, 1.0, 1.0, 1.1])
    v = speeds[:, None] * np.stack([np.cos(heads), np.sin(heads)], axis=-1)
    pos = t[:, None, None] * v[None]
    f = course_figures(t, pos, np.ones((len(t), 4), bool), np.radians(90.0))
    vc = v.mean(axis=0)
    assert f["course_error_rms_deg"] == pytest.approx(np.degrees(np.arctan2(vc[1], vc[0])) - 90.0, abs=1e-4)
    assert f["centroid_speed_mps"] == pytest.approx(np.hypot(*vc), abs=1e-6)
    assert f["speed_spread_mps"] == pytest.approx(np.std(speeds), abs=1e-6)
    R = abs(np.exp(1j * heads).mean())
    assert f["heading_spread_deg"] == pytest.approx(np.degrees(np.sqrt(-2 * np.log(R))), abs=1e-4)
