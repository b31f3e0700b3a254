"""`fleetctl pki`'s TLS and access control over real Zenoh sessions on loopback (issue 23;
docs/security.md, "Zenoh TLS and access control").

A router opened from `router.json5`, the supervisor and boats from theirs (as `--zenoh-config`
gives them to every process), and strangers: with no certificate, with a certificate named
`boat-1` from another CA, and in plain tcp. Every boat-to-router byte passes through a relay
here that keeps it: the capture holds no key expression (``usvfleet/``).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
import zenoh
from _deployment import Relay

from comms.link import alive_key, state_key
from comms.zenoh_config import fleet_config, free_tcp_port
from fleetctl.fleet_protocol import cmd_key, heartbeat_key, supervisor_key
from fleetctl.ground.pki import write_pki

FLEET = "default"


def variant(cfg_file: Path, name: str, **top) -> Path:
    """A copy of a role's configuration beside it, with some top-level settings replaced."""
    doc = json.loads("\n".join(cfg_file.read_text().splitlines()[1:]))  # its first line: a comment
    doc.update(top)
    out = cfg_file.parent / f"{name}.json5"
    out.write_text(json.dumps(doc))
    return out


def session(cfg_file: Path | None = None, **kw) -> zenoh.Session:
    """A session as the fleet's processes open theirs (comms.zenoh_config; relative paths from the file's folder)."""
    return zenoh.open(fleet_config(overrides=str(cfg_file) if cfg_file else kw.pop("overrides", None), **kw))


class Ears:
    """What one session hears on some key expressions (samples and liveliness)."""

    def __init__(self, s: zenoh.Session, keys: list[str], tokens: list[str] = ()) -> None:
        self.heard: list[tuple[str, bytes]] = []
        self.tokens: list[str] = []
        self.subs = [s.declare_subscriber(k, lambda x: self.heard.append((str(x.key_expr), x.payload.to_bytes())),
                                          allowed_origin=zenoh.Locality.REMOTE) for k in keys]
        self.subs += [s.liveliness().declare_subscriber(k, lambda x: self.tokens.append(str(x.key_expr)), history=True) for k in tokens]

    def got(self, payload: bytes) -> bool:
        return any(p == payload for _, p in self.heard)


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("pki")
    port = free_tcp_port()
    pki = write_pki(tmp / "pki", 2, f"tls/127.0.0.1:{port}", fleet=FLEET)
    other = write_pki(tmp / "other", 2, f"tls/127.0.0.1:{port}", fleet=FLEET)  # another CA, the same names
    router = session(pki.configs["router"])
    relay = Relay(port)
    # boat 2 dials through the relay (its certificate check holds: the router's names 127.0.0.1)
    variant(pki.configs["boat-2"], "via-relay", connect={"endpoints": [f"tls/127.0.0.1:{relay.port}"]})
    # a stranger with another CA's boat-1: a peer that keeps trying (it never gets in)
    variant(other.configs["boat-1"], "stranger", mode="peer", connect={"endpoints": [f"tls/127.0.0.1:{port}"], "timeout_ms": 0})
    opened = {"router": router}
    try:
        opened["supervisor"] = session(pki.configs["supervisor"], mode="client")
        opened["boat-1"] = session(pki.configs["boat-1"], mode="client")
        opened["boat-2"] = session(pki.configs["boat-2"].parent / "via-relay.json5", mode="client")
        # strangers: peers that keep trying (they never get in), listening nowhere
        stranger = {"connect": {"timeout_ms": 0}, "listen": {"endpoints": []}}
        opened["no-cert"] = session(overrides={**stranger, "transport": {"link": {"tls": {"root_ca_certificate": str(pki.root / "ca.pem")}}}},
                                    connect=[f"tls/127.0.0.1:{port}"])
        opened["other-ca"] = session(other.configs["boat-1"].parent / "stranger.json5")
        opened["plain"] = session(overrides=stranger, connect=[f"tcp/127.0.0.1:{port}"])
        yield {"s": opened, "relay": relay, "pki": pki}
    finally:
        for s in reversed(list(opened.values())):
            s.close()
        relay.close()


