"""The operating area (docs/operating-area.md): missions in degrees and from planning tools' files,
the check before sailing, the barrier in flight (batch), real files and real processes."""

from __future__ import annotations

import json
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pymap3d
import pytest
import yaml
from _support import PYTHON, REPO, cli_env

from missionfile import ConfigError, load_mission
from missionfile.geo import to_deg
from missionfile.planfiles import read_plan_file

DATA = REPO / "tests" / "data"
PLAN = DATA / "qgc_boat.plan"
HOME = (44.4, 8.93, 0.0)  # the plan's plannedHomePosition
WAYPOINTS_DEG = [(44.4002, 8.9303), (44.4006, 8.9305), (44.4007, 8.9311)]  # its three NAV_WAYPOINTs


def fleetctl(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([PYTHON, "-m", "fleetctl", *args], capture_output=True, text=True, timeout=timeout, cwd=REPO, env=cli_env())


def pymap3d_local(points_deg, home=HOME) -> np.ndarray:
    """The reference: pymap3d's geodetic → NED about home, point by point."""
    out = []
    for lat, lon in points_deg:
        n, e, _ = pymap3d.geodetic2ned(lat, lon, home[2], home[0], home[1], home[2])
        out.append((n, e))
    return np.array(out)


def plan_mission(tmp: Path, count: int = 3, duration_s: float = 160, **extra: object) -> Path:
    """A mission next to a copy of the QGC plan, which it names relative to itself."""
    shutil.copy(PLAN, tmp / PLAN.name)
    raw = {"name": "qgc", "duration_s": duration_s, "fleet": {"count": count, "start": {"kind": "parallel", "spacing_m": 8}},
           "path": {"file": PLAN.name}, **extra}
    f = tmp / "mission.yaml"
    f.write_text(yaml.safe_dump(raw, sort_keys=False))
    return f


# ---------------------------------------------------------------------------------- target 1: files
def test_qgc_plan_reads_waypoints_home_and_fence(tmp_path: Path) -> None:
    m = load_mission(plan_mission(tmp_path))
    assert (m.home.lat, m.home.lon, m.home.alt_m) == HOME  # plannedHomePosition: the mission gives none
    assert m.path.kind == "waypoints"
    # the takeoff and the mount command are not waypoints: skipped, each with a note
    assert [n.split(":")[1].split()[0] for n in m.path.notes] == ["NAV_TAKEOFF", "DO_MOUNT_CONTROL"]
    err = np.abs(np.array(m.path.points_m) - pymap3d_local(WAYPOINTS_DEG))
    assert err.max() < 0.01  # within centimetres of pymap3d's conversion (measured: 0, the same call)
    from fleetctl.guidance.paths import path_for

    path = path_for(m)
    # the path is the polyline of the waypoints: it starts and ends on them
    assert np.abs(path.position(0.0) - pymap3d_local(WAYPOINTS_DEG)[0]).max() < 0.01
    assert np.abs(path.position(path.length_m) - pymap3d_local(WAYPOINTS_DEG)[-1]).max() < 0.01
    assert m.area is not None and len(m.area.keep_in_deg) == 4 and m.area.keep_out_deg == ()
    # a mission's own home wins over the plan's: the same waypoints, other local metres
    other = load_mission(plan_mission(tmp_path, home={"lat": 44.401, "lon": 8.931}))
    assert other.home.lat == 44.401
    np.testing.assert_allclose(other.path.points_m, pymap3d_local(WAYPOINTS_DEG, (44.401, 8.931, 0.0)), atol=0.01)


def _write_formats(tmp: Path) -> dict[str, Path]:
    lat0, lon0, _ = HOME
    wpl = ["QGC WPL 110", f"0\t1\t0\t16\t0\t0\t0\t0\t{lat0}\t{lon0}\t0\t1", f"1\t0\t3\t22\t0\t0\t0\t0\t{lat0}\t{lon0}\t0\t1"]
    wpl += [f"{k + 2}\t0\t3\t16\t0\t0\t0\t0\t{lat:.7f}\t{lon:.7f}\t0\t1" for k, (lat, lon) in enumerate(WAYPOINTS_DEG)]
    wpl.append("5\t0\t3\t205\t-45\t0\t0\t0\t0\t0\t2\t1")
    box = [(44.39964, 8.92962), (44.4009, 8.92962), (44.4009, 8.93151), (44.39964, 8.93151)]  # the plan's geoFence
    pier = [(44.39973, 8.92975), (44.39982, 8.92975), (44.39982, 8.92987)]
    ring = lambda r: [[lon, lat] for lat, lon in r] + [[r[0][1], r[0][0]]]
    geo = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"name": "route"}, "geometry": {"type": "LineString", "coordinates": [[lon, lat] for lat, lon in WAYPOINTS_DEG]}},
        {"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": [ring(box)]}},
        {"type": "Feature", "properties": {"area": "keep_out"}, "geometry": {"type": "MultiPolygon", "coordinates": [[ring(pier)]]}},
    ]}
    co = lambda r: " ".join(f"{lon},{lat},0" for lat, lon in r)
    kml = f"""<?xml version="1.0" encoding="UTF-8"?>
<kml xmlns="http://www.opengis.net/kml/2.2"><Document>
<Placemark><name>route</name><LineString><coordinates>{co(WAYPOINTS_DEG)}</coordinates></LineString></Placemark>
<Placemark><name>harbour</name><Polygon><outerBoundaryIs><LinearRing><coordinates>{co(box + box[:1])}</coordinates></LinearRing></outerBoundaryIs>
<innerBoundaryIs><LinearRing><coordinates>{co(pier + pier[:1])}</coordinates></LinearRing></innerBoundaryIs></Polygon></Placemark>
</Document></kml>"""
    files = {"waypoints": tmp / "route.waypoints", "geojson": tmp / "route.geojson", "kml": tmp / "route.kml"}
    files["waypoints"].write_text("\n".join(wpl) + "\n")
    files["geojson"].write_text(json.dumps(geo))
    files["kml"].write_text(kml)
    return files


