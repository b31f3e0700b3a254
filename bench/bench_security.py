"""What security costs (docs/security.md, "Measured cost"): CPU per message of the fleet state
MAC and of MAVLink 2 signing, and the receive path of FleetLink with and without a key.

    python bench/bench_security.py [--n 20000]

Prints one JSON document. Micro-benchmarks run in this process (time.perf_counter, best of 5);
the FleetLink figures use two real Zenoh sessions over loopback TCP in this process.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import zenoh

from comms.auth import StateAuthenticator
from comms.link import EmulatedClock, FleetLink, state_key
from comms.mavlink import open_connection, setup_signing
from comms.payload import StateMsg, decode, encode
from comms.zenoh_config import fleet_config, free_tcp_port, loopback_endpoint


def per_call_us(fn, n: int) -> float:
    """Best of 5 runs of ``n`` calls, µs per call."""
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


def mac_costs(n: int) -> dict:
    auth = StateAuthenticator(os.urandom(32), "bench")
    block = encode(StateMsg(2, 1, 10.0, time.time(), 1.0, 2.0, 0.5, 0.5, 0.1, 3.0, 1.0, 3))
    tag = auth.trailer(block)
    buf = block + tag
    return {
        "encode_us": per_call_us(lambda: encode(StateMsg(2, 1, 10.0, 1.0, 1.0, 2.0, 0.5, 0.5, 0.1, 3.0, 1.0, 3)), n),
        "decode_us": per_call_us(lambda: decode(buf), n),
        "mac_sign_us": per_call_us(lambda: auth.trailer(block), n),
        "mac_verify_us": per_call_us(lambda: auth.verify(block, tag), n),
        "payload_bytes": {"plain": len(block), "authenticated": len(buf)},
    }


def mavlink_costs(n: int) -> dict:
    """Packing a setpoint and parsing it, unsigned vs signed (pymavlink, no socket I/O timed)."""
    key = os.urandom(32)
    out = {}
    for signed in (False, True):
        tx = open_connection("udpout:127.0.0.1:9", 1, 191)
        rx = open_connection("udpin:127.0.0.1:0", 1, 1)
        if signed:
            setup_signing(tx, key)
            setup_signing(rx, key)
        msg = tx.mav.set_position_target_local_ned_encode(0, 1, 1, 1, 2535, 0, 0, 0, 1.0, 0.0, 0, 0, 0, 0, 0.0, 0)
        frames = []

        def pack() -> None:
            frames.append(msg.pack(tx.mav))

        pack_us = per_call_us(pack, n)
        frames = frames[-n:]  # signed frames have increasing timestamps: each parses once
        it = iter(frames)

        def parse() -> None:
            rx.mav.parse_buffer(next(it))

        parse_us = per_call_us(lambda: None, 1)  # warm
        t0 = time.perf_counter()
        for _ in range(len(frames)):
            parse()
        parse_us = (time.perf_counter() - t0) / len(frames) * 1e6
        tag = "signed" if signed else "unsigned"
        out[tag] = {"pack_us": pack_us, "parse_us": parse_us, "frame_bytes": len(frames[0])}
        tx.close()
        rx.close()
    return out


def link_receive(n: int, key: bytes | None) -> dict:
    """CPU (this process: sender + Zenoh + receiver) per state, and one-way latency p50/p99,
    for ``n`` genuine states at 1 kHz and then ``n`` forged ones as fast as possible."""
    ep = loopback_endpoint(free_tcp_port())
    clock = EmulatedClock()
    rx = FleetLink(1, fleet="bench", clock=clock, listen=[ep], fleet_key=key, degrade=False)
    tx = FleetLink(2, fleet="bench", clock=clock, connect=[ep], fleet_key=key, degrade=False)
    forger = zenoh.open(fleet_config(connect=[ep]))
    try:
        end = time.time() + 5
        while 2 not in rx.alive() and time.time() < end:
            time.sleep(0.02)
        c0 = time.process_time()
        for _ in range(n):
            tx.publish(x_m=1.0, y_m=2.0)
            time.sleep(0.001)
        time.sleep(0.3)
        genuine_cpu = (time.process_time() - c0) / n * 1e6
        stats = rx.stats_dict()["summary"]
        c0 = time.process_time()
        for k in range(n):
            m = StateMsg(2, k, clock.now_s(), time.time(), 0.0, 0.0, 0, 0, 0, 0, 0, 0)
            forger.put(state_key("bench", 2), encode(m, os.urandom(16)))
        time.sleep(0.5)
        forged_cpu = (time.process_time() - c0) / n * 1e6
        return {
            "delivered": stats["delivered"], "latency_p50_ms": stats["latency_p50_ms"], "latency_p99_ms": stats["latency_p99_ms"],
            "cpu_per_genuine_state_us": round(genuine_cpu, 1), "cpu_per_forged_state_us": round(forged_cpu, 1),
            "invalid": dict(rx.invalid),
        }
    finally:
        forger.close()
        tx.close()
        rx.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000, help="calls per micro-benchmark")
    ap.add_argument("--link-n", type=int, default=2000, help="states per FleetLink run")
    args = ap.parse_args()
    doc = {
        "state_mac": {k: round(v, 2) if isinstance(v, float) else v for k, v in mac_costs(args.n).items()},
        "mavlink": {k: {kk: round(vv, 2) for kk, vv in v.items()} for k, v in mavlink_costs(args.n).items()},
        "fleetlink_no_key": link_receive(args.link_n, None),
        "fleetlink_key": link_receive(args.link_n, os.urandom(32)),
    }
    print(json.dumps(doc, indent=1))


if __name__ == "__main__":
    main()