def test_boats_and_supervisor_talk_and_no_one_else(fleet) -> None:
    s = fleet["s"]
    all_keys = [f"usvfleet/{FLEET}/**"]
    sup = Ears(s["supervisor"], [f"usvfleet/{FLEET}/telemetry/*", f"usvfleet/{FLEET}/ack/*", state_key(FLEET, "*")],
               tokens=[alive_key(FLEET, "*")])
    b1 = Ears(s["boat-1"], [state_key(FLEET, "*"), cmd_key(FLEET, 1), heartbeat_key(FLEET, 1)], tokens=[alive_key(FLEET, "*"), supervisor_key(FLEET)])
    b2 = Ears(s["boat-2"], [state_key(FLEET, "*"), cmd_key(FLEET, 2), heartbeat_key(FLEET, 2)], tokens=[alive_key(FLEET, "*"), supervisor_key(FLEET)])
    b2_greedy = Ears(s["boat-2"], [cmd_key(FLEET, "*")])  # boat 2 listening for boat 1's commands: refused
    strangers = {k: Ears(s[k], all_keys, tokens=all_keys) for k in ("no-cert", "other-ca", "plain")}
    tokens = [s["supervisor"].liveliness().declare_token(supervisor_key(FLEET)),
              s["boat-1"].liveliness().declare_token(alive_key(FLEET, 1)),
              s["boat-2"].liveliness().declare_token(alive_key(FLEET, 2))]
    time.sleep(1.5)
    for k in range(3):  # a few times: a first put may go before every declaration arrived
        s["boat-1"].put(state_key(FLEET, 1), b"b1 state")
        s["boat-1"].put(state_key(FLEET, 2), b"b1 forges b2 state")
        s["boat-1"].put(cmd_key(FLEET, 2), b"b1 forges a command")
        s["boat-1"].put(heartbeat_key(FLEET, 2), b"b1 forges a heartbeat")
        s["boat-2"].put(f"usvfleet/{FLEET}/telemetry/2", b"b2 telemetry")
        s["boat-2"].put(f"usvfleet/{FLEET}/ack/1", b"b2 forges b1 ack")
        s["supervisor"].put(cmd_key(FLEET, 1), b"sup cmd 1")
        s["supervisor"].put(heartbeat_key(FLEET, 2), b"sup heartbeat 2")
        for name in strangers:
            s[name].put(state_key(FLEET, 1), f"{name} state".encode())
            s[name].put(cmd_key(FLEET, 1), f"{name} cmd".encode())
        time.sleep(0.3)
    forged_token = s["boat-1"].liveliness().declare_token(supervisor_key(FLEET))
    tokens.append(forged_token)
    seen_by_strangers = {name: list(e.tokens) for name, e in strangers.items()}  # before they declare their own
    stranger_tokens = [s[n].liveliness().declare_token(supervisor_key(FLEET)) for n in strangers]
    time.sleep(1.0)
    # what belongs: delivered
    assert b2.got(b"b1 state") and sup.got(b"b1 state") and sup.got(b"b2 telemetry")
    assert b1.got(b"sup cmd 1") and b2.got(b"sup heartbeat 2")
    assert alive_key(FLEET, 1) in b2.tokens and alive_key(FLEET, 2) in sup.tokens and supervisor_key(FLEET) in b1.tokens
    # boat 1's certificate cannot speak for boat 2, command, beat for the supervisor, nor hold its token
    for ears in (b2, sup):
        assert not ears.got(b"b1 forges b2 state") and not ears.got(b"b1 forges a command") and not ears.got(b"b1 forges a heartbeat")
    assert not sup.got(b"b2 forges b1 ack")
    assert not b2_greedy.heard, b2_greedy.heard  # only its own commands
    assert b1.tokens.count(supervisor_key(FLEET)) == 1 and b2.tokens.count(supervisor_key(FLEET)) == 1  # the supervisor's own, once
    # strangers hear nothing and say nothing
    for name, ears in strangers.items():
        assert ears.heard == [] and seen_by_strangers[name] == [], (name, ears.heard, seen_by_strangers[name])
        for e in (b1, b2, sup):
            assert not e.got(f"{name} state".encode()) and not e.got(f"{name} cmd".encode())
    # boat 2's link carried it all, encrypted: not one key expression in the capture
    cap = bytes(fleet["relay"].captured)
    assert len(cap) > 2000 and b"usvfleet/" not in cap and b"b1 state" not in cap
    for t in tokens + stranger_tokens:
        t.undeclare()