def test_waypoints_geojson_and_kml_read_the_same_path(tmp_path: Path) -> None:
    files = _write_formats(tmp_path)
    wpl = read_plan_file(files["waypoints"])
    assert wpl.home_deg == HOME and np.allclose(wpl.points_deg, WAYPOINTS_DEG)
    assert [n.split(":")[1].split()[0] for n in wpl.notes] == ["NAV_TAKEOFF", "DO_MOUNT_CONTROL"]
    for kind in ("geojson", "kml"):
        d = read_plan_file(files[kind])
        assert np.allclose(d.points_deg, WAYPOINTS_DEG), kind
        assert len(d.keep_in_deg) == 4 and len(d.keep_out_deg) == 1 and len(d.keep_out_deg[0]) == 3, kind
    # a mission on the GeoJSON with a home of its own flies the same local points as the plan
    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump({"fleet": {"count": 2}, "home": {"lat": HOME[0], "lon": HOME[1]}, "path": {"file": "route.geojson"}}))
    m = load_mission(f)
    np.testing.assert_allclose(m.path.points_m, pymap3d_local(WAYPOINTS_DEG), atol=0.01)
    assert len(m.area.keep_out_m) == 1
    # area.keep_in: {file: F}: the KML's harbour (and its hole as a keep-out) for the plan's path
    f.write_text(yaml.safe_dump({"fleet": {"count": 2}, "path": {"file": PLAN.name}, "area": {"keep_in": {"file": "route.kml"}, "margin_m": 2}}))
    shutil.copy(PLAN, tmp_path / PLAN.name)
    m = load_mission(f)
    assert m.home.lat == HOME[0] and m.area.margin_m == 2 and len(m.area.keep_in_deg) == 4 and len(m.area.keep_out_deg) == 1


