"""The rig watching itself in real time (issue 27; fleetctl/ground/rig.py).

Experiment 2 flown in real time at 15× beside four CPU hogs (started here, ended by pid): far
beyond what two cores can keep (docs/benchmarks.md, "The rig watching itself": agents missing
5.8–6.1 % of their ticks against the 3 % allowed; at 10× beside two or four hogs the rig was at
the edge, 1.6–2.8 %). The supervisor must say so first,
exit 1 naming the rig and suggesting --lockstep, with the figures it measured in the summary's
``rig`` block, rather than report the rig's lag as the fleet's collisions. A flight the rig
keeps up with has no verdict (tests/onboard/test_clock_sync.py asserts it of its two flights).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from _support import CONFIGS
from test_mission_hil import assert_all_reaped, fleetctl

pytestmark = pytest.mark.slow


def test_a_starved_real_time_flight_names_the_rig(tmp_path: Path) -> None:
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(4)]
    try:
        r = fleetctl("mission", str(CONFIGS / "paper" / "exp2_path_following.yaml"), "--speedup", "15",
                     "--out", str(tmp_path / "run"), timeout=400)
    finally:
        for h in hogs:
            os.kill(h.pid, signal.SIGKILL)
            h.wait(timeout=10)
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    print(json.dumps(s.get("rig")), s["failures"])
    assert r.returncode == 1, r.stderr[-2000:]
    rig = s["rig"]
    assert rig["verdict"] is not None and s["failures"][0] == rig["verdict"], s["failures"]
    assert s["failures"][0].startswith("the rig could not keep up: ") and s["failures"][0].endswith("fly it with --lockstep")
    assert "the rig could not keep up" in r.stdout + r.stderr
    # the agents missed ticks (the measure that separates a starved rig from a loaded one)
    assert rig["missed_tick_share"] > rig["thresholds"]["missed_tick_share_max"], rig
    assert_all_reaped(s)