def test_pki_files_are_owner_only_and_never_overwritten(fleet, tmp_path: Path) -> None:
    import stat

    from fleetctl.keys import KeyFileError

    pki = fleet["pki"]
    for f in pki.root.rglob("*"):
        if f.stem in ("via-relay", "stranger", "fifth"):
            continue  # this test's own variants
        assert stat.S_IMODE(f.stat().st_mode) == (0o700 if f.is_dir() else 0o600), f
    assert not (pki.root / "boat-1" / "ca.key").exists()  # the CA's key stays in DIR, in no bundle
    with pytest.raises(KeyFileError, match="exists"):
        write_pki(pki.root, 2, "tls/127.0.0.1:7447")
    with pytest.raises(ValueError, match="tls/HOST:PORT"):
        write_pki(tmp_path / "x", 2, "tls/127.0.0.1")


def test_plain_tcp_beyond_loopback_needs_insecure(tmp_path: Path) -> None:
    """Every process refuses plain tcp/ to a non-loopback address (exit 2, one line) unless --insecure."""
    import subprocess

    from _support import CONFIGS, PYTHON, REPO, cli_env

    m = str(CONFIGS / "deployment.yaml")
    cases = [
        ["-m", "comms.router", "--listen", "tcp/0.0.0.0:7447"],
        ["-m", "fleetctl", "agent", "--mission", m, "--boat", "1", "--mavlink", "udpout:127.0.0.1:14560", "--zenoh-mode", "client",
         "--zenoh-connect", "tcp/192.168.78.254:7447"],
        ["-m", "fleetctl", "mission", m, "--no-launch", "--zenoh-connect", "tcp/10.1.2.3:7447", "--out", str(tmp_path / "run")],
    ]
    for args in cases:
        r = subprocess.run([PYTHON, *args], capture_output=True, text=True, timeout=60, cwd=REPO, env=cli_env())
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, (args, r.stderr)
        assert "plain" in r.stderr and "--insecure" in r.stderr and "fleetctl pki" in r.stderr, r.stderr
    assert not (tmp_path / "run").exists()


def test_router_limits_size_rate_and_sessions(fleet) -> None:
    """The router's low_pass_filter drops a state bigger than any genuine one, its downsampling
    keeps boat 1's states at 3 × 10 Hz whatever it sends, and max_sessions (n + 2 = 4) turns a
    fifth session away, certificate or not."""
    s, pki = fleet["s"], fleet["pki"]
    extra = [session(pki.configs["supervisor"], mode="client")]  # sessions: the supervisor, 2 boats, this one
    b2 = Ears(s["boat-2"], [state_key(FLEET, 1)])
    time.sleep(0.5)
    s["boat-1"].put(state_key(FLEET, 1), b"x" * 300)  # a genuine state is 84 B
    t0 = time.time()
    for k in range(400):  # 200 Hz for 2 s
        s["boat-1"].put(state_key(FLEET, 1), b"flood %d" % k)
        time.sleep(max(0.0, t0 + (k + 1) * 0.005 - time.time()))
    time.sleep(0.5)
    got = [p for _, p in b2.heard if p.startswith(b"flood")]
    print(f"boat 1 put 400 states in {time.time() - t0 - 0.5:.2f} s; boat 2 got {len(got)}; the 300-byte one: {b2.got(b'x' * 300)}")
    assert not b2.got(b"x" * 300)
    assert 20 <= len(got) <= 3 * 10 * 2.6 + 5, len(got)  # 30 Hz over ≈ 2 s (measured: 56)
    try:
        ears = Ears(extra[0], [state_key(FLEET, 1)])
        time.sleep(1.0)
        s["boat-1"].put(state_key(FLEET, 1), b"to the fourth")
        time.sleep(0.5)
        assert ears.got(b"to the fourth")
        cfg = variant(pki.configs["supervisor"], "fifth", connect={"endpoints": json.loads(
            "\n".join(pki.configs["supervisor"].read_text().splitlines()[1:]))["connect"]["endpoints"], "timeout_ms": 0})
        try:
            fifth = zenoh.open(fleet_config(overrides=str(cfg), mode="peer"))
        except zenoh.ZError as exc:  # the router closed it at once
            assert "Unable to connect" in str(exc)
        else:
            extra.append(fifth)
            late = Ears(fifth, [state_key(FLEET, 1)])
            time.sleep(1.5)
            s["boat-1"].put(state_key(FLEET, 1), b"to the fifth")
            time.sleep(0.5)
            assert not late.got(b"to the fifth"), "a fifth session got in"
    finally:
        for x in extra:
            x.close()
