"""The lattice law (docs/formation-safety.md): eqs L1–L3, the pre-sailing analysis, and the
fleet-size and link failures of the paper's law it was built to remove. Each check here fails
with the paper's law (or without the part it tests)."""

from __future__ import annotations

import copy
import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from _support import REPO as ROOT  # noqa: E402

from fleetctl.guidance.formation import check_formation, equilibrium, random_starts
from fleetctl.guidance.swarm import cohesion_velocity, formation_radius_m, lattice_cutoff
from fleetctl.sim.batch import simulate
from missionfile import SwarmParams, load_mission, parse_mission

OTTER = ROOT / "configs" / "otter" / "exp2_path_following.yaml"
LATTICE = SwarmParams()
PAPER = SwarmParams(law="paper")


def _mission(count: int, law: str, **network) -> object:
    raw = yaml.safe_load(OTTER.read_text())
    raw = copy.deepcopy(raw)
    raw["fleet"]["count"] = count
    raw["fleet"]["start"]["radius_m"] = 7.5 * np.sqrt(count)
    raw["swarm"]["law"] = law
    if law == "lattice":
        del raw["swarm"]["k_mps"]  # the lattice law's own default, inside eq. 30's band (issue 25)
    if network:
        raw["network"] = network
    return parse_mission(raw, "test")


def test_cutoff_is_one_to_d_eq_and_zero_past_r() -> None:
    d_eq, r = LATTICE.d_eq_m, LATTICE.lattice_range_factor * LATTICE.d_eq_m
    d = np.array([0.5, d_eq, 0.5 * (d_eq + r), r, r + 1, 100.0])
    np.testing.assert_allclose(lattice_cutoff(d, LATTICE), [1, 1, 0.5, 0, 0, 0], atol=1e-12)
    assert r < np.sqrt(3) * d_eq  # second neighbours of a triangular lattice do not interact


def test_cohesion_is_zero_inside_the_formation_and_bounded_outside() -> None:
    x = np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 200.0]])
    c = cohesion_velocity(x, np.zeros(2), np.array(4), LATTICE)
    assert formation_radius_m(np.array(4), LATTICE) > 5.0
    np.testing.assert_allclose(c[:2], 0.0)
    assert 0.99 * LATTICE.cohesion_mps < np.linalg.norm(c[2]) <= LATTICE.cohesion_mps
    assert c[2, 1] < 0  # towards the centroid


def test_equilibrium_spacing_does_not_shrink_with_the_fleet() -> None:
    # the paper's law closes its nearest pairs towards 2η = 6 m as n grows (6.07 m at n = 16)
    starts = random_starts(16, LATTICE, 2, seed=3)
    for p, lo, hi in ((LATTICE, 7.5, 8.5), (PAPER, 6.0, 6.3)):
        eq = equilibrium(starts, p)
        d = np.linalg.norm(eq[:, :, None] - eq[:, None], axis=-1) + np.eye(16) * 1e9
        assert lo < d.min() < hi, (p.law, d.min())


def test_analysis_verdicts_on_the_default_boat() -> None:
    base = load_mission(OTTER)
    paper = check_formation(dataclasses.replace(base, count=6))
    lattice = check_formation(dataclasses.replace(base, count=6, swarm=LATTICE))
    assert paper.verdict == "limit cycle" and paper.growth_ps > 0.5
    assert lattice.verdict == "settles" and lattice.growth_ps < 1e-3 and lattice.damping > 0.3
    assert lattice.spacing_min_m > 7.9 and lattice.stiffness_max_ps < 0.5


def test_check_exits_2_for_the_paper_law_on_the_default_boat(tmp_path: Path) -> None:
    raw = yaml.safe_load(OTTER.read_text())
    f = tmp_path / "m.yaml"
    for law, rc in (("paper", 2), ("lattice", 0)):
        raw["swarm"]["law"] = law
        raw["swarm"].pop("k_mps", None)  # each law's default k (the lattice's inside eq. 30's band, issue 25)
        f.write_text(yaml.safe_dump(raw))
        r = subprocess.run([sys.executable, "-m", "fleetctl", "check", str(f)], capture_output=True, text=True, timeout=120)
        assert r.returncode == rc, r.stdout + r.stderr
        assert ("ENTERS 2η" in r.stdout) == (law == "paper")
        # issue 28: the compact equilibrium's radius (4 boats: 6.93 m) and whether every start gathers
        assert "compact equilibrium:  radius 6.93 m" in r.stdout and "gathering:" in r.stdout


@pytest.mark.parametrize("count, paper_entries", [(6, 100), (12, 550)])  # half the paper's measured 194 and 1133
def test_default_boat_fleets_never_enter_2eta(count: int, paper_entries: int) -> None:
    runs = 12
    lattice = simulate(_mission(count, "lattice"), runs, record=False, stop_when_done=False)
    paper = simulate(_mission(count, "paper"), runs, record=False, stop_when_done=False)
    assert lattice.collisions.sum() == 0 and lattice.min_pair_distance_m.min() > 6.4  # measured 7.02 (n = 6), 6.70 (n = 12)
    assert np.isfinite(lattice.done_s).all()
    assert paper.collisions.sum() > paper_entries


def test_steady_heading_and_speed_settle_on_a_line() -> None:
    raw = yaml.safe_load(OTTER.read_text())
    raw["fleet"]["count"] = 8
    raw["fleet"]["start"]["radius_m"] = 21
    raw["swarm"]["law"] = "lattice"
    raw["path"] = {"kind": "line", "start_m": [0, 0], "end_m": [0, 150]}
    raw["duration_s"] = 140
    del raw["swarm"]["k_mps"]  # the lattice law's own default, inside eq. 30's band (issue 25)
    r = simulate(parse_mission(raw, "line"), 6, stop_when_done=False)
    last = r.t_s >= r.t_s[-1] - 20
    psi = r.heading_rad[last]
    mean = np.angle(np.exp(1j * psi).mean(axis=-1, keepdims=True))
    heading_std = np.degrees(np.sqrt((np.angle(np.exp(1j * (psi - mean))) ** 2).mean(axis=0)))
    assert heading_std.max() < 2.4  # measured 1.61° (the target: 3°)
    assert r.speed_mps[last].std(axis=0).max() < 0.017  # measured 0.011 m/s (target: 0.03)


def test_remembered_boats_keep_a_partitioned_fleet_apart() -> None:
    partition = {"partitions": [{"from_s": 20, "to_s": 40, "groups": [[1, 2, 3, 4], [5, 6, 7, 8]]}]}
    m = _mission(8, "lattice", **partition)
    forget = dataclasses.replace(m, swarm=dataclasses.replace(m.swarm, memory_s=0.0))
    runs = 6
    kept = simulate(m, runs, record=False)
    lost = simulate(forget, runs, record=False)
    assert kept.collisions.sum() == 0 and kept.min_pair_distance_m.min() > 6.3  # measured 6.49 (7.19 before eq. L2')
    assert lost.collisions.sum() >= 5  # measured 10 in these 6 runs, min 0.53 m
