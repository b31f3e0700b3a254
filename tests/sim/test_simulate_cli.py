"""`fleetctl simulate` and `fleetctl check-path` end to end: real processes, real files."""

import csv
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from _support import CONFIGS, PYTHON, REPO, cli_env

SUMMARY_KEYS = {
    "centroid_cross_track_rms_m",
    "centroid_cross_track_max_m",
    "convergence_time_s",
    "min_pair_distance_m",
    "collisions",
    "final_mean_neighbour_distance_m",
    "path_progress",
    "duration_s",
    "mission",
    "versions",
    "seed",
    "wall_time_s",
}


def fleetctl(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [PYTHON, "-m", "fleetctl", *args], capture_output=True, text=True, timeout=timeout, cwd=REPO, env=cli_env()
    )


def simulate(cfg: Path, out: Path, *extra: str) -> dict:
    r = fleetctl("simulate", str(cfg), "--out", str(out), *extra)
    assert r.returncode in (0, 1), r.stderr
    assert "Traceback" not in r.stderr
    return json.loads((out / "summary.json").read_text())


def test_exp2_path_following_acceptance(tmp_path: Path) -> None:
    s = simulate(CONFIGS / "paper/exp2_path_following.yaml", tmp_path)
    assert SUMMARY_KEYS <= set(s)
    assert s["collisions"] == 0
    assert s["centroid_cross_track_rms_m"] < 0.5
    assert s["path_progress"] >= 0.95
    for f in ("telemetry.csv", "trajectory.png", "profiles.png"):
        assert (tmp_path / f).stat().st_size > 1000
    with (tmp_path / "telemetry.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["t_s", "vehicle", "x_m", "y_m", "speed_mps", "heading_deg", "speed_ref_mps", "heading_ref_deg"]
    assert {int(r["vehicle"]) for r in rows} == {1, 2, 3, 4}
    assert s["mission"]["swarm"]["eta_m"] == 3.0  # the resolved mission, defaults filled in


def test_exp1_speeds_settle_at_the_cruise_speed(tmp_path: Path) -> None:
    simulate(CONFIGS / "paper/exp1_aggregation.yaml", tmp_path, "--no-plots")
    with (tmp_path / "telemetry.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(r["t_s"]) for r in rows])
    u = np.array([float(r["speed_mps"]) for r in rows])
    settled = t > 10.0
    assert np.all((u[settled] >= 0.5) & (u[settled] <= 1.5))
    assert np.all(np.abs(u[t >= t.max() - 0.05] - 1.0) < 0.05)


def _mean_offset_m(run: Path, mission: Path) -> float:
    """The centroid's mean signed cross-track offset over the second half of the run [m]."""
    from _support import centroid_track

    from fleetctl.guidance.paths import path_for
    from missionfile import load_mission

    t, c = centroid_track(run)
    xt = path_for(load_mission(mission)).cross_track(c)
    return float(np.mean(xt[t >= t[-1] / 2]))


def test_exp4_current_no_collision_and_bounded_offset(tmp_path: Path) -> None:
    """The paper's Fig. 11: a steady cross-track offset under the cross current, its size set by
    the current: the same flight with the current halved has about half of it, with the current
    reversed the opposite one (the RMS alone, 0.1–1.5 m, passed all three)."""
    import yaml

    raw = yaml.safe_load((CONFIGS / "paper/exp4_current.yaml").read_text())
    offsets = {}
    for name, speed, direction in (("as flown", 0.25, 0), ("halved", 0.125, 0), ("reversed", 0.25, 180)):
        raw["disturbance"]["current"] = {"speed_mps": speed, "direction_deg": direction}
        f = tmp_path / f"{name}.yaml"
        f.write_text(yaml.safe_dump(raw, sort_keys=False))
        s = simulate(f, tmp_path / name, "--no-plots")
        assert s["collisions"] == 0 and s["path_progress"] >= 0.95, (name, s["failures"])
        offsets[name] = _mean_offset_m(tmp_path / name, f)
    # measured (seed 7, the same every run): −0.659 m as flown, −0.308 halved, +0.732 reversed
    assert -0.73 < offsets["as flown"] < -0.59, offsets
    assert 0.35 < offsets["halved"] / offsets["as flown"] < 0.65, offsets
    assert -1.3 < offsets["reversed"] / offsets["as flown"] < -0.7, offsets


def test_seed_makes_runs_reproducible(tmp_path: Path) -> None:
    a = simulate(CONFIGS / "paper/exp3_noise.yaml", tmp_path / "a", "--seed", "11", "--no-plots")
    b = simulate(CONFIGS / "paper/exp3_noise.yaml", tmp_path / "b", "--seed", "11", "--no-plots")
    c = simulate(CONFIGS / "paper/exp3_noise.yaml", tmp_path / "c", "--seed", "12", "--no-plots")
    assert not list((tmp_path / "a").glob("*.png")) and (tmp_path / "a/report.html").exists()  # --no-plots: the PNGs only left out
    assert (tmp_path / "a/telemetry.csv").read_bytes() == (tmp_path / "b/telemetry.csv").read_bytes()
    assert a["centroid_cross_track_rms_m"] == b["centroid_cross_track_rms_m"]
    assert (tmp_path / "a/telemetry.csv").read_bytes() != (tmp_path / "c/telemetry.csv").read_bytes()
    assert c["seed"] == 12


BAD = [
    ("name: x\nfleet: {count: 4}\nswarm: {etta_m: 3}\n", "swarm.etta_m: unknown key"),
    ("name: x\nfleet: {count: four}\n", "fleet.count: must be an integer"),
    ("name: x\nfleet: {count: 4}\nswarm: {eta_m: -1}\n", "swarm.eta_m: must be > 0"),
    ("name: x\nfleet: {count: 4\n", "unreadable YAML"),
    ("name: x\nfleet: {count: 4}\npath: {kind: spiral}\n", "path.kind: must be one of"),
    ("name: x\nfleet: {count: 4}\npath: {kind: course, course_deg: 90}\nnetwork: {partitions: [{from_s: 5, to_s: 2, groups: [[1], [2]]}]}\n", "network.partitions[0].to_s"),
    ("name: x\nfleet: {count: 4}\npath: {kind: course, course_deg: 90}\nfaults: [{at_s: 1, kill_vehicle: 9}]\n", "faults[0].kill_vehicle: must be <= 4"),
    ("name: x\nfleet: {count: 2}\npath: {kind: waypoints, points_m: [[0, 0], [10, 0], [10, 10]], turn_radius_m: 30}\n", "path.turn_radius_m"),
]


@pytest.mark.parametrize("text,msg", BAD)
def test_bad_mission_files_exit_2_with_one_line(tmp_path: Path, text: str, msg: str) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    r = fleetctl("simulate", str(f), "--out", str(tmp_path / "out"))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert lines[0].startswith(f"{f}: ") and msg in lines[0], lines[0]
    assert not (tmp_path / "out").exists()


def test_missing_file_exit_2(tmp_path: Path) -> None:
    r = fleetctl("simulate", str(tmp_path / "nope.yaml"))
    assert r.returncode == 2 and "no such file" in r.stderr and "Traceback" not in r.stderr


def test_infeasible_path_is_refused_naming_curvature_and_limit(tmp_path: Path) -> None:
    f = tmp_path / "tight.yaml"
    f.write_text("name: tight\nfleet: {count: 4}\npath: {kind: arc, center_m: [0, 0], radius_m: 5, sweep_deg: 180}\n")
    r = fleetctl("simulate", str(f), "--out", str(tmp_path / "out"))
    assert r.returncode == 2
    assert "max curvature 0.2000 1/m exceeds the limit" in r.stderr
    c = fleetctl("check-path", str(f))
    assert c.returncode == 2 and "INFEASIBLE" in c.stdout


def test_check_path_prints_the_figures() -> None:
    r = fleetctl("check-path", str(CONFIGS / "paper/exp2_path_following.yaml"))
    assert r.returncode == 0
    for needle in ("length 69.46 m", "max path curvature:   0.0902", "formation radius L:   5.66 m", "verdict:              feasible"):
        assert needle in r.stdout
