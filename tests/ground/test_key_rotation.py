"""The secured deployment flown, and its command keys rotated in flight (issue 23; docs/security.md,
"Key rotation"; docs/deployment.md).

Real processes on loopback, as docs/deployment.md lays them out: `fleetctl pki` for 3 boats, the
router with its configuration (mutual TLS, access control, limits), emulators that require
MAVLink signing, one agent per boat with its bundle, `fleetctl mission --no-launch` with the
supervisor's certificate and every boat's keyring, at 3×. Two seconds into the flight
`fleetctl keys rotate --lead 2 --window 2`: the fleet flies on to the path's end through the
switch. After the window an insider holding the supervisor's certificate and the *old* keys
sends boat 1 a `hold`: refused (``unknown_key``), the boat flies on. Boat 1's link to the router
passes through a relay that keeps every byte: no key expression in the capture.
"""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import yaml
from _deployment import Procs, events, start_boats, wait_for
from _support import PYTHON, REPO, TESTS, cli_env

SPEEDUP = 3.0
LEAD_S, WINDOW_S = 2.0, 2.0  # wall
MISSION = {
    "name": "rotation",
    "duration_s": 90,
    "seed": 3,
    "fleet": {"count": 3, "start": {"kind": "explicit", "positions_m": [[0, -4], [0, 4], [-6, 0]], "headings_deg": [0, 0, 0]}},
    "path": {"kind": "line", "start_m": [0, 0], "end_m": [30, 0]},
}


def fleetctl(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([PYTHON, "-m", "fleetctl", *args], capture_output=True, text=True, timeout=60, cwd=REPO, env=cli_env())


def test_a_rotation_in_flight_keeps_the_fleet_flying_and_the_old_key_is_refused_after(tmp_path: Path) -> None:
    from comms.zenoh_config import fleet_config, free_tcp_port
    from fleetctl.fleet_protocol import Command, ProtocolAuth, cmd_key
    from fleetctl.keys import read_keyring

    mission = tmp_path / "m.yaml"
    mission.write_text(yaml.safe_dump(MISSION))
    port = free_tcp_port()
    pki = tmp_path / "pki"
    r = fleetctl("pki", str(pki), "--boats", "3", "--router", f"tls/127.0.0.1:{port}", "--mission", str(mission),
                 "--speedup", f"{SPEEDUP:g}")
    assert r.returncode == 0, r.stderr
    old = {v: read_keyring(pki / "supervisor" / "keys" / f"boat-{v}.keys") for v in (1, 2, 3)}  # an insider's copy
    run = tmp_path / "run"
    epoch = time.time()
    procs = Procs(tmp_path)
    insider = None
    try:
        # boat 1 dials the router through a relay (its own process) that keeps every byte
        procs.start("relay", str(TESTS / "_relay.py"), str(port), str(tmp_path / "capture.bin"), ready=r"RELAY READY \d+")
        relay_port = int(procs.wait_log("relay", r"RELAY READY (\d+)", 5).group(1))
        b1 = pki / "boat-1" / "boat-1.json5"
        doc = json.loads("\n".join(b1.read_text().splitlines()[1:]))
        doc["connect"]["endpoints"] = [f"tls/127.0.0.1:{relay_port}"]
        b1.write_text(json.dumps(doc))
        procs.start("router", "-m", "comms.router", "--zenoh-config", str(pki / "router" / "router.json5"), ready="ROUTER READY")
        start_boats(procs, mission, [1, 2, 3], [], pki=pki, speedup=SPEEDUP, epoch=epoch)
        sup = procs.start("supervisor", "-m", "fleetctl", "mission", str(mission), "--no-launch", "--speedup", f"{SPEEDUP:g}", "--epoch",
                          repr(epoch), "--zenoh-config", str(pki / "supervisor" / "supervisor.json5"),
                          "--command-keys", str(pki / "supervisor" / "keys"), "--out", str(run))
        assert wait_for(lambda: any(e["kind"] == "go" for e in events(run)), 60), procs.log("supervisor")[-2000:]
        time.sleep(2.0)
        t_rotate = time.time()
        r = fleetctl("keys", "rotate", "--out", str(pki), "--lead", f"{LEAD_S:g}", "--window", f"{WINDOW_S:g}")
        assert r.returncode == 0, r.stderr
        new = read_keyring(pki / "boat-1" / "command.keys")
        assert len(new.entries()) == 2 and new.entries()[1].kid == old[1].entries()[0].kid  # the next key, then the old one
        # after the window: the old key, with the supervisor's own certificate (the spare session of max_sessions)
        time.sleep(max(0.0, t_rotate + LEAD_S + WINDOW_S + 1.5 - time.time()))
        insider = __import__("zenoh").open(fleet_config(overrides=str(pki / "supervisor" / "supervisor.json5"), mode="client"))
        time.sleep(1.0)
        auth = ProtocolAuth(old[1], "default")
        pub = insider.declare_publisher(cmd_key("default", 1))
        for k in range(5):
            pub.put(auth.seal_command(1, Command(seq=2**50 + k, verb="hold", t_s=(time.time() - epoch) * SPEEDUP)))
            time.sleep(0.1)
        pub.undeclare()
        code = sup.wait(timeout=60)
        assert code == 0, procs.log("supervisor")[-3000:]
        for b in (1, 2, 3):
            procs.stop(f"agent{b}")
        procs.stop("relay")
    finally:
        if insider is not None:
            insider.close()
        procs.end()
    s = json.loads((run / "summary.json").read_text())
    stats = {v: json.loads((tmp_path / f"agent_{v}.stats.json").read_text()) for v in (1, 2, 3)}  # on the boats, not in the run folder
    ev = [(e["kind"], e.get("detail")) for e in s["events"]]
    print(f"rotation at go + 2 s (lead {LEAD_S} s, window {WINDOW_S} s): events {ev}; boat 1 refused {stats[1]['commands_rejected']}; "
          f"supervisor refused telemetry {s['security']['telemetry_rejected']}, acks {s['security']['acks_rejected']}")
    assert s["partial"] is False and not s["failures"] and not s["lost_boats"] and s["path_progress"] > 0.95, s["failures"]
    assert ("end", "path done") in ev and not any(k in ("lost", "error", "hold_not_confirmed") for k, _ in ev)
    assert s["security"]["command_key"] == "per_boat"
    assert stats[1]["commands_rejected"]["unknown_key"] >= 3, stats[1]["commands_rejected"]  # the old id, after the window
    assert any("command refused: unknown_key" in line for line in stats[1]["log"])
    for v in (1, 2, 3):
        # through the switch nothing genuine was refused: no command, no heartbeat, no telemetry, no ack
        assert sum(stats[v]["heartbeats_rejected"].values()) == 0, stats[v]["heartbeats_rejected"]
        assert v == 1 or sum(stats[v]["commands_rejected"].values()) == 0, stats[v]["commands_rejected"]
        assert stats[v]["setpoints_sent"] > 50  # signing on: the autopilots took only their agents' signed frames
    assert s["security"]["telemetry_rejected"]["unknown_key"] == 0 and s["security"]["acks_rejected"]["unknown_key"] == 0
    cap = (tmp_path / "capture.bin").read_bytes()
    assert len(cap) > 20_000 and b"usvfleet/" not in cap, len(cap)
