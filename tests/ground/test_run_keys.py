"""A run's own keys never touch a disk (issue 15: "keys removed on every exit path").

`fleetctl mission` with `security.mavlink_signing: true` and no key in the mission makes per-boat
MAVLink keys for the run, and a command key for the supervisor protocol: in-memory files
(memfd) handed to the children as inherited descriptors (fleetctl/ground/security.py). A kill -9 of the
supervisor, the agents' dead-man exit and `fleetctl stop` then leave no key anywhere: not in
TMPDIR (where a per-run key folder used to stay behind), not in the run folder.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from _support import PYTHON, REPO, cli_env

from fleetctl.ground.security import fd_path, memory_key_file, provision
from fleetctl.keys import read_key_file
from missionfile import parse_mission

KEY = bytes(range(32))


def test_an_in_memory_key_file_is_private_sealed_and_read_by_a_child() -> None:
    fd = memory_key_file(KEY)
    try:
        assert read_key_file(fd_path(fd)) == KEY  # mode 0600: the key-file rules hold as on disk
        assert os.fstat(fd).st_mode & 0o777 == 0o600
        with pytest.raises(PermissionError):  # sealed: nobody holding it can change it
            os.write(fd, b"0" * 65)
        code = "import sys; from pathlib import Path; print(Path(sys.argv[1]).read_text().strip())"
        r = subprocess.run([sys.executable, "-c", code, fd_path(fd)], pass_fds=(fd,), capture_output=True, text=True, timeout=30)
        assert r.returncode == 0 and r.stdout.strip() == KEY.hex()
        # close-on-exec: a child it is not passed to does not get it
        r = subprocess.run([sys.executable, "-c", code, fd_path(fd)], capture_output=True, text=True, timeout=30)
        assert r.returncode != 0
    finally:
        os.close(fd)


def test_provision_hands_each_process_only_its_keys(tmp_path: Path) -> None:
    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump({"name": "k", "fleet": {"count": 3}, "path": {"kind": "line", "start_m": [0, 0], "end_m": [50, 0]},
                                 "security": {"mavlink_signing": True}}))
    keys = provision(parse_mission(yaml.safe_load(f.read_text()), str(f)), [1, 2, 3])
    try:
        assert keys.command_source == "per_run" and isinstance(keys.command, dict) and sorted(keys.command) == [1, 2, 3]
        assert all(p.startswith("/dev/fd/") for p in [*keys.mavlink.values(), *keys.command_files.values()])
        # independent keys: per boat its MAVLink key and its own command key (the supervisor holds every boat's)
        assert len({read_key_file(p) for p in [*keys.mavlink.values(), *keys.command_files.values()]}) == 6
        assert all(keys.command[v].lookup(keys.command[v].entries()[0].kid, 0.0) == read_key_file(keys.command_files[v]) for v in (1, 2, 3))
        emu2, agent2 = keys.pass_fds("vehicle-sim", [2]), keys.pass_fds("agent", [2])
        assert len(emu2) == 1 and len(agent2) == 2 and set(emu2) < set(agent2)
        assert keys.command_args(2) == ["--command-key-file", keys.command_files[2]]
        assert not list(tmp_path.glob("**/*.key"))
    finally:
        keys.close()
    assert keys.fds == {}


def _running(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_kill_9_of_the_supervisor_leaves_no_key_anywhere(tmp_path: Path) -> None:
    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump({
        "name": "keys", "duration_s": 60, "seed": 1, "failsafe": {"supervisor_timeout_s": 2.0},
        "fleet": {"count": 2, "start": {"kind": "explicit", "positions_m": [[0, -4], [0, 4]], "headings_deg": [0, 0]}},
        "path": {"kind": "line", "start_m": [0, 0], "end_m": [200, 0]}, "security": {"mavlink_signing": True},
    }))
    run, tmpdir = tmp_path / "run", tmp_path / "tmpdir"
    tmpdir.mkdir()
    env = {**cli_env(), "TMPDIR": str(tmpdir)}  # where a per-run key folder would go (tempfile)
    log = (tmp_path / "mission.log").open("w")
    p = subprocess.Popen([PYTHON, "-m", "fleetctl", "mission", str(f), "--speedup", "5", "--out", str(run)], stdout=log,
                         stderr=subprocess.STDOUT, cwd=REPO, env=env, start_new_session=True)
    pids: list[int] = []
    try:
        end = time.time() + 60
        ev = run / "events.jsonl"
        while not (ev.exists() and '"go"' in ev.read_text()):
            assert p.poll() is None and time.time() < end, (tmp_path / "mission.log").read_text()[-2000:]
            time.sleep(0.1)
        procs = json.loads((run / "fleet.json").read_text())["processes"]
        pids = [e["pid"] for e in procs]
        # the keys, as a process of the same user could read them from the children (the same
        # access a 0600 file gives): each child reads /dev/fd/<n>, an in-memory file
        keys = set()
        for e in procs:
            args = Path(f"/proc/{e['pid']}/cmdline").read_bytes().split(b"\0")
            for flag in (b"--signing-key-file", b"--command-key-file"):
                if flag in args:
                    path = args[args.index(flag) + 1].decode()
                    assert path.startswith("/dev/fd/"), path
                    fd = path.rsplit("/", 1)[1]
                    assert "memfd:" in os.readlink(f"/proc/{e['pid']}/fd/{fd}")
                    keys.add(Path(f"/proc/{e['pid']}/fd/{fd}").read_text().strip())
        assert len(keys) == 4, keys  # two boats' MAVLink keys, each boat's own command key
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=5)
        agents = [e["pid"] for e in procs if e["role"] == "agent"]
        end = time.time() + 10
        while any(_running(a) for a in agents) and time.time() < end:
            time.sleep(0.1)
        assert not any(_running(a) for a in agents)  # the dead-man exit
        r = subprocess.run([PYTHON, "-m", "fleetctl", "stop", str(run)], capture_output=True, text=True, timeout=20, cwd=REPO, env=env)
        assert r.returncode == 0, r.stderr
        assert not any(_running(pid) for pid in pids)
    finally:
        if p.poll() is None:
            os.kill(p.pid, signal.SIGKILL)
        for pid in pids:
            if _running(pid):
                os.kill(pid, signal.SIGKILL)
        log.close()
    assert list(tmpdir.iterdir()) == []
    for folder in (run, tmpdir, tmp_path):
        for file in folder.rglob("*"):
            if file.is_file():
                data = file.read_bytes()
                for k in keys:
                    assert k.encode() not in data and bytes.fromhex(k) not in data, f"key in {file}"


def test_which_command_key(tmp_path: Path) -> None:
    """The fleet key when the mission has one; a per-run key when the supervisor launches the
    agents; none (commands unauthenticated, the supervisor warns) with --no-launch and no fleet key."""
    from fleetctl.keys import write_fleet_key

    key_file = write_fleet_key(tmp_path / "keys")
    base = {"name": "k", "fleet": {"count": 2}, "path": {"kind": "line", "start_m": [0, 0], "end_m": [50, 0]}}
    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump(base))
    m = parse_mission(yaml.safe_load(f.read_text()), str(f))
    no_launch = provision(m, [1, 2], launch=False)
    assert (no_launch.command, no_launch.command_source, no_launch.command_args(1), no_launch.fds) == (None, None, [], {})
    f.write_text(yaml.safe_dump({**base, "security": {"fleet_key_file": str(key_file)}}))
    m = parse_mission(yaml.safe_load(f.read_text()), str(f))
    for launch in (True, False):
        keys = provision(m, [1, 2], launch=launch)
        # agents read the fleet key themselves: no descriptor, no --command-key-file
        assert keys.command == read_key_file(key_file) and keys.command_source == "fleet_key" and keys.command_args(1) == []
        assert keys.pass_fds("agent", [1, 2]) == ()
