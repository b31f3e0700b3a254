"""Who commands a boat (fleetctl/onboard/authority.py), the abort / rejoin protocol, and neighbours out of
the formation in the one per-tick decision (fleetctl/guidance/decision.py). Pure: no processes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from comms.payload import MAX_UNCERTAINTY_M, uncertainty_m
from fleetctl.fleet_protocol import Command
from fleetctl.guidance.decision import View, decide
from fleetctl.guidance.paths import path_for
from fleetctl.onboard.authority import out_of_formation, rejoin_refusal, taken_over, yield_detail
from missionfile import parse_mission
from missionfile.reader import ConfigError

HOLD, LOITER, RTL, GUIDED, MANUAL = 4, 5, 11, 15, 0


def test_who_took_the_boat_as_far_as_the_autopilot_says() -> None:
    assert not taken_over(True, GUIDED) and taken_over(True, HOLD) and taken_over(False, GUIDED)
    assert yield_detail(True, RTL, ["Mode RTL", "GCS Failsafe"], False) == "RTL, autopilot: GCS Failsafe"
    assert yield_detail(True, HOLD, ["EKF failsafe: no position, HOLD", "Mode HOLD"], False) == "HOLD, autopilot: EKF failsafe: no position, HOLD"
    # Rover announces no pilot's or ground station's mode change: its own "Mode X" echo is no "who"
    assert yield_detail(True, MANUAL, ["Mode MANUAL"], False).startswith("MANUAL, not the agent")
    assert yield_detail(False, HOLD, [], True) == "HOLD disarmed, autopilot restarted"


def test_who_is_out_of_the_formation() -> None:
    assert not out_of_formation("flying", False, "") and out_of_formation("flying", True, "fell behind: 9.0 m")
    assert out_of_formation("yielded", False, "HOLD, not the agent") and out_of_formation("aborted", False, "aborted by the operator: rtl")
    # its own failsafe (the dead-man, an area breach): out, an obstacle where it loiters; the end of the mission's HOLD: not
    assert out_of_formation("holding", False, "supervisor lost: LOITER") and out_of_formation("disarmed", False, "area breach: HOLD")
    assert not out_of_formation("holding", False, "") and not out_of_formation("ready", False, "")


def test_rejoin_only_armed_and_in_guided_or_the_agents_own_mode() -> None:
    assert rejoin_refusal(2, True, GUIDED, None) is None  # the pilot handed it back
    assert rejoin_refusal(2, True, LOITER, LOITER) is None  # still in the abort's LOITER
    assert "disarmed" in (rejoin_refusal(2, False, GUIDED, GUIDED) or "")
    assert "in HOLD, a mode its pilot" in (rejoin_refusal(2, True, HOLD, LOITER) or "")


def test_abort_carries_one_of_its_actions_and_nothing_else_does() -> None:
    def dec(**d: object) -> Command | None:
        return Command.decode(json.dumps({"seq": 3, "t_s": 1.0, **d}).encode())

    assert dec(verb="abort", action="rtl") == Command(seq=3, verb="abort", t_s=1.0, action="rtl")
    assert dec(verb="abort") is None and dec(verb="abort", action="sink") is None
    assert dec(verb="arm", action="rtl") is None and dec(verb="hold", action="disarm") is None
    assert dec(verb="hold", action="loiter") is not None and dec(verb="rejoin") is not None


def test_failsafe_keys() -> None:
    base = {"name": "t", "fleet": {"count": 2}, "path": {"kind": "line", "start_m": [0, 0], "end_m": [200, 0]}}
    m = parse_mission(base, "t.yaml")
    assert (m.failsafe.action, m.failsafe.end_mode, m.failsafe.fell_behind_m) == ("loiter", "loiter", 30.0)
    m = parse_mission({**base, "failsafe": {"action": "rtl", "end_action": "hold"}}, "t.yaml")
    assert (m.failsafe.action, m.failsafe.end_mode) == ("rtl", "hold")
    with pytest.raises(ConfigError, match="failsafe.action"):
        parse_mission({**base, "failsafe": {"action": "drift"}}, "t.yaml")
    with pytest.raises(ConfigError, match="failsafe.disarm"):
        parse_mission({**base, "failsafe": {"disarm": True}}, "t.yaml")  # a LOITER disarmed would drift


def test_the_no_fix_disc_grows_with_the_fixs_age_and_is_bounded() -> None:
    assert uncertainty_m(4.0, 1.5) == 6.0 and uncertainty_m(-1.0, 1.5) == 0.0
    assert uncertainty_m(1e6, 1.5) == MAX_UNCERTAINTY_M


def _decide(neighbour_m: tuple[float, float], *, oof: bool, unc: float = 0.0, s_nb: float = 0.0):
    m = parse_mission({"name": "t", "fleet": {"count": 2}, "swarm": {"law": "paper"},
                       "path": {"kind": "line", "start_m": [0, 0], "end_m": [200, 0]}}, "t.yaml")
    view = View(
        own_position_m=np.array([10.0, 0.0]), own_velocity_mps=np.array([1.0, 0.0]), own_age_s=np.array(0.0),
        position_m=np.array([neighbour_m]), velocity_mps=np.zeros((1, 2)), age_s=np.zeros(1),
        s_m=np.array([s_nb]), s_dot_mps=np.zeros(1), heard=np.ones(1, bool), guided=np.array([not oof]),
        known=np.ones(1, bool), out_of_formation=np.array([oof]), uncertainty_m=np.array([unc]),
    )
    return decide(view, np.asarray(10.0), path_for(m), m.swarm, m.guidance, period_s=0.1)


def _alone():
    m = parse_mission({"name": "t", "fleet": {"count": 2}, "swarm": {"law": "paper"},
                       "path": {"kind": "line", "start_m": [0, 0], "end_m": [200, 0]}}, "t.yaml")
    view = View(own_position_m=np.array([10.0, 0.0]), own_velocity_mps=np.array([1.0, 0.0]), own_age_s=np.array(0.0),
                position_m=np.zeros((0, 2)), velocity_mps=np.zeros((0, 2)), age_s=np.zeros(0), s_m=np.zeros(0),
                s_dot_mps=np.zeros(0), heard=np.zeros(0, bool), guided=np.zeros(0, bool))
    return decide(view, np.asarray(10.0), path_for(m), m.swarm, m.guidance, period_s=0.1)


def test_a_neighbour_out_of_the_formation_repels_and_is_out_of_the_centroid_and_target() -> None:
    alone = _alone()
    # far (25 m East): a formation neighbour would attract and shift the centroid off the path;
    # out of the formation it changes nothing, and its s (50) does not pull the target
    far = _decide((10.0, 25.0), oof=True, s_nb=50.0)
    assert far.heading_rad == pytest.approx(alone.heading_rad) and far.s_m == pytest.approx(alone.s_m)
    inf = _decide((10.0, 25.0), oof=False, s_nb=50.0)
    assert abs(float(inf.heading_rad - alone.heading_rad)) > 0.05 and float(inf.s_m) > 20.0
    # close (4 m East, inside d_eq): pushed West, away from it
    near = _decide((10.0, 4.0), oof=True)
    assert float(near.heading_rad) < float(alone.heading_rad) - 0.05
    # no fix, 12 m East with a 8 m disc: pushed as by a boat at the disc's edge (4 m)
    disc = _decide((10.0, 12.0), oof=True, unc=8.0)
    assert float(disc.heading_rad) == pytest.approx(float(near.heading_rad), abs=1e-9)
    assert _decide((10.0, 12.0), oof=True).heading_rad > disc.heading_rad  # the disc matters
