"""The fleet link between real processes over real Zenoh sessions on loopback TCP (no mocks).

Each test gets its own free ports and fleet name; every process is ended by its pid at teardown.
"""

from __future__ import annotations

import signal
import time
import uuid

import pytest


def fleet_name() -> str:
    return "t" + uuid.uuid4().hex[:8]


def link_from(final: dict, src: int) -> dict:
    """The receiving node's statistics of the link src → it."""
    (link,) = [l for l in final["final"]["links"] if l["src"] == src]
    return link


@pytest.fixture
def boats(mesh, ports):
    """``boats(ids, **common)``: one spec per boat, a full mesh on fresh ports, a fresh fleet name."""

    def specs(ids, **common) -> dict[int, dict]:
        fleet = fleet_name()
        return {vid: {"id": vid, "fleet": fleet, **wiring, **common} for vid, wiring in mesh(ids, ports(len(ids))).items()}

    return specs


def test_delivery_and_fields(nodes, boats):
    specs = boats([1, 2], rate_hz=50, duration_s=3.0, velocity_mps=(1.5, -0.5))
    specs[2].update(start_m=(100.0, 200.0), duration_s=2.5)  # ends first: 1 hears all of it
    a, b = nodes(specs[1]), nodes(specs[2])
    fa, fb = a.final(15), b.final(15)
    assert a.proc.returncode == 0 and b.proc.returncode == 0
    for final, other in ((fa, 2), (fb, 1)):
        link = link_from(final, other)
        # everything published after the connection came up is delivered, nothing dropped (the
        # equality is the subject; how many were sent after it came up depends on how late it came
        # up: 97 of the 2.5 s's 125, 0.55 s late, in a slow hour beside the logic pass)
        assert link["delivered"] == link["arrived"] == link["sent"] >= 0.6 * 125
        assert final["final"]["invalid"] == {}
        assert [e["id"] for e in (a if other == 2 else b).events("joined")] == [other]
    st = fa["neighbours"]["2"]
    assert st["vehicle_id"] == 2 and st["seq"] == fb["published"] - 1
    assert st["x_m"] == pytest.approx(100.0 + 1.5 * st["t_s"]) and st["y_m"] == pytest.approx(200.0 - 0.5 * st["t_s"])
    assert (st["vn_mps"], st["ve_mps"]) == (1.5, -0.5)
    assert fa["final"]["summary"]["latency_p50_ms"] < 20.0


def test_kill9_noticed_within_lease(nodes, boats):
    net = {"lease_s": 2.5, "stale_after_s": 1.0}
    specs = boats([1, 2], rate_hz=20, duration_s=12.0, network=net)
    watcher, victim = nodes(specs[1]), nodes(specs[2])
    assert watcher.wait_line(lambda l: l.get("event") == "fresh" and l["id"] == 2, 8), watcher.stderr_tail()
    t_kill = time.time()
    victim.kill(signal.SIGKILL)
    left = watcher.wait_line(lambda l: l.get("event") == "left" and l["id"] == 2, 5)
    stale = watcher.wait_line(lambda l: l.get("event") == "stale" and l["id"] == 2, 5)
    assert left is not None and left["wall_s"] - t_kill < 2.5
    assert stale is not None and stale["wall_s"] - t_kill < 1.0 + 0.5


def test_dropout_30_percent_over_5000(nodes, boats):
    specs = boats([1, 2], network={"dropout": 0.3}, seed=11)
    specs[1].update(duration_s=15.0, count=0, expect_arrived=5000)  # the receiver only listens
    specs[2].update(duration_s=15.0, count=5000, rate_hz=2000, warmup_s=1.0, linger_s=0.2)
    rx, tx = nodes(specs[1]), nodes(specs[2])
    assert tx.final(20)["published"] == 5000
    link = link_from(rx.final(20), 2)
    assert link["sent"] == link["arrived"] == 5000  # loopback TCP loses nothing itself
    assert link["dropped"]["dropout"] / link["arrived"] == pytest.approx(0.30, abs=0.03)
    assert link["delivered"] + link["dropped"]["dropout"] == 5000


def test_latency_100ms_p50(nodes, boats):
    # 10 ms jitter on 20 ms spacing reorders some; those arrive after a newer one and are
    # discarded, which biases the delivered latencies slightly low
    specs = boats([1, 2], network={"latency_ms": 100, "jitter_ms": 10}, rate_hz=50, duration_s=4.0)
    a, b = nodes(specs[1]), nodes(specs[2])
    fa = a.final(15)
    b.final(15)
    link = link_from(fa, 2)
    assert 90.0 <= link["latency_p50_ms"] <= 110.0
    assert link["dropped"].get("reordered", 0) > 0
    assert link["delivered"] + link["dropped"]["reordered"] <= link["arrived"]


