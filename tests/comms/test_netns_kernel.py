"""Real-kernel impairment: two boats in two network namespaces, loss and a partition by nftables.

The kernel here has no netem, but nftables works inside namespaces the test creates: a veth
pair 192.168.77.1/24 ↔ .2 (addresses that exist only inside these namespaces, so nothing
leaves them), ``numgen random mod 100 < 20 drop`` on each side's ingress hook for 20 % loss,
``policy drop`` for a partition. Beside them, two loopback boats run the same timeline with
the in-app model (``dropout: 0.2`` and a partition), and the staleness and liveliness logic is
compared. Namespaces (and with them the veth pair) are removed at teardown, whatever happens.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import time
import uuid

import pytest

pytestmark = pytest.mark.netns

ADDR = {"a": "192.168.77.1", "b": "192.168.77.2"}
PORT = 7447  # inside our own namespaces nothing else listens
TABLE = "usvfleet_test"

# Timeline, emulated s = wall s from the shared epoch (speedup 1)
LOSS_FROM, PART_FROM, PART_TO, END = 2.0, 8.0, 13.0, 18.0
STALE_S, LEASE_S = 1.0, 2.5


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)


def _nft(ns: str, script: str) -> None:
    subprocess.run(["ip", "netns", "exec", ns, "nft", "-f", "-"], input=script, text=True, check=True, capture_output=True, timeout=10)


@pytest.fixture
def netns_pair():
    """Two namespaces joined by a veth pair; yields {"a": (ns, dev), "b": (ns, dev)}."""
    if os.geteuid() != 0 or shutil.which("ip") is None or shutil.which("nft") is None:
        pytest.skip("needs root, iproute2 and nftables")
    tag = uuid.uuid4().hex[:6]
    pair = {k: (f"usv{k}{tag}", f"usv{k}{tag}") for k in ("a", "b")}
    made: list[str] = []
    try:
        for ns, _ in pair.values():
            try:
                _ip("netns", "add", ns)
            except subprocess.CalledProcessError as exc:
                pytest.skip(f"network namespaces not permitted here: {exc.stderr.decode().strip()}")
            made.append(ns)
        (na, da), (nb, db) = pair["a"], pair["b"]
        _ip("link", "add", da, "netns", na, "type", "veth", "peer", "name", db, "netns", nb)
        for k, (ns, dev) in pair.items():
            _ip("-n", ns, "addr", "add", f"{ADDR[k]}/24", "dev", dev)
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "link", "set", dev, "up")
            # an ingress chain on our veth; rules are added and removed by the test
            _nft(ns, f'table netdev {TABLE} {{\n chain ingress {{\n  type filter hook ingress device "{dev}" priority 0; policy accept;\n }}\n}}\n')
        yield pair
    finally:
        for ns in made:  # deleting a namespace deletes its end of the veth pair, and the pair
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)


def _impair(pair: dict, rule: str, policy: str) -> None:
    for ns, _ in pair.values():
        _nft(ns, f"flush chain netdev {TABLE} ingress\nchain netdev {TABLE} ingress {{ policy {policy}; }}\n" + (f"add rule netdev {TABLE} ingress {rule}\n" if rule else ""))


def _wait_until(epoch: float, t_s: float) -> None:
    time.sleep(max(0.0, epoch + t_s - time.time()))


def _times(node, kind: str, vid: int) -> list[float]:
    return [e["t_s"] for e in node.events(kind, vid)]


def test_kernel_loss_and_partition_match_the_in_app_model(netns_pair, nodes, ports):
    epoch = time.time() + 1.0
    fleet = "nsk" + uuid.uuid4().hex[:6]
    common = {"fleet": fleet, "epoch": epoch, "rate_hz": 10, "duration_s": END + 1.0, "n": 2}
    net = {"stale_after_s": STALE_S, "lease_s": LEASE_S}
    (na, _), (nb, _) = netns_pair["a"], netns_pair["b"]
    ep_a, ep_b = f"tcp/{ADDR['a']}:{PORT}", f"tcp/{ADDR['b']}:{PORT}"
    real = {
        1: nodes({"id": 1, "listen": [ep_a], "network": net, **common}, prefix=["ip", "netns", "exec", na]),
        2: nodes({"id": 2, "listen": [ep_b], "connect": [ep_a], "network": net, **common}, prefix=["ip", "netns", "exec", nb]),
    }
    # the same timeline, modelled in the app on loopback
    lo = ports(2)
    model_net = {**net, "dropout": 0.2, "partitions": [{"from_s": PART_FROM, "to_s": PART_TO, "groups": [[1], [2]]}]}
    app = {
        1: nodes({"id": 1, "listen": [lo[0]], "network": model_net, **common}),
        2: nodes({"id": 2, "listen": [lo[1]], "connect": [lo[0]], "network": model_net, **common}),
    }
    _wait_until(epoch, LOSS_FROM)
    _impair(netns_pair, "numgen random mod 100 < 20 drop", "accept")
    _wait_until(epoch, PART_FROM)
    _impair(netns_pair, "", "drop")
    _wait_until(epoch, PART_TO)
    _impair(netns_pair, "", "accept")
    finals = {(kind, vid): n.final(15) for kind, group in (("real", real), ("app", app)) for vid, n in group.items()}

    for kind, group in (("real", real), ("app", app)):
        for vid in group:
            print(kind, vid, [(e["event"], round(e["t_s"], 2)) for e in group[vid].events()])
        for vid, other in ((1, 2), (2, 1)):
            node = group[vid]
            stale, fresh = _times(node, "stale", other), _times(node, "fresh", other)
            # 20 % loss: over TCP the loss becomes delay, not silence (docs/conventions.md: p99 ≈ 1.6 s), so
            # a retransmission back-off may age the neighbour past the 1 s stale timeout for a
            # moment; the in-app Bernoulli model never does. Either way it must come back fresh
            # at once, never be lost for long, and the liveliness token must hold (below).
            cut = [t for t in stale if PART_FROM - STALE_S <= t < PART_TO and not [f for f in fresh if t < f < PART_TO]]
            transient = [t for t in stale if t < PART_TO and t not in cut]
            if kind == "app":
                assert not transient, (kind, vid, stale)
            for t in transient:
                assert [f for f in fresh if t < f <= t + 2.0], (kind, vid, "stale without recovery", stale, fresh)
            assert len(transient) <= 2, (kind, vid, stale)
            # partition: stale within the stale timeout of the last state through (under 20 %
            # loss that one may be a few samples before the cut)
            # (over the kernel, a TCP back-off already under way when the cut comes makes the
            # last state through older, so the stale can come before the cut itself, up to the
            # stale timeout: a fresh clone's CI run saw it at 7.74 s for a cut at 8 s; the list
            # `cut` above already takes stales from PART_FROM - STALE_S)
            early = 2 * STALE_S if kind == "real" else 0.5
            assert cut and PART_FROM + STALE_S - early <= cut[0] <= PART_FROM + STALE_S + 0.5, (kind, stale)
            # heal: fresh again (the kernel path first has to reconnect the TCP session)
            back = [t for t in fresh if t >= PART_TO]
            assert back and back[0] <= PART_TO + (4.0 if kind == "real" else 0.5), (kind, fresh)
            link = [l for l in finals[(kind, vid)]["final"]["links"] if l["src"] == other][0]
            if kind == "app":
                # a partition is decided before dropout: its messages never reach the coin
                eligible = link["arrived"] - link["dropped"].get("partition", 0)
                assert link["dropped"]["dropout"] / eligible == pytest.approx(0.2, abs=0.06)

    for vid, other in ((1, 2), (2, 1)):
        # 20 % loss keeps the liveliness token: no left before the partition
        assert not [t for t in _times(real[vid], "left", other) if t < PART_FROM], _times(real[vid], "left", other)
        # the real partition outlasts the lease: Zenoh drops the token, and brings it back on heal
        left, joined = _times(real[vid], "left", other), _times(real[vid], "joined", other)
        assert [t for t in left if PART_FROM < t <= PART_FROM + LEASE_S + 1.0], left
        assert [t for t in joined if PART_TO <= t <= PART_TO + 4.0], joined
        # the in-app partition cuts states only: the Zenoh session and the token stay
        assert not [t for t in _times(app[vid], "left", other) if t < END]
