"""Security pieces on their own (issue 8): the state MAC and replay guard, key files, the mission
file's security section, MAVLink signing order, and FleetLink with a fleet key over real Zenoh."""

from __future__ import annotations

import os
import stat
import subprocess
import time
from pathlib import Path

import pytest
import yaml
from _support import PYTHON, REPO, cli_env
from pymavlink import mavutil  # noqa: E402  (comms.mavlink chose MAVLink 2)

from comms.auth import TAG_BYTES, ReplayGuard, StateAuthenticator, state_tag
from comms.link import EmulatedClock, FleetLink
from comms.mavlink import open_connection, setup_signing
from comms.payload import BASE_SIZE, StateMsg, encode
from comms.zenoh_config import free_tcp_port, loopback_endpoint
from fleetctl.keys import KeyFileError, read_key_file, write_boat_keys, write_fleet_key, write_key_file
from missionfile import ConfigError, parse_mission

KEY = bytes(range(32))


def block(seq: int = 0, t_s: float = 10.0, vid: int = 2) -> bytes:
    return encode(StateMsg(vid, seq, t_s, 1.0, 1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0))


# ------------------------------------------------------------------ comms.auth
def test_tag_binds_key_fleet_and_every_byte() -> None:
    a = StateAuthenticator(KEY, "f")
    b = block()
    tag = a.trailer(b)
    assert len(tag) == TAG_BYTES and a.verify(b, tag) is None
    assert a.verify(b, b"") == "unauthenticated" and a.verify(b, tag[:8]) == "unauthenticated"
    assert StateAuthenticator(bytes(32), "f").verify(b, tag) == "bad_mac"
    assert StateAuthenticator(KEY, "other").verify(b, tag) == "bad_mac"  # no replay across fleets
    for i in range(BASE_SIZE):
        flipped = bytearray(b)
        flipped[i] ^= 0x01
        assert a.verify(bytes(flipped), tag) == "bad_mac", i
    assert state_tag(KEY, "f", b) == tag


def test_guard_order_window_and_restart() -> None:
    g = ReplayGuard(window_s=5.0)
    assert g.check(2, 10, 100.0, now_s=100.2) is None
    assert g.check(2, 10, 100.0, now_s=100.3) == "replayed"  # the same message again
    assert g.check(2, 9, 99.9, now_s=100.3) == "replayed"  # an earlier one
    assert g.check(2, 11, 100.1, now_s=100.3) is None
    assert g.check(2, 0, 100.5, now_s=100.6) is None  # restarted sender: seq from 0, later t_s
    assert g.check(2, 12, 100.2, now_s=100.6) == "replayed"  # the old run's next message
    assert g.check(3, 0, 90.0, now_s=100.6) == "time_window"  # a recording from 10 s ago
    assert g.check(3, 0, 110.0, now_s=100.6) == "time_window"  # from the future
    assert g.check(3, 0, 100.6, now_s=100.6) is None  # the refused ones left no trace
    with pytest.raises(ValueError):
        ReplayGuard(window_s=0)


def test_authenticator_checks_mac_before_order() -> None:
    a = StateAuthenticator(KEY, "f")
    b = block(seq=5, t_s=50.0)
    # a forgery with a far-future-looking order must not poison the guard for the real sender
    forged = block(seq=0xFFFFFFFF, t_s=54.0)
    assert a.check(forged + os.urandom(TAG_BYTES), 2, 0xFFFFFFFF, 54.0, now_s=50.0) == "bad_mac"
    assert a.check(b + a.trailer(b), 2, 5, 50.0, now_s=50.0) is None


# ------------------------------------------------------------------ key files
def test_key_files_are_owner_only(tmp_path: Path) -> None:
    p = write_fleet_key(tmp_path / "k")
    assert stat.S_IMODE(p.stat().st_mode) == 0o600 and stat.S_IMODE(p.parent.stat().st_mode) == 0o700
    assert len(read_key_file(p)) == 32
    with pytest.raises(KeyFileError, match="exists"):
        write_fleet_key(tmp_path / "k")
    write_fleet_key(tmp_path / "k", overwrite=True)
    boats = write_boat_keys(3, tmp_path / "k")
    assert [b.name for b in boats] == ["boat_1.key", "boat_2.key", "boat_3.key"]
    assert len({read_key_file(b) for b in boats}) == 3  # independent keys
    os.chmod(boats[0], 0o644)
    with pytest.raises(KeyFileError, match="chmod 600"):
        read_key_file(boats[0])
    with pytest.raises(KeyFileError):
        write_key_file(tmp_path / "short.key", b"123")


