"""The decentralised batch simulator flies what the agents fly (fleetctl/sim/decentralised.py).

- the per-tick decision (fleetctl.guidance.decision) is the agent's rule (docs/agent.md), and the
  batch simulator's tick of a boat equals the agent's tick on the same inputs;
- each boat's view: its own tick phase, GLOBAL_POSITION_INT as the emulator and agent convert
  it, per-message delivery (dropout, partitions, bursts), the delay line, the stale timeout;
- late states never replace newer ones; own views are chosen when the network degrades.
Real simulations throughout, short missions.
"""

from __future__ import annotations

import inspect
import math
import statistics

import numpy as np
import pymap3d
import pytest
import yaml
from _support import CONFIGS

from comms.link import NeighbourView
from comms.payload import FLAG_GUIDED
from fleetctl.guidance.combined import command
from fleetctl.guidance.decision import View, decide
from fleetctl.guidance.path_following import advance_target
from fleetctl.onboard.agent import own_view
from fleetctl.sim.batch import path_for, resolve_information, simulate
from fleetctl.sim.decentralised import GlobalPositionInt, tick_phases
from missionfile import Home, parse_mission

EXP2 = CONFIGS / "paper" / "exp2_path_following.yaml"


def _mission(network: dict, duration_s: float = 15.0, **top):
    raw = yaml.safe_load(EXP2.read_text())
    raw["network"] = network
    raw["duration_s"] = duration_s
    raw.update(top)
    return parse_mission(raw)


def _capture(mission, runs: int = 2, **kw):
    log = []

    def probe(k, rb, ri, view, own_s, d):
        log.append((k, rb.copy(), ri.copy(), view, own_s.copy(), d))

    r = simulate(mission, runs, information="own", stop_when_done=False, probe=probe, **kw)
    return r, log


# ------------------------------------------------------------------------------------ decision
def test_decide_is_the_agents_rule():
    """The rule of docs/agent.md written out plainly (dead reckoning over the age, at most 2 s;
    mean of own and flying neighbours' advanced s, median on (re)joining, 0 alone; the law on
    the view; s advanced over one period) against the shared function, on random views."""
    m = _mission({})
    path = path_for(m)
    rng = np.random.default_rng(3)
    for trial in range(40):
        k = int(rng.integers(0, 6))
        own, own_v = rng.normal(0, 5, 2), rng.normal(0, 1, 2)
        pos, vel, age = rng.normal(0, 8, (k, 2)), rng.normal(0, 1, (k, 2)), rng.uniform(0, 3, k)
        s_n, s_dot, guided = rng.uniform(0, 60, k), rng.uniform(0, 1, k), rng.random(k) < 0.7
        own_s = None if trial % 4 == 0 else float(rng.uniform(0, 60))
        view_p = np.vstack([own, pos]) + np.vstack([own_v, vel]) * np.clip(np.concatenate([[0.002], age]), 0, 2)[:, None]
        s_est = np.minimum(s_n + s_dot * age, path.length_m)[guided].tolist()
        if own_s is None:
            s = statistics.median(s_est) if s_est else 0.0
        else:
            s = (own_s + sum(s_est)) / (1 + len(s_est))
        ref = command(view_p, np.vstack([own_v, vel]), np.asarray(s), path, m.swarm, m.guidance, rows=np.array([0]))
        got = decide(
            View(own, own_v, np.asarray(0.002), pos, vel, age, s_n, s_dot, np.ones(k, bool), guided),
            np.asarray(math.nan if own_s is None else own_s), path, m.swarm, m.guidance, period_s=0.1,
        )
        assert float(got.speed_mps) == pytest.approx(float(ref.speed_mps[0]), abs=1e-12)
        assert float(got.heading_rad) == pytest.approx(float(ref.heading_rad[0]), abs=1e-12)
        assert float(got.s_m) == pytest.approx(s, abs=1e-12)
        assert float(got.s_next_m) == pytest.approx(float(advance_target(np.asarray(s), ref.target.s_dot_mps, 0.1, path.length_m)), abs=1e-12)


