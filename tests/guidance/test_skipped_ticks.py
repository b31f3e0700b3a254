"""A skipped guidance tick must not lose ṡ·T (issue 27, "Time on real boats").

A real boat's agent ticks when its autopilot's position arrives and its computer lets it: a tick
can come late or not at all. The own virtual target is advanced over the *measured* time since
the last tick (fleetctl.guidance.decision.own_target, what the agent calls); advancing it over
the nominal period (the decision's ``s_next_m``, right only for a tick on time) drops ṡ·T at
every skipped tick and the fleet's target falls behind the fleet.

The harness: experiment 2's four boats, each tick the shared decision (``decide``) on a view of
the others' current states and last published targets (an ideal link), boats moving at their
setpoints (kinematic), and 30 % of the boat-ticks skipped (seeded draws; a skipped boat holds
its setpoint). Figures: the centroid's cross-track RMS against the path and its along-track
lag behind the target, over the flight.
"""

from __future__ import annotations

import numpy as np
import pytest

from fleetctl.guidance.decision import View, decide, own_target
from fleetctl.guidance.paths import path_for
from missionfile import load_mission
from tests._support import CONFIGS


def _fly(skip: float, measured: bool, seed: int = 5, duration_s: float = 70.0) -> tuple[float, float]:
    m = load_mission(str(CONFIGS / "paper" / "exp2_path_following.yaml"))
    path = path_for(m)
    n, T = m.count, 1.0 / m.guidance.rate_hz
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-10.0, 10.0, (n, 2))
    vel = np.zeros((n, 2))
    s = np.full(n, np.nan)  # each boat's s at its last tick (NaN: none yet)
    s_next = np.full(n, np.nan)  # ... advanced by one nominal period (the rule without the fix)
    s_dot = np.zeros(n)
    t_tick = np.zeros(n)
    steps = int(duration_s / T)
    xt, lag = [], []
    for k in range(steps):
        t = k * T
        for i in np.flatnonzero(rng.random(n) >= skip):
            others = np.array([j for j in range(n) if j != i])
            age = t - t_tick[others]
            view = View(
                own_position_m=pos[i], own_velocity_mps=vel[i], own_age_s=np.asarray(0.0),
                position_m=pos[others], velocity_mps=vel[others], age_s=np.zeros(n - 1),
                s_m=np.nan_to_num(s[others]), s_dot_mps=s_dot[others] * (age >= 0), heard=np.ones(n - 1, bool),
                guided=~np.isnan(s[others]),
            )
            # the neighbours' targets are aged by the time since their tick, as a state stamped then would be
            view = View(**{**view.__dict__, "age_s": age})
            own = own_target(s[i], s_dot[i], t - t_tick[i], path.length_m) if measured else s_next[i]
            d = decide(view, np.asarray(own), path, m.swarm, m.guidance, period_s=T)
            vel[i] = float(d.speed_mps) * np.array([np.cos(float(d.heading_rad)), np.sin(float(d.heading_rad))])
            s[i], s_next[i], s_dot[i], t_tick[i] = float(d.s_m), float(d.s_next_m), float(d.s_dot_mps), t
        pos = pos + vel * T
        if t >= 20.0 and np.isfinite(s).all() and np.nanmax(s) < path.length_m - 1.0:  # converged, before the end
            c = pos.mean(axis=0)
            xt.append(float(path.cross_track(c[None, :])[0]))
            lag.append(float(np.mean(own_target(s, s_dot, t - t_tick, path.length_m)) - path.closest_s(c[None, :])[0]))
    return float(np.sqrt(np.mean(np.square(xt)))), float(np.mean(lag))


def test_skipped_ticks_keep_the_target_with_the_measured_time():
    base_xt, base_lag = _fly(0.0, measured=True)
    nominal_xt, nominal_lag = _fly(0.3, measured=False)
    skip_xt, skip_lag = _fly(0.3, measured=True)
    print(f"cross-track RMS: on time {base_xt:.4f} m, 30 % skipped: measured {skip_xt:.4f} m, nominal {nominal_xt:.4f} m; "
          f"target ahead of the centroid: {base_lag:.3f} / {skip_lag:.3f} / {nominal_lag:.3f} m")
    # on time, the two rules are one number
    assert _fly(0.0, measured=False) == pytest.approx((base_xt, base_lag), rel=1e-6)
    # measured (seeded, deterministic): cross-track 0.0077 m on time; 30 % skipped 0.0233 m with the
    # measured time (the held setpoints remain), 0.0360 m with the nominal period; the target
    # -0.087 m ahead of the centroid on time, -0.046 m measured, -0.181 m nominal
    assert abs(skip_lag - base_lag) < 0.06  # the target where it is on time
    assert nominal_lag < base_lag - 0.07  # ... where the nominal period lets it fall behind (ṡT lost per skip)
    assert skip_xt < 0.8 * nominal_xt