def test_keys_command_prints_paths_not_keys(tmp_path: Path) -> None:
    r = subprocess.run([PYTHON, "-m", "fleetctl", "keys", "boats", "--count", "2", "--out", str(tmp_path)], capture_output=True, text=True, cwd=REPO, env=cli_env(), timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == [str(tmp_path / "boat_1.key"), str(tmp_path / "boat_2.key")]
    for f in ("boat_1.key", "boat_2.key"):
        assert (tmp_path / f).read_text().strip() not in r.stdout + r.stderr
    again = subprocess.run([PYTHON, "-m", "fleetctl", "keys", "boats", "--count", "2", "--out", str(tmp_path)], capture_output=True, text=True, cwd=REPO, env=cli_env(), timeout=60)
    assert again.returncode == 2 and "exists" in again.stderr


# ------------------------------------------------------------------ the mission file
BASE = {"fleet": {"count": 2}, "path": {"kind": "course", "course_deg": 0}}


def test_security_section(tmp_path: Path) -> None:
    m = parse_mission({**BASE, "security": {"mavlink_signing": True, "mavlink_key_dir": "keys", "fleet_key_file": "keys/fleet.key"}}, str(tmp_path / "m.yaml"))
    assert m.security.fleet_key_file == str(tmp_path / "keys/fleet.key")  # relative to the mission file
    assert m.security.mavlink_key_path(2) == str(tmp_path / "keys/boat_2.key")
    assert m.security.fleet_time_window_s == 5.0
    assert parse_mission(BASE).security.mavlink_key_path(1) is None
    for bad, key in (
        ({"mavlink_signing": True, "mavlink_key_dir": "k", "mavlink_key_file": "f"}, "mavlink_key_dir"),
        ({"mavlink_key_file": "f"}, "mavlink_signing"),
        ({"fleet_time_window_s": 0}, "fleet_time_window_s"),
        ({"fleet_key": "x"}, "fleet_key"),
    ):
        with pytest.raises(ConfigError, match=key):
            parse_mission({**BASE, "security": bad})


def test_mission_refuses_a_world_readable_key(tmp_path: Path) -> None:
    key = write_fleet_key(tmp_path / "keys")
    os.chmod(key, 0o644)
    mission = {**BASE, "path": {"kind": "line", "start_m": [0, 0], "end_m": [50, 0]}, "security": {"fleet_key_file": "keys/fleet.key"}}
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(mission))
    r = subprocess.run([PYTHON, "-m", "fleetctl", "mission", str(tmp_path / "m.yaml"), "--out", str(tmp_path / "run")], capture_output=True, text=True, cwd=REPO, env=cli_env(), timeout=60)
    assert r.returncode == 2 and "chmod 600" in r.stderr, r.stderr
    assert not (tmp_path / "run").exists()


# ------------------------------------------------------------------ MAVLink signing order
def _poisoned(receiver_setup) -> bool:
    """Does one forged frame with a far-future timestamp lock the genuine sender out?"""
    rx = open_connection("udpin:127.0.0.1:0", 1, 1)
    port = rx.port.getsockname()[1]
    genuine = open_connection(f"udpout:127.0.0.1:{port}", 1, 191)
    forger = open_connection(f"udpout:127.0.0.1:{port}", 1, 191)
    try:
        receiver_setup(rx)
        setup_signing(genuine, KEY)
        setup_signing(forger, os.urandom(32), initial_timestamp=2**48 - 1000)
        heard = []

        def drain() -> None:
            end = time.time() + 0.3
            while time.time() < end:
                m = rx.recv_match(blocking=False)
                if m is None:
                    time.sleep(0.01)
                elif m.get_type() == "HEARTBEAT":
                    heard.append(m)

        genuine.mav.heartbeat_send(18, 8, 0, 0, 0)
        drain()
        assert len(heard) == 1
        forger.mav.heartbeat_send(18, 8, 0, 0, 0)
        drain()
        genuine.mav.heartbeat_send(18, 8, 0, 0, 0)
        drain()
        return len(heard) == 1
    finally:
        for c in (rx, genuine, forger):
            c.close()


def test_forged_timestamp_cannot_lock_out_the_agent() -> None:
    from comms.mavlink import allow_unsigned_never, signing_timestamp

    def pymavlink_own(rx: mavutil.mavfile) -> None:
        rx.setup_signing(KEY, sign_outgoing=True, allow_unsigned_callback=allow_unsigned_never, initial_timestamp=signing_timestamp())

    assert _poisoned(pymavlink_own), "pymavlink's own check is expected to be poisoned (the threat)"
    assert not _poisoned(lambda rx: setup_signing(rx, KEY)), "comms.mavlink.setup_signing must not be"


# ------------------------------------------------------------------ FleetLink with a key
def _wait(pred, timeout: float = 5.0) -> bool:
    end = time.time() + timeout
    while time.time() < end:
        if pred():
            return True
        time.sleep(0.02)
    return pred()


def test_fleetlink_with_key_over_zenoh() -> None:
    clock = EmulatedClock()
    ep, ep_keyless = [loopback_endpoint(free_tcp_port())], [loopback_endpoint(free_tcp_port())]
    rx = FleetLink(1, fleet="sec", clock=clock, listen=ep, fleet_key=KEY, degrade=False)
    keyless_rx = FleetLink(5, fleet="sec", clock=clock, listen=ep_keyless, degrade=False)
    both = ep + ep_keyless  # peers do not route for each other: every sender connects to both
    friend = FleetLink(2, fleet="sec", clock=clock, connect=both, fleet_key=KEY, degrade=False)
    stranger = FleetLink(3, fleet="sec", clock=clock, connect=both, fleet_key=os.urandom(32), degrade=False)
    open_node = FleetLink(4, fleet="sec", clock=clock, connect=both, degrade=False)
    try:
        assert _wait(lambda: {2, 3, 4} <= rx.alive() and {2, 3, 4} <= keyless_rx.alive())
        for _ in range(5):
            for link in (friend, stranger, open_node):
                link.publish(x_m=1.0, y_m=2.0)
            time.sleep(0.05)
        assert _wait(lambda: rx.invalid["bad_mac"] == 5 and rx.invalid["unauthenticated"] == 5)
        assert set(rx.neighbours(include_stale=True)) == {2}
        assert rx.stats_dict()["authenticated"] is True
        # a receiver without the key reads the trailer-carrying states as before
        assert _wait(lambda: {2, 3, 4} <= set(keyless_rx.neighbours(include_stale=True)))
        assert not keyless_rx.invalid
    finally:
        for link in (rx, friend, stranger, open_node, keyless_rx):
            link.close()
