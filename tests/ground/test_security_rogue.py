"""Rogue-node suite (issue 8): real missions (`fleetctl mission --lockstep`), a real stranger
process (tests/_security_rogue.py) on the same Zenoh network and UDP ports, holding no key.

In lockstep (the supervisor's steps are the fleet's clock) the stranger times its attacks on the
steps it hears, so each lands at the same time of the boats' clock whatever the machine's load:
what this module asserts is the fleet's logic (what is refused, counted, obeyed), not the rig's
speed. What a flood costs an agent against the wall clock is asserted where the fleet is secured,
at the router (tests/ground/test_key_rotation.py, issue 23's gap and share of ticks).

Three missions, each flown once for the module (a 3-boat line, 40 s of fleet time):

- ``baseline``: security on (MAVLink signing + fleet key), nobody else;
- ``secure``: security on, the stranger runs every attack (fake boat, replays, setpoints, flood);
- ``open``: security off, the stranger publishes the fake boat only — the threat, demonstrated.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml
from _support import PYTHON, REPO, TESTS, cli_env, normal_priority

ROGUE = TESTS / "_security_rogue.py"
ATTACK_FROM_S = 5.0  # the rogue's FAKE_FROM_S; the fleet settles onto the path before
FLOOD_AT_S = 25.0  # the rogue's, fleet time after the first flying state
# In lockstep a tick is due at every step: through the flood every agent ticks once a period of
# fleet time, none skipped (a flood that made an agent skip or repeat a step would show here).
GAP_PERIODS_MAX = 1.01
KEPT_MIN = 0.99
# ... and the steps go on while the 20,000 forged states arrive (2 s of wall): an agent whose MAC
# check blocked its loop would hold every step. Measured: see test_flood_keeps_loop_rate's print.
FLOOD_FLEET_S_MIN = 0.5
# the 20,000 sent within 6 s of wall: a flood of 3,300 a second at least. The stranger paces it at
# 10,000 a second; on a loaded host its own loop is slower: measured 2.79, 3.07, 3.42 and 4.31 s
# in the first pass beside other lockstep flights (the agents' gaps 1.0 period in every one)
FLOOD_WALL_S_MAX = 6.0
# how long the stranger may take to end after the flight (its own bound, max_wall_s, is 60 s from
# its start): beside two CPU hogs its flood ran on for more than 30 s after a flight of 19 s
ROGUE_WAIT_WALL_S = 90.0

MISSION = {
    "name": "rogue",
    "duration_s": 40,
    "seed": 3,
    "fleet": {"count": 3, "start": {"kind": "explicit", "positions_m": [[0, -4], [0, 4], [-6, 0]], "headings_deg": [0, 0, 0]}},
    "path": {"kind": "line", "start_m": [0, 0], "end_m": [80, 0]},
}


def fleetctl(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([PYTHON, "-m", "fleetctl", *args], capture_output=True, text=True, timeout=timeout, cwd=REPO, env=cli_env())


def fly(tmp: Path, name: str, secure: bool, attacks: list[str]) -> dict:
    """Fly the mission (with the rogue alongside if ``attacks``); returns summary, rogue report, run."""
    mission = dict(MISSION)
    if secure:
        mission["security"] = {"mavlink_signing": True, "mavlink_key_dir": "keys", "fleet_key_file": "keys/fleet.key"}
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(mission))
    run = tmp / name
    rogue = None
    if attacks:
        spec = {"run": str(run), "attacks": attacks, "max_wall_s": 60}
        rogue = subprocess.Popen([PYTHON, str(ROGUE), json.dumps(spec)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
                                 env=cli_env(), preexec_fn=normal_priority)
    try:
        # one agent process a boat, as on boats: each its own Zenoh session the stranger reaches
        res = fleetctl("mission", str(path), "--lockstep", "--boats-per-process", "1", "--no-plots", "--out", str(run))
        report = None
        if rogue is not None:
            out, err = rogue.communicate(timeout=ROGUE_WAIT_WALL_S)
            assert rogue.returncode == 0, err[-2000:]
            report = json.loads(out.strip().splitlines()[-1])
    finally:
        if rogue is not None and rogue.poll() is None:
            os.kill(rogue.pid, 9)
            rogue.wait()
    assert res.returncode in (0, 1), res.stderr[-2000:]  # 1: the path is longer than the run (by design)
    return {"summary": json.loads((run / "summary.json").read_text()), "rogue": report, "run": run}


def centroid_track(run: Path, n: int = 3) -> dict[float, np.ndarray]:
    """Mission time → centroid, at the grid times where every boat has a sample."""
    by_t: dict[float, list[tuple[float, float]]] = {}
    with (run / "telemetry.csv").open() as fh:
        for r in csv.DictReader(fh):
            x, y = float(r["x_m"] or "nan"), float(r["y_m"] or "nan")
            if np.isfinite(x) and np.isfinite(y):
                by_t.setdefault(round(float(r["t_s"]), 1), []).append((x, y))
    return {t: np.mean(v, axis=0) for t, v in by_t.items() if len(v) == n}


def lateral_shift(run: Path, reference: Path) -> float:
    """Largest |East difference| of the centroid from the reference run's, under the fake boat and
    before the flood (2 s of 10,000 forged states a second shift every agent's ticks, and so the
    tracks of two flights, by a few tenths of a metre: not the fake boat's doing)."""
    a, b = centroid_track(run), centroid_track(reference)
    common = [t for t in a if t in b and ATTACK_FROM_S + 5.0 <= t < FLOOD_AT_S]
    assert len(common) > 100, "too few common samples to compare tracks"
    return float(max(abs(a[t][1] - b[t][1]) for t in common))


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory) -> dict:
    tmp = tmp_path_factory.mktemp("rogue")
    for which in ("fleet", "boats"):
        args = ["keys", which, "--out", str(tmp / "keys")] + (["--count", "3"] if which == "boats" else [])
        assert fleetctl(*args).returncode == 0
    return {
        "baseline": fly(tmp, "baseline", True, []),
        "secure": fly(tmp, "secure", True, ["fake", "replay", "setpoints", "flood"]),
        "open": fly(tmp, "open", False, ["fake"]),
        "keys": [p.read_text().strip() for p in sorted((tmp / "keys").iterdir())],
    }


