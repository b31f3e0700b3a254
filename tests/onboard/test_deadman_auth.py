"""The authenticated dead-man (issue 23; docs/security.md, "The dead-man").

Units: the supervisor's sealed heartbeat and the agent's watch (fleetctl/onboard/deadman.py): a
forged, replayed or held-back heartbeat never makes the supervisor present; a token only ends
presence. Real processes: a keyed fleet laid out as docs/deployment.md says (a router, emulators,
one agent process per boat, `fleetctl mission --no-launch`, at 1×), a stranger (no key) holding the
supervisor's liveliness token and forging heartbeats, then kill -9 of the supervisor: every boat
leaves GUIDED for the failsafe action (LOITER) within supervisor_timeout_s + 1 s.
"""

from __future__ import annotations

import json
import os
import re
import signal
import time
from pathlib import Path
from types import SimpleNamespace

import yaml
from _deployment import Procs, events, start_boats, wait_for
from _support import TESTS

from comms.link import EmulatedClock
from fleetctl.fleet_protocol import Heartbeat, ProtocolAuth
from fleetctl.onboard.deadman import SupervisorWatch

KEY = bytes(range(32))
MODE_LOITER, MODE_GUIDED = 5, 15


class Clock(EmulatedClock):
    """A fleet clock the test sets."""

    def __init__(self) -> None:
        super().__init__(0.0, 1.0)
        self.t = 1000.0

    def now_s(self) -> float:
        return self.t


def _sample(buf: bytes, kind: str = "PUT") -> SimpleNamespace:
    import zenoh

    return SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda: buf), kind=getattr(zenoh.SampleKind, kind))


def test_only_a_verified_fresh_heartbeat_makes_the_supervisor_present() -> None:
    clock = Clock()
    sup, agent = ProtocolAuth(KEY, "f"), ProtocolAuth(KEY, "f")
    w = SupervisorWatch(2, agent, clock, timeout_s=2.0)
    w.on_token(_sample(b"", "PUT"))  # anyone's token: no evidence
    assert not w.present(clock.t)
    w.on_heartbeat(_sample(Heartbeat(seq=1, t_s=clock.t).encode()))  # bare: a stranger's
    w.on_heartbeat(_sample(Heartbeat(seq=2, t_s=clock.t).encode() + b"\x00" + os.urandom(20)))  # a random key id and tag
    w.on_heartbeat(_sample(sup.seal_heartbeat(1, Heartbeat(seq=3, t_s=clock.t))))  # boat 1's, at boat 2
    w.on_heartbeat(_sample(ProtocolAuth(os.urandom(32), "f").seal_heartbeat(2, Heartbeat(seq=3, t_s=clock.t))))  # another key
    rej = agent.heartbeats_rejected
    assert not w.present(clock.t) and (rej["unauthenticated"], rej["unknown_key"], rej["bad_mac"]) == (1, 2, 1), rej
    genuine = sup.seal_heartbeat(2, Heartbeat(seq=4, t_s=clock.t))
    w.on_heartbeat(_sample(genuine))
    assert w.present(clock.t) and w.overdue(clock.t, time.time(), 1.0) is None
    clock.t += 1.9
    w.on_heartbeat(_sample(genuine))  # replayed: not newer
    assert agent.heartbeats_rejected["replayed"] == 1 and w.present(clock.t)
    clock.t += 0.2
    assert not w.present(clock.t) and abs(w.overdue(clock.t, time.time(), 1.0) - 2.1) < 1e-9
    # one held back for 1.5 s (inside the MAC's 5 s window) counts from its stamp, not its arrival
    held = sup.seal_heartbeat(2, Heartbeat(seq=5, t_s=clock.t - 1.5))
    w.on_heartbeat(_sample(held))
    assert w.present(clock.t) and not w.present(clock.t + 0.6)
    w.on_token(_sample(b"", "DELETE"))  # the token's loss ends the presence at once
    assert not w.present(clock.t)
    clock.t += 0.1
    w.on_heartbeat(_sample(sup.seal_heartbeat(2, Heartbeat(seq=6, t_s=clock.t))))  # sent after the loss: back
    assert w.present(clock.t)


def test_never_heard_waits_the_grace() -> None:
    clock = Clock()
    w = SupervisorWatch(1, ProtocolAuth(KEY, "f"), clock, timeout_s=2.0)
    assert w.overdue(clock.t, w.started_wall + 5.0, 1.0) is None
    assert w.overdue(clock.t, w.started_wall + 31.0, 1.0) is not None


