"""`fleetctl sweep` (fleetctl/sim/sweep.py): the grid of mission keys, every cell validated by the
mission parser, per-run metrics equal to a single run's summary, statistics, the process pool
(same numbers with 1 or 2 workers), the output folder, bad input exits 2 with one line."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
import yaml
from _support import CONFIGS, PYTHON, cli_env

from fleetctl.cli import main
from fleetctl.sim.batch import simulate
from fleetctl.sim.run import summarise
from fleetctl.sim.sweep import grid, mean_ci, parse_set, run_metrics, run_sweep, set_key, share_ci
from missionfile import ConfigError, parse_mission

EXP2 = CONFIGS / "paper" / "exp2_path_following.yaml"


def _raw(**top):
    raw = yaml.safe_load(EXP2.read_text())
    raw.update(top)
    return raw


def test_parse_set_reads_yaml_values():
    assert parse_set("network.dropout=0,0.3,0.5") == ("network.dropout", [0, 0.3, 0.5])
    assert parse_set("swarm.inner=paper,barrier") == ("swarm.inner", ["paper", "barrier"])
    assert parse_set("network.range_m=null,30") == ("network.range_m", [None, 30])
    assert parse_set("fleet.start.center_m=[0,0],[5,5]") == ("fleet.start.center_m", [[0, 0], [5, 5]])
    for bad in ("network.dropout", "=1,2", "net..x=1", "a.b=1,,2", "a.b=1,1"):
        with pytest.raises(ValueError):
            parse_set(bad)


def test_set_key_walks_and_creates_mappings():
    raw = {"fleet": {"count": 4}, "network": {"partitions": [{"from_s": 1, "to_s": 2, "groups": [[1], [2]]}]}}
    set_key(raw, "fleet.count", 8)
    set_key(raw, "disturbance.current.speed_mps", 0.2)  # missing mappings are made
    set_key(raw, "network.partitions[0].to_s", 9)
    assert raw["fleet"]["count"] == 8 and raw["disturbance"] == {"current": {"speed_mps": 0.2}}
    assert raw["network"]["partitions"][0]["to_s"] == 9
    with pytest.raises(ValueError, match="no such item"):
        set_key(raw, "network.partitions[3].to_s", 1)
    with pytest.raises(ValueError, match="not a mapping"):
        set_key(raw, "fleet.count.x", 1)


def test_every_cell_is_validated_by_the_mission_parser():
    cells = grid(_raw(), str(EXP2), [parse_set("network.dropout=0,0.5"), parse_set("fleet.count=3,5")])
    assert [(c.values["network.dropout"], c.mission.count) for c in cells] == [(0, 3), (0, 5), (0.5, 3), (0.5, 5)]
    assert cells[2].mission.network.dropout == 0.5
    with pytest.raises(ConfigError) as err:
        grid(_raw(), str(EXP2), [parse_set("network.dropout=0.2,1.5")])
    assert str(err.value).startswith(f"{EXP2}: network.dropout: must be <= 1")
    with pytest.raises(ConfigError, match="swarm.typo: unknown key"):
        grid(_raw(), str(EXP2), [parse_set("swarm.typo=1")])


def test_run_metrics_equal_the_single_runs_summary():
    m = parse_mission(_raw(duration_s=90, network={"dropout": 0.3}))
    for seed in (7, 11):
        mm = m.with_seed(seed)
        r = simulate(mm, 1)
        fig = summarise(mm, r)
        got = run_metrics(mm, r)
        assert got["cross_track_rms_m"][0] == pytest.approx(fig["centroid_cross_track_rms_m"], abs=2e-6)
        assert got["cross_track_max_m"][0] == pytest.approx(fig["centroid_cross_track_max_m"], abs=2e-6)
        assert got["convergence_time_s"][0] == pytest.approx(fig["convergence_time_s"], abs=1e-9)
        assert got["collisions"][0] == fig["collisions"]
        assert got["delivered_share"][0] == pytest.approx(fig["delivered_share"], abs=1e-4)


def test_confidence_intervals():
    x = np.array([1.0, 2.0, 3.0, 4.0])
    ci = mean_ci(x)
    half = 1.959963984540054 * np.std(x, ddof=1) / 2
    assert ci["mean"] == 2.5 and ci["ci95"] == pytest.approx([2.5 - half, 2.5 + half]) and ci["n"] == 4
    assert mean_ci(np.array([np.nan, 1.0, 3.0]))["n"] == 2  # NaN: a run without that figure
    w = share_ci(np.zeros(20, bool))  # Wilson: no hit in 20 still allows ≈ 16 %
    assert w["mean"] == 0 and w["ci95"][0] == 0 and w["ci95"][1] == pytest.approx(0.1611, abs=1e-4)
    w = share_ci(np.arange(100) < 30)
    assert w["ci95"] == pytest.approx([0.2189, 0.3958], abs=1e-3)


def test_same_numbers_with_one_or_two_workers():
    cells = grid(_raw(duration_s=25), str(EXP2), [parse_set("network.dropout=0,0.4")])
    a = run_sweep(cells, 6, workers=1, chunk_runs=3)
    b = run_sweep(cells, 6, workers=2, chunk_runs=3)
    assert b.units == 4 and b.information == ["full", "own"]
    for ca, cb in zip(a.per_run, b.per_run):
        assert ca.keys() == cb.keys()
        for k in ca:
            np.testing.assert_array_equal(ca[k], cb[k])
    share = a.summary[1]["delivered_share"]["mean"]
    assert abs(share - 0.6) < 0.03 and a.summary[0]["delivered_share"]["mean"] == 1.0


def test_sweep_cli_writes_the_table_and_a_figure_per_key(tmp_path):
    out = tmp_path / "sw"
    code = main([
        "sweep", str(EXP2), "--set", "network.dropout=0,0.5", "--set", "network.latency_ms=0,200",
        "--runs", "4", "--workers", "2", "--out", str(out),
    ])
    assert code == 0
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["keys"] == ["network.dropout", "network.latency_ms"] and doc["runs_per_cell"] == 4
    assert [c["information"] for c in doc["cells"]] == ["full", "own", "own", "own"]
    for c in doc["cells"]:
        assert {"p_collision", "collisions", "cross_track_rms_m", "convergence_time_s", "delivered_share"} <= set(c["metrics"])
        assert len(c["per_run"]["collisions"]) == 4
        lo, hi = c["metrics"]["p_collision"]["ci95"]
        assert 0 <= lo <= c["metrics"]["p_collision"]["mean"] <= hi <= 1
    delivered = [c["metrics"]["delivered_share"]["mean"] for c in doc["cells"]]
    assert delivered[:2] == [1.0, 1.0] and all(abs(d - 0.5) < 0.03 for d in delivered[2:])
    md = (out / "sweep.md").read_text()
    assert "P(any entry into 2η)" in md and md.count("\n| 0.5 |") == 2
    for key in ("network.dropout", "network.latency_ms"):
        assert (out / f"sweep_{key}.png").stat().st_size > 10_000
    page = (out / "index.html").read_text()  # the table and both figures in one offline page
    assert page.count("data:image/png;base64,") == 2 and "<script src=" not in page and "http" not in page.split("Made by")[0]
    assert page.count("<tr>") == 1 + 4


@pytest.mark.parametrize(
    "args, start",
    [
        (["--set", "network.dropout=0,2", "--runs", "2"], f"{EXP2}: network.dropout:"),
        (["--set", "network.dropout", "--runs", "2"], "--set:"),
        (["--set", "network.dropout=0.1", "--runs", "0"], "--runs:"),
        (["--runs", "2"], "--set:"),
    ],
)
def test_bad_input_exits_2_with_one_line(args, start, tmp_path):
    r = subprocess.run(
        [PYTHON, "-m", "fleetctl", "sweep", str(EXP2), *args, "--out", str(tmp_path / "x")],
        capture_output=True, text=True, env=cli_env(), timeout=120,
    )
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(start), r.stderr


def test_dask_local_cluster_gives_the_same_numbers():
    distributed = pytest.importorskip("distributed")
    cells = grid(_raw(duration_s=8), str(EXP2), [parse_set("network.dropout=0,0.4")])
    local = run_sweep(cells, 4, workers=1, chunk_runs=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None) as cluster:
        remote = run_sweep(cells, 4, chunk_runs=2, scheduler=cluster.scheduler_address)
    assert remote.units == 4 and remote.scheduler.startswith("tcp://127.0.0.1:")
    for a, b in zip(local.per_run, remote.per_run):
        for k in a:
            np.testing.assert_array_equal(a[k], b[k])
