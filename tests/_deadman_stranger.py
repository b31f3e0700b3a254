"""A stranger who tries to keep the boats' dead-man from firing, as a real process
(tests/onboard/test_deadman_auth.py). It holds no key.

    python tests/_deadman_stranger.py '{"connect": ["tcp/127.0.0.1:7447"], "fleet": "default", "boats": [1, 2, 3]}'

It declares the supervisor's liveliness token (``usvfleet/<fleet>/supervisor/alive``: any session
may), and every 0.1 s sends every boat forged heartbeats stamped with the current fleet clock
(Unix time): bare, and with a forged tag (the boat's key id copied from the supervisor's
heartbeats it hears, and a random MAC). Prints ``STRANGER READY`` once its token is
declared; on SIGTERM (or after ``max_wall_s``) one JSON line with what it sent.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time

import zenoh

from comms.auth import KID_BYTES, split_sealed
from comms.zenoh_config import fleet_config
from fleetctl.fleet_protocol import Heartbeat, heartbeat_key, supervisor_key


def main(spec: dict) -> dict:
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    session = zenoh.open(fleet_config(mode="client", connect=spec["connect"]))
    token = session.liveliness().declare_token(supervisor_key(spec["fleet"]))
    pubs = {v: session.declare_publisher(heartbeat_key(spec["fleet"], v)) for v in spec["boats"]}
    kids: dict[str, bytes] = {}  # each boat's key id, copied from the supervisor's heartbeats on the wire

    def on_heartbeat(sample: zenoh.Sample) -> None:
        tag = split_sealed(sample.payload.to_bytes())[1]
        if tag is not None and len(tag) == KID_BYTES + 16:
            kids[str(sample.key_expr)] = tag[:KID_BYTES]

    sub = session.declare_subscriber(heartbeat_key(spec["fleet"], "*"), on_heartbeat, allowed_origin=zenoh.Locality.REMOTE)
    print("STRANGER READY", flush=True)
    sent, seq = 0, 10**9
    deadline = time.time() + float(spec.get("max_wall_s", 120))
    try:
        while not stop.is_set() and time.time() < deadline:
            for v, pub in pubs.items():
                seq += 1
                body = Heartbeat(seq=seq, t_s=time.time()).encode()
                pub.put(body)
                kid = kids.get(heartbeat_key(spec["fleet"], v)) or os.urandom(KID_BYTES)
                pub.put(body + b"\x00" + kid + os.urandom(16))
                sent += 2
            stop.wait(0.1)
    finally:
        for pub in pubs.values():
            pub.undeclare()
        sub.undeclare()
        token.undeclare()
        session.close()
    return {"forged_heartbeats": sent}


if __name__ == "__main__":
    print(json.dumps(main(json.loads(sys.argv[1]))), flush=True)
