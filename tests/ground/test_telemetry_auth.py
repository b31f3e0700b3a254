"""Sealed telemetry at the supervisor (issue 23; docs/security.md, "Telemetry"): the supervisor's
real Inbox fed sealed, forged, implausible, oversized and too frequent telemetry, one boat's
alone and a process's group message (the flight with a stranger's forgeries:
tests/onboard/test_command_auth.py)."""

from __future__ import annotations

import os
import types

import pytest

from comms.link import EmulatedClock
from fleetctl.fleet_protocol import ProtocolAuth, Telemetry, telemetry_group_key, telemetry_key
from fleetctl.ground.inbox import Inbox
from fleetctl.ground.plausible import MAX_TELEMETRY_BYTES, TelemetryBounds

KEY = bytes(range(32))
BOUNDS = TelemetryBounds(n=3, reach_m=2000.0, max_speed_mps=10.0, max_s_m=110.0, max_rate_hz=20.0)


def sample(key: str, buf: bytes) -> types.SimpleNamespace:
    return types.SimpleNamespace(key_expr=key, payload=types.SimpleNamespace(to_bytes=lambda: buf))


@pytest.fixture
def inbox() -> Inbox:
    rec = Inbox(3, protocol=ProtocolAuth(KEY, "f"), clock=EmulatedClock(0.0, 1.0), bounds=BOUNDS)
    return rec


def tel(vid: int, t_s: float, seq: int, **kw) -> Telemetry:
    return Telemetry(vehicle_id=vid, t_s=t_s, phase="flying", seq=seq, **{"x_m": 1.0, "y_m": 2.0, **kw})


def test_only_sealed_fresh_telemetry_is_recorded(inbox: Inbox) -> None:
    import time

    agent = ProtocolAuth(KEY, "f")
    now = time.time()
    t = tel(2, now, 1, s_m=100.0)
    inbox.on_telemetry(sample(telemetry_key("f", 2), t.encode()))  # bare: a stranger's
    inbox.on_telemetry(sample(telemetry_key("f", 2), t.encode() + b"\x00" + os.urandom(20)))  # a random key id and tag
    inbox.on_telemetry(sample(telemetry_key("f", 2), ProtocolAuth(os.urandom(32), "f").seal_telemetry(2, t)))
    inbox.on_telemetry(sample(telemetry_key("f", 1), agent.seal_telemetry(2, t)))  # boat 2's, on boat 1's key
    inbox.on_telemetry(sample(telemetry_key("f", 3), agent.seal_telemetry(1, tel(1, now, 1))))  # sealed for boat 1, says boat 1, on 3's key
    assert inbox.latest == {}
    r = inbox.rejected_summary()
    assert (r["unauthenticated"], r["unknown_key"], r["bad_mac"]) == (1, 2, 2), r
    assert r["per_boat"]["2"] == {"unauthenticated": 1, "unknown_key": 2}
    genuine = agent.seal_telemetry(2, t)
    inbox.on_telemetry(sample(telemetry_key("f", 2), genuine))
    assert inbox.latest[2].s_m == 100.0
    inbox.on_telemetry(sample(telemetry_key("f", 2), genuine))  # replayed
    inbox.on_telemetry(sample(telemetry_key("f", 2), agent.seal_telemetry(2, tel(2, now - 60.0, 2))))  # a recording
    assert inbox.rejected_summary()["per_boat"]["2"]["replayed"] == 1 and inbox.telemetry_rejected["time_window"] == 1
    inbox.on_telemetry(sample(telemetry_key("f", 9), genuine))
    inbox.on_telemetry(sample(telemetry_key("f", 2), b"x" * (MAX_TELEMETRY_BYTES + 1)))
    assert inbox.telemetry_rejected["wrong_key"] == 1 and inbox.telemetry_rejected["oversize"] == 1
    assert len(inbox.samples[2]) == 1


def test_a_group_message_opens_item_by_item(inbox: Inbox) -> None:
    import time

    now = time.time()
    agents = {v: ProtocolAuth(KEY, "f") for v in (1, 2, 3)}
    items = [(v, agents[v].seal_telemetry(v, tel(v, now, 1))) for v in (1, 2)]
    items.append((3, tel(3, now, 1).encode()))  # unsealed
    items.append((2, agents[1].seal_telemetry(1, tel(1, now + 0.1, 2))))  # boat 1's item framed as boat 2's
    inbox.on_telemetry_group(sample(telemetry_group_key("f", 1, 3), Telemetry.encode_group(items)))
    inbox.on_telemetry_group(sample(telemetry_group_key("f", 1, 2), Telemetry.encode_group([items[0]])[:-3]))  # cut short
    inbox.on_telemetry_group(sample(telemetry_group_key("f", 1, 1), Telemetry.encode_group([(2, items[1][1])])))  # out of its range
    assert sorted(inbox.latest) == [1, 2]
    r = inbox.telemetry_rejected
    assert (r["unauthenticated"], r["bad_mac"], r["malformed"], r["wrong_key"]) == (1, 1, 1, 1), r


def test_implausible_and_too_frequent_telemetry_is_not_recorded(inbox: Inbox) -> None:
    import time

    agent = ProtocolAuth(KEY, "f")
    now = time.time()
    bad = [tel(1, now, 1, x_m=1e7), tel(1, now, 2, vn_mps=300.0), tel(1, now, 3, s_m=1e4), tel(1, now, 4, heard=(2, 2)),
           tel(1, now, 5, heard=(2, 70_000)), tel(1, now, 6, heard=tuple(range(1, 2000))),
           Telemetry(vehicle_id=1, t_s=now, phase="landed", seq=7)]
    for t in bad:
        inbox.on_telemetry(sample(telemetry_key("f", 1), agent.seal_telemetry(1, t)))
    assert inbox.telemetry_rejected["implausible"] == len(bad) and inbox.latest == {}
    inbox.on_telemetry(sample(telemetry_key("f", 1), agent.seal_telemetry(1, tel(1, now, 8, heard=(2, 9)))))  # a fake boat 9, believed: reported
    assert inbox.latest[1].heard == (2, 9)
    # a boat that sends 200 a second (stamped 5 ms apart) has 20 back to back, then 20 a second
    for k in range(200):
        inbox.on_telemetry(sample(telemetry_key("f", 1), agent.seal_telemetry(1, tel(1, now + 1.0 + k * 0.005, 100 + k))))
    kept = len(inbox.samples[1]) - 1  # the fake-boat one above
    assert 20 <= kept <= 20 + 20 * 1.0 + 1 and inbox.telemetry_rejected["over_rate"] == 200 - kept, kept
    # at the guidance rate (10 Hz), none refused
    for k in range(50):
        inbox.on_telemetry(sample(telemetry_key("f", 2), agent.seal_telemetry(2, tel(2, now + k * 0.1, k))))
    assert len(inbox.samples[2]) == 50
