"""The run folder's figures stay readable for a big fleet: no legend of 64 boats, no layout warning."""

from __future__ import annotations

import warnings
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np

from fleetctl.guidance import paths
from fleetctl.recording import plots


def test_big_fleet_figures_are_drawn_without_warnings(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    T, n = 200, 64
    t = np.arange(T) * 0.1
    pos = rng.uniform(-50, 50, (1, n, 2)) + np.stack([np.zeros(T), t], 1)[:, None, :]
    heard = rng.uniform(0.7, 1.0, (T, n))
    heard[:3] = np.nan  # before anyone flew
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a tight-layout or all-NaN warning fails the test
        f1 = plots.plot_trajectory(tmp_path, pos, paths.line((0.0, 0.0), (0.0, 57.0)), "64 boats")
        f2 = plots.plot_network(tmp_path, t, heard, np.full(T, 20.0), "64 boats")
    for f in (f1, f2):
        img = mpimg.imread(f)
        assert img.shape[0] > 300 and img.shape[1] > 600
