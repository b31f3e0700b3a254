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