@pytest.mark.parametrize("body, key", [
    ({"path": {"kind": "waypoints", "points_deg": [[44.4, 8.9], [44.401, 8.9]]}}, "home"),  # degrees and no home
    ({"path": {"file": "nowhere.plan"}}, "path.file"),
    ({"home": {"lat": 44.4, "lon": 8.9}, "path": {"kind": "waypoints", "points_deg": [[95, 8.9], [44.401, 8.9]]}}, "path.points_deg[0]"),
    ({"home": {"lat": 44.4, "lon": 8.9}, "path": {"kind": "course", "course_deg": 0}, "area": {"keep_in": [[44.4, 8.9], [44.41, 8.9]]}}, "area.keep_in"),
])
def test_bad_geographic_input_is_one_line_naming_the_key(tmp_path: Path, body: dict, key: str) -> None:
    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump({"fleet": {"count": 2}, **body}))
    with pytest.raises(ConfigError) as exc:
        load_mission(f)
    assert exc.value.key == key, str(exc.value)
    r = fleetctl("check", str(f))
    assert r.returncode == 2 and "Traceback" not in r.stderr and key in r.stderr


def test_simulate_flies_the_qgc_plan(tmp_path: Path) -> None:
    r = fleetctl("simulate", str(plan_mission(tmp_path)), "--out", str(tmp_path / "run"), "--no-plots")
    assert r.returncode == 0, r.stderr[-2000:]
    s = json.loads((tmp_path / "run/summary.json").read_text())
    assert s["collisions"] == 0 and s["path_progress"] >= 0.95
    assert s["centroid_cross_track_rms_m"] < 2.0
    # fleet.mcap carries the area on /area (GeoJSON for Foxglove's Map panel): it reads back as the plan's fence
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    from missionfile.planfiles import read_geojson

    with (tmp_path / "run/fleet.mcap").open("rb") as fh:
        msgs = [m for *_, m in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(topics=["/area"])]
    assert len(msgs) >= 2  # logged with the path, so a viewer that joins late gets it
    assert read_geojson(msgs[-1].geojson).keep_in_deg == load_mission(tmp_path / "mission.yaml").area.keep_in_deg
    # report.html draws the same area (its data, from fleet.mcap's metadata)
    from fleetctl.recording.html_report import report_data

    area = report_data(tmp_path / "run")["area"]
    np.testing.assert_allclose(area["keep_in"], load_mission(tmp_path / "mission.yaml").area.keep_in_m)
    assert area["keep_out"] == [] and "drawArea" in (tmp_path / "run/report.html").read_text()


# ---------------------------------------------------------------------------------- target 2: check
def _area_mission(tmp: Path, keep_in_m, keep_out_m=(), count: int = 5, path_m=((0.0, 0.0), (0.0, 200.0)), start_e_m: float = -20.0) -> Path:
    """A line due East from home, an area given in degrees (drawn here in metres about home)."""
    deg = lambda pts: [[float(a), float(b)] for a, b in to_deg(pts, HOME[0], HOME[1])]
    raw = {"name": "area", "duration_s": 300, "home": {"lat": HOME[0], "lon": HOME[1]},
           "fleet": {"count": count, "start": {"kind": "aligned", "spacing_m": 8, "center_m": [0.0, start_e_m], "heading_deg": 90}},
           "path": {"kind": "line", "points_deg": deg(path_m)},
           "area": {"keep_in": deg(keep_in_m), "keep_out": [deg(r) for r in keep_out_m], "margin_m": 3}}
    f = tmp / "area.yaml"
    f.write_text(yaml.safe_dump(raw, sort_keys=False))
    return f


HARBOUR = [(-60, -60), (60, -60), (60, 260), (-60, 260)]


