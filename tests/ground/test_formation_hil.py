"""The lattice law in the agents (issue 12): six default boats over a lossy radio, flown as
processes over MAVLink and Zenoh, finish a waypoint path without any pair entering 2η.

The same mission with the paper's law is not flown here: in the batch simulator it enters 2η
in every run (tests/guidance/test_lattice.py), and docs/formation-safety.md has its HIL figures."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from _support import CONFIGS
from test_mission_hil import assert_all_reaped, fleetctl


@pytest.mark.slow
def test_six_default_boats_lossy_radio_waypoints(tmp_path: Path) -> None:
    raw = yaml.safe_load((CONFIGS / "fleet" / "waypoints_6_lossy.yaml").read_text())
    raw["path"]["points_m"] = [[0, 0], [0, 45], [30, 75], [30, 105]]  # shorter: ≈ 115 s instead of 160
    raw["duration_s"] = 160
    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump(raw, sort_keys=False))
    # in lockstep: the law's logic over a lossy radio (its model drawn in fleet time), the same
    # flight whatever the machine's load (issue 27)
    run = tmp_path / "run"
    r = fleetctl("mission", str(f), "--lockstep", "--out", str(run), "--no-plots", timeout=240)
    s = json.loads((run / "summary.json").read_text())
    assert r.returncode == 0, (s.get("failures"), r.stdout[-2000:], r.stderr[-2000:])
    assert s["collisions"] == 0
    assert s["path_progress"] > 0.99
    # measured 7.45 m in lockstep (the same every time); in real time at 3× it ranged 6.13–6.82 m
    # with the load, which is what the 6.3 m floor of then was set on
    assert s["min_pair_distance_m"] > 7.0
    net = s["network"]
    # the radio's model really dropped 30 % (binomial over ≈ 10⁴ states: σ ≈ 0.5 %) ...
    assert 0.28 < net["dropped_by_cause"].get("dropout", 0) / net["sent"] < 0.32, net
    # ... and the 50 ms jitter reorders a few more (older than the last delivered: dropped as
    # stale); measured 0.335 in lockstep (0.34 in real time quiet, 0.367 on a loaded CI host)
    lost = 1 - net["delivered"] / net["sent"]
    assert 0.31 < lost < 0.36, net
    assert_all_reaped(s)
