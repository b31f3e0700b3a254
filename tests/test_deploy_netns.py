"""Many computers: network namespaces as hosts (docs/deployment.md).

Four namespaces on a bridge of their own (192.168.78.0/24, made and removed here): three
"boat" hosts, each running its boats' emulators (one `vehicle_sim.multi`) and agents (one
`fleetctl agent A ::: B`, a Zenoh client), and a "ground" host running a Zenoh router session
(`python -m comms.router`) and `fleetctl mission --no-launch`, which supervises and summarises
the fleet over Zenoh only. Skipped where namespaces cannot be made (not root, no `ip`).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml
from _support import CONFIGS, PYTHON, REPO, assert_flown, cli_env

SUBNET = "192.168.78"
ROUTER_IP = f"{SUBNET}.254"
PORT = 7447
BOATS = {"a": [1, 2], "b": [3, 4], "c": [5, 6]}


def sh(*cmd: str) -> None:
    subprocess.run(cmd, check=True, capture_output=True, timeout=10)


def _can_netns() -> bool:
    if os.geteuid() != 0 or shutil.which("ip") is None:
        return False
    probe = f"usvdp{os.getpid() % 100000}"
    try:
        sh("ip", "netns", "add", probe)
        sh("ip", "netns", "del", probe)
        return True
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired):
        return False


@pytest.fixture
def hosts():
    """{name: namespace} for a, b, c (boats) and g (ground: router + supervisor); torn down after."""
    if not _can_netns():
        pytest.skip("network namespaces not permitted here")
    tag = f"{os.getpid() % 10000}"
    ns = {h: f"usvd{tag}{h}" for h in ("a", "b", "c", "g")}
    made: list[str] = []
    try:
        for h, name in ns.items():
            sh("ip", "netns", "add", name)
            made.append(name)
            sh("ip", "-n", name, "link", "set", "lo", "up")
        g = ns["g"]
        sh("ip", "-n", g, "link", "add", "br0", "type", "bridge")
        sh("ip", "-n", g, "addr", "add", f"{ROUTER_IP}/24", "dev", "br0")
        sh("ip", "-n", g, "link", "set", "br0", "up")
        for k, h in enumerate(("a", "b", "c"), start=1):
            host_if, br_if = f"ud{tag}{h}", f"ud{tag}{h}b"
            # made inside the host namespace, so nothing of ours ever appears in the root one
            sh("ip", "-n", ns[h], "link", "add", host_if, "type", "veth", "peer", "name", br_if, "netns", g)
            sh("ip", "-n", ns[h], "addr", "add", f"{SUBNET}.{k}/24", "dev", host_if)
            sh("ip", "-n", ns[h], "link", "set", host_if, "up")
            sh("ip", "-n", g, "link", "set", br_if, "master", "br0", "up")
        yield ns
    finally:
        for name in made:  # deleting a namespace deletes its links (veth pairs go with either end)
            subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=10)


def _start(ns: str, cmd: list[str], log: Path) -> subprocess.Popen:
    fh = log.open("wb")
    return subprocess.Popen(["ip", "netns", "exec", ns, *cmd], cwd=REPO, env=cli_env(), stdout=fh, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, start_new_session=True)


def _end(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            os.kill(p.pid, signal.SIGTERM)
    end = time.time() + 5
    for p in procs:
        try:
            p.wait(timeout=max(0.1, end - time.time()))
        except subprocess.TimeoutExpired:
            os.kill(p.pid, signal.SIGKILL)
            p.wait(timeout=5)


def test_fleet_over_three_hosts_and_a_router(tmp_path: Path, hosts: dict[str, str]) -> None:
    from missionfile import load_mission
    from missionfile.start import initial_poses

    raw = yaml.safe_load((CONFIGS / "scale_32.yaml").read_text())
    raw.update(name="netns", duration_s=45)
    raw["fleet"].update(count=6, start={"kind": "random", "center_m": [0, 0], "radius_m": 15, "heading_deg": 90})
    raw["path"] = {"kind": "line", "start_m": [0, 0], "end_m": [0, 25]}
    mission = tmp_path / "m.yaml"
    mission.write_text(yaml.safe_dump(raw, sort_keys=False))
    m = load_mission(str(mission))
    import numpy as np

    pos, head = initial_poses(m, np.array([m.seed]))
    # 2x: thirteen processes on the 2-core CI host at 5x left the rig behind (setpoints at 7.8 Hz,
    # 7 % of the ticks missed: fleetctl/ground/rig.py's verdict, exit 1); this test is the deployment's
    speedup, fleet, epoch = "2", "netns", f"{time.time():.3f}"
    router = f"tcp/{ROUTER_IP}:{PORT}"
    procs: list[subprocess.Popen] = []
    try:
        procs.append(_start(hosts["g"], [PYTHON, "-m", "comms.router", "--listen", router, "--insecure"], tmp_path / "router.log"))
        for h, boats in BOATS.items():
            emu, agents = [PYTHON, "-m", "vehicle_sim.multi"], [PYTHON, "-m", "fleetctl", "agent"]
            for k, i in enumerate(boats):
                x, y, hd = pos[0, i - 1, 0], pos[0, i - 1, 1], np.degrees(head[0, i - 1])
                emu += [":::"] * (k > 0) + ["--sysid", str(i), "--mission", str(mission), f"--start={x:.3f},{y:.3f},{hd:.2f}",
                                            "--mavlink", f"udpin:127.0.0.1:{14560 + i}", "--speedup", speedup]
                agents += [":::"] * (k > 0) + ["--mission", str(mission), "--boat", str(i), "--mavlink", f"udpout:127.0.0.1:{14560 + i}",
                                               "--fleet", fleet, "--epoch", epoch, "--speedup", speedup,
                                               "--zenoh-mode", "client", "--zenoh-connect", router, "--insecure"]
            procs.append(_start(hosts[h], emu, tmp_path / f"emu_{h}.log"))
            procs.append(_start(hosts[h], agents, tmp_path / f"agents_{h}.log"))
        run = tmp_path / "run"
        sup = subprocess.run(
            ["ip", "netns", "exec", hosts["g"], PYTHON, "-m", "fleetctl", "mission", str(mission), "--no-launch", "--out", str(run),
             "--speedup", speedup, "--fleet", fleet, "--epoch", epoch, "--zenoh-connect", router,
             "--insecure"],  # plain tcp/ between hosts and no keys: the bench's choice (docs/security.md)
            cwd=REPO, env=cli_env(), capture_output=True, text=True, timeout=90,
        )
        assert (run / "summary.json").exists(), sup.stderr[-2000:] + sup.stdout[-2000:]
        s = json.loads((run / "summary.json").read_text())
        # the subject is the deployment (three hosts, a router, every boat flown): asserted below
        # whatever the rig check said of the machine (CI: setpoints at 8.8 Hz of 10, 4.2 % of the
        # ticks missed, on a shared host; the flight itself 0 collisions, progress 1.0)
        assert_flown(sup.returncode, s, sup.stderr)
        assert s["partial"] is False and not s["lost_boats"]
        assert s["collisions"] == 0 and s["path_progress"] > 0.95
        assert sorted(map(int, s["setpoints"]["per_boat"])) == [1, 2, 3, 4, 5, 6]
        assert s["network"]["sent"] > 0 and s["network"]["delivered"] >= 0.95 * s["network"]["sent"]
    finally:
        _end(procs)
    assert all(p.poll() is not None for p in procs)