def test_check_refuses_a_keep_out_across_the_path(tmp_path: Path) -> None:
    pier = [(-5, 100), (5, 100), (5, 110), (-5, 110)]  # across the line at 100–110 m East
    r = fleetctl("check", str(_area_mission(tmp_path, HARBOUR, [pier])))
    assert r.returncode == 2, r.stdout
    line = [ln for ln in r.stdout.splitlines() if ": area: " in ln][0]
    # the first point of the path within margin + footprint (3 + 8.47 m: the compact formation of 5
    # boats, issue 28) of the pier: s ≈ 100 − 11.5 m
    assert "path at s = 88.5 m" in line and "of keep_out[0]: 16.47 m short at worst (s = 105.0 m, outside the area)" in line, line
    # the same area with the pier 40 m North of the line (off the path and its footprint): exit 0
    off = [(40, 100), (50, 100), (50, 110), (40, 110)]
    r = fleetctl("check", str(_area_mission(tmp_path, HARBOUR, [off])))
    assert r.returncode == 0, r.stdout
    # and simulate refuses the first one too (exit 2, one line naming area)
    r = fleetctl("simulate", str(_area_mission(tmp_path, HARBOUR, [pier])), "--out", str(tmp_path / "run"))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and ": area: path at s = 88.5 m" in r.stderr, r.stderr


def test_check_refuses_a_corridor_narrower_than_the_formation(tmp_path: Path) -> None:
    # 5 boats: the lattice law's compact equilibrium radius 8.47 m, + margin 3 m: a corridor needs ±11.5 m
    narrow = [(-10, -60), (10, -60), (10, 260), (-10, 260)]
    r = fleetctl("check", str(_area_mission(tmp_path, narrow)))
    assert r.returncode == 2
    assert "formation footprint:  8.47 m (the lattice law's equilibrium radius for 5 boats" in r.stdout
    assert "path at s = 0.0 m" in r.stdout and "of keep_in: 1.47 m short at worst" in r.stdout, r.stdout
    wide = [(-12, -60), (12, -60), (12, 260), (-12, 260)]
    r = fleetctl("check", str(_area_mission(tmp_path, wide, count=5)))
    assert r.returncode == 0, r.stdout


def test_check_refuses_a_start_outside(tmp_path: Path) -> None:
    f = _area_mission(tmp_path, [(-60, -30), (60, -30), (60, 260), (-60, 260)], start_e_m=-40.0)  # a column 24–56 m West: its tail outside
    r = fleetctl("check", str(f))
    assert r.returncode == 2 and "fleet.start: boat 1 starts at" in r.stdout and "outside the area of keep_in" in r.stdout, r.stdout


@pytest.mark.slow  # 64 s wall at load average 15 (113 s emulated at --speedup 3)
def test_mission_flies_the_qgc_plan_over_mavlink_and_zenoh(tmp_path: Path) -> None:
    """Real processes: three emulators and three agents fly the plan's waypoints, home from the
    plan; the emulators' positions follow the path the plan's degrees make."""
    t0 = time.time()
    from fleetctl.evaluation.truth import truth_track
    from fleetctl.guidance.area import area_shape, signed_distance

    # five default boats abreast just short of the first waypoint, heading along the first leg
    fleet = {"count": 5, "start": {"kind": "parallel", "spacing_m": 8, "center_m": [8.0, 18.0], "heading_deg": 20}}
    f = plan_mission(tmp_path, duration_s=200, fleet=fleet)  # done at ≈ 113 s emulated
    # in lockstep: ten processes on a shared 2-core machine fly the fleet's flight whatever the load
    # (in real time at 5×, with a load average of 12, agents fell behind and two pairs came to
    # 4.75 m; the batch simulator flies the same mission at 7.01 m)
    r = fleetctl("mission", str(f), "--lockstep", "--out", str(tmp_path / "run"), "--no-plots")
    assert r.returncode == 0, r.stderr[-2000:]
    s = json.loads((tmp_path / "run/summary.json").read_text())
    assert s["collisions"] == 0 and s["path_progress"] >= 0.95, s
    # measured in lockstep: cross-track RMS 0.262 m, min distance 7.50 m (the batch: 7.01 m)
    assert s["centroid_cross_track_rms_m"] < 0.4 and s["min_pair_distance_m"] > 6.8, s
    assert not [e for e in s["events"] if e["kind"] == "area_breach"]
    # every position of every boat (the emulators' truth, at the physics rate) inside the plan's fence, by the margin
    m = load_mission(f)
    for v in range(1, 6):
        h, _ = signed_distance(truth_track(tmp_path / f"run/vehicle_{v}.truth")[1][:, 1:], area_shape(m.area))
        assert h.min() > m.area.margin_m, (v, h.min())
    print(f"wall {time.time() - t0:.1f} s")


