"""The agent's MAVLink socket (fleetctl.onboard.autopilot_link) against a hand-made autopilot socket:
it hears only its own autopilot's address, a truncated frame never swallows the next
datagram's messages, garbage is dropped, and with signing on unsigned frames are refused."""

from __future__ import annotations

import random
import socket
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from comms.mavlink import open_connection, setup_signing  # noqa: F401  (MAVLINK20 before pymavlink)
from fleetctl.onboard.autopilot_link import AutopilotLink
from missionfile import Home

KEY = bytes(range(32))


def frames(n: int, signed: bool = False, sysid: int = 1) -> list[bytes]:
    enc = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if signed:
        enc.signing.secret_key = KEY
        enc.signing.sign_outgoing = True
        enc.signing.timestamp = int((time.time() - 1420070400) * 100_000)
    h = Home()
    return [enc.global_position_int_encode(i * 100, int(h.lat * 1e7) + i, int(h.lon * 1e7), 50, 50, 100, 0, 0, 0).pack(enc) for i in range(n)]


def drain(link: AutopilotLink, until: int, timeout: float = 3.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end and link.positions_received < until:
        link.pump()
        time.sleep(0.005)
    link.pump()


@pytest.fixture
def autopilot_socket():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    yield s
    s.close()


def test_truncated_and_garbage_datagrams_never_hide_a_real_position(autopilot_socket) -> None:
    ap = autopilot_socket
    port = ap.getsockname()[1]
    link = AutopilotLink(f"udpout:127.0.0.1:{port}", 1, Home())
    try:
        link.heartbeat(0.0)  # the agent talks first, as it does
        _, addr = ap.recvfrom(4096)
        rng = random.Random(15)
        good = frames(300)
        for i, f in enumerate(good):
            bad = good[(i + 1) % len(good)]
            if i % 3 == 0:
                ap.sendto(bad[: rng.randint(1, len(bad) - 1)], addr)  # a truncated frame, alone
            elif i % 3 == 1:
                ap.sendto(rng.randbytes(rng.randint(1, 80)) + b"\xfd", addr)  # garbage ending in a start byte
            else:
                ap.sendto(b"\xfd\x09", addr)  # the start of a header only
            ap.sendto(f, addr)
            if i % 50 == 0:
                link.pump()
        drain(link, len(good))
        assert link.positions_received == len(good)  # every real GLOBAL_POSITION_INT decoded
        assert link.truncated >= 100
        assert link.own is not None and link.own.time_boot_ms == 299 * 100
    finally:
        link.close()


def test_datagrams_from_another_address_never_reach_the_agent(autopilot_socket) -> None:
    ap = autopilot_socket
    link = AutopilotLink(f"udpout:127.0.0.1:{ap.getsockname()[1]}", 1, Home())
    rogue = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        link.heartbeat(0.0)
        _, addr = ap.recvfrom(4096)
        for f in frames(50):  # valid positions of "boat 1", from a stranger's socket
            rogue.sendto(f, addr)
        ap.sendto(frames(1)[0], addr)
        drain(link, 1)
        time.sleep(0.1)
        link.pump()
        assert link.positions_received == 1 and link.datagrams == 1
    finally:
        rogue.close()
        link.close()


def test_with_signing_on_unsigned_frames_are_refused(autopilot_socket) -> None:
    ap = autopilot_socket
    link = AutopilotLink(f"udpout:127.0.0.1:{ap.getsockname()[1]}", 1, Home(), signing_key=KEY)
    try:
        link.heartbeat(0.0)
        _, addr = ap.recvfrom(4096)
        for f in frames(20):
            ap.sendto(f, addr)
        signed = frames(20, signed=True)
        for f in signed:
            ap.sendto(f, addr)
        drain(link, 20)
        time.sleep(0.1)
        link.pump()
        assert link.positions_received == 20 and link.datagrams == 40
    finally:
        link.close()
