"""A corpus of hostile mission files (tests/hostile/, written by tests/hostile/make_corpus.py):
every command refuses every file with exit 2 and one line naming the file and the key, no
traceback, none past 30 s, and `mission` before it launches anything (no run folder, no child)."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from _support import CONFIGS, PYTHON, REPO, cli_env

HOSTILE = REPO / "tests" / "hostile"
FILES = sorted(HOSTILE.glob("*.yaml"))


def expected_key(f: Path) -> str:
    first = f.read_bytes().split(b"\n", 1)[0].decode()
    assert first.startswith("# expect: "), f
    return first.split(":", 1)[1].strip()


def check_one(f: Path, rc: int, stderr: str, traceback: str = "") -> None:
    lines = stderr.strip().splitlines()
    assert rc == 2, (f.name, rc, stderr[-500:], traceback[-800:])
    assert "Traceback" not in stderr and not traceback, (f.name, traceback)
    assert len(lines) == 1, (f.name, lines)
    assert lines[0].startswith(f"{f}: "), (f.name, lines[0])
    key = expected_key(f)
    if key != "-":  # '-': an error of the YAML itself, named by line and column
        assert f": {key}: " in lines[0], (f.name, key, lines[0])


def test_the_corpus_is_big_enough() -> None:
    assert len(FILES) >= 60


@pytest.mark.parametrize("command", ["simulate", "check-path", "mission"])
def test_every_command_refuses_every_hostile_file(command: str, tmp_path: Path) -> None:
    # one interpreter per command runs fleetctl.cli.main on each file (tests/_hostile_runner.py)
    r = subprocess.run([PYTHON, str(REPO / "tests/_hostile_runner.py"), command, str(tmp_path), *map(str, FILES)],
                       capture_output=True, text=True, timeout=600, cwd=REPO, env=cli_env())
    assert r.returncode == 0, r.stderr[-2000:]
    results = [json.loads(line) for line in r.stdout.splitlines()]
    assert len(results) == len(FILES)
    for d in results:
        f = Path(d["file"])
        assert not d["hang"] and d["wall_s"] < 30, (f.name, d["wall_s"])
        check_one(f, d["rc"], d["stderr"], d["traceback"])
        assert not d["out_exists"], f"{f.name}: a run folder was created"
        assert d["children"] == 0, f"{f.name}: {d['children']} processes launched"


SAMPLE = ["yaml_billion_laughs", "yaml_deep_lists", "seed_5001_digits", "tf_heading_pole_60", "explicit_stacked",
          "name_star", "mavlink_shell", "poly_coeff_1e300", "yaml_duplicate_top_key", "physics_dt_1e-7"]


@pytest.mark.parametrize("command", ["simulate", "check-path", "mission"])
def test_real_processes_on_a_sample(command: str, tmp_path: Path) -> None:
    for name in SAMPLE:
        f = HOSTILE / f"{name}.yaml"
        extra = [] if command == "check-path" else ["--out", str(tmp_path / name)]
        r = subprocess.run([PYTHON, "-m", "fleetctl", command, str(f), *extra], capture_output=True, text=True, timeout=30,
                           cwd=REPO, env=cli_env())
        check_one(f, r.returncode, r.stderr)
        assert not (tmp_path / name).exists()


def fleetctl(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([PYTHON, "-m", "fleetctl", *args], capture_output=True, text=True, timeout=60, cwd=REPO, env=cli_env())


def test_a_file_too_big_to_be_a_mission(tmp_path: Path) -> None:
    f = tmp_path / "big.yaml"
    f.write_text("name: big\nfleet: {count: 2}\n# " + "x" * (2 << 20) + "\n")
    r = fleetctl("check-path", str(f))
    assert r.returncode == 2 and r.stderr.strip() == f"{f}: larger than 1024 KiB: not a mission file"


def test_huge_seed_on_the_command_line(tmp_path: Path) -> None:
    exp2 = str(CONFIGS / "paper/exp2_path_following.yaml")
    r = fleetctl("simulate", exp2, "--seed", str(2**40), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and r.stderr.strip() == f"--seed: must be in 0..{2**32 - 1}, got {2**40}"
    r = fleetctl("simulate", exp2, "--seed", "9" * 5001, "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes anywhere")
def test_unwritable_out_is_bad_input_in_one_line(tmp_path: Path) -> None:
    exp2 = str(CONFIGS / "paper/exp2_path_following.yaml")
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o500)
    try:
        r = fleetctl("simulate", exp2, "--out", str(ro / "run"))
        assert r.returncode == 2, r.stderr
        assert r.stderr.strip() == f"--out {ro / 'run'}: cannot write there: Permission denied"
    finally:
        ro.chmod(0o700)


def test_out_under_a_file_is_bad_input_in_one_line(tmp_path: Path) -> None:
    exp2 = str(CONFIGS / "paper/exp2_path_following.yaml")
    blocker = tmp_path / "file"
    blocker.write_text("x")
    r = fleetctl("mission", exp2, "--out", str(blocker / "run"), "--speedup", "5")
    assert r.returncode == 2 and r.stderr.strip() == f"--out {blocker / 'run'}: cannot write there: Not a directory"


def test_bad_fleet_name_and_endpoint_on_the_command_line(tmp_path: Path) -> None:
    exp2 = str(CONFIGS / "paper/exp2_path_following.yaml")
    r = fleetctl("mission", exp2, "--fleet", "a/*", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and r.stderr.startswith("--fleet: 'a/*'") and len(r.stderr.strip().splitlines()) == 1
    r = fleetctl("mission", exp2, "--zenoh-connect", "tcp/127.0.0.1", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and r.stderr.startswith("--zenoh-connect: 'tcp/127.0.0.1'")
    assert not (tmp_path / "o").exists()


def _heading_step_radius(x: float) -> float:
    """Spectral radius of vehicle_sim.model.step's transfer-function heading loop over one step,
    x = pole × dt (state ψ, r, i; the same update order as the code)."""
    irow = np.array([-x, -3 * x, 1 - 3 * x])  # pole 1, dt x: the map depends on p·dt only
    rrow = np.array([0.0, 1.0, 0.0]) + x * irow
    prow = np.array([1.0, 0.0, 0.0]) + x * rrow
    return float(max(abs(np.linalg.eigvals(np.vstack([prow, rrow, irow])))))


def test_the_heading_stability_bound_is_the_codes() -> None:
    from missionfile.schema import HEADING_POLE_DT_STABLE

    assert _heading_step_radius(HEADING_POLE_DT_STABLE - 1e-3) < 1 < _heading_step_radius(HEADING_POLE_DT_STABLE + 1e-3)
    # and the real step function: bounded at the mission bound (p·dt = 0.25), diverging past the limit
    from missionfile import BoatParams
    from vehicle_sim.model import BoatState, step

    for pdt, stable in ((0.25, True), (0.6, False)):
        b = BoatParams(model="transfer_function", heading_loop_pole_rps=pdt / 0.02, max_yaw_moment_nm=1e9)
        s = BoatState.at_rest(np.zeros(1), np.zeros(1), np.zeros(1))
        for _ in range(500):
            s = step(s, np.ones(1), np.full(1, 0.3), b, 0.02)
        err = float(abs(s.psi_rad[0] - 0.3))
        assert (err < 1e-3) == stable, (pdt, err)
