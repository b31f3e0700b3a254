"""A boat whose computer's clock is 2 s ahead flies as if the clocks agreed (issue 27).

Each agent estimates its clock against its peers' from the clock exchange (comms/clocksync.py,
NTP's four times per peer) and steps its own fleet clock onto the fleet's median; the
supervisor then measures every clock within its limit, lets the fleet go, and reports the
offsets in the summary's ``clocks``. The same fleet of docs/deployment.md flown twice (real
processes on loopback: a router, the emulators, the agents' processes, `fleetctl mission
--no-launch`, as tests/onboard/test_clock.py lays them out): once with every clock right, once
with boat 4's agent on a computer 2 s ahead (the testing-only ``--clock-offset-s 2``). The two
fleets fly at once, side by side on their own ports: in real time at 1x each takes a fraction
of a core, and the rig check of each (asserted below) says whether the machine kept up.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from _support import fly_again_if_rig_judged
from test_clock import _fly

pytestmark = pytest.mark.slow


def test_a_computer_2_s_ahead_flies_as_if_synchronised(tmp_path: Path) -> None:
    def both(tag: str) -> tuple:
        (tmp_path / tag / "synced").mkdir(parents=True)
        (tmp_path / tag / "ahead").mkdir()
        with ThreadPoolExecutor(2) as pool:
            f0 = pool.submit(_fly, tmp_path / tag / "synced", [[(1,), (2,), (3,)], [(4,)]])
            f1 = pool.submit(_fly, tmp_path / tag / "ahead", [[(1,), (2,), (3,)], [(4, "--clock-offset-s", "2")]])
            return f0.result() + f1.result()

    # the figures compared below are the fleet's only where the rig kept up: both flown again once on its verdict
    r0, synced, r1, ahead = fly_again_if_rig_judged(both, lambda got: [got[1], got[3]])
    assert r0.returncode == 0, (r0.stderr[-2000:], synced["failures"])
    assert r1.returncode == 0, (r1.stderr[-2000:], ahead["failures"])
    c = ahead["clocks"]
    print("synced:", synced["centroid_cross_track_rms_m"], synced["clocks"])
    print("ahead:", ahead["centroid_cross_track_rms_m"], c)
    # boat 4 stepped its clock back by the 2 s; the others did not move; the supervisor sees them agree
    assert c["4"]["correction_s"] == pytest.approx(-2.0, abs=0.05), c
    for v in ("1", "2", "3"):
        assert abs(c[v]["correction_s"]) < 0.05, c
        assert c[v]["peers_offset_s"] and all(abs(o) < 0.05 for o in c[v]["peers_offset_s"].values()), c
    assert all(abs(c[v]["offset_s"]) < 0.05 for v in c), c
    assert all(abs(synced["clocks"][v]["correction_s"]) < 0.05 for v in synced["clocks"]), synced["clocks"]
    # the rig kept up with both flights (fleetctl/ground/rig.py): no verdict
    assert synced["rig"]["verdict"] is None and ahead["rig"]["verdict"] is None, (synced["rig"], ahead["rig"])
    # ... and the fleet flew as it does with the clocks right
    assert ahead["collisions"] == 0 and ahead["path_progress"] == pytest.approx(synced["path_progress"], abs=0.02)
    assert ahead["centroid_cross_track_rms_m"] <= 1.2 * synced["centroid_cross_track_rms_m"] + 0.01, (
        ahead["centroid_cross_track_rms_m"], synced["centroid_cross_track_rms_m"])
