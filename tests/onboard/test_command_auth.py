"""Authenticated supervisor commands and acks (issue 15, docs/security.md "Supervisor commands").

Units: the seal and its checks (comms.auth.MessageAuthenticator through
fleetctl.fleet_protocol.ProtocolAuth). Over real Zenoh sessions: a real `fleetctl mission`
(2 boats, --lockstep, one agent process a boat, no keys in the mission: the supervisor makes the
run's command key) with a real stranger process (tests/_command_stranger.py) holding no key,
which forges acks before the flight, then `quit` and `disarm` to every boat and replays every
genuine command it heard — on the boats' clock (the supervisor's steps), so what is asserted is
the fleet's logic, whatever the machine's load.
"""

from __future__ import annotations

import json
import os
import subprocess

import pytest
import yaml
from _support import PYTHON, REPO, TESTS, cli_env

from comms.auth import KID_BYTES, TAG_BYTES, Keyring
from fleetctl.fleet_protocol import Ack, Command, ProtocolAuth

KEY = bytes(range(32))
STRANGER = TESTS / "_command_stranger.py"


def test_sealed_command_opens_once_and_only_where_it_was_sent() -> None:
    sup, agent = ProtocolAuth(KEY, "f"), ProtocolAuth(KEY, "f")
    buf = sup.seal_command(2, Command(seq=1, verb="quit", t_s=100.0))
    assert len(buf) == len(Command(seq=1, verb="quit", t_s=100.0).encode()) + 1 + KID_BYTES + TAG_BYTES
    assert agent.open_command(1, buf, 100.0) == (None, "bad_mac")  # boat 2's command, at boat 1
    assert ProtocolAuth(KEY, "g").open_command(2, buf, 100.0) == (None, "bad_mac")  # another fleet
    assert agent.open_ack(2, buf, 100.0) == (None, "bad_mac")  # a command is no ack
    c, why = agent.open_command(2, buf, 100.5)
    assert why is None and c is not None and (c.seq, c.verb) == (1, "quit")
    assert agent.open_command(2, buf, 100.6) == (None, "replayed")  # the same bytes again
    earlier = sup.seal_command(2, Command(seq=1, verb="quit", t_s=99.7))  # an earlier send, held back by a stranger
    assert agent.open_command(2, earlier, 100.6) == (None, "replayed")  # not newer than the last taken
    later = sup.seal_command(2, Command(seq=1, verb="quit", t_s=101.0))
    assert agent.open_command(2, later, 101.0)[1] is None
    old = sup.seal_command(2, Command(seq=5, verb="hold", t_s=90.0))
    assert agent.open_command(2, old, 101.0) == (None, "time_window")
    assert ProtocolAuth(bytes(32), "f").open_command(2, buf, 100.0) == (None, "unknown_key")  # another key: its id
    assert agent.rejected == {"unauthenticated": 0, "bad_mac": 2, "time_window": 1, "replayed": 2, "malformed": 0, "unknown_key": 0}


def test_strangers_messages_refused_and_counted() -> None:
    agent = ProtocolAuth(KEY, "f")
    bare = Command(seq=7, verb="disarm", t_s=10.0).encode()
    assert agent.open_command(1, bare, 10.0) == (None, "unauthenticated")
    kid = Keyring.of(KEY).entries()[0].kid  # on the wire in every sealed message: a stranger may copy it
    assert agent.open_command(1, bare + b"\x00" + os.urandom(KID_BYTES + TAG_BYTES), 10.0) == (None, "unknown_key")
    assert agent.open_command(1, bare + b"\x00" + kid + os.urandom(TAG_BYTES), 10.0) == (None, "bad_mac")
    assert agent.open_command(1, bare + b"\x00" + b"short", 10.0) == (None, "unauthenticated")
    assert agent.open_command(1, b"\xff\x00" * 40, 10.0)[1] == "unauthenticated"  # garbage: its "tag" is 79 bytes
    assert agent.open_command(1, b"\xff" * 30 + b"\x00" + kid + os.urandom(TAG_BYTES), 10.0)[1] == "bad_mac"
    genuine_garbage = ProtocolAuth(KEY, "f").commands.seal(1, b'{"verb": "fly"}')  # sealed, but no command
    assert agent.open_command(1, genuine_garbage, 10.0) == (None, "malformed")
    assert agent.rejected["unauthenticated"] == 3 and agent.rejected["bad_mac"] == 2 and agent.rejected["malformed"] == 1
    assert agent.rejected["unknown_key"] == 1


def test_without_a_key_everything_is_taken_as_it_comes() -> None:
    """An unauthenticated fleet (--no-launch, no fleet key): bare and sealed messages both read."""
    open_ = ProtocolAuth(None, "f")
    assert open_.seal_command(1, Command(seq=1, verb="arm")) == Command(seq=1, verb="arm").encode()
    sealed = ProtocolAuth(KEY, "f").seal_ack(1, Ack(seq=3, verb="arm", ok=True, t_s=1.0))
    a, why = open_.open_ack(1, sealed, 1e9)
    assert why is None and a is not None and a.ok and a.seq == 3


def test_a_forged_body_cannot_carry_a_nul_to_move_the_tag() -> None:
    with pytest.raises(ValueError):
        ProtocolAuth(KEY, "f").commands.seal(1, b'{"a": 1}\x00xx')


MISSION = {
    "name": "cmdauth",
    "duration_s": 60,
    "seed": 3,
    "fleet": {"count": 2, "start": {"kind": "explicit", "positions_m": [[0, -4], [0, 4]], "headings_deg": [0, 0]}},
    "path": {"kind": "line", "start_m": [0, 0], "end_m": [30, 0]},
}


