"""Keyrings of the supervisor protocol (issue 23; docs/security.md, "Key rotation"): ids in every
tag, a rotation's switch and window on the wall clock, keyring files that follow their file, and
the owner-only rule (the flight through a rotation: tests/ground/test_key_rotation.py)."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from comms.auth import KeyEntry, Keyring
from fleetctl.fleet_protocol import Command, ProtocolAuth
from fleetctl.keys import KeyFileError, KeyringFile, new_entry, read_keyring, rotate_keyrings, write_keyring


def test_rotation_switches_then_refuses_the_old_id(tmp_path: Path) -> None:
    sup_file, boat_file = tmp_path / "sup" / "boat-1.keys", tmp_path / "boat" / "command.keys"
    first = new_entry()
    for f in (sup_file, boat_file):
        write_keyring(f, [first])
    t0 = 1_000_000.0
    rotate_keyrings([[sup_file, boat_file]], lead_s=10.0, window_s=5.0, now=t0)
    ring = read_keyring(sup_file)
    assert [e.kid for e in ring.entries()] == [e.kid for e in read_keyring(boat_file).entries()]  # the same new key in both copies
    nxt = ring.entries()[0]
    assert ring.sealing(t0 + 9.9).kid == first.kid and ring.sealing(t0 + 10.0).kid == nxt.kid  # the switch, on every computer's clock
    assert ring.lookup(nxt.kid, t0) == nxt.key  # the next key opens at once: a fast sender is never refused
    assert ring.lookup(first.kid, t0 + 14.9) == first.key and ring.lookup(first.kid, t0 + 15.0) is None  # the window, then refused
    clock = [t0 + 12.0]
    sup = ProtocolAuth(ring, "f")
    sup.commands._wall = sup.acks._wall = lambda: clock[0]
    old = ProtocolAuth(Keyring([KeyEntry(first.kid, first.key)]), "f")  # a copy from before the rotation
    agent = ProtocolAuth(read_keyring(boat_file), "f")
    agent.commands._wall = lambda: clock[0]
    c = sup.seal_command(1, Command(seq=1, verb="hold", t_s=5.0))
    assert agent.open_command(1, c, 5.0)[1] is None
    assert agent.open_command(1, old.seal_command(1, Command(seq=2, verb="hold", t_s=5.1)), 5.1)[1] is None  # inside the window
    clock[0] = t0 + 15.5
    assert agent.open_command(1, old.seal_command(1, Command(seq=3, verb="hold", t_s=5.2)), 5.2) == (None, "unknown_key")
    rotate_keyrings([[sup_file, boat_file]], lead_s=1.0, window_s=1.0, now=t0 + 20.0)  # the next rotation drops the ended key
    assert first.kid not in [e.kid for e in read_keyring(sup_file).entries()] and len(read_keyring(sup_file).entries()) == 2


def test_a_keyring_file_follows_its_file_and_must_be_owner_only(tmp_path: Path, monkeypatch) -> None:
    import fleetctl.keys as keys

    f = tmp_path / "k" / "command.keys"
    a, b = new_entry(), new_entry()
    write_keyring(f, [a])
    ring = KeyringFile(f)
    assert ring.sealing(time.time()).kid == a.kid
    monkeypatch.setattr(keys, "RELOAD_S", 0.0)
    write_keyring(f, [b, a], overwrite=True)
    os.utime(f, ns=(time.time_ns(), time.time_ns() + 10**9))  # a new mtime even on a coarse clock
    assert [e.kid for e in ring.entries()] == [b.kid, a.kid]
    os.chmod(f, 0o644)
    with pytest.raises(KeyFileError, match="chmod 600"):
        read_keyring(f)
    with pytest.raises(KeyFileError, match="exists"):
        write_keyring(f, [a])
    (tmp_path / "bad.keys").write_text("# usvfleet keyring\nzz 00\n")
    os.chmod(tmp_path / "bad.keys", 0o600)
    with pytest.raises(KeyFileError, match="line 2"):
        read_keyring(tmp_path / "bad.keys")


def test_abort_direct_takes_the_supervisors_keyrings_from_fleet_json(tmp_path: Path) -> None:
    """`fleetctl abort --direct` of a secured deployment: the keyrings and Zenoh configuration the
    supervisor named in fleet.json (paths, never keys), else the mission's fleet key."""
    from fleetctl.ground.pki import write_pki
    from fleetctl.ground.security import direct_keys
    from missionfile import parse_mission

    pki = write_pki(tmp_path / "pki", 2, "tls/127.0.0.1:7447")
    m = parse_mission({"name": "d", "fleet": {"count": 2}, "path": {"kind": "line", "start_m": [0, 0], "end_m": [50, 0]}}, str(tmp_path / "m.yaml"))
    doc = {"command_keys": str(pki.root / "supervisor" / "keys"), "zenoh_config": str(pki.configs["supervisor"])}
    keys, cfg = direct_keys(doc, m)
    assert isinstance(keys, dict) and sorted(keys) == [1, 2] and cfg == doc["zenoh_config"]
    boat2 = read_keyring(pki.root / "boat-2" / "command.keys")
    c = ProtocolAuth(keys, "default").seal_command(2, Command(seq=1, verb="abort", t_s=1.0, action="hold"))
    assert ProtocolAuth(boat2, "default").open_command(2, c, 1.0)[1] is None  # boat 2 opens it with its own keys
    assert direct_keys({}, m) == (None, None)


def test_every_process_refuses_a_key_others_can_read(tmp_path: Path) -> None:
    """The agent and vehicle-sim check a MAVLink key file's mode as `fleetctl` does (exit 2, one
    line), and vehicle-sim takes no key on its command line (issue 23)."""
    import subprocess

    from _support import CONFIGS, PYTHON, REPO, cli_env

    from fleetctl.keys import write_key_file

    key = write_key_file(tmp_path / "k" / "boat_1.key", bytes(range(32)))
    os.chmod(key, 0o644)
    m = str(CONFIGS / "deployment.yaml")
    for args in (["-m", "fleetctl", "agent", "--mission", m, "--boat", "1", "--mavlink", "udpout:127.0.0.1:14560", "--signing-key-file", str(key)],
                 ["-m", "vehicle_sim", "--sysid", "1", "--signing-key-file", str(key)],
                 ["-m", "vehicle_sim", "--sysid", "1", "--signing-key", bytes(range(32)).hex()]):
        r = subprocess.run([PYTHON, *args], capture_output=True, text=True, timeout=60, cwd=REPO, env=cli_env())
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, (args, r.stderr)
        assert "chmod 600" in r.stderr or "command line" in r.stderr, r.stderr
