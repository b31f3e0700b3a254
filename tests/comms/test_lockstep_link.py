"""The fleet link in lockstep (comms.link.FleetLink.settle, comms.timebase): what a tick sees does
not depend on the order in which the states arrived, only on fleet time and each sender's order.

Real FleetLinks (real Zenoh sessions on loopback); the states are handed to ``receive``, the
entry Zenoh's callback uses, in the orders two different runs could see them.
"""

from __future__ import annotations

import random

import pytest

from comms import timebase
from comms.link import EmulatedClock, FleetLink, state_key
from comms.payload import StateMsg, encode
from comms.zenoh_config import free_tcp_port, loopback_endpoint
from missionfile.schema import NetworkParams

EPOCH = 1_797_000_000.0
STEP = 0.1
NET = NetworkParams(dropout=0.3, latency_ms=150.0, jitter_ms=40.0)


def state(vid: int, k: int) -> StateMsg:
    """Boat ``vid``'s state of step k (sent at t_k, its k-th message)."""
    return StateMsg(vehicle_id=vid, seq=k, t_s=k * STEP, wall_s=EPOCH + k * STEP, x_m=float(vid), y_m=0.1 * k,
                    vn_mps=0.0, ve_mps=1.0, heading_rad=0.0, s_m=0.1 * k, s_dot_mps=1.0)


def fly(order_seed: int, steps: int = 40) -> list[tuple]:
    """Boat 1's view at every step while boats 2..4 publish one state a step, the states of each
    step arriving in an order drawn from ``order_seed`` — some before boat 1's tick of that same
    step, the rest after it but before its next tick (as Zenoh may deliver them)."""
    clock = EmulatedClock(EPOCH, 1.0)
    timebase.enter_lockstep(EPOCH)
    link = FleetLink(1, fleet="lockstep", network=NET, seed=7, clock=clock, listen=[loopback_endpoint(free_tcp_port())], lockstep=True)
    rng = random.Random(order_seed)
    views = []
    try:
        late: list[StateMsg] = []
        for k in range(steps):
            timebase.set_step(k * STEP)
            # the last step's states not yet in arrive first, shuffled across senders (the step's
            # seqs make the tick wait for them: fleetctl/onboard/lockstep.py), then some of this
            # step's own, early, in a random order across senders
            now = [state(v, k) for v in (2, 3, 4)]
            rng.shuffle(late)
            rng.shuffle(now)
            cut = rng.randint(0, len(now))
            for m in late + now[:cut]:
                link.receive(encode(m), state_key("lockstep", m.vehicle_id), timebase.wall_s())
            late = now[cut:]
            link.settle()
            v = link.neighbour_view()
            views.append((k, tuple(v.ids.tolist()), tuple(v.seq.tolist()), tuple(round(a, 9) for a in v.age_s.tolist())))
        stats = {s.src: (s.delivered, dict(s.dropped)) for s in link.stats().values()}
        views.append(("stats", tuple(sorted(stats.items()))))
    finally:
        link.close()
        timebase.leave_lockstep()
    return views


def test_the_view_does_not_depend_on_the_arrival_order() -> None:
    a, b = fly(1), fly(2)
    assert a == b
    delivered = sum(d for _, (d, _) in a[-1][1])
    assert 0 < delivered < 3 * 39  # the model dropped some (dropout 0.3), delivered the rest


def test_a_state_is_used_from_the_first_step_after_its_send_time_plus_delay() -> None:
    views = fly(3)
    first_age: dict[tuple[int, int], float] = {}
    for k, ids, seqs, ages in views[:-1]:
        for vid, seq, age in zip(ids, seqs, ages):
            assert seq < k  # never a state of the tick's own step
            first_age.setdefault((vid, seq), age)
    ages_s = sorted(first_age.values())
    assert len(ages_s) > 20
    # 150 ms ± 40 (jitter, ≥ 0) released on the 0.1 s grid of the steps: 0.2 s old when first
    # used for most, 0.1 for the few drawn under 100 ms, 0.3 for those over 200
    assert ages_s[0] >= 0.1 - 1e-9 and ages_s[-1] <= 0.3 + 1e-9
    assert ages_s[len(ages_s) // 2] == pytest.approx(0.2)


def test_settle_outside_lockstep_needs_the_flag() -> None:
    """A link not made for lockstep delivers on arrival as before (the real-time path)."""
    link = FleetLink(1, fleet="rt", network=NetworkParams(), listen=[loopback_endpoint(free_tcp_port())])
    try:
        assert link.lockstep is False and link.last_seq == -1
        link.receive(encode(state(2, 0)), state_key("rt", 2), EPOCH)
        assert link.missing({2: 0}) == [] and link.missing({2: 1}) == [2]
    finally:
        link.close()
