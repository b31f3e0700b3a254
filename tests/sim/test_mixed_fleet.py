"""Mixed fleets (issue 25): per-boat `vehicles[].boat` through the batch simulators (parameters as
arrays over the boats), montecarlo, sweep, the HIL mission, `check` naming the slowest boat, and
eq. 30's speed band checked on every boat."""

from __future__ import annotations

import dataclasses
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml
from _support import PYTHON, REPO, cli_env

from fleetctl.guidance.boat_loops import boat_loops, fleet_poles
from fleetctl.guidance.formation import (
    check_formation,
    closed_loop_poles,
    equilibrium,
    jacobian,
    random_starts,
)
from fleetctl.sim.batch import simulate
from fleetctl.sim.montecarlo import run_table
from fleetctl.validate import check_mission
from missionfile import BoatParams, ConfigError, load_mission, parse_mission
from vehicle_sim.fleet_boats import BoatArrays, fleet_params
from vehicle_sim.model import BoatState, step

MIXED = REPO / "configs" / "fleet" / "mixed_5.yaml"


def _fleetctl(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run([PYTHON, "-m", "fleetctl", *args], capture_output=True, text=True, timeout=timeout, env=cli_env(), cwd=REPO)


def test_arrays_over_boats_step_each_boat_as_itself() -> None:
    """One step of a fleet of three different boats (the dynamic Otter, eq. 5/7 transfer functions
    with other loops, first-order lags) with parameters as arrays is, boat for boat and bit for
    bit, the step of each boat alone with its own scalar parameters."""
    boats = [BoatParams(), BoatParams(model="transfer_function", heading_loop_pole_rps=0.9, speed_loop_omega_n_rps=0.35),
             BoatParams(model="transfer_function", speed_loop_lag_ps=0.4, heading_loop_lag_ps=0.3, max_speed_mps=1.2)]
    p = fleet_params(boats)
    assert isinstance(p, BoatArrays) and fleet_params([boats[1]] * 3) is boats[1]  # a homogeneous fleet stays scalar
    rng = np.random.default_rng(5)
    B = 4
    s = BoatState.at_rest(rng.normal(0, 10, (B, 3)), rng.normal(0, 10, (B, 3)), rng.uniform(-3, 3, (B, 3)))
    alone = [BoatState(*(getattr(s, f.name)[:, i].copy() for f in dataclasses.fields(BoatState))) for i in range(3)]
    for k in range(300):
        u_ref, psi_ref = rng.uniform(0, 1.6, (B, 3)), rng.uniform(-3, 3, (B, 3))
        s = step(s, u_ref, psi_ref, p, 0.02)
        alone = [step(a, u_ref[:, i], psi_ref[:, i], boats[i], 0.02) for i, a in enumerate(alone)]
    for i, a in enumerate(alone):
        for f in dataclasses.fields(BoatState):
            assert np.array_equal(getattr(s, f.name)[:, i], getattr(a, f.name)), (i, f.name)
    assert np.all(s.u_mps[:, 2] <= 1.2 + 1e-12)  # boat 3's own speed limit


def test_mixed_fleet_simulate_montecarlo_sweep(tmp_path: Path) -> None:
    """The five-boat, two-model fleet flies in `simulate` (exit 0), in 200 Monte Carlo runs at
    Table I's σd = 0.025 without an entry into 2η (measured: 0 of 200; 1 of 200 when the boats
    started 7 m apart instead of d_eq), and in a sweep."""
    r = _fleetctl("simulate", str(MIXED), "--out", str(tmp_path / "sim"), "--no-plots")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "sim" / "summary.json").read_text())
    assert summary["collisions"] == 0 and summary["path_progress"] > 0.99
    table = run_table(load_mission(MIXED), [0.025], 200, workers=1)
    assert int(table.collisions.sum()) == 0 and table.rows[0].share_path_done == 1.0
    r = _fleetctl("sweep", str(MIXED), "--set", "vehicles[0].boat.heading_loop_pole_rps=0.6,0.9", "--runs", "3", "--workers", "1",
                  "--out", str(tmp_path / "sweep"))
    assert r.returncode == 0, r.stderr
    cells = json.loads((tmp_path / "sweep" / "sweep.json").read_text())["cells"]
    assert len(cells) == 2


def test_mixed_fleet_differs_from_one_boat_model() -> None:
    """The per-boat parameters reach the batch: boats 4 and 5 (heading pole 0.9) turn onto the
    course more slowly than in the same mission with every boat the default."""
    mixed = load_mission(MIXED)
    same = dataclasses.replace(mixed, vehicles=())
    a, b = simulate(mixed, 1, information="full"), simulate(same, 1, information="full")
    err = lambda r: np.abs(np.angle(np.exp(1j * (r.heading_rad - r.heading_ref_rad))))[:40, 0]
    assert err(a)[:, 3:].mean() > 1.2 * err(b)[:, 3:].mean()
    assert np.allclose(a.positions_m[:2, 0, :3], b.positions_m[:2, 0, :3])  # boats 1-3 start as they would