def test_import_then_export_plan_round_trip(tmp_path: Path) -> None:
    m = tmp_path / "harbour.yaml"
    r = fleetctl("import", str(PLAN), "--out", str(m), "--count", "3")
    assert r.returncode == 0, r.stderr
    assert "note: mission.items[0]: NAV_TAKEOFF skipped" in r.stdout and "3 waypoints, keep_in yes" in r.stdout
    mission = load_mission(m)
    np.testing.assert_allclose(mission.path.points_m, pymap3d_local(WAYPOINTS_DEG), atol=0.01)
    assert fleetctl("check", str(m)).returncode == 0
    out = tmp_path / "harbour.plan"
    r = fleetctl("export-plan", str(m), "--out", str(out))
    assert r.returncode == 0, r.stderr
    back = read_plan_file(out)  # QGC's format, read back as QGC would write it
    assert back.home_deg == HOME and len(back.keep_in_deg) == 4
    np.testing.assert_allclose(pymap3d_local(back.points_deg), pymap3d_local(WAYPOINTS_DEG), atol=0.01)
    # the other formats import too; a file that is none of them is one line, exit 2
    from fleetctl.cli import main  # in process: the same command, without an interpreter's start per format

    for f in _write_formats(tmp_path).values():
        assert main(["import", str(f), "--out", str(tmp_path / "x.yaml")]) == 0, f
    bad = tmp_path / "route.kml"
    bad.write_text("<kml><Placemark><LineString><coordinates>nonsense</coordinates></LineString></Placemark></kml>")
    r = fleetctl("import", str(bad), "--out", str(tmp_path / "y.yaml"))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "route.kml: Placemark" in r.stderr, r.stderr


