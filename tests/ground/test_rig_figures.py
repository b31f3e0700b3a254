"""The rig's verdict from the agents' own tick counts (fleetctl/ground/rig.py), on figures like
those the CI host and a loaded suite gave (docs/benchmarks.md, "The rig watching itself").

Each agent counts its ticks only while it steers its boat in the formation (``steered_s``); the
setpoint rate is those ticks per steered second and the missed share is pooled over the fleet's
ticks, so an agent whose boat was taken early says nothing with a few missed ticks, while a
starved agent, or a stalled one, still names the rig."""

from __future__ import annotations

from pathlib import Path

from fleetctl.ground.rig import rig_summary

RATE_HZ = 10.0


def ticks(n: int, missed: int = 0, period_s: float = 0.1, max_gap_s: float = 0.15) -> dict:
    """An agent's ``tick_gaps``: n ticks, ``missed`` of them after a gap of two periods."""
    return {"ticks": n, "steered_s": round((n + missed) * period_s, 4), "late": missed, "missed": missed,
            "max_gap_s": max(max_gap_s, 2 * period_s if missed else 0.0)}


def test_a_boat_taken_after_ten_seconds_with_four_missed_ticks_is_not_the_rig(tmp_path: Path) -> None:
    # the takeover flight a loaded suite failed on (3.3 %): boat 5 steered 100 ticks, 4 of them missed
    fleet = {1: ticks(800), 2: ticks(800, 2), 3: ticks(800, 1), 4: ticks(800), 5: ticks(100, 4)}
    rig = rig_summary(tmp_path, (1, 2, 3, 4, 5), RATE_HZ, fleet)
    assert rig["verdict"] is None, rig
    assert rig["missed_tick_share"] < 0.01 and rig["missed_tick_share_worst_agent"] == 0.04
    assert 0.95 < rig["setpoint_share"] <= 1.0


def test_a_starved_agent_among_four_names_the_rig(tmp_path: Path) -> None:
    fleet = {1: ticks(700), 2: ticks(700), 3: ticks(560, 140), 4: ticks(700)}  # boat 3: 20 % of its own missed
    rig = rig_summary(tmp_path, (1, 2, 3, 4), RATE_HZ, fleet)
    assert rig["verdict"] is not None and "the agents missed" in rig["verdict"] and "boat 3's" in rig["verdict"], rig
    assert rig["verdict"].endswith("fly it with --lockstep")


def test_one_stalled_agent_names_the_rig_by_its_gap(tmp_path: Path) -> None:
    fleet = {1: ticks(700), 2: ticks(700, max_gap_s=2.6), 3: ticks(700), 4: ticks(700)}
    rig = rig_summary(tmp_path, (1, 2, 3, 4), RATE_HZ, fleet)
    assert rig["verdict"] is not None and "boat 2's agent went 2.60 s without a tick" in rig["verdict"], rig


def test_uniformly_late_ticks_show_as_the_setpoint_rate(tmp_path: Path) -> None:
    # every tick 1.2 periods after the last, none missed: 8.3 Hz of 10
    late = {"ticks": 700, "steered_s": 84.0, "late": 0, "missed": 0, "max_gap_s": 0.12}
    rig = rig_summary(tmp_path, (1, 2), RATE_HZ, {1: late, 2: dict(late)})
    assert rig["verdict"] is not None and "setpoints at 8.3 Hz of 10" in rig["verdict"], rig


def test_agents_that_never_steered_a_second_are_not_judged_on_rate(tmp_path: Path) -> None:
    rig = rig_summary(tmp_path, (1,), RATE_HZ, {1: {"ticks": 3, "steered_s": 0.5, "late": 0, "missed": 0, "max_gap_s": 0.2}})
    assert rig["verdict"] is None and rig["setpoint_share"] is None, rig
