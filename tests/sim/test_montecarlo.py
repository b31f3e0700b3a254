"""Table I Monte Carlo (paper §IX-A): real batch runs, no mocks.

- run b of a batch equals the same run simulated alone (to 1e-12);
- the protocol's draws (current direction U[0, π/2], intensity |N(0, σd)|) and seeds;
- determinism for a seed, independent of chunking and of the other sets beside a row;
- `fleetctl montecarlo --runs 200` of the whole table: files, the acceptance properties;
- bad input exits 2 with one line naming the option.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess

import numpy as np
import pytest
from _support import CONFIGS, PYTHON, cli_env

from fleetctl.cli import main
from fleetctl.sim.batch import simulate
from fleetctl.sim.montecarlo import DEFAULT_SIGMAS, plan, protocol_mission, run_table
from missionfile import load_mission

TABLE1 = CONFIGS / "paper" / "table1_montecarlo.yaml"
TABLE1_BARRIER = CONFIGS / "paper" / "table1_barrier.yaml"


def _short(path, duration_s: float = 30.0, noise_period_s: float | None = None):
    m = protocol_mission(load_mission(path))
    d = m.disturbance if noise_period_s is None else dataclasses.replace(m.disturbance, noise_period_s=noise_period_s)
    return dataclasses.replace(m, duration_s=duration_s, disturbance=d)


def test_run_of_a_batch_equals_the_run_alone():
    # a strong, frequent perturbation so that run b actually collides: the equality covers the
    # collision counter, not only smooth tracks
    m = _short(TABLE1, duration_s=30.0, noise_period_s=0.1)
    p = plan(m, [0.08, 0.25, 0.2], 1)
    b = 1  # not the first run, with its own seed, current and σd
    kw = dict(record=True, stop_when_done=False)
    batch = simulate(m, 3, run_seeds=p.run_seeds, current_ne_mps=p.current_ne_mps, position_sigma_m=p.sigma_d, **kw)
    alone = simulate(
        m, 1, run_seeds=p.run_seeds[b : b + 1], current_ne_mps=p.current_ne_mps[b : b + 1], position_sigma_m=p.sigma_d[b : b + 1], **kw
    )
    assert batch.collisions[b] > 0, "the test run should collide (choose a stronger disturbance)"
    assert batch.collisions[b] == alone.collisions[0]
    assert abs(batch.min_pair_distance_m[b] - alone.min_pair_distance_m[0]) <= 1e-12
    np.testing.assert_allclose(batch.final_positions_m[b], alone.final_positions_m[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(batch.positions_m[:, b], alone.positions_m[:, 0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(batch.heading_rad[:, b], alone.heading_rad[:, 0], rtol=0, atol=1e-12)
    # and the other runs really are different runs
    assert not np.allclose(batch.positions_m[:, 0], batch.positions_m[:, b])


def test_protocol_draws_and_seeds():
    m = load_mission(TABLE1)
    p = plan(m, [0.08, 0.25], 2000)
    assert p.run_seeds.shape == (4000,) and len(set(p.run_seeds.tolist())) == 4000
    c = p.current_ne_mps[2000:]  # the σd = 0.25 set
    direction = np.arctan2(c[:, 1], c[:, 0])
    assert np.all(direction >= 0) and np.all(direction <= math.pi / 2)  # U[0, π/2] from North to East
    speed = np.hypot(c[:, 0], c[:, 1])
    # |N(0, σ)| has mean σ √(2/π); 2000 draws: standard error ≈ 0.6 % of σ
    assert abs(speed.mean() - 0.25 * math.sqrt(2 / math.pi)) < 0.01
    assert abs(np.mean(direction) - math.pi / 4) < 0.05
    # a set's runs do not depend on the other sets computed beside it, nor on their order
    alone = plan(m, [0.25], 2000)
    np.testing.assert_array_equal(alone.run_seeds, p.run_seeds[2000:])
    np.testing.assert_array_equal(alone.current_ne_mps, p.current_ne_mps[2000:])


def test_deterministic_for_a_seed_and_independent_of_chunking():
    m = _short(TABLE1, duration_s=40.0, noise_period_s=0.2)
    a = run_table(m, [0.2, 0.25], 12)
    b = run_table(m, [0.2, 0.25], 12, chunk_runs=5)
    np.testing.assert_array_equal(a.collisions, b.collisions)
    np.testing.assert_array_equal(a.min_pair_distance_m, b.min_pair_distance_m)
    assert a.collisions.sum() > 0
    other = run_table(dataclasses.replace(m, seed=m.seed + 1), [0.2, 0.25], 12)
    assert not np.array_equal(a.min_pair_distance_m, other.min_pair_distance_m)


@pytest.mark.parametrize("config", [TABLE1, TABLE1_BARRIER], ids=["paper", "barrier"])
def test_montecarlo_200_runs_acceptance(config, tmp_path):
    out = tmp_path / "table"
    assert main(["montecarlo", str(config), "--runs", "200", "--out", str(out)]) == 0
    for name in ("table.json", "table.md", "table.png"):
        assert (out / name).stat().st_size > 0
    doc = json.loads((out / "table.json").read_text())
    rows = doc["rows"]
    assert [r["sigma_d"] for r in rows] == list(DEFAULT_SIGMAS)
    for r in rows:
        assert {"sigma_d", "runs", "mean_collisions", "std_collisions", "max_collisions", "share_with_collision"} <= set(r)
        assert r["runs"] == 200
    mean = {r["sigma_d"]: r["mean_collisions"] for r in rows}
    assert mean[0.025] <= 0.01 and mean[0.08] <= 0.01  # calm seas: no collisions (Table I sets 1–2)
    means = [r["mean_collisions"] for r in rows]
    assert all(a <= b for a, b in zip(means, means[1:])), means  # non-decreasing with σd
    top = rows[-1]
    assert top["mean_collisions"] >= 0.5 and top["share_with_collision"] >= 0.3  # σd = 0.25 clearly above zero
    md = (out / "table.md").read_text()
    assert "paper μc" in md and "8.860" in md  # the paper's rows beside ours
    assert doc["noise_period_s"] == 0.5 and doc["total_runs"] == 1000


@pytest.mark.parametrize(
    "args, option",
    [(["--runs", "0"], "--runs"), (["--sigmas", "0.1,abc"], "--sigmas"), (["--sigmas", "0.1,-0.2"], "--sigmas")],
)
def test_bad_input_exits_2_naming_the_option(args, option):
    r = subprocess.run(
        [PYTHON, "-m", "fleetctl", "montecarlo", str(TABLE1), *args], capture_output=True, text=True, env=cli_env(), timeout=60
    )
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(option), r.stderr


def test_batch_keeps_the_heap_top_on_glibc():
    """batch.simulate asks glibc to keep 64 MB at the heap's top (page faults between numpy
    calls were 10 % of Table I, docs/benchmarks.md); where there is glibc the call must work."""
    import platform

    from fleetctl.sim.batch import keep_heap_top

    if platform.libc_ver()[0] != "glibc":
        pytest.skip("not glibc: nothing to tune")
    assert keep_heap_top() is True
