"""The batch simulator applies the mission's network model (comms.degradation) to its masks."""

import numpy as np
import yaml
from _support import CONFIGS

from fleetctl.sim.batch import degrades, simulate
from fleetctl.sim.run import summarise
from missionfile import parse_mission


def _exp2(network: dict):
    raw = yaml.safe_load((CONFIGS / "paper/exp2_path_following.yaml").read_text())
    raw["network"] = network
    return parse_mission(raw)


def test_no_network_section_changes_nothing() -> None:
    assert not degrades(_exp2({}).network)
    assert not degrades(_exp2({"latency_ms": 200}).network)  # delay only: not modelled in batch
    assert degrades(_exp2({"dropout": 0.1}).network)


def test_partition_removes_the_repulsion_between_groups() -> None:
    # the HIL link-degradation suite finds that two groups that cannot hear each other close in
    # on the same path; the batch simulator, with the same model on its masks, finds it too
    base = summarise(m := _exp2({}), simulate(m))
    cut = summarise(m := _exp2({"partitions": [{"from_s": 20, "to_s": 40, "groups": [[1, 2], [3, 4]]}]}), simulate(m))
    assert base["collisions"] == 0 and cut["collisions"] > 0
    assert cut["min_pair_distance_m"] < 6.0 < base["min_pair_distance_m"]


def test_total_loss_leaves_every_boat_alone() -> None:
    m = _exp2({"dropout": 1.0})
    r = simulate(m, stop_when_done=False, information="full")
    # full information with the model's masks: nobody hears anybody, no swarm term, every boat
    # steers by the fleet's ug alone, so their relative positions keep the start's offsets (up
    # to the boats' own turning transients). With own views each boat instead follows the path
    # on its own centroid (itself): tests/sim/test_batch_decentralised.py
    d0 = np.linalg.norm(r.positions_m[0, 0, 0] - r.positions_m[0, 0, 1])
    d1 = np.linalg.norm(r.positions_m[-1, 0, 0] - r.positions_m[-1, 0, 1])
    assert abs(d1 - d0) < 2.0
