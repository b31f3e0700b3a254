"""`fleetctl mission --live`: a client of the Foxglove WebSocket protocol (the v1 wire format,
written here with the `websockets` package) watches a short mission; then the mission's own
fleet.mcap and report.html."""

from __future__ import annotations

import asyncio
import csv
import json
import socket
import struct
import subprocess
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import pymap3d
import websockets
import yaml
from _support import CONFIGS, PYTHON, REPO, cli_env
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from fleetctl.recording.mcap_read import Recording, iter_records

EXP2 = CONFIGS / "paper/exp2_path_following.yaml"
SPEEDUP = 5.0
RATE_HZ = 10.0  # exp2's guidance rate
WATCH_WALL_S = 2.0
# the Foxglove SDK's server (0.30) names the v1 protocol foxglove.sdk.v1: the wire format of
# foxglove.websocket.v1 (serverInfo, advertise, subscribe, binary 0x01 message data)
SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def watch(port: int, run: Path, deadline: float) -> dict:
    """Connect (retrying while the supervisor starts), subscribe to every boat's fix and state,
    count what arrives for WATCH_WALL_S once the boats fly, and how old it is on arrival."""
    while True:
        try:
            ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS, max_size=None, open_timeout=2)
            break
        except (TimeoutError, OSError, websockets.InvalidHandshake):
            if time.time() > deadline:
                raise
            await asyncio.sleep(0.2)
    async with ws:
        assert ws.subprotocol in SUBPROTOCOLS
        channels: dict[str, dict] = {}
        info = None
        while len([t for t in channels if t.startswith("/boat/")]) < 9 and time.time() < deadline:
            msg = await asyncio.wait_for(ws.recv(), timeout=max(0.1, deadline - time.time()))
            if isinstance(msg, str):
                doc = json.loads(msg)
                if doc["op"] == "serverInfo":
                    info = doc
                elif doc["op"] == "advertise":
                    channels.update({c["topic"]: c for c in doc["channels"]})
        assert info is not None and info["name"].startswith("usvfleet")
        topics = [f"/boat/{v}/{k}" for v in (1, 2, 3) for k in ("fix", "state")]
        subs = {k + 1: channels[t] for k, t in enumerate(topics)}
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": sid, "channelId": c["id"]} for sid, c in subs.items()]}))
        # fleet.json is written once every process has started, which may come after the live
        # server's first advertisements (a loaded machine): wait for it, within the deadline
        while not (run / "fleet.json").exists() and time.time() < deadline:
            await asyncio.sleep(0.05)
        epoch = json.loads((run / "fleet.json").read_text())["epoch_wall_s"]
        counts: dict[str, int] = defaultdict(int)
        ages, mission_t = [], []
        start = None
        while time.time() < deadline:
            msg = await asyncio.wait_for(ws.recv(), timeout=max(0.1, deadline - time.time()))
            if isinstance(msg, str) or msg[0] != 0x01:  # 0x01: message data
                continue
            sid, log_ns = struct.unpack_from("<IQ", msg, 1)
            topic = subs[sid]["topic"]
            if topic.endswith("/state"):
                doc = json.loads(msg[13:])
                if doc["phase"] != "flying":
                    continue
                if start is None:
                    start = time.time()
                if topic == "/boat/1/state":
                    mission_t.append(doc["t_s"])
            if start is None:
                continue
            if time.time() - start > WATCH_WALL_S:
                break
            counts[topic] += 1
            # how old the message is on arrival, on the fleet clock (emulated s)
            ages.append((time.time() - epoch) * SPEEDUP - (log_ns / 1e9 - epoch))
        return {"channels": channels, "counts": dict(counts), "ages": np.array(ages), "mission_t": mission_t}