MISSION = {
    "name": "deadman",
    "duration_s": 120,
    "seed": 3,
    "fleet": {"count": 3, "start": {"kind": "explicit", "positions_m": [[0, -4], [0, 4], [-6, 0]], "headings_deg": [0, 0, 0]}},
    "path": {"kind": "line", "start_m": [0, 0], "end_m": [200, 0]},
    "failsafe": {"supervisor_timeout_s": 2.0},
    "security": {"fleet_key_file": "keys/fleet.key"},
}


def _agent_times(log: str, what: str) -> list[float]:
    return [float(m.group(1)) for m in re.finditer(rf" (\d+\.\d+) {what}", log)]


def test_a_strangers_token_cannot_hold_off_the_dead_man(tmp_path: Path) -> None:
    from comms.zenoh_config import free_tcp_port
    from fleetctl.keys import write_fleet_key

    write_fleet_key(tmp_path / "keys")
    mission = tmp_path / "m.yaml"
    mission.write_text(yaml.safe_dump(MISSION))
    zenoh = f"tcp/127.0.0.1:{free_tcp_port()}"
    run = tmp_path / "run"
    procs = Procs(tmp_path)
    try:
        procs.start("router", "-m", "comms.router", "--listen", zenoh, ready="ROUTER READY")
        start_boats(procs, mission, [1, 2, 3], [zenoh])
        spec = {"connect": [zenoh], "fleet": "default", "boats": [1, 2, 3]}
        procs.start("stranger", str(TESTS / "_deadman_stranger.py"), json.dumps(spec), ready="STRANGER READY")
        sup = procs.start("supervisor", "-m", "fleetctl", "mission", str(mission), "--no-launch", "--zenoh-connect", zenoh, "--out", str(run))
        assert wait_for(lambda: any(e["kind"] == "go" for e in events(run)), 60), procs.log("supervisor")[-2000:]
        time.sleep(2.0)  # flying, every boat in GUIDED, the stranger's token declared all along
        assert sup.poll() is None, procs.log("supervisor")[-2000:]
        t_kill = time.time()
        os.kill(sup.pid, signal.SIGKILL)
        sup.wait(timeout=5)
        timeout_s = MISSION["failsafe"]["supervisor_timeout_s"]
        # the fleet clock is Unix time (--no-launch, speedup 1): the agents' log stamps compare with the kill's
        assert wait_for(lambda: all(_agent_times(procs.log(f"agent{b}"), "supervisor lost: LOITER") for b in (1, 2, 3)),
                        timeout_s + 6.0), [procs.log(f"agent{b}")[-800:] for b in (1, 2, 3)]
        after = {b: _agent_times(procs.log(f"agent{b}"), "supervisor lost: LOITER")[0] - t_kill for b in (1, 2, 3)}
        print(f"kill -9 of the supervisor → LOITER (ACKed by the autopilot) after {after} s; timeout {timeout_s} s")
        assert all(0.0 < a <= timeout_s + 1.0 for a in after.values()), after
        assert all(a >= timeout_s - 2 * timeout_s / 5 - 0.1 for a in after.values()), after  # not before the timeout (the last heartbeat)
        time.sleep(1.2)  # the autopilots' next HEARTBEAT (1 Hz) in their tlogs
        procs.stop("stranger")
        forged = json.loads(procs.log("stranger").strip().splitlines()[-1])["forged_heartbeats"]
        for b in (1, 2, 3):
            assert procs.stop(f"agent{b}") == 0
        procs.stop("emulators")
    finally:
        procs.end()
    from pymavlink import mavutil

    for b in (1, 2, 3):
        stats = json.loads((tmp_path / f"agent_{b}.stats.json").read_text())
        rej = stats["heartbeats_rejected"]
        # a third of the stranger's forgeries went to each boat: half bare, half with a forged tag (a random key id
        # until it heard the supervisor's heartbeats, then theirs: unknown_key, then bad_mac)
        assert rej["unauthenticated"] >= 0.8 * forged / 6 and rej["bad_mac"] + rej["unknown_key"] >= 0.8 * forged / 6, (rej, forged)
        assert rej["bad_mac"] > 0
        m = mavutil.mavlink_connection(str(tmp_path / f"vehicle_{b}.tlog"), robust_parsing=True)
        modes = []
        while (msg := m.recv_match(type="HEARTBEAT")) is not None:
            if msg.get_srcSystem() == b and msg.get_srcComponent() == 1:
                modes.append(msg.custom_mode)
        m.close()
        assert MODE_GUIDED in modes and modes[-1] == MODE_LOITER, (b, modes[-5:])
