"""Collisions of a mission from the emulators' tlogs (fleetctl/evaluation/truth.py): real tlog files in the
emulator's format (8-byte big-endian µs stamp + MAVLink 2 frame), two boats crossing."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import pymap3d
import yaml
from pymavlink.dialects.v20 import ardupilotmega as mav2

from fleetctl.evaluation.truth import tlog_fixes, true_pair_figures
from missionfile import parse_mission

EPOCH, SPEEDUP, WALL_START = 1_000.0, 5.0, 1_002.0  # the emulators started 2 s (wall) after the fleet clock's zero


def _mission(tmp: Path):
    f = tmp / "m.yaml"
    f.write_text(yaml.safe_dump({"name": "t", "fleet": {"count": 2}, "path": {"kind": "line", "start_m": [0, 0], "end_m": [50, 0]}}))
    return parse_mission(yaml.safe_load(f.read_text()), str(f))


def _write_tlog(path: Path, sysid: int, track, m) -> None:
    """``track(t) -> (north, east)`` at 10 Hz emulated for 20 s, with the agent's setpoints
    (another system) and heartbeats between, as an emulator's tlog has them."""
    mav = mav2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    other = mav2.MAVLink(None, srcSystem=sysid, srcComponent=191)
    h = m.home
    with path.open("wb") as fh:
        for k in range(201):
            t = k * 0.1
            n, e = track(t)
            lat, lon, _ = pymap3d.ned2geodetic(n, e, 0.0, h.lat, h.lon, h.alt_m)
            frames = [mav.global_position_int_encode(int(t * 1000), int(round(lat * 1e7)), int(round(lon * 1e7)), 0, 0, 0, 0, 0, 0).pack(mav),
                      other.heartbeat_encode(18, 8, 0, 0, 0).pack(other)]
            if k % 2 == 0:
                frames.append(mav.heartbeat_encode(10, 3, 0, 15, 4).pack(mav))
            for fr in frames:
                fh.write(struct.pack(">Q", int((WALL_START + t) * 1e6) & ~3) + fr)
        fh.write(struct.pack(">Q", 0) + b"\xfd\x1c")  # killed mid-write: a truncated last record


def test_two_boats_crossing_counted_from_their_tlogs(tmp_path: Path) -> None:
    m = _mission(tmp_path)
    eta = m.swarm.eta_m
    # boat 1 sails East along North = 0; boat 2 sails North across its track at East = 10 + 0.6η
    _write_tlog(tmp_path / "vehicle_1.tlog", 1, lambda t: (0.0, t), m)
    _write_tlog(tmp_path / "vehicle_2.tlog", 2, lambda t: (-10.0 + t, 10.0 + 0.6 * eta), m)
    (tmp_path / "fleet.json").write_text(json.dumps({"epoch_wall_s": EPOCH, "speedup": SPEEDUP}))
    fx = tlog_fixes(tmp_path / "vehicle_1.tlog", 1)
    assert fx.shape == (201, 4) and abs(fx[5, 1] - 0.5) < 1e-9  # its own fixes only, the truncated tail ignored
    t0 = (WALL_START - EPOCH) * SPEEDUP  # the fleet clock at the emulators' start: mission time 0 there
    fig = true_pair_figures(tmp_path, m, t0, 20.0)
    assert fig is not None and fig["collisions"] == 1 and fig["fix_rate_hz"] == 10.0
    # closest approach: |(t − 10, 10 + 0.6η − t)| is least at t = 10 + 0.3η, 0.6η/√2; the grid (0.05 s
    # at a closing speed of √2 m/s) samples it within a few mm
    assert math.isclose(fig["min_pair_distance_m"], 0.6 * eta / math.sqrt(2), abs_tol=0.01), fig
    # the same crossing seen only where the other boat's fixes stop (its emulator killed at 5 s) is no collision
    _write_tlog(tmp_path / "vehicle_2.tlog", 2, lambda t: (-10.0 + t, 10.0 + 0.6 * eta), m)
    data = (tmp_path / "vehicle_2.tlog").read_bytes()
    (tmp_path / "vehicle_2.tlog").write_bytes(data[: len(data) // 4])
    fig = true_pair_figures(tmp_path, m, t0, 20.0)
    assert fig is not None and fig["collisions"] == 0 and fig["min_pair_distance_m"] > 5.0


def test_no_figures_without_every_boats_tlog(tmp_path: Path) -> None:
    m = _mission(tmp_path)
    _write_tlog(tmp_path / "vehicle_1.tlog", 1, lambda t: (0.0, t), m)
    (tmp_path / "fleet.json").write_text(json.dumps({"epoch_wall_s": EPOCH, "speedup": SPEEDUP}))
    assert true_pair_figures(tmp_path, m, 10.0, 20.0) is None  # boat 2's autopilot is not ours (vehicles: / --no-launch)


def _write_truth(path: Path, track, dt: float = 0.02, seconds: float = 20.0) -> None:
    """The emulator's own writer (vehicle_sim.recordings.TruthTrack): ``track(t)`` every physics step."""
    from vehicle_sim.recordings import TruthTrack

    tr = TruthTrack(path, WALL_START)
    for k in range(1, int(round(seconds / dt)) + 1):
        tr.add(k * dt, *track(k * dt))
        if k % 100 == 0:
            tr.flush()
    tr.close()


def test_a_dip_between_two_fixes_is_counted_at_the_physics_rate(tmp_path: Path) -> None:
    m = _mission(tmp_path)
    eta = m.swarm.eta_m
    # boat 2 holds 2η + 0.5 m from boat 1 but dips 1 m towards it for 0.06 s around t = 10.05 s:
    # between the 10 Hz fixes at 10.0 and 10.1 s, so the tlogs see nothing
    def dip(t: float) -> tuple[float, float]:
        return (2 * eta + 0.5 - (1.0 if abs(t - 10.05) <= 0.03 else 0.0), t)

    for track, vid in ((lambda t: (0.0, t), 1), (dip, 2)):
        _write_tlog(tmp_path / f"vehicle_{vid}.tlog", vid, track, m)
    (tmp_path / "fleet.json").write_text(json.dumps({"epoch_wall_s": EPOCH, "speedup": SPEEDUP}))
    t0 = (WALL_START - EPOCH) * SPEEDUP
    by_fixes = true_pair_figures(tmp_path, m, t0, 20.0)
    assert by_fixes is not None and by_fixes["collisions"] == 0 and by_fixes["source"] == "tlog fixes"
    for track, vid in ((lambda t: (0.0, t), 1), (dip, 2)):
        _write_truth(tmp_path / f"vehicle_{vid}.truth", track)
    with (tmp_path / "vehicle_2.truth").open("ab") as fh:
        fh.write(b"\x00" * 13)  # killed mid-write: a record cut short is dropped
    fig = true_pair_figures(tmp_path, m, t0, 20.0)
    assert fig is not None and fig["source"].startswith("truth") and fig["fix_rate_hz"] == 50.0
    assert fig["collisions"] == 1 and math.isclose(fig["min_pair_distance_m"], 2 * eta - 0.5, abs_tol=1e-6)
