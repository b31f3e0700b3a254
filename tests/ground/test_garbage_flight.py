"""20,000 pieces of garbage at a flying fleet (issue 15): datagrams at the agents' MAVLink
sockets, puts on the fleet's Zenoh keys, junk TCP connections to its endpoints. The mission must
not notice: exit 0, no entry into 2η, every boat flying to the end. Flown in lockstep (issue 27):
what is asserted is the fleet's logic under garbage, not the rig's speed, so the same flight
whatever the load; the garbage arrives while the steps run, as on a radio."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from _support import CONFIGS, PYTHON, REPO, TESTS, cli_env

EXP2 = CONFIGS / "paper" / "exp2_path_following.yaml"


@pytest.mark.slow
def test_garbage_at_the_agents_and_at_zenoh_during_exp2(tmp_path: Path) -> None:
    run = tmp_path / "run"
    mission = subprocess.Popen(
        [PYTHON, "-m", "fleetctl", "mission", str(EXP2), "--lockstep", "--no-plots", "--out", str(run)],
        cwd=REPO, env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    spec = {"run": str(run), "datagrams": 10000, "puts": 10000, "max_wall_s": 90}
    attacker = subprocess.run(
        [PYTHON, str(TESTS / "_garbage_attacker.py"), json.dumps(spec)],
        cwd=REPO, env=cli_env(), capture_output=True, text=True, timeout=120,
    )
    out, err = mission.communicate(timeout=240)
    assert attacker.returncode == 0, attacker.stderr[-2000:]
    sent = json.loads(attacker.stdout.strip().splitlines()[-1])
    assert sent["datagrams"] == 10000 and sent["puts"] == 10000, sent
    assert len(sent["agent_ports"]) >= 4, sent  # every agent's MAVLink socket was hit
    s = json.loads((run / "summary.json").read_text())
    assert mission.returncode == 0, (s.get("failures"), err[-2000:])
    assert s["collisions"] == 0
    assert s["path_progress"] >= 0.95
    assert s["lost_boats"] == []
    # the garbage reached every agent and was refused, not ignored by accident (measured: all
    # 10,000 puts at each of the 4 agents)
    assert s["network"]["invalid_payloads"] >= 0.9 * 4 * sent["puts"], s["network"]
