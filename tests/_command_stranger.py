"""A stranger on the fleet's Zenoh network who talks the supervisor protocol, as a real process
(tests/onboard/test_command_auth.py). It holds no key.

    python tests/_command_stranger.py '{"run": RUN_DIR, "max_wall_s": 60}'

It learns the fleet from the run folder's ``fleet.json``, opens its own Zenoh session to every
endpoint, records every genuine command the supervisor sends (``cmd/*``) and:

- from the moment it connects: forged acks (``ok: false`` for command numbers 1..20, bare and
  with a forged tag) to the supervisor, as every agent: accepted, they would fail the arming. A
  forged tag carries the boat's key id once it has seen one on the wire (``bad_mac``), a random
  one before (``unknown_key``);
- once a boat flies (telemetry phase ``flying``) for ATTACK_FROM_S (emulated): ``quit`` and
  ``disarm`` to every boat, bare (``unauthenticated``) and with a forged tag (``bad_mac``), stamped with the fleet clock (so only the MAC stops them);
- every genuine command it recorded, replayed as it was (``replayed``: not newer than the
  last one the agent took) and to another boat than the one it was for (``bad_mac``);
- with ``path_end`` in the spec (``[x, y, length]``), in the same window: telemetry of every boat
  claiming the path's end (at its end point, s = its length, flying), bare and with a random
  tag, on each boat's key and as a group message: believed, it would end the mission there.

Its clock is the fleet's (tests/_fleet_clock.py): the wall's in real time, the supervisor's
steps in lockstep, so the attacks land at the same time of the boats' clock whatever the load.

Prints one JSON line with what it sent and saw, then exits; bounded by ``max_wall_s``.
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from pathlib import Path

import zenoh
from _fleet_clock import FleetClock

from comms.auth import KID_BYTES, split_sealed
from comms.zenoh_config import fleet_config
from fleetctl.fleet_protocol import Ack, Command, Telemetry, ack_key, cmd_key, key_id, telemetry_group_key, telemetry_key

ATTACK_FROM_S = 1.0  # emulated, after the first flying telemetry (the go is then ≈ 2.5 s old: replays inside the window)
ATTACK_FOR_S = 8.0  # emulated
FORGED_ACK_SEQS = range(1, 21)


def main(spec: dict) -> dict:
    run = Path(spec["run"])
    deadline = time.time() + float(spec.get("max_wall_s", 60))
    while not (run / "fleet.json").exists() and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.1)
    fleet = json.loads((run / "fleet.json").read_text())
    name = fleet["fleet"]
    vids = sorted(int(v) for v in fleet["mavlink"])

    lock = threading.Lock()
    recorded: list[tuple[int, bytes]] = []  # (boat, genuine sealed command) as heard
    flying_since: list[float] = []
    phases: dict[int, str] = {}
    sent = {"forged_acks": 0, "forged_commands": 0, "replayed": 0, "cross_boat": 0, "forged_telemetry": 0}
    path_end = spec.get("path_end")

    kids: dict[int, bytes] = {}  # each boat's key id, as the supervisor's sealed commands show it

    def on_cmd(sample: zenoh.Sample) -> None:
        vid = key_id(str(sample.key_expr))
        if vid is not None:
            buf = sample.payload.to_bytes()
            with lock:
                recorded.append((vid, buf))
                tag = split_sealed(buf)[1]
                if tag is not None and len(tag) == KID_BYTES + 16:
                    kids[vid] = tag[:KID_BYTES]

    def guessed_tag(v: int) -> bytes:
        """A forged tag: the boat's key id copied from the wire when seen (then ``bad_mac``), else random (``unknown_key``)."""
        with lock:
            kid = kids.get(v)
        return (kid or os.urandom(KID_BYTES)) + os.urandom(16)

    def on_tel(t: Telemetry | None) -> None:
        if t is None:
            return
        with lock:
            phases[t.vehicle_id] = t.phase
            if t.phase == "flying" and not flying_since:
                flying_since.append(now())

    session = zenoh.open(fleet_config(connect=fleet["zenoh_endpoints"]))
    clock = FleetClock(session, fleet)
    now = clock.now
    subs = [
        session.declare_subscriber(cmd_key(name, "*"), on_cmd, allowed_origin=zenoh.Locality.REMOTE),  # the supervisor's, not ours
        # telemetry is sealed, not encrypted: the body before the tag reads as it is
        session.declare_subscriber(telemetry_key(name, "*"), lambda s: on_tel(Telemetry.decode(split_sealed(s.payload.to_bytes())[0]))),
        session.declare_subscriber(telemetry_group_key(name, "*"), lambda s: [
            on_tel(Telemetry.decode(split_sealed(b)[0])) for _, b in (Telemetry.decode_group(s.payload.to_bytes()) or [])]),
    ]
    pubs = {v: (session.declare_publisher(cmd_key(name, v)), session.declare_publisher(ack_key(name, v))) for v in vids}
    tel_pubs = {v: session.declare_publisher(telemetry_key(name, v)) for v in vids}
    group_pub = session.declare_publisher(telemetry_group_key(name, vids[0], vids[-1]))
    seq = 10_000
    replay_at = 0
    try:
        while time.time() < deadline:
            with lock:
                t_fly = flying_since[0] if flying_since else None
            t = now()
            if t_fly is None:  # before the flight: forged refusals of whatever the supervisor asks
                for v in vids:
                    for s in FORGED_ACK_SEQS:
                        for verb in ("arm", "go"):
                            body = Ack(seq=s, verb=verb, ok=False, detail="forged refusal", t_s=t).encode()
                            pubs[v][1].put(body)
                            pubs[v][1].put(body + b"\x00" + guessed_tag(v))
                            sent["forged_acks"] += 2
                time.sleep(0.05)
                continue
            if t - t_fly > ATTACK_FROM_S + ATTACK_FOR_S:
                break
            if t - t_fly >= ATTACK_FROM_S:
                for v in vids:
                    for verb in ("quit", "disarm"):
                        seq += 1
                        body = Command(seq=seq, verb=verb, t_s=now()).encode()
                        pubs[v][0].put(body)
                        pubs[v][0].put(body + b"\x00" + guessed_tag(v))
                        sent["forged_commands"] += 2
                if path_end is not None:
                    x, y, length = path_end
                    forged = [Telemetry(vehicle_id=v, t_s=now(), phase="flying", x_m=x, y_m=y, s_m=length, heard=tuple(o for o in vids if o != v),
                                        armed=True, mode=15, autopilot_age_s=0.05, seq=10**9 + seq) for v in vids]
                    for t in forged:
                        tel_pubs[t.vehicle_id].put(t.encode())
                        tel_pubs[t.vehicle_id].put(t.encode() + b"\x00" + guessed_tag(t.vehicle_id))
                    group_pub.put(Telemetry.encode_group(forged))
                    sent["forged_telemetry"] += 3 * len(forged)
                with lock:
                    todo = recorded[replay_at:] if replay_at < len(recorded) else list(recorded)
                    replay_at = len(recorded)
                for v, buf in todo:
                    pubs[v][0].put(buf)
                    sent["replayed"] += 1
                    other = vids[(vids.index(v) + 1) % len(vids)]
                    if other != v:
                        pubs[other][0].put(buf)
                        sent["cross_boat"] += 1
            clock.wait(0.1)
        with lock:
            verbs = sorted({(Command.decode(b.split(b"\x00")[0]) or Command(0, "arm")).verb for _, b in recorded})
            return {"sent": sent, "recorded": len(recorded), "recorded_verbs": verbs, "saw_flying": bool(flying_since),
                    "phases": {str(k): v for k, v in phases.items()}}
    finally:
        for s in subs:
            s.undeclare()
        for c, a in pubs.values():
            c.undeclare()
            a.undeclare()
        for p in [*tel_pubs.values(), group_pub]:
            p.undeclare()
        clock.close()
        session.close()


if __name__ == "__main__":
    print(json.dumps(main(json.loads(sys.argv[1]))), flush=True)