def test_fake_boat_pulls_an_open_fleet(flights: dict) -> None:
    """Without security the fake boat is a neighbour like any other: the fleet's track moves."""
    shift = lateral_shift(flights["open"]["run"], flights["baseline"]["run"])
    print(f"open fleet, fake boat 20 m East: centroid displaced up to {shift:.2f} m")
    assert flights["open"]["rogue"]["sent"]["fake_states"] > 100
    assert shift > 1.5


def test_fake_boat_ignored_with_fleet_key(flights: dict) -> None:
    sec = flights["secure"]
    shift = lateral_shift(sec["run"], flights["baseline"]["run"])
    rej = sec["summary"]["security"]["fleet_states_rejected"]
    print(f"secured fleet under every attack: centroid displaced up to {shift:.2f} m; states rejected {rej}")
    assert shift < 0.3  # noise level between two identical flights
    for vid, counts in rej["per_boat"].items():
        assert counts["unauthenticated"] > 0 and counts["bad_mac"] > 0, vid
    assert sec["summary"]["security"]["fleet_auth"] is True


def test_replayed_states_ignored(flights: dict) -> None:
    sec = flights["secure"]
    sent = sec["rogue"]["sent"]
    rej = sec["summary"]["security"]["fleet_states_rejected"]
    assert sent["replayed_recent"] > 100 and sent["replayed_old"] > 0
    for vid, counts in rej["per_boat"].items():
        assert counts["replayed"] > 0 and counts["time_window"] > 0, vid
    # a replay of the boat's own recorded states never becomes its neighbours' view: every
    # delivered state is newer than the last, so no 'reordered' drops appear either
    links = sec["summary"]["network"]
    assert links.get("dropped_by_cause", {}).get("reordered", 0) == 0


def test_strangers_setpoints_rejected_and_counted(flights: dict) -> None:
    sec = flights["secure"]
    sent = sec["rogue"]["sent"]
    mav = sec["summary"]["security"]["mavlink_rejected"]
    print(f"stranger's MAVLink: sent {sent}; emulators rejected {mav}")
    assert mav["unsigned_rejected"] >= sent["setpoints_unsigned"] > 0
    assert mav["bad_signature"] >= sent["setpoints_wrong_key"] + sent["poison_frames"]
    assert mav["replayed"] >= sent["setpoints_replayed"] > 0
    # the boats kept obeying their agents: no setpoint timeout (the poisoned timestamp did not
    # lock the agents out) and a rate near the nominal 10 Hz
    for vid in ("1", "2", "3"):
        stats = json.loads((sec["run"] / f"vehicle_{vid}.stats.json").read_text())
        assert stats["setpoint_timeouts"] == 0 and stats["setpoints_accepted"] > 200, stats
    assert sec["summary"]["lost_boats"] == []


def test_flood_keeps_loop_rate(flights: dict) -> None:
    """Under the stranger's flood (10,000 forged states a second for 2 s, tests/_security_rogue.py)
    every agent keeps its guidance ticks: the longest gap between two of its ticks during the
    flood, in guidance periods, and the share of the ticks it should have had (issue 23: the
    gap, not a mean rate over a window longer than the flood); and the fleet's steps go on."""
    r = flights["secure"]["rogue"]
    rates = {v: x for v, x in r["agent_tick_rate"].items() if v in ("1", "2", "3")}
    print(f"flood of {r['sent']['flood_states']} forged states in {r['flood_wall_s']} s of wall, "
          f"{r['flood_fleet_s']} s of fleet time; per agent: {rates}")
    # the flood is paced at 10,000 a second (2 s); a loaded host slows the stranger's own loop
    # (FLOOD_WALL_S_MAX), so what is asserted is a flood of at least a third of that rate, not the
    # stranger's speed
    assert len(rates) == 3 and r["sent"]["flood_states"] == 20_000 and 1.8 < r["flood_wall_s"] < FLOOD_WALL_S_MAX, r
    assert r["flood_fleet_s"] >= FLOOD_FLEET_S_MIN, r
    for v, x in rates.items():
        assert x["longest_gap_periods"] < GAP_PERIODS_MAX, (v, x)
        assert x["kept"] >= KEPT_MIN, (v, x)


def test_keys_never_in_run_folder_or_logs(flights: dict) -> None:
    for name in ("baseline", "secure", "open"):
        for f in flights[name]["run"].rglob("*"):
            if f.is_file():
                data = f.read_bytes()
                for k in flights["keys"]:
                    assert k.encode() not in data and bytes.fromhex(k) not in data, f"key found in {f}"