def test_batch_tick_equals_the_agents_tick_on_the_same_inputs():
    """Every boat-tick of a degraded decentralised batch, handed to the agent's own code path
    (its NeighbourView → fleetctl.onboard.agent.own_view → decide, a batch of one), gives the same
    setpoints and s: the masked slots of the batch are the neighbours the agent does not have."""
    m = _mission({"dropout": 0.3, "latency_ms": 150, "jitter_ms": 40}, duration_s=12.0)
    path = path_for(m)
    _, log = _capture(m, runs=2)
    # the agent's view holds its known neighbours (the lattice law remembers the stale ones);
    # before that law, only the fresh ones
    remembers = "stale_after_s" in inspect.signature(own_view).parameters
    stale = m.network.stale_after_s
    checked = 0
    for k, rb, ri, view, own_s, d in log[::7]:
        for row in range(len(rb)):
            age = view.age_s[row]
            slots = np.flatnonzero(np.isfinite(age) & (view.known[row] if getattr(view, "known", None) is not None and remembers else view.heard[row]))
            nv = NeighbourView(
                ids=slots + 1, position_m=view.position_m[row, slots], velocity_mps=view.velocity_mps[row, slots],
                s_m=view.s_m[row, slots], s_dot_mps=view.s_dot_mps[row, slots],
                flags=np.where(view.guided[row, slots], FLAG_GUIDED, 0), age_s=age[slots],
                seq=np.zeros(len(slots), np.int64), wall_s=np.zeros(len(slots)),
            )
            kw = {"stale_after_s": stale} if remembers else {}
            agent = decide(
                own_view(tuple(view.own_position_m[row]), tuple(view.own_velocity_mps[row]), 0.0, nv, **kw),
                np.asarray(own_s[row]), path, m.swarm, m.guidance, period_s=0.1,
            )
            assert float(agent.speed_mps) == pytest.approx(float(d.speed_mps[row]), abs=1e-9)
            assert float(agent.heading_rad) == pytest.approx(float(d.heading_rad[row]), abs=1e-9)
            assert float(agent.s_next_m) == pytest.approx(float(d.s_next_m[row]), abs=1e-9)
            checked += 1
    assert checked > 100


# ------------------------------------------------------------------------------------ the view
def test_global_position_int_is_the_emulators_and_agents_conversion():
    home = Home()
    gpi = GlobalPositionInt(home)
    rng = np.random.default_rng(0)
    for radius in (150.0, 1900.0, 5000.0):  # the last beyond the fit: pymap3d itself
        p = rng.uniform(-radius, radius, (400, 2))
        v = rng.normal(0, 1, (400, 2))
        q, vq = gpi(p, v)
        # the emulator: ned2geodetic, int(round(deg * 1e7)); the agent: deg * 1e-7, geodetic2ned
        for (x, y), (qx, qy) in zip(p[:60], q[:60]):
            lat, lon, _ = pymap3d.ned2geodetic(x, y, 0.0, home.lat, home.lon, home.alt_m)
            n, e, _ = pymap3d.geodetic2ned(int(round(lat * 1e7)) * 1e-7, int(round(lon * 1e7)) * 1e-7, home.alt_m, home.lat, home.lon, home.alt_m)
            assert (qx, qy) == pytest.approx((float(n), float(e)), abs=1e-8)
        err = np.abs(q - p)
        # half of 1e-7 deg North, East (plus the round trip's own error far out: the point on
        # the tangent plane is above the ellipsoid, converted back at the home's altitude)
        far = radius**2 / 6.4e6 * 2e-3
        assert err[:, 0].max() <= 0.0057 + far and err[:, 1].max() <= 0.0041 + far
        assert err[:, 0].mean() > 0.002  # and it does quantise
        np.testing.assert_array_equal(vq, np.round(v * 100) / 100.0)  # the agent: msg.vx / 100.0


def test_each_boat_ticks_once_a_period_on_its_own_phase():
    m = _mission({"dropout": 0.1}, duration_s=3.0, fleet={"count": 8, "start": {"kind": "random", "radius_m": 22, "heading_deg": 90}})
    _, log = _capture(m, runs=3)
    ticks: dict[tuple[int, int], list[int]] = {}
    for k, rb, ri, *_ in log:
        for b, i in zip(rb.tolist(), ri.tolist()):
            ticks.setdefault((b, i), []).append(k)
    assert len(ticks) == 24
    for steps in ticks.values():
        assert set(np.diff(steps).tolist()) == {5}  # 10 Hz at a 0.02 s physics step
    phases = np.array([[ticks[(b, i)][0] for i in range(8)] for b in range(3)])
    assert all(len(set(row.tolist())) > 1 for row in phases)  # not synchronised
    np.testing.assert_array_equal(phases, tick_phases(np.array([m.seed + b * 1_000_003 for b in range(3)]), 8, 5))


def test_delivery_latency_and_jitter_as_the_delay_line():
    m = _mission({"dropout": 0.3, "latency_ms": 150, "jitter_ms": 20}, duration_s=20.0)
    r, log = _capture(m, runs=4)
    share = r.delivered / r.sent
    assert np.all(np.abs(share - 0.7) < 0.03), share
    ages = np.concatenate([v.age_s[v.heard] for *_, v, _s, _d in [(x[0], x[1], x[2], x[3], x[4], x[5]) for x in log] if v.heard.any()])
    # a state is used only once it arrived: at least latency − 4 σ old, and on average the
    # latency plus half a publish period plus the wait for the receiver's tick
    assert ages.min() >= 0.150 - 4 * 0.020 - 1e-9
    assert 0.15 + 0.05 < ages.mean() < 0.15 + 0.15


