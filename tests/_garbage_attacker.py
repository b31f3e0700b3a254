"""Garbage at a flying fleet, as a real process (tests/ground/test_garbage_flight.py).

    python tests/_garbage_attacker.py '{"run": RUN_DIR, "datagrams": 10000, "puts": 10000, "max_wall_s": 60}'

Once the fleet flies (``go`` in events.jsonl) it sends, as fast as the machine lets it:

- ``datagrams`` UDP datagrams to the agents' own MAVLink sockets (found from their pids in
  fleet.json through psutil): random bytes, MAVLink 2 headers cut short, whole frames with a
  wrong CRC, and one genuine-looking GLOBAL_POSITION_INT from a stranger's address (a
  connected socket never delivers it);
- ``puts`` Zenoh puts of garbage on every boat's ``state/<id>`` key (random bytes, cut-short
  and over-long payloads), from its own session connected to the fleet's endpoints; and raw
  TCP connections to every Zenoh endpoint that write junk and close.

Prints one JSON line with what it sent, then exits; bounded by ``max_wall_s``.
"""

from __future__ import annotations

import json
import os
import random
import socket
import sys
import time
from pathlib import Path

import psutil
import zenoh
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from comms.link import state_key
from comms.zenoh_config import fleet_config


def agent_udp_ports(fleet: dict) -> list[int]:
    """The local UDP ports of every agent process named in fleet.json."""
    ports: list[int] = []
    for p in fleet.get("processes", []):
        if p.get("role") != "agent":
            continue
        try:
            for c in psutil.Process(int(p["pid"])).net_connections(kind="udp"):
                if c.laddr and c.laddr.ip.startswith("127."):
                    ports.append(int(c.laddr.port))
        except psutil.Error:
            continue
    return sorted(set(ports))


def frames(rng: random.Random) -> list[bytes]:
    """The kinds of garbage a datagram carries."""
    mav = mavlink.MAVLink(None, srcSystem=rng.randint(1, 250), srcComponent=1)
    good = mavlink.MAVLink_global_position_int_message(1, 444056000, 89463000, 0, 0, 100, 0, 0, 9000).pack(mav)
    bad_crc = good[:-2] + bytes([good[-2] ^ 0xFF, good[-1]])
    cut = good[: rng.randint(1, len(good) - 1)]
    return [os.urandom(rng.randint(1, 300)), bytes([0xFD]) + os.urandom(rng.randint(0, 8)), bad_crc, cut, cut + good[:5]]


def main(spec: dict) -> dict:
    run = Path(spec["run"])
    deadline = time.time() + float(spec.get("max_wall_s", 60))
    rng = random.Random(spec.get("seed", 7))
    while time.time() < deadline:
        ev = run / "events.jsonl"
        if ev.exists() and '"go"' in ev.read_text():
            break
        time.sleep(0.05)
    fleet = json.loads((run / "fleet.json").read_text())
    ports = agent_udp_ports(fleet)
    sent = {"datagrams": 0, "puts": 0, "tcp_junk": 0, "agent_ports": ports}
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    session = zenoh.open(fleet_config(connect=fleet["zenoh_endpoints"]))
    vids = sorted(int(v) for v in fleet["mavlink"])
    pubs = [session.declare_publisher(state_key(fleet["fleet"], v)) for v in vids]
    try:
        n_dgram, n_put = int(spec.get("datagrams", 10000)), int(spec.get("puts", 10000))
        while (sent["datagrams"] < n_dgram or sent["puts"] < n_put) and time.time() < deadline:
            for _ in range(50):
                if sent["datagrams"] < n_dgram and ports:
                    udp.sendto(rng.choice(frames(rng)), ("127.0.0.1", rng.choice(ports)))
                    sent["datagrams"] += 1
                if sent["puts"] < n_put:
                    payload = rng.choice([os.urandom(rng.randint(0, 64)), os.urandom(rng.randint(65, 4096)), b"\x01" * 3])
                    rng.choice(pubs).put(payload)
                    sent["puts"] += 1
            if sent["tcp_junk"] < 40:
                for ep in fleet["zenoh_endpoints"]:
                    host, port = ep.split("/", 1)[1].rsplit(":", 1)
                    try:
                        with socket.create_connection((host, int(port)), timeout=0.5) as s:
                            s.sendall(os.urandom(512))
                        sent["tcp_junk"] += 1
                    except OSError:
                        pass
            time.sleep(0.005)  # ≈ 10⁴ of each in a few seconds, spread over the flight
        return sent
    finally:
        for p in pubs:
            p.undeclare()
        session.close()
        udp.close()


if __name__ == "__main__":
    print(json.dumps(main(json.loads(sys.argv[1]))), flush=True)
