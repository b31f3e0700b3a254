"""A boat's agent started by hand (docs/deployment.md) refuses a path its fleet cannot follow,
as `fleetctl mission` does (§VIII): exit 2, one line naming the file and the key."""

from __future__ import annotations

import subprocess
from pathlib import Path

import yaml
from _support import CONFIGS, PYTHON, REPO, cli_env


def test_agent_refuses_an_infeasible_path(tmp_path: Path) -> None:
    raw = yaml.safe_load((CONFIGS / "deployment.yaml").read_text())
    raw["path"] = {"kind": "waypoints", "points_m": [[0, 0], [0, 30], [30, 30]], "turn_radius_m": 1}
    f = tmp_path / "sharp.yaml"
    f.write_text(yaml.safe_dump(raw))
    cmd = [PYTHON, "-m", "fleetctl", "agent", "--mission", str(f), "--boat", "1", "--mavlink", "udpout:127.0.0.1:9"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=60, cwd=REPO, env=cli_env())
    assert r.returncode == 2, r.stdout + r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"{f}: path: infeasible") and "Traceback" not in r.stderr


def test_an_agent_started_by_hand_logs_as_it_goes_and_leaves_the_radio_alone(tmp_path: Path) -> None:
    """Its log lines reach its stderr (a run folder's logs/ file under `fleetctl mission`) as they
    happen, so a kill -9 keeps them; and a hand-started agent never applies the mission's
    simulated network model to a real radio unless asked (--degrade)."""
    import os
    import signal
    import time

    from comms.zenoh_config import free_tcp_port

    raw = yaml.safe_load((CONFIGS / "deployment.yaml").read_text())
    raw["network"] = {"dropout": 0.3}
    f = tmp_path / "lossy.yaml"
    f.write_text(yaml.safe_dump(raw))
    log = tmp_path / "agent.log"
    cmd = [PYTHON, "-m", "fleetctl", "agent", "--mission", str(f), "--boat", "1", "--mavlink", "udpout:127.0.0.1:9",
           "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}"]
    with log.open("wb") as fh:
        p = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, cwd=REPO, env=cli_env(), start_new_session=True)
    try:
        end = time.time() + 30
        while time.time() < end and "boat 1 up" not in log.read_text():
            time.sleep(0.2)
    finally:
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=10)
    text = log.read_text()
    line = next((ln for ln in text.splitlines() if "boat 1 up" in ln), None)
    assert line is not None, text[-2000:]
    assert "usvfleet.agent.1 INFO" in line and "simulated network model off" in line, line