def test_check_names_the_slowest_boat() -> None:
    """`check` puts each boat's own loops in the fleet's closed loop and names the slowest; a
    homogeneous fleet's poles are the original analysis's (closed_loop_poles)."""
    r = _fleetctl("check", str(MIXED))
    assert r.returncode == 0, r.stderr
    # the verdict is that of the rest the config's seeded flow reaches: over seeds 0-9 of this mission
    # `limit cycle` (a mode growing at +0.003 1/s, bounded, 0 entries) in 3 of 10 with the default law and
    # in 3 of 10 before `cohesion_slide: chains` (docs/formation-safety.md); seed 25 settled before and
    # reaches such a rest now. What is asserted: the slowest boat named, and no verdict of an unsafe fleet
    verdict = next(line for line in r.stdout.splitlines() if line.startswith("formation verdict:"))
    assert "slowest boat 4" in r.stdout and verdict.endswith("(slowest boat 4)"), verdict
    assert verdict.split(":", 1)[1].strip().startswith(("settles", "limit cycle, bounded: 0 entries")), verdict
    m = load_mission(MIXED)
    assert check_formation(m).slowest_boat == 4
    assert check_formation(dataclasses.replace(m, vehicles=())).slowest_boat == 1
    x = equilibrium(random_starts(5, m.swarm, 1, 0), m.swarm)[0]
    j = jacobian(x, m.swarm)
    old = np.sort_complex(closed_loop_poles(j, m.vehicle, 0.05, 0.4))
    new = np.sort_complex(fleet_poles(j, [boat_loops(m.vehicle)] * 5, 0.05, 0.4))
    assert np.allclose(old, new, atol=1e-4)  # the triple pole's eigenvalues are sensitive: measured 2.7e-5


def test_speed_band_of_every_boat(tmp_path: Path) -> None:
    """Eq. 30's band: u* + k (+ c for the lattice law) ≤ max_speed_mps and u* − k (− c) ≥
    min_speed_mps for every boat, exit 2 naming the boat and its key; every shipped config is
    inside it (the lattice defaults k 0.35, c 0.15 at u* 1.0 in [0.5, 1.5])."""
    raw = yaml.safe_load(MIXED.read_text())
    raw["vehicles"][1]["boat"]["max_speed_mps"] = 1.2
    f = tmp_path / "fast.yaml"
    f.write_text(yaml.safe_dump(raw))
    r = _fleetctl("check", str(f))
    assert r.returncode == 2
    assert "vehicles[1].boat.max_speed_mps: boat 5" in r.stderr and "1.5 m/s exceeds its max_speed_mps 1.2" in r.stderr
    raw = yaml.safe_load(MIXED.read_text())
    raw["vehicle"] = {"min_speed_mps": 0.6}
    del raw["vehicles"]
    with pytest.raises(ConfigError, match=r"vehicle.min_speed_mps: boat 1: .* 0.5 m/s is below its min_speed_mps 0.6"):
        check_mission(parse_mission(raw, "slow.yaml"))
    raw["swarm"] = {"law": "paper", "k_mps": 0.5}  # the paper's own band: exactly [0.5, 1.5] with k = 0.5
    raw["vehicle"] = {}
    check_mission(parse_mission(raw, "paper.yaml"))
    with pytest.raises(ConfigError, match="vehicle.min_speed_mps: must be below max_speed_mps"):
        parse_mission({"fleet": {"count": 1}, "path": {"kind": "course", "course_deg": 0}, "vehicle": {"min_speed_mps": 2}}, "m.yaml")
    for cfg in sorted((REPO / "configs").rglob("*.yaml")):
        check_mission(load_mission(cfg))


def test_mixed_fleet_mission_hil(tmp_path: Path) -> None:
    """The same fleet over MAVLink and Zenoh (five emulators, five agents) in lockstep (its boats'
    logic, whatever the machine's load: issue 27): no entry into 2η, the path done."""
    r = _fleetctl("mission", str(MIXED), "--lockstep", "--out", str(tmp_path / "run"), "--no-plots", timeout=120)
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["collisions"] == 0 and s["path_progress"] > 0.99
    # measured in lockstep: min distance 7.37 m (7.39 in real time at 5×), cross-track RMS 0.049 m
    assert s["min_pair_distance_m"] > 7.0 and s["centroid_cross_track_rms_m"] < 0.08, s["failures"]
