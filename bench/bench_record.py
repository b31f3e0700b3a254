"""What the recording costs, and how fast report.html opens (docs/benchmarks.md, "Recording and views").

1. ``--synthetic``: the recorder alone, fed 16 boats' telemetry items at 10 Hz of fleet time as
   fast as it takes them: CPU per item and per second of flight.
2. ``--mission``: `fleetctl mission` of 16 boats (one process per boat), then the recording's own
   figures from fleet.mcap: the CPU its calls took in the supervisor's threads against the
   supervisor process's CPU over the same span (open → close of the recorder: launch, flight, landing).
3. ``--page``: the page of a 64-boat, 120 s run (simulated), opened in headless Chromium: time
   from navigation to the first frame drawn, and the file's size.

    .venv/bin/python bench/bench_record.py --synthetic --mission --page
    .venv/bin/python bench/bench_record.py --mission --live     (the same mission serving --live, nobody watching)
    .venv/bin/python bench/bench_record.py --mission --viewer   (... and a viewer subscribed to every channel)
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import math
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from fleetctl.fleet_protocol import Telemetry  # noqa: E402
from fleetctl.recording.mcap_read import Recording, iter_records  # noqa: E402
from fleetctl.recording.mcap_writer import FleetRecorder  # noqa: E402
from fleetctl.sim.batch import path_for  # noqa: E402
from missionfile import load_mission  # noqa: E402

EXP2 = REPO / "configs/paper/exp2_path_following.yaml"


def synthetic(n: int = 16, seconds: float = 60.0, profile: bool = False, burst_s: float | None = None) -> dict:
    mission = dataclasses.replace(load_mission(EXP2), count=n)
    path = path_for(mission)
    rate = mission.guidance.rate_hz
    rng = np.random.default_rng(1)
    ids = list(range(1, n + 1))
    with tempfile.TemporaryDirectory() as d:
        clock = [0.0]  # the flushes' wall clock: the fleet time fed so far (a flight at 1×)
        rec = FleetRecorder(Path(d), mission, path, epoch_wall_s=time.time(), t0_s=lambda: 0.0, wall_clock=lambda: clock[0],
                            burst_s=burst_s)
        items = []
        for k in range(int(seconds * rate)):
            t = k / rate
            for v in ids:
                x, y = 10.0 + 0.5 * t + rng.normal(), 2.0 * v + rng.normal()
                items.append(Telemetry(
                    vehicle_id=v, t_s=t + 0.002 * v, phase="flying", x_m=x, y_m=y, vn_mps=0.5, ve_mps=0.1, heading_rad=0.2,
                    speed_ref_mps=0.5, heading_ref_rad=0.21, s_m=0.5 * t, heard=tuple(j for j in ids if j != v),
                    link={"links": [{"src": j, "dst": v, "sent": 100, "delivered": 97} for j in ids if j != v]} if k % 30 == 0 else {},
                ))
        prof = None
        if profile:
            import cProfile

            prof = cProfile.Profile()
            prof.enable()
        c0 = time.thread_time()
        sink = rec.telemetry  # as the supervisor calls it (fleetctl/ground/inbox.py: Inbox.sink)
        for k in range(0, len(items), n):
            clock[0] = items[k].t_s
            for it in items[k:k + n]:
                sink(it)
        rec.close()
        cpu = time.thread_time() - c0
        if prof is not None:
            import pstats

            prof.disable()
            pstats.Stats(prof).sort_stats("tottime").print_stats(25)
        size = (Path(d) / "fleet.mcap").stat().st_size
    return {"boats": n, "flight_s": seconds, "items": len(items), "cpu_s": round(cpu, 3), "us_per_item": round(1e6 * cpu / len(items), 1),
            "cpu_ms_per_flight_s": round(1e3 * cpu / seconds, 2), "cpu_parts_s": {k: round(v, 4) for k, v in rec.cpu_parts.items()},
            "mcap_bytes": size}


class Viewer(threading.Thread):
    """A Foxglove WebSocket client (the v1 wire format) subscribed to every channel the server
    advertises, reading everything until the server goes: what an operator's Foxglove does."""

    def __init__(self, port: int, deadline_s: float) -> None:
        super().__init__(daemon=True)
        self.port, self.deadline = port, time.time() + deadline_s
        self.messages = 0
        self.subscribed = 0

    def run(self) -> None:
        asyncio.run(self._watch())

    async def _watch(self) -> None:
        import websockets

        while time.time() < self.deadline:
            try:
                ws = await websockets.connect(f"ws://127.0.0.1:{self.port}", subprotocols=["foxglove.websocket.v1", "foxglove.sdk.v1"],
                                              max_size=None, open_timeout=2)
                break
            except (TimeoutError, OSError, websockets.InvalidHandshake):
                await asyncio.sleep(0.2)
        else:
            return
        try:
            async with ws:
                while time.time() < self.deadline:
                    msg = await asyncio.wait_for(ws.recv(), timeout=max(0.1, self.deadline - time.time()))
                    if isinstance(msg, str):
                        doc = json.loads(msg)
                        if doc.get("op") == "advertise":
                            subs = [{"id": c["id"], "channelId": c["id"]} for c in doc["channels"]]
                            self.subscribed += len(subs)
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    else:
                        self.messages += 1
        except Exception:  # noqa: BLE001 - the server went away with the mission
            return


