"""fleet.mcap read back with the mcap library: every channel with its schema, the boats' fixes
against telemetry.csv, time order, `fleetctl export`, and a writer killed with SIGKILL."""

from __future__ import annotations

import csv
import dataclasses
import json
import shutil
import signal
import subprocess
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import pymap3d
import pytest
from _support import CONFIGS, PYTHON, REPO, cli_env
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from fleetctl.fleet_protocol import Telemetry
from fleetctl.guidance.swarm import algebraic_connectivity
from fleetctl.recording import schemas as sc
from fleetctl.recording.mcap_read import Recording, iter_records, read_json_topics
from fleetctl.recording.mcap_writer import FILE_BURST_S, FleetRecorder
from fleetctl.sim.batch import path_for
from missionfile import load_mission

EXP2 = CONFIGS / "paper/exp2_path_following.yaml"
HOME = (44.4056, 8.9463, 0.0)  # exp2's home

WELL_KNOWN = {"fix": "foxglove.LocationFix", "odometry": "foxglove.Odometry"}
FLEET_TOPICS = {
    sc.TF: ("foxglove.FrameTransforms", "protobuf"), sc.SCENE: ("foxglove.SceneUpdate", "protobuf"),
    sc.PATH: ("foxglove.SceneUpdate", "protobuf"), sc.EVENTS: ("foxglove.Log", "protobuf"),
    sc.FLEET_STATE: ("usvfleet.FleetState", "json"), sc.LINKS: ("usvfleet.Links", "json"),
}