def test_live_foxglove_client_sees_the_boats_at_the_guidance_rate_and_the_run_folder_has_its_views(tmp_path: Path) -> None:
    raw = yaml.safe_load(EXP2.read_text())
    raw.update(name="live", duration_s=25)
    raw["fleet"]["count"] = 3
    mission = tmp_path / "live.yaml"
    mission.write_text(yaml.safe_dump(raw, sort_keys=False))
    run = tmp_path / "run"
    port = free_port()
    log = tmp_path / "mission.log"
    with log.open("w") as fh:
        p = subprocess.Popen([PYTHON, "-m", "fleetctl", "mission", str(mission), "--speedup", f"{SPEEDUP:g}", "--out", str(run),
                              "--live", f"127.0.0.1:{port}", "--no-plots"], cwd=REPO, env=cli_env(), stdout=fh, stderr=subprocess.STDOUT)
        try:
            got = asyncio.run(watch(port, run, deadline=time.time() + 60))
            p.wait(timeout=120)
        finally:
            if p.poll() is None:
                p.kill()
                p.wait(timeout=10)
    out = log.read_text()
    assert p.returncode in (0, 1), out  # 1: a 25 s mission does not finish the path
    ch = got["channels"]
    assert ch["/boat/1/fix"]["schemaName"] == "foxglove.LocationFix" and ch["/boat/1/fix"]["encoding"] == "protobuf"
    assert ch["/fleet/scene"]["schemaName"] == "foxglove.SceneUpdate" and ch["/events"]["schemaName"] == "foxglove.Log"
    # the boats' states at the guidance rate on the fleet clock (RATE_HZ × SPEEDUP a wall second), fixes at 2 Hz
    expected = RATE_HZ * SPEEDUP * WATCH_WALL_S
    for topic in ("/boat/1/state", "/boat/2/state", "/boat/3/state"):
        assert 0.75 * expected <= got["counts"].get(topic, 0) <= 1.2 * expected, (topic, got["counts"])
    for topic in ("/boat/1/fix", "/boat/2/fix", "/boat/3/fix"):
        assert 0.75 * expected / 5 <= got["counts"].get(topic, 0) <= 1.2 * expected / 5, (topic, got["counts"])
    # fresh: within two guidance periods (≤ 1 tick in the recorder + the network), emulated
    assert np.percentile(got["ages"], 95) < 2.0 / RATE_HZ + 0.05 * SPEEDUP, np.percentile(got["ages"], [50, 95, 100])
    mt = got["mission_t"]
    assert mt == sorted(mt) and mt[-1] - mt[0] > 0.8 * WATCH_WALL_S * SPEEDUP

    # the run folder: fleet.mcap written by the supervisor as it flew, and report.html
    assert (run / "report.html").stat().st_size > 10_000
    rec = Recording()
    per_topic: dict[str, list[int]] = defaultdict(list)
    for c, m in iter_records(run / "fleet.mcap", rec):
        per_topic[c.topic].append(m.log_time)
    kinds = [e["kind"] for e in rec.events]
    assert rec.complete and kinds[:1] == ["go"] and kinds[-2:] == ["end", "landed"], kinds  # landed: every boat confirmed in its end mode
    for topic, ts in per_topic.items():
        assert ts == sorted(ts), f"{topic}: out of time order"
    # a fix is a boat's latest sample every 0.5 s; telemetry.csv takes the latest sample at each 0.1 s grid point
    epoch = float(rec.metadata["usvfleet"]["epoch_wall_s"])
    t0 = float(json.loads((run / "summary.json").read_text())["events"][0]["t_s"])  # go, before the start (mission time)
    fixes: dict[int, list[tuple[float, float, float]]] = defaultdict(list)
    with open(run / "fleet.mcap", "rb") as fh:
        for _, c, m, fix in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(topics=["/boat/1/fix", "/boat/2/fix"]):
            x, y, _ = pymap3d.geodetic2ned(fix.latitude, fix.longitude, fix.altitude, 44.4056, 8.9463, 0.0)
            fixes[int(c.topic.split("/")[2])].append((m.log_time / 1e9 - epoch, x, y))
    with (run / "telemetry.csv").open() as fh:
        rows = [r for r in csv.DictReader(fh) if r["vehicle"] in ("1", "2")]
    assert len(rows) > 300 and t0 < 0
    # each fix is one of the boat's telemetry items as the supervisor got them (telemetry.jsonl:
    # every item; telemetry.csv keeps one a 0.1 s grid point, so two items in one cell leave
    # the earlier out of the csv though a fix may carry it)
    items = [json.loads(ln) for ln in (run / "telemetry.jsonl").read_text().splitlines() if ln.strip()]
    for vid in (1, 2):
        f = np.array(fixes[vid])
        xy = np.array([(it["x_m"], it["y_m"]) for it in items if it["vehicle_id"] == vid and it["x_m"] is not None], float)
        d = np.hypot(*(f[:, None, 1:] - xy[None, :, :]).transpose(2, 0, 1)).min(axis=1)
        assert len(f) > 40 and np.percentile(d, 95) < 0.002, (vid, np.percentile(d, [50, 95]))


