"""A boat's fleet link in a process of its own, driven by the comms tests (and the benchmark).

    python tests/comms/fleet_node.py '<json spec>'

Prints JSON lines on stdout, flushed: ``{"ready": ...}`` once the link is up, one
``{"event": kind, "id", "t_s", "wall_s"}`` per link event, and at the end ``{"final": ...}``
with the link's statistics. Ends after ``duration_s`` (wall), after ``count`` messages, or on
SIGTERM / SIGINT — always through ``FleetLink.close()``.

Spec keys: ``role`` (``boat`` | ``bad`` | ``router``), ``id``, ``fleet``, ``listen``,
``connect``, ``mode``, ``network`` (a mission file's ``network:`` section), ``n`` (fleet size
for that section's checks), ``epoch``, ``speedup``, ``rate_hz`` (wall), ``duration_s`` (wall),
``count``, ``expect_arrived``, ``linger_s``, ``degrade``, ``warmup_s`` (keep receiving after the last message), ``start_m`` / ``velocity_mps``
(the boat moves on a straight line in emulated time).
"""

from __future__ import annotations

import json
import signal
import sys
import time
from dataclasses import asdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository, when run as a script

from comms.link import EmulatedClock, FleetLink, state_key  # noqa: E402
from comms.payload import StateMsg, encode  # noqa: E402
from comms.zenoh_config import fleet_config  # noqa: E402
from missionfile import NetworkParams, parse_mission  # noqa: E402


class _Stop(Exception):
    pass


def _raise_stop(*_: object) -> None:
    raise _Stop


def emit(**obj: object) -> None:
    print(json.dumps(obj), flush=True)


def network_params(section: dict, n: int) -> NetworkParams:
    """The ``network:`` section through the one mission-file parser."""
    fleet = {"count": n, "start": {"kind": "parallel"}}  # any start: only the network section matters
    raw = {"name": "t", "fleet": fleet, "path": {"kind": "course", "course_deg": 90}, "network": section}
    return parse_mission(raw).network


def run_boat(spec: dict) -> None:
    network = network_params(spec.get("network", {}), spec.get("n", 8))
    clock = EmulatedClock(spec.get("epoch", time.time()), spec.get("speedup", 1.0))
    x0, y0 = spec.get("start_m", (0.0, 0.0))
    vx, vy = spec.get("velocity_mps", (0.0, 0.0))
    period = 1.0 / spec.get("rate_hz", 10.0)
    end = time.time() + spec.get("duration_s", 5.0)
    count = spec.get("count")
    expect, next_check = spec.get("expect_arrived"), 0.0  # stop early once this many arrived
    link = FleetLink(
        spec["id"],
        fleet=spec["fleet"],
        network=network,
        seed=spec.get("seed", 0),
        clock=clock,
        listen=spec.get("listen", ()),
        connect=spec.get("connect", ()),
        mode=spec.get("mode", "peer"),
        degrade=spec.get("degrade", True),
    )
    try:
        emit(ready=spec["id"])
        sent = 0
        next_t = first_t = time.time() + spec.get("warmup_s", 0.0)
        last_t = first_t
        while time.time() < end:
            now = time.time()
            if now >= next_t and (count is None or sent < count):
                t = clock.now_s()
                link.publish(x_m=x0 + vx * t, y_m=y0 + vy * t, vn_mps=vx, ve_mps=vy, t_s=t)
                sent += 1
                last_t = now
                next_t += period
                if count is not None and sent == count:
                    end = min(end, time.time() + spec.get("linger_s", 1.0))
            for ev in link.poll():
                emit(event=ev.kind, id=ev.vehicle_id, t_s=ev.t_s, wall_s=ev.wall_s)
            if expect is not None and now >= next_check:
                next_check = now + 0.1
                if sum(s.arrived for s in link.stats().values()) >= expect:
                    break
            time.sleep(max(0.0, min(next_t - time.time(), 0.005)))
        states = {vid: asdict(nb.state) for vid, nb in link.neighbours(include_stale=True).items()}
        emit(final=link.stats_dict(), published=sent, publish_s=last_t - first_t, neighbours=states, alive=sorted(link.alive()))
    finally:
        link.close()


def run_bad(spec: dict) -> None:
    """Publish malformed payloads (and one good one) on ``state/<id>``, from a raw session."""
    import zenoh

    good = StateMsg(spec["id"], 0, 0.0, time.time(), 1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    raw = encode(good)
    bad = {
        "short": raw[:20],
        "version": bytes([99]) + raw[1:],
        "nonfinite": encode(StateMsg(spec["id"], 1, 0.0, time.time(), float("nan"), 2.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
        "impossible": encode(StateMsg(spec["id"], 2, 0.0, time.time(), 1.0, 2.0, 5000.0, 0.0, 0.0, 0.0, 0.0)),
        "id_mismatch": encode(StateMsg(spec["id"] + 1, 3, 0.0, time.time(), 1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
    }
    session = zenoh.open(fleet_config(listen=spec.get("listen", ()), connect=spec.get("connect", ())))
    try:
        pub = session.declare_publisher(state_key(spec["fleet"], spec["id"]))
        time.sleep(spec.get("warmup_s", 1.0))  # let the connection come up before the first put
        for _ in range(spec.get("repeat", 3)):
            for payload in bad.values():
                pub.put(payload)
        pub.put(encode(good))
        time.sleep(0.5)
        pub.undeclare()
        emit(final={"sent_bad": {k: spec.get("repeat", 3) for k in bad}})
    finally:
        session.close()


def run_router(spec: dict) -> None:
    """A Python session in router mode: the stand-in for zenohd (no zenohd package here)."""
    import zenoh

    session = zenoh.open(fleet_config(mode="router", listen=spec["listen"]))
    try:
        emit(ready="router")
        end = time.time() + spec.get("duration_s", 10.0)
        while time.time() < end:
            time.sleep(0.05)
    finally:
        session.close()


def main() -> None:
    signal.signal(signal.SIGTERM, _raise_stop)
    signal.signal(signal.SIGINT, _raise_stop)
    spec = json.loads(sys.argv[1])
    try:
        {"boat": run_boat, "bad": run_bad, "router": run_router}[spec.get("role", "boat")](spec)
    except _Stop:
        emit(stopped=True)


if __name__ == "__main__":
    main()