def test_range_cut(nodes, boats):
    # boat 2 runs away from boat 1 at 20 m/s: beyond 50 m nothing of it is delivered
    specs = boats([1, 2], network={"range_m": 50.0, "stale_after_s": 0.5}, rate_hz=20, duration_s=5.0)
    specs[2]["velocity_mps"] = (20.0, 0.0)
    a, b = nodes(specs[1]), nodes(specs[2])
    fa = a.final(15)
    b.final(15)
    link = link_from(fa, 2)
    assert link["delivered"] > 10 and link["dropped"]["range"] > 10
    assert fa["neighbours"]["2"]["x_m"] <= 50.0
    stale = [e for e in a.events("stale", 2)]
    assert stale and stale[-1]["t_s"] == pytest.approx(2.5 + 0.5, abs=0.4)  # 50 m at 20 m/s, + stale timeout


# fleet time 0 this long after the nodes are started: every node is up and hears the others
# before the partition at 2.5 s (beside two CPU hogs and the logic pass a node took more than
# 2.5 s to start, and with the epoch at its start it never heard anyone before the cut)
START_MARGIN_S = 4.0
# a neighbour unheard this long is stale: 1 s, not 0.5, so that the only silence this long is the
# partition's (beside two CPU hogs and the logic pass one node stalled 0.5 s before the cut)
PARTITION_STALE_S = 1.0


def test_partition_and_heal(nodes, boats):
    epoch = time.time() + START_MARGIN_S
    net = {"stale_after_s": PARTITION_STALE_S, "partitions": [{"from_s": 2.5, "to_s": 5.0, "groups": [[1], [2, 3]]}]}
    specs = boats([1, 2, 3], network=net, n=3, epoch=epoch, rate_hz=20, duration_s=START_MARGIN_S + 7.0)
    ns = {vid: nodes(s) for vid, s in specs.items()}
    finals = {vid: n.final(20) for vid, n in ns.items()}
    for other in (2, 3):
        stale = ns[1].events("stale", other)
        fresh = ns[1].events("fresh", other)
        assert len(stale) == 1 and stale[0]["t_s"] == pytest.approx(2.5 + PARTITION_STALE_S, abs=0.3)
        assert len(fresh) == 2 and fresh[1]["t_s"] == pytest.approx(5.0, abs=0.3)
        assert link_from(finals[1], other)["dropped"]["partition"] > 30
    assert ns[2].events("stale", 3) == [] and ns[3].events("stale", 2) == []
    # an in-app partition cuts states, not Zenoh's session: liveliness stays (until the end)
    assert all(e["t_s"] > 6.5 for v in ns for e in ns[v].events("left"))


def test_bad_payloads_dropped_and_counted(nodes, ports):
    (ep,) = ports(1)
    fleet = fleet_name()
    rx = nodes({"id": 1, "fleet": fleet, "listen": [ep], "duration_s": 4.0, "count": 0})
    assert rx.wait_line(lambda l: "ready" in l, 8)
    bad = nodes({"role": "bad", "id": 5, "fleet": fleet, "connect": [ep], "repeat": 3})
    sent = bad.final(15)["final"]["sent_bad"]
    final = rx.final(15)
    assert rx.proc.returncode == 0
    assert final["final"]["invalid"] == sent
    assert link_from(final, 5)["delivered"] == 1  # the one good message still gets through


def test_sigterm_closes_cleanly(nodes, boats):
    specs = boats([1, 2], rate_hz=20, duration_s=30.0)
    a, b = nodes(specs[1]), nodes(specs[2])
    assert a.wait_line(lambda l: l.get("event") == "fresh", 8)
    t0 = time.time()
    a.kill(signal.SIGTERM)
    assert a.proc.wait(timeout=5) == 0 and time.time() - t0 < 3.0
    assert b.wait_line(lambda l: l.get("event") == "left" and l["id"] == 1, 3)


def test_client_mode_behind_router(nodes, ports):
    (ep,) = ports(1)
    fleet = fleet_name()
    router = nodes({"role": "router", "listen": [ep], "duration_s": 15.0})
    assert router.wait_line(lambda l: "ready" in l, 8)
    common = {"fleet": fleet, "mode": "client", "connect": [ep], "rate_hz": 20, "duration_s": 3.0}
    a, b = nodes({"id": 1, **common}), nodes({"id": 2, **common})
    fa, fb = a.final(15), b.final(15)
    assert link_from(fa, 2)["delivered"] > 30 and link_from(fb, 1)["delivered"] > 30
    assert [e["id"] for e in a.events("joined")] == [2] and [e["id"] for e in b.events("joined")] == [1]