def test_the_recorder_logs_every_guidance_period_only_while_a_viewer_watches(tmp_path: Path) -> None:
    """With --live and nobody connected the recorder bursts as a file does (every FILE_BURST_S);
    from a viewer's first subscription every guidance period, and the viewer receives each
    boat's state as its period is logged; when it leaves, every FILE_BURST_S again."""
    from fleetctl.fleet_protocol import Telemetry
    from fleetctl.recording.mcap_writer import FILE_BURST_S, FleetRecorder
    from fleetctl.sim.batch import path_for
    from missionfile import load_mission

    m = load_mission(EXP2)
    port = free_port()
    rec = FleetRecorder(tmp_path, m, path_for(m), epoch_wall_s=1.7e9, t0_s=lambda: 0.0, live=f"127.0.0.1:{port}")

    def feed(k0: int, k1: int) -> int:
        b = rec.bursts
        for k in range(k0, k1):
            for v in range(1, m.count + 1):
                rec.telemetry(Telemetry(vehicle_id=v, t_s=0.1 * k, phase="flying", x_m=float(v), y_m=0.1 * k, vn_mps=0.5, ve_mps=0.0,
                                        heading_rad=0.0, speed_ref_mps=0.5, heading_ref_rad=0.0, s_m=0.05 * k, heard=(1,)))
        return rec.bursts - b

    async def viewer() -> tuple[int, int, int]:
        alone = feed(0, 60)  # 6 s, nobody watching
        async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS, max_size=None, open_timeout=5) as ws:
            channels: dict[str, dict] = {}
            end = time.time() + 10
            while "/boat/1/state" not in channels and time.time() < end:
                msg = await asyncio.wait_for(ws.recv(), timeout=5)
                if isinstance(msg, str) and json.loads(msg)["op"] == "advertise":
                    channels.update({c["topic"]: c for c in json.loads(msg)["channels"]})
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channels["/boat/1/state"]["id"]}]}))
            while rec._viewers.open == 0 and time.time() < end:
                await asyncio.sleep(0.02)
            watched = feed(60, 120)  # 6 s watched
            got = 0
            while time.time() < end:
                try:
                    msg = await asyncio.wait_for(ws.recv(), timeout=1.0)
                except TimeoutError:
                    break
                got += isinstance(msg, bytes) and msg[0] == 0x01
        while rec._viewers.open and time.time() < end + 5:
            await asyncio.sleep(0.02)
        return alone, watched, got

    try:
        alone, watched, got = asyncio.run(viewer())
        left = feed(120, 180)  # 6 s after the viewer left
    finally:
        rec.close()
    assert rec.errors == 0, rec.error
    assert alone <= 6.0 / FILE_BURST_S + 1 and left <= 6.0 / FILE_BURST_S + 1, (alone, left)
    assert watched >= 55, watched  # a burst each of the 60 guidance periods (the first may join two)
    assert got >= 55, got  # boat 1's state of each period (60) reached the viewer