@pytest.fixture(scope="module")
def attacked(tmp_path_factory: pytest.TempPathFactory) -> dict:
    tmp = tmp_path_factory.mktemp("cmdauth")
    f = tmp / "m.yaml"
    f.write_text(yaml.safe_dump(MISSION))
    run = tmp / "run"
    spec = {"run": str(run), "max_wall_s": 60, "path_end": [30.0, 0.0, 30.0]}  # the end of MISSION's path
    stranger = subprocess.Popen([PYTHON, str(STRANGER), json.dumps(spec)], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, cwd=REPO, env=cli_env())
    try:
        res = subprocess.run([PYTHON, "-m", "fleetctl", "mission", str(f), "--lockstep", "--boats-per-process", "1", "--no-plots", "--out", str(run)],
                             capture_output=True, text=True, timeout=120, cwd=REPO, env=cli_env())
        out, err = stranger.communicate(timeout=60)
        assert stranger.returncode == 0, err[-2000:]
    finally:
        if stranger.poll() is None:
            stranger.kill()
            stranger.wait()
    return {"res": res, "run": run, "stranger": json.loads(out.strip().splitlines()[-1]),
            "summary": json.loads((run / "summary.json").read_text())}


def test_forged_quit_and_disarm_ignored_and_counted_the_boats_fly_on(attacked: dict) -> None:
    res, s, st = attacked["res"], attacked["summary"], attacked["stranger"]
    sec = s["security"]
    print(f"stranger sent {st['sent']}; agents refused {sec['commands_rejected']}; supervisor refused acks {sec['acks_rejected']}")
    assert st["saw_flying"] and st["sent"]["forged_commands"] > 50
    # the mission flew to the end of its path: nobody quit, nobody disarmed, no forged refusal believed
    assert res.returncode == 0, (res.stdout[-1500:], res.stderr[-1500:])
    assert s["path_progress"] > 0.95 and s["lost_boats"] == [] and s["collisions"] == 0, (s["failures"], s["events"])
    assert not any(e["kind"] in ("lost", "error") for e in s["events"])
    assert sec["commands_auth"] is True and sec["command_key"] == "per_run"
    # per boat a quarter of the forgeries are bare and a quarter carry a random tag (the rest go to the other
    # boat); Zenoh may drop a few puts of a stranger's burst on a loaded machine (congestion control: drop)
    for vid, counts in sec["commands_rejected"]["per_boat"].items():
        assert counts["unauthenticated"] >= 0.8 * st["sent"]["forged_commands"] / 4, (vid, counts, st["sent"])
        assert counts["bad_mac"] >= 0.8 * st["sent"]["forged_commands"] / 4, (vid, counts, st["sent"])  # the boat's key id, copied
        stats = json.loads((attacked["run"] / f"agent_{vid}.stats.json").read_text())
        assert any("command refused: unauthenticated" in line for line in stats["log"])
    acks = sec["acks_rejected"]
    assert acks["unauthenticated"] > 0 and acks["unknown_key"] + acks["bad_mac"] > 0  # a random key id, or one copied once seen
    # collisions counted from the emulators' physics-rate truth tracks (fleetctl/evaluation/truth.py); the
    # telemetry (each agent's report, resampled) agrees to its resampling
    tr = s["truth"]
    assert s["collisions_from"] == "emulators' truth tracks (every physics step)" and tr["fix_rate_hz"] == 50.0 and tr["samples"] > 1000
    assert abs(tr["min_pair_distance_m"] - tr["telemetry_min_pair_distance_m"]) < 0.3, tr


def test_forged_telemetry_claiming_the_end_is_refused_and_counted(attacked: dict) -> None:
    """Believed, one forged sample per boat at the path's end (s = its length) makes the fleet
    done: the supervisor would land it mid-path and report "path done" (issue 23)."""
    st, s = attacked["stranger"], attacked["summary"]
    rej = s["security"]["telemetry_rejected"]
    print(f"stranger's forged telemetry {st['sent']['forged_telemetry']}; supervisor refused {rej}")
    assert st["sent"]["forged_telemetry"] > 50
    # a third bare, a third with a random tag, a third in group messages (bare: unauthenticated)
    assert rej["unauthenticated"] >= 0.8 * st["sent"]["forged_telemetry"] * 2 / 3, rej
    assert rej["bad_mac"] >= 0.8 * st["sent"]["forged_telemetry"] / 3, rej
    assert set(rej["per_boat"]) == {"1", "2"}
    # the mission ran on: the first "end" is the real one, the path flown (test above: progress > 0.95)
    ends = [e for e in s["events"] if e["kind"] == "end"]
    go = [e for e in s["events"] if e["kind"] == "go"]
    assert len(ends) == 1 and ends[0]["detail"] == "path done" and ends[0]["t_s"] > 15.0, (ends, go)


def test_replayed_genuine_commands_ignored(attacked: dict) -> None:
    st, sec = attacked["stranger"], attacked["summary"]["security"]
    assert {"arm", "go"} <= set(st["recorded_verbs"]) and st["sent"]["replayed"] > 10 and st["sent"]["cross_boat"] > 10, st
    total = sec["commands_rejected"]
    # a replay inside the window is not newer than the last command taken; later ones are too old;
    # one sent to the other boat fails that boat's MAC (the boat id is sealed in)
    assert total["replayed"] > 0 and total["time_window"] > 0
    assert total["replayed"] + total["time_window"] >= st["sent"]["replayed"] * 0.8, (total, st["sent"])
    # the genuine ones all went through: no ack was missing, so the supervisor never re-sent past the window
    assert "go" in [e["kind"] for e in attacked["summary"]["events"]]