def mission_run(n: int = 16, duration_s: float = 60.0, speedup: float = 1.0, live: bool = False, viewer: bool = False) -> dict:
    import yaml
    from _fleetrun import fly, loadavg

    with tempfile.TemporaryDirectory() as d:
        doc = yaml.safe_load((REPO / "configs/scale_64.yaml").read_text())  # the scale runs' mission, n boats
        doc["name"] = f"bench-record-{n}"
        doc["fleet"]["count"] = n
        doc["fleet"]["start"]["radius_m"] = 56 * math.sqrt(n / 64)
        doc["duration_s"] = duration_s
        f = Path(d) / "m.yaml"
        f.write_text(yaml.safe_dump(doc))
        out = Path(d) / "run"
        la0 = loadavg()
        extra: tuple[str, ...] = ()
        watcher = None
        if live or viewer:  # a live server; with ``viewer`` a client subscribed to every channel all along
            import socket

            with socket.socket() as s:
                s.bind(("127.0.0.1", 0))
                port = s.getsockname()[1]
            extra = ("--live", f"127.0.0.1:{port}")
            if viewer:
                watcher = Viewer(port, deadline_s=duration_s / speedup + 120)
                watcher.start()
        summary, sampler, wall = fly(f, out, "--speedup", f"{speedup:g}", "--boats-per-process", "1", *extra)
        if watcher is not None:
            watcher.join(timeout=5)
        rec = Recording()
        msgs = sum(1 for _ in iter_records(out / "fleet.mcap", rec))
        r = rec.metadata.get("recording", {})
        cpu, proc = float(r.get("cpu_s", "nan")), float(r.get("process_cpu_s", "nan"))
        seen = {} if watcher is None else {"viewer_messages": watcher.messages, "viewer_subscriptions": watcher.subscribed}
        return {"boats": n, "speedup": speedup, "live": live or viewer, **seen, "flight_s": summary.get("duration_s"), "messages": msgs, "recorder_cpu_s": cpu,
                "supervisor_cpu_s_recorder_span": proc, "share": round(cpu / proc, 4) if proc > 0 else None,
                "supervisor_cpu_s_total": round(sampler.root_cpu_s, 2), "wall_s": round(wall, 1), "mcap_bytes": (out / "fleet.mcap").stat().st_size,
                "load_before_after": [la0, loadavg()], "errors": r.get("errors"), "items": int(r.get("items", 0)),
                "us_per_item": round(1e6 * cpu / max(1, int(r.get("items", 0))), 1),
                "supervisor_us_per_item": round(1e6 * proc / max(1, int(r.get("items", 0))), 1),
                "bursts": int(r.get("bursts", 0)), "cpu_parts_s": json.loads(r.get("cpu_parts", "{}"))}


def page(n: int = 64, duration_s: float = 120.0) -> dict:
    import yaml

    from fleetctl.sim.run import run_simulation
    from missionfile import load_mission as lm

    sys.path.insert(0, str(REPO / "tests"))
    from _chromium import Chromium, chromium_path

    with tempfile.TemporaryDirectory() as d:
        doc = yaml.safe_load((REPO / "configs/scale_64.yaml").read_text())
        doc["duration_s"] = duration_s
        doc["path"]["end_m"] = [0, duration_s + 10]  # still flying at the end: a full 120 s of track
        f = Path(d) / "m.yaml"
        f.write_text(yaml.safe_dump(doc))
        mission = lm(f)
        out = Path(d) / "run"
        t0 = time.perf_counter()
        run_simulation(mission, out, command="bench")
        sim_s = time.perf_counter() - t0
        html = out / "report.html"
        exe = chromium_path()
        if exe is None:
            return {"error": "no chromium"}
        loads = []
        with Chromium(exe) as br:
            for _ in range(3):
                loads.append(br.load_ms(html.as_uri()))
        summary = json.loads((out / "summary.json").read_text())
        return {"boats": mission.count, "duration_s": summary["duration_s"], "html_bytes": html.stat().st_size,
                "mcap_bytes": (out / "fleet.mcap").stat().st_size, "simulate_wall_s": round(sim_s, 2),
                "load_ms": [round(v) for v in loads]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--synthetic", action="store_true")
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--mission", action="store_true")
    ap.add_argument("--page", action="store_true")
    ap.add_argument("--live", action="store_true", help="--mission with --live (a server, no viewer)")
    ap.add_argument("--viewer", action="store_true", help="--mission with --live and a viewer subscribed to every channel")
    ap.add_argument("--boats", type=int, default=16)
    ap.add_argument("--speedup", type=float, default=1.0)
    ap.add_argument("--burst", type=float, default=None, help="--synthetic: log the feed every BURST s of fleet time (default: as without --live)")
    a = ap.parse_args()
    if a.synthetic or a.profile:
        print("synthetic", json.dumps(synthetic(a.boats, profile=a.profile, burst_s=a.burst)))
    if a.mission:
        print("mission", json.dumps(mission_run(a.boats, speedup=a.speedup, live=a.live, viewer=a.viewer)))
    if a.page:
        print("page", json.dumps(page()))


if __name__ == "__main__":
    main()