@pytest.mark.slow  # ≈ 35 s wall (54 s at load average 12)
def test_agents_upload_the_fence_and_a_boat_without_its_agent_stops_at_it(tmp_path: Path) -> None:
    """Real processes: boat 2's autopilot is started here with a second port for a ground
    station. Its agent uploads the area as the fence (listed by the ground station); the agent
    is killed; the ground station then sends the boat to a point 60 m beyond the fence (West): the
    autopilot's fence puts it in HOLD at the edge. Boats 1 and 3 (the emulators' truth) stay
    inside the area throughout."""
    from comms.mavlink import free_udp_port, open_connection
    from fleetctl.evaluation.truth import truth_track
    from fleetctl.guidance.area import area_shape, signed_distance

    agent_port, gcs_port = free_udp_port(), free_udp_port()
    f = plan_mission(tmp_path, count=3, duration_s=75,
                     vehicles=[{"id": 2, "mavlink": f"udpout:127.0.0.1:{agent_port}"}], faults=[{"at_s": 30, "kill_agent": 2}])
    m = load_mission(f)
    west_edge = min(e for _, e in m.area.keep_in_m)  # 30 m West of home; boat 2 starts at home
    ext = subprocess.Popen(
        [PYTHON, "-m", "vehicle_sim", "--sysid", "2", "--mission", str(f), "--speedup", "5",
         "--mavlink", f"udpin:127.0.0.1:{agent_port}", "--mavlink", f"udpin:127.0.0.1:{gcs_port}"],
        cwd=REPO, env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    g = open_connection(f"udpout:127.0.0.1:{gcs_port}", 255, 190)
    run = tmp_path / "run"
    p = None
    try:
        assert ext.stdout.readline().startswith("READY")
        p = subprocess.Popen([PYTHON, "-m", "fleetctl", "mission", str(f), "--speedup", "5", "--out", str(run), "--no-plots"],
                             cwd=REPO, env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

        def wait(kind: str | list[str], cond=lambda m: True, timeout: float = 5.0):
            end = time.monotonic() + timeout
            while time.monotonic() < end:
                g.mav.heartbeat_send(6, 8, 0, 0, 0)
                msg = g.recv_match(type=kind, blocking=True, timeout=0.2)
                if msg is not None and msg.get_srcSystem() == 2 and cond(msg):
                    return msg
            return None

        # the ground station lists boat 2's fence once its agent has uploaded it
        listed: list = []
        end = time.monotonic() + 30
        while time.monotonic() < end and len(listed) != 4:
            g.mav.mission_request_list_send(2, 1, 1)
            cnt = wait("MISSION_COUNT", lambda c: c.mission_type == 1, 1.0)
            if cnt is not None and cnt.count == 4:
                for seq in range(4):
                    g.mav.mission_request_int_send(2, 1, seq, 1)
                    it = wait("MISSION_ITEM_INT", lambda i, s=seq: i.seq == s and i.mission_type == 1, 2.0)
                    assert it is not None
                    listed.append(it)
        assert [(i.command, int(i.param1)) for i in listed] == [(5001, 4)] * 4
        got = [(i.x, i.y) for i in listed]
        assert got == [(int(round(a * 1e7)), int(round(b * 1e7))) for a, b in m.area.keep_in_deg]

        def upload(items: list[tuple[int, int, int, int]]) -> None:  # (command, count, lat, lon) as a ground station
            g.mav.mission_count_send(2, 1, len(items), 1)
            while (r := wait(["MISSION_REQUEST_INT", "MISSION_ACK"], lambda r: r.mission_type == 1, 3.0)) is not None:
                if r.get_type() == "MISSION_ACK":
                    assert r.type == 0, r
                    return
                cmd, count, lat, lon = items[r.seq]
                g.mav.mission_item_int_send(2, 1, r.seq, 0, cmd, 0, 1, count, 0, 0, 0, lat, lon, 0, 1)
            raise AssertionError("fence upload: no MISSION_ACK")

        # while its agent flies it, a ground station narrows boat 2's fence to 12 m about its start:
        # the boat leaves it, the autopilot holds, and the agent respects that (no GUIDED again)
        square = [(-12.0, -12.0), (12.0, -12.0), (12.0, 12.0), (-12.0, 12.0)]
        upload([(5001, 4, *(int(round(v * 1e7)) for v in pymap3d.ned2geodetic(n_, e_, 0.0, m.home.lat, m.home.lon, m.home.alt_m)[:2]))
                for n_, e_ in square])
        assert wait("STATUSTEXT", lambda t: t.text.startswith("Fence breached"), 20) is not None
        assert wait("HEARTBEAT", lambda h: h.custom_mode == 4, 3) is not None  # HOLD
        time.sleep(1.5)  # 7.5 s emulated: an agent that took the boat back would have re-armed it in GUIDED (every 2 s)
        assert wait("HEARTBEAT", timeout=2).custom_mode == 4
        upload([(i.command, int(i.param1), i.x, i.y) for i in listed])  # the area's fence again
        # the agent is killed at 30 s (the supervisor's events.jsonl says when); the ground station then takes the boat
        end = time.monotonic() + 20
        while time.monotonic() < end and '"kill_agent"' not in ((run / "events.jsonl").read_text() if (run / "events.jsonl").exists() else ""):
            time.sleep(0.1)
        assert g.mav.command_long_send(2, 1, 176, 0, 1, 15, 0, 0, 0, 0, 0) is None  # MAV_CMD_DO_SET_MODE GUIDED
        assert wait("HEARTBEAT", lambda h: h.custom_mode == 15, 3) is not None
        lat, lon, _ = pymap3d.ned2geodetic(0.0, west_edge - 60.0, 0.0, m.home.lat, m.home.lon, m.home.alt_m)
        g.mav.mission_item_int_send(2, 1, 0, 6, 16, 2, 0, 0, 0, 0, 0, int(lat * 1e7), int(lon * 1e7), 0)  # guided go-to
        assert wait("MISSION_ACK", timeout=2) is not None
        assert wait("STATUSTEXT", lambda t: t.text.startswith("Fence breached"), 30) is not None
        assert wait("HEARTBEAT", lambda h: h.custom_mode == 4, 3) is not None  # HOLD
        time.sleep(2.0)  # 10 s emulated: the boat has coasted to rest
        pos = wait("LOCAL_POSITION_NED", timeout=3)
        # measured: 0.58 and 0.84 m beyond the edge at WP_SPEED 1.5 m/s (the target was 60 m beyond)
        print(f"boat 2 stopped {west_edge - pos.y:.2f} m beyond the fence")
        assert west_edge - 2.5 < pos.y < west_edge, (pos.y, west_edge)
        out, err = p.communicate(timeout=90)
        s = json.loads((run / "summary.json").read_text())
        assert ("kill_agent", 2) in [(e["kind"], e["boat"]) for e in s["events"]]
        log2 = json.loads((run / "agent_2.stats.json").read_text())["log"] if (run / "agent_2.stats.json").exists() else []
        if log2:  # written at exit: a SIGKILLed agent may leave none
            assert any("area_breach" in ln and "the autopilot fence" in ln for ln in log2), log2
        for v in (1, 3):
            log = json.loads((run / f"agent_{v}.stats.json").read_text())["log"]
            assert any("fence uploaded: 4 items" in ln for ln in log), log
            track = truth_track(run / f"vehicle_{v}.truth")
            assert track is not None
            h, _ = signed_distance(track[1][:, 1:], area_shape(m.area))
            assert h.min() > m.area.margin_m, h.min()  # every true position inside keep_in, margin to spare
    finally:
        g.close()
        for proc in (p, ext):
            if proc is not None and proc.poll() is None:
                proc.send_signal(subprocess.signal.SIGTERM)
                proc.wait(timeout=15)


# ---------------------------------------------------------------------------------- target 3: barrier
def _edge_mission(edge_n_m: float):
    """5 boats on a line due East with a 0.3 m/s current towards the keep-in's North edge."""
    from missionfile import parse_mission

    deg = lambda pts: [[float(a), float(b)] for a, b in to_deg(pts, HOME[0], HOME[1])]
    return parse_mission({
        "name": "edge", "home": {"lat": HOME[0], "lon": HOME[1]}, "duration_s": 200,
        "fleet": {"count": 5, "start": {"kind": "random", "center_m": [-15, -25], "radius_m": 14, "heading_deg": 90}},
        "path": {"kind": "line", "points_deg": deg([(0, 0), (0, 150)])},
        "area": {"keep_in": deg([(-60, -60), (edge_n_m, -60), (edge_n_m, 200), (-60, 200)]), "margin_m": 3},
        "disturbance": {"speed_sigma_mps": 0.05, "heading_sigma_rad": 0.03, "position_sigma_m": 0.05,
                        "current": {"speed_mps": 0.3, "direction_deg": 0}},
    })


def test_the_barrier_keeps_the_boats_inside_in_the_batch() -> None:
    """The path 8 m from the edge (the check would refuse it: the footprint is 8.47 m + 3 m): the
    batch simulator, through the one law (combined.command), with and without eq. A1, over the
    mission's first 10 runs."""
    import dataclasses

    from fleetctl.guidance.area import area_shape, signed_distance
    from fleetctl.sim.batch import simulate

    m = _edge_mission(8.0)
    bare = dataclasses.replace(m, guidance=dataclasses.replace(m.guidance, area=None))
    h_on = signed_distance(simulate(m, 10).positions_m, area_shape(m.area))[0].min(axis=(0, 2))
    h_off = signed_distance(simulate(bare, 10).positions_m, area_shape(m.area))[0].min(axis=(0, 2))
    # measured: with the barrier 2 of 10 runs a little outside (worst −0.15 m); without it 6 of 10,
    # by 0.58–2.29 m. The barrier is the last line: the check keeps such a path from sailing.
    assert (h_on < 0).sum() <= 2 and h_on.min() > -0.3, h_on
    assert (h_off < 0).sum() >= 5 and h_off.min() < -2.0, h_off


def test_signed_distance_and_barrier_shape() -> None:
    """eq. A1 on a square keep-in with a keep-out: h, the inward normal, 0 beyond the margin,
    k_a/2 at m/2, full k_a outside; the breach is off the water."""
    from fleetctl.guidance.area import (
        area_shape,
        area_velocity,
        breached,
        signed_distance,
    )
    from missionfile import Area

    a = Area(keep_in_m=((0, 0), (100, 0), (100, 100), (0, 100)), keep_out_m=(((40, 40), (60, 40), (60, 60), (40, 60)),),
             margin_m=4.0, repulsion_mps=1.0)
    p = np.array([[50.0, 2.0], [50.0, 30.0], [50.0, 38.0], [50.0, 45.0], [50.0, -1.0], [98.0, 50.0]])
    h, n = signed_distance(p, area_shape(a))
    np.testing.assert_allclose(h, [2.0, 10.0, 2.0, -5.0, -1.0, 2.0])
    np.testing.assert_allclose(n, [[0, 1], [0, -1], [0, -1], [0, -1], [0, 1], [-1, 0]], atol=1e-12)
    u = area_velocity(p, a)
    np.testing.assert_allclose(np.hypot(*u.T)[:3], [np.tanh(0.5), 0.0, np.tanh(0.5)])
    assert np.hypot(*u[3]) > 0.99 and u[4, 1] > 0.99  # outside: back towards the water at ≈ k_a
    assert breached(p, a).tolist() == [False, False, False, True, True, False]


def test_supervisor_area_breach_events_once_per_excursion(tmp_path: Path) -> None:
    """fleetctl/guidance/area_check.py's new_breaches, as the supervisor's watch_area calls it on the boats' latest positions."""
    from fleetctl.guidance.area_check import check_positions_at_go, new_breaches
    from fleetctl.guidance.paths import path_for

    m = load_mission(_area_mission(tmp_path, HARBOUR))  # keep-in ±60 m North, −60..260 m East
    seen: set[int] = set()
    assert new_breaches(m, {1: (0.0, 0.0), 2: (59.0, 0.0)}, seen) == []  # 1 m inside is not a breach
    ev = new_breaches(m, {1: (0.0, 0.0), 2: (61.5, 0.0)}, seen)
    assert [v for v, _ in ev] == [2] and ev[0][1].startswith("1.50 m off the area at (61.5 m N")
    assert new_breaches(m, {2: (62.0, 0.0)}, seen) == []  # still out: reported once
    assert new_breaches(m, {2: (50.0, 0.0)}, seen) == [] and seen == set()  # back on the water
    assert [v for v, _ in new_breaches(m, {2: (61.0, 0.0)}, seen)] == [2]  # a second excursion
    # at go: a boat 1 m inside the edge is short of the 3 m margin
    why = check_positions_at_go(m, path_for(m), {1: (0.0, 0.0), 3: (59.0, 0.0)})
    assert why is not None and why.startswith("boat 3 at (59.0 m N") and "2.00 m short of the margin" in why