def test_no_delay_still_means_the_next_tick():
    m = _mission({"dropout": 0.2}, duration_s=6.0)
    _, log = _capture(m, runs=2)
    ages = np.concatenate([x[3].age_s[x[3].heard] for x in log if x[3].heard.any()])
    assert ages.min() >= 0.02 - 1e-9  # a state published at the receiver's own step is still on the wire
    assert ages.max() <= 0.1 + 1e-9 + 0.5  # fresh states: a period old, or older after a loss


def test_stale_timeout_drops_late_states():
    m = _mission({"latency_ms": 1200}, duration_s=6.0)  # every state arrives older than 1 s
    r, log = _capture(m, runs=1)
    assert r.delivered.sum() > 0
    assert not any(x[3].heard.any() for x in log)
    # and each boat flew alone on its own s (nothing counted towards the shared target)
    assert np.all(np.isfinite(r.final_s_m))


def test_partition_cuts_messages_sent_inside_it():
    m = _mission({"partitions": [{"from_s": 3, "to_s": 8, "groups": [[1, 2], [3, 4]]}]}, duration_s=10.0)
    _, log = _capture(m, runs=2)
    group = np.array([0, 0, 1, 1])
    seen_across_before = False
    for k, rb, ri, view, _s, _d in log:
        t = k * 0.02
        sent_at = t - view.age_s
        across = group[ri][:, None] != group[None, :]
        heard_across = view.heard & across
        assert not np.any(heard_across & (sent_at >= 3.0 - 1e-9) & (sent_at < 8.0 - 1e-9))
        seen_across_before |= bool(np.any(heard_across & (sent_at < 3.0)))
    assert seen_across_before


def test_late_states_never_replace_newer_ones():
    # jitter as large as the latency reorders messages on the wire: a receiver still keeps, per
    # neighbour, the newest state that arrived (send times never go backwards)
    m = _mission({"latency_ms": 200, "jitter_ms": 150}, duration_s=10.0)
    _, log = _capture(m, runs=2)
    last: dict[tuple[int, int, int], float] = {}
    backwards = reordered = 0
    for k, rb, ri, view, _s, _d in log:
        sent_at = k * 0.02 - view.age_s
        for row, (b, i) in enumerate(zip(rb.tolist(), ri.tolist())):
            for j in np.flatnonzero(view.heard[row]).tolist():
                prev = last.get((b, i, j), -np.inf)
                backwards += sent_at[row, j] < prev - 1e-9
                reordered += sent_at[row, j] > prev + 0.1 + 1e-9  # skipped a newer state's predecessor
                last[(b, i, j)] = sent_at[row, j]
    assert backwards == 0 and reordered > 0


def test_bursts_lose_the_stationary_share_per_message():
    ge = {"p_good_to_bad": 0.05, "p_bad_to_good": 0.3, "loss_in_bad": 1.0}
    r = simulate(_mission({"burst": ge}, duration_s=30.0), 6, information="own", stop_when_done=False)
    loss = 1 - r.delivered.sum() / r.sent.sum()
    assert loss == pytest.approx(0.05 / 0.35, abs=0.015)  # one Gilbert–Elliott step per message


# ------------------------------------------------------------------------------------ modes
def test_own_views_when_the_network_degrades_or_delays():
    assert resolve_information(_mission({})) == "full"
    assert resolve_information(_mission({"dropout": 0.1})) == "own"
    assert resolve_information(_mission({"latency_ms": 100})) == "own"
    assert resolve_information(_mission({"dropout": 0.1}), "full") == "full"
    assert simulate(_mission({"latency_ms": 50}, duration_s=1.0), record=False).information == "own"


def test_total_loss_each_boat_follows_the_path_on_its_own():
    # the agent's rule for a boat that hears nobody: its own centroid (itself) and its own s;
    # the full-information masks instead keep the fleet's one centroid (test_batch_network.py)
    m = _mission({"dropout": 1.0}, duration_s=40.0)
    r = simulate(m, 1, information="own", stop_when_done=False)
    path = r.path
    xt_end = np.abs(path.cross_track(r.positions_m[-1, 0]))
    assert r.delivered.sum() == 0
    assert np.all(xt_end < 0.5), xt_end  # every boat on the path itself, not in a formation
    d = np.linalg.norm(r.positions_m[-1, 0, :, None] - r.positions_m[-1, 0, None, :], axis=-1)
    assert d[np.triu_indices(4, 1)].min() < m.swarm.d_eq_m  # nothing holds them apart


def test_own_view_batch_run_matches_clean_full_information_closely():
    """With a clean network the own views differ from full information only by sampling (phases,
    one-period-old neighbours, quantisation): the centroid tracks agree within centimetres."""
    m = _mission({}, duration_s=40.0)
    full = simulate(m, 2, information="full", stop_when_done=False)
    own = simulate(m, 2, information="own", stop_when_done=False)
    diff = np.linalg.norm(full.centroid_m - own.centroid_m, axis=-1)
    assert diff.max() < 0.3 and diff[len(diff) // 2 :].mean() < 0.1, (diff.max(), diff.mean())
    assert own.collisions.sum() == full.collisions.sum() == 0