def fleetctl(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([PYTHON, "-m", "fleetctl", *args], capture_output=True, text=True, timeout=timeout, cwd=REPO, env=cli_env())


@pytest.fixture(scope="module")
def exp2_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim") / "exp2"
    r = fleetctl("simulate", str(EXP2), "--out", str(out), "--no-plots")  # the recording's tests: no PNG looked at
    assert r.returncode == 0, r.stderr
    assert "report.html" in r.stdout and "fleet.mcap" in r.stdout
    return out


def telemetry_rows(run: Path) -> dict[int, list[dict[str, float]]]:
    rows: dict[int, list[dict[str, float]]] = defaultdict(list)
    with (run / "telemetry.csv").open() as fh:
        for r in csv.DictReader(fh):
            rows[int(r["vehicle"])].append({k: float(v) for k, v in r.items()})
    return rows


def decoded_fixes(file: Path) -> tuple[dict[int, list[tuple[float, float, float]]], float]:
    """Per boat (t mission [s], x, y) of its LocationFix messages, back to ned with pymap3d."""
    with open(file, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        epoch = float(meta["usvfleet"]["epoch_wall_s"])
    out: dict[int, list[tuple[float, float, float]]] = defaultdict(list)
    with open(file, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, ch, m, fix in reader.iter_decoded_messages(topics=[sc.BOAT_FIX.format(id=v) for v in range(1, 5)]):
            vid = int(ch.topic.split("/")[2])
            x, y, _ = pymap3d.geodetic2ned(fix.latitude, fix.longitude, fix.altitude, *HOME)
            out[vid].append((m.log_time / 1e9 - epoch, x, y))
    return out, epoch


def assert_fixes_match_telemetry(run: Path, tol_m: float) -> None:
    fixes, _ = decoded_fixes(run / "fleet.mcap")
    rows = telemetry_rows(run)
    assert sorted(fixes) == sorted(rows) == [1, 2, 3, 4]
    for vid, rs in rows.items():
        f = np.array(fixes[vid])
        csv_t = np.array([r["t_s"] for r in rs])
        csv_xy = np.array([(r["x_m"], r["y_m"]) for r in rs])
        # a fix every fifth sample (2 Hz), each at its sample's time and place
        assert len(f) == (len(rs) + 4) // 5, f"boat {vid}: {len(f)} fixes for {len(rs)} telemetry rows"
        k = np.searchsorted(csv_t, f[:, 0] - 1e-4)
        assert np.abs(f[:, 0] - csv_t[k]).max() < 1e-3  # fix times are the samples' times
        err = np.hypot(*(f[:, 1:] - csv_xy[k]).T)
        assert err.max() < tol_m, f"boat {vid}: fix {err.max():.4f} m from telemetry.csv"


def test_simulate_records_every_channel_with_its_schema(exp2_run: Path) -> None:
    with open(exp2_run / "fleet.mcap", "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None  # a finished file has its summary section
    chans = {c.topic: (summary.schemas[c.schema_id].name, c.message_encoding) for c in summary.channels.values()}
    counts = {summary.channels[k].topic: v for k, v in summary.statistics.channel_message_counts.items()}
    expected = dict(FLEET_TOPICS)
    for v in range(1, 5):
        expected[sc.BOAT_FIX.format(id=v)] = (WELL_KNOWN["fix"], "protobuf")
        expected[sc.BOAT_ODOMETRY.format(id=v)] = (WELL_KNOWN["odometry"], "protobuf")
        expected[sc.BOAT_STATE.format(id=v)] = ("usvfleet.BoatState", "json")
    assert chans == expected
    assert all(counts[t] > 0 for t in expected), counts
    # the boats' states at the guidance rate (10 Hz over the 71.6 s run), /tf at 5 Hz, fixes at 2 Hz, the fleet's at 1 Hz
    assert counts["/boat/1/state"] == 717 and counts[sc.TF] == 359 and counts["/boat/1/fix"] == 144
    assert counts[sc.FLEET_STATE] == counts[sc.LINKS] == counts["/boat/1/odometry"] == 72


def test_fixes_match_telemetry_csv(exp2_run: Path) -> None:
    # telemetry.csv rounds to mm; the local fit of pymap3d's conversion is within 1e-6 m here
    assert_fixes_match_telemetry(exp2_run, tol_m=0.002)


def test_messages_are_in_time_order_and_states_carry_the_references(exp2_run: Path) -> None:
    rec = Recording()
    times = [m.log_time for _, m in iter_records(exp2_run / "fleet.mcap", rec)]
    assert rec.complete and len(times) > 4_000
    assert all(a <= b for a, b in zip(times, times[1:])), "messages out of time order in the file"
    rows = telemetry_rows(exp2_run)[3]
    states = [json.loads(m.data) for ch, m in iter_records(exp2_run / "fleet.mcap", Recording()) if ch.topic == "/boat/3/state"]
    assert len(states) == len(rows)
    for s, r in zip(states[::50], rows[::50]):
        assert s["t_s"] == pytest.approx(r["t_s"], abs=1e-3)
        assert s["speed_ref_mps"] == pytest.approx(r["speed_ref_mps"], abs=1e-3)
        assert s["heading_ref_deg"] == pytest.approx(r["heading_ref_deg"], abs=0.02)
    # the virtual target advances along the path to its end (simulate knows it)
    fleet = [json.loads(m.data) for ch, m in iter_records(exp2_run / "fleet.mcap", Recording()) if ch.topic == sc.FLEET_STATE]
    s_m = [d["target_s_m"] for d in fleet]
    assert s_m[0] == pytest.approx(0.0, abs=0.2) and 68.5 < s_m[-1] <= 69.47  # 1 Hz: the last is at 71 s of 71.6
    assert states[-1]["s_m"] == pytest.approx(69.46, abs=0.01)  # the path's end
    assert all(a <= b + 1e-9 for a, b in zip(s_m, s_m[1:]))
    assert fleet[-1]["lambda2"] == pytest.approx(4.0)  # full information: the complete graph of 4


def test_export_rebuilds_the_recording_of_an_older_run(exp2_run: Path, tmp_path: Path) -> None:
    old = tmp_path / "old"
    old.mkdir()
    for name in ("summary.json", "telemetry.csv"):
        shutil.copy(exp2_run / name, old / name)  # a run folder from before fleet.mcap existed
    r = fleetctl("export", str(old), "--mcap")
    assert r.returncode == 0, r.stderr
    assert (old / "fleet.mcap").exists() and (old / "report.html").exists()
    assert_fixes_match_telemetry(old, tol_m=0.002)
    bad = fleetctl("export", str(tmp_path / "nowhere"), "--mcap")
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "not a folder" in bad.stderr
    (old / "summary.json").write_text(json.dumps({"mission_file": "missing.yaml"}))
    bad = fleetctl("export", str(old), "--mcap")
    assert bad.returncode == 2 and "summary.json: mission_file: missing.yaml not found" in bad.stderr


WRITER = r"""
import sys, time, dataclasses
from pathlib import Path
import numpy as np
from missionfile import load_mission
from fleetctl.sim.batch import path_for
from fleetctl.recording.mcap_writer import FleetRecorder
m = load_mission(sys.argv[1])
rec = FleetRecorder(Path(sys.argv[2]), m, path_for(m), epoch_wall_s=1.7e9)
n = m.count
for k in range(100000):
    t = 0.1 * k
    x = np.arange(n, dtype=float) * 8.0
    y = np.full(n, 0.5 * t)
    rec.boats(t, x, y, np.full(n, 0.5), np.full(n, 1.5), np.full(n, 0.5), np.full(n, 1.5), 0.5 * t)
    print(f"{t:.1f}", flush=True)
    time.sleep(0.02)
"""


def test_a_writer_killed_with_sigkill_leaves_a_readable_file_up_to_its_last_chunk(tmp_path: Path) -> None:
    p = subprocess.Popen([PYTHON, "-c", WRITER, str(EXP2), str(tmp_path)], stdout=subprocess.PIPE, text=True, cwd=REPO, env=cli_env())
    t_logged = 0.0
    try:
        end = time.time() + 30
        while time.time() < end:  # ≈ 3 s of wall time: 3 flushes
            line = p.stdout.readline()
            if not line:
                break
            t_logged = float(line)
            if t_logged >= 12.0:
                break
        p.send_signal(signal.SIGKILL)
    finally:
        p.kill()
        p.wait(timeout=10)
    assert t_logged >= 12.0
    rec = Recording()
    fix_t = [m.log_time / 1e9 - 1.7e9 for ch, m in iter_records(tmp_path / "fleet.mcap", rec) if ch.topic == "/boat/1/fix"]
    assert not rec.complete  # no summary, cut inside a record
    assert "usvfleet" in rec.metadata and rec.schemas and rec.channels
    # the writer flushes a chunk at least every FLUSH_WALL_S = 1 s (≈ 4 s of fleet time here)
    assert max(fix_t) >= t_logged - 6.0, (max(fix_t), t_logged)
    assert fix_t == sorted(fix_t) and len(fix_t) == round(max(fix_t) / 0.5) + 1  # (2 Hz) nothing lost before the cut
    with pytest.raises(Exception):  # the summary-based reader refuses it: a stream read is how to get it back
        with open(tmp_path / "fleet.mcap", "rb") as fh:
            list(make_reader(fh).iter_messages())


def test_the_local_fit_of_the_geodetic_conversion_matches_pymap3d() -> None:
    geo = sc.LocalGeodetic(*HOME)
    rng = np.random.default_rng(3)
    # What the physics needs, not a library's last bits: a fix on the wire is an integer of 1e-7°
    # (GLOBAL_POSITION_INT, ≈ 1.1 cm of latitude), so the fit must stay well inside a tenth of that
    # quantum wherever it is used. Beyond 2 km it hands over to pymap3d, whose own round trip here
    # is ≈ 1e-6 m with last bits that depend on the CPU's vector maths (a 1e-6 m bound failed on
    # fresh machines). Measured: 1.9e-7 m at 500 m, 1.5e-6 m at 2 km, 1.1e-6 m at 5 km.
    for radius in (500.0, 2000.0, 5000.0):
        x, y = rng.uniform(-radius, radius, (2, 400))
        lat, lon = geo(x, y)
        lat2, lon2, _ = pymap3d.ned2geodetic(x, y, np.zeros_like(x), *HOME)
        n, e, _ = pymap3d.geodetic2ned(lat, lon, 0.0, lat2, lon2, 0.0)
        assert np.hypot(n, e).max() < 1e-3, radius
    # and the fit is a fit, not the conversion itself: inside its radius it costs a handful of
    # multiplications, so it must agree far better than the wire's quantum at 500 m
    x, y = rng.uniform(-500.0, 500.0, (2, 400))
    lat, lon = geo(x, y)
    lat2, lon2, _ = pymap3d.ned2geodetic(x, y, np.zeros_like(x), *HOME)
    assert np.abs(lat - lat2).max() < 1e-9 and np.abs(lon - lon2).max() < 1e-9  # 1e-9° ≈ 0.1 mm


def test_the_shipped_foxglove_layout_is_current_and_names_recorded_topics(exp2_run: Path) -> None:
    from fleetctl.recording.layout import layout

    shipped = json.loads((REPO / "docs/foxglove-layout.json").read_text())
    assert shipped == json.loads(layout().to_json()), "docs/foxglove-layout.json is stale: python -m fleetctl.recording.layout"
    with open(exp2_run / "fleet.mcap", "rb") as fh:
        recorded = {c.topic for c in make_reader(fh).get_summary().channels.values()}
    named: set[str] = set()

    def walk(node: object) -> None:
        if isinstance(node, dict):
            for k, v in node.items():
                if isinstance(k, str) and k.startswith("/"):
                    named.add(k)
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)
        elif isinstance(node, str) and node.startswith("/"):
            named.add(node.split(".")[0])

    walk(shipped)
    assert {sc.SCENE, sc.PATH, sc.EVENTS, sc.FLEET_STATE, sc.LINKS, "/boat/1/state", "/boat/1/fix"} <= named
    # every topic it names is recorded (boats past the 4 of exp2 follow the same pattern)
    assert {t for t in named if not t.startswith("/boat/") or int(t.split("/")[2]) <= 4} <= recorded


def test_the_supervisors_feed_logs_every_item_once_a_tick_with_null_where_unknown(tmp_path: Path) -> None:
    """FleetRecorder.telemetry as the supervisor calls it (one call per item, from Zenoh's
    thread): every valid item becomes one state, in order, logged at the first item past each
    burst; before the start and before a boat's autopilot answers, the unknowns are null."""
    m = load_mission(EXP2)
    start = {"t0": None}
    rec = FleetRecorder(tmp_path, m, path_for(m), epoch_wall_s=1.7e9, t0_s=lambda: start["t0"])
    sent: dict[int, list[float]] = defaultdict(list)
    for k in range(60):  # 6 s at 10 Hz; the start at 2 s of fleet time
        t = 10.0 + 0.1 * k
        if k == 20:
            start["t0"] = t
        for v in range(1, m.count + 1):
            known = k >= 5  # the first 0.5 s: no autopilot position yet
            rec.telemetry(Telemetry(
                vehicle_id=v, t_s=t + 0.003 * v, phase="flying" if start["t0"] is not None else "armed",
                x_m=float(v) if known else float("nan"), y_m=0.1 * k if known else float("nan"), vn_mps=0.5, ve_mps=0.0,
                heading_rad=0.0, speed_ref_mps=0.5, heading_ref_rad=float("nan") if k < 20 else 0.1, s_m=0.05 * k, heard=(1,)))
            sent[v].append(t + 0.003 * v)
        rec.telemetry(Telemetry(vehicle_id=99, t_s=t, phase="flying"))  # not a boat of this mission: not recorded
        if k == 30:  # logged as the run goes: the items up to the last tick are in already
            assert 0 < rec.items <= 31 * m.count
    rec.close()
    assert rec.errors == 0, rec.error
    states: dict[int, list[dict]] = defaultdict(list)
    for ch, msg in iter_records(tmp_path / "fleet.mcap", Recording()):
        if ch.topic.startswith("/boat/") and ch.topic.endswith("/state"):
            states[int(ch.topic.split("/")[2])].append((msg.log_time, json.loads(msg.data)))
    assert sorted(states) == list(range(1, m.count + 1))
    for v, got in states.items():
        assert [lt for lt, _ in got] == [int(round(1.7e9 * 1e9)) + int(round(t * 1e9)) for t in sent[v]]  # each item once, in order
        docs = [d for _, d in got]
        # (no live viewer: the inbox is logged every FILE_BURST_S = 2 s, so an item of the last 2 s
        # before "go" may be logged once the start is known: its mission time then negative, not null)
        assert docs[0]["x_m"] is None and docs[0]["heading_ref_deg"] is None and docs[0]["phase"] == "armed"
        assert docs[0]["t_s"] is None or -2.01 < docs[0]["t_s"] < -1.9
        assert docs[10]["x_m"] == pytest.approx(v) and (docs[10]["t_s"] is None or -1.01 < docs[10]["t_s"] < 0)
        assert docs[25]["t_s"] == pytest.approx(0.5 + 0.003 * v, abs=1e-3) and docs[25]["heading_ref_deg"] == pytest.approx(5.73, abs=0.01)
        assert docs[25]["speed_mps"] == pytest.approx(0.5) and docs[25]["heard"] == 1
    # the links heard (every boat heard boat 1): one line per pair, by index into the boats' points
    with open(tmp_path / "fleet.mcap", "rb") as fh:
        scenes = [msg for _, _, _, msg in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(topics=[sc.SCENE])]
    lines = [ln for ent in scenes[-1].entities for ln in ent.lines]
    pts = lines[0].points
    pairs = {tuple(sorted(ln.indices[k:k + 2])) for ln in lines for k in range(0, len(ln.indices), 2)}
    assert len(pts) == m.count and len(pairs) == m.count - 1
    assert {(round(pts[a].x), round(pts[b].x)) for a, b in pairs} == {(1, v) for v in range(2, m.count + 1)}  # x_m = the boat's id


def test_bursts_log_the_same_messages_in_the_same_order_as_a_tick_a_period(tmp_path: Path) -> None:
    """Without a live viewer the supervisor's items are logged every FILE_BURST_S, cut at each
    guidance period inside the burst: the file is the one a tick a period writes, message for
    message (items out of order across boats, jittered times, link statistics, an event)."""
    m = load_mission(EXP2)
    ids = list(range(1, m.count + 1))

    def record(out: Path, burst_s: float) -> tuple[list[tuple[str, int, bytes]], int]:
        out.mkdir()
        rec = FleetRecorder(out, m, path_for(m), epoch_wall_s=1.7e9, t0_s=lambda: 0.0, wall_clock=lambda: 0.0, burst_s=burst_s)
        rng = np.random.default_rng(3)
        for k in range(200):
            for v in rng.permutation(ids).tolist():
                heard = tuple(j for j in ids if j != v and rng.random() < 0.7)
                link = {"links": [{"src": j, "dst": v, "sent": 100, "delivered": int(rng.integers(30, 100))} for j in ids if j != v]} if k % 20 == v else {}
                rec.telemetry(Telemetry(vehicle_id=v, t_s=0.1 * k + 0.01 * rng.random(), phase="flying", x_m=3.0 * v + rng.normal(),
                                        y_m=0.1 * k + rng.normal(), vn_mps=0.5, ve_mps=0.1, heading_rad=0.2, speed_ref_mps=0.5,
                                        heading_ref_rad=0.21, s_m=0.05 * k, heard=heard, link=link))
            if k == 77:
                rec.event(7.7, "lost", 3, "test")
        rec.close()
        assert rec.errors == 0, rec.error
        return [(ch.topic, msg.log_time, msg.data) for ch, msg in iter_records(out / "fleet.mcap", Recording())], rec.bursts

    per_period, ticks = record(tmp_path / "period", 0.1)
    per_burst, bursts = record(tmp_path / "burst", FILE_BURST_S)
    assert bursts < ticks / 10 and len(per_period) > 1000
    assert per_burst == per_period


def test_the_fleet_channels_follow_the_graph_as_it_changes(tmp_path: Path) -> None:
    """λ2, the share of links heard and the links drawn are made again only when the graph (who
    is in view, what each heard) or the delivery shares change: through a ring, the complete
    graph, the ring again, two islands, a drop in delivery and a boat gone silent, every second's
    /fleet/state and /fleet/links scene agree with that second's own heard lists."""
    m = dataclasses.replace(load_mission(EXP2), count=6)
    ids = list(range(1, 7))
    ring = {v: (v % 6 + 1, (v - 2) % 6 + 1) for v in ids}
    graphs = [ring, {v: tuple(j for j in ids if j != v) for v in ids}, ring,
              {v: tuple(j for j in ((1, 2, 3) if v <= 3 else (4, 5, 6)) if j != v) for v in ids}]
    rec = FleetRecorder(tmp_path, m, path_for(m), epoch_wall_s=1.7e9, t0_s=lambda: 0.0, wall_clock=lambda: 0.0)
    for k in range(200):  # 20 s at 10 Hz: each graph for 3 s, then the complete graph at lower delivery, then boat 6 silent
        t = 0.1 * k
        g = graphs[k // 30] if k < 120 else graphs[1]
        for v in ids:
            if k >= 150 and v == 6:
                continue
            link = {}
            if k == 135:  # boat 2's states reach the others at 60 %, the graph unchanged: its links amber from here
                link = {"links": [{"src": 2, "dst": v, "sent": 100, "delivered": 60}]} if v != 2 else {}
            rec.telemetry(Telemetry(vehicle_id=v, t_s=t, phase="flying", x_m=4.0 * v, y_m=0.1 * k, vn_mps=0.5, ve_mps=0.0,
                                    heading_rad=0.0, speed_ref_mps=0.5, heading_ref_rad=0.0, s_m=0.05 * k,
                                    heard=tuple(j for j in g[v] if not (k >= 150 and j == 6)), link=link))
    rec.close()
    assert rec.errors == 0, rec.error
    fleet = read_json_topics(tmp_path / "fleet.mcap", (sc.FLEET_STATE,))[1][sc.FLEET_STATE]
    with open(tmp_path / "fleet.mcap", "rb") as fh:
        scenes = {m_.log_time: msg for _, _, m_, msg in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(topics=[sc.SCENE])}
    assert len(fleet) >= 15
    seen = set()
    for ns, doc in fleet:
        view = sorted(int(v) for v in doc["heard"])
        pos = {v: k for k, v in enumerate(view)}
        mask = np.zeros((len(view), len(view)), bool)
        for v, heard in doc["heard"].items():
            for j in heard:
                if j in pos:
                    mask[pos[int(v)], pos[j]] = True
        assert doc["boats"] == len(view)
        if len(view) < 2:  # (the first second: one boat heard of yet)
            assert doc["lambda2"] is None
            continue
        assert doc["lambda2"] == pytest.approx(float(algebraic_connectivity(mask)), abs=1e-4)
        assert doc["heard_share"] == pytest.approx(mask.sum() / (len(view) * (len(view) - 1)), abs=1e-3)
        either = mask | mask.T
        lines = [ln for ent in scenes[ns].entities for ln in ent.lines]
        drawn = {}
        for ln in lines:
            xs = [round(p.x / 4.0) for p in ln.points]  # x_m = 4 × the boat's id
            for a in range(0, len(ln.indices), 2):
                pair = tuple(sorted((xs[ln.indices[a]], xs[ln.indices[a + 1]])))
                drawn[pair] = (round(ln.color.r, 2), round(ln.color.g, 2))
        want = {(view[a], view[b]) for a, b in zip(*np.nonzero(np.triu(either, 1)))}
        assert set(drawn) == want
        if abs(doc["t_s"] - 13.5) > 0.15:  # (at 13.5 s each receiver's statistics arrive one by one)
            green, amber, red = (0.15, 0.7), (0.9, 0.7), (0.85, 0.1)
            for (a, b), colour in drawn.items():  # each link as good as its worse direction, a direction not heard 0
                both = mask[pos[a], pos[b]] and mask[pos[b], pos[a]]
                assert colour == (red if not both else amber if 2 in (a, b) and doc["t_s"] > 13.5 else green), (doc["t_s"], a, b)
        seen.add((len(view), round(doc["lambda2"], 2)))
    # the ring (λ2 = 1 at 6 boats), the complete graph (6), the islands (0), the complete graph of 5 (5)
    assert {(6, 1.0), (6, 6.0), (6, 0.0), (5, 5.0)} <= seen


def test_the_boat_state_record_and_its_schema_come_from_one_declaration() -> None:
    """Both encodings of usvfleet.BoatState (the fast bytes format, and the one with nulls) carry
    exactly the schema's fields in its order, with the declared decimals."""
    import json

    from fleetctl.recording import mcap_writer as mw
    from fleetctl.recording import schemas as sc

    names = [f.name for f in sc.BOAT_STATE_FIELDS]
    assert list(sc.BOAT_STATE_SCHEMA["properties"]) == names
    fast = json.loads(mw._STATE_JSON_B % (12.3456, 3, b"flying", 1.23456, -2.5, 1.23456, 1.5, 90.123, 91.0, 33.33333, 4))
    assert list(fast) == names and fast["x_m"] == 1.235 and fast["speed_mps"] == 1.2346 and fast["heading_deg"] == 90.12
    nulls = json.loads(mw._state_with_nulls(1.0, 2, "odd phase", (float("nan"), 0.0, 1.0, 1.0, 0.0, 0.0, 5.0), 0))
    assert list(nulls) == names and nulls["x_m"] is None and nulls["phase"] == "odd phase"
