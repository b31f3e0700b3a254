"""fleetctl identify (docs/identification.md): the emulator's own loops recovered from its tlog,
a boat whose loops are first-order lags (a plant of our own, written as a real tlog with
pymavlink) identified to its −3 dB bandwidths and to the same formation verdict, the refusals,
and the --plan missions."""

from __future__ import annotations

import json
import math
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml
from _identify_drive import fly_manoeuvre
from _support import PYTHON, REPO, cli_env
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from comms import mavlink as _mav  # noqa: F401  (MAVLink 2 before pymavlink)
from fleetctl.guidance.boat_loops import first_order
from fleetctl.guidance.formation import check_formation
from fleetctl.identify.fit import IdentifyError, identify
from fleetctl.identify.logs import read_log
from fleetctl.identify.plan import Manoeuvre, schedule, schedule_duration_s, write_plan
from fleetctl.validate import check_mission
from missionfile import load_mission, parse_mission

MIXED = REPO / "configs" / "fleet" / "mixed_5.yaml"


def _fleetctl(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([PYTHON, "-m", "fleetctl", *args], capture_output=True, text=True, timeout=timeout, env=cli_env(), cwd=REPO)


def lag_flight(speed_rate_ps: float, heading_rate_ps: float, m: Manoeuvre = Manoeuvre(), *, constant: bool = False,
               seed: int = 0):
    """A boat the project has never seen: u̇ = a_u (u* − u), ψ̇ = a_ψ wrap(ψ* − ψ) (first-order lags,
    not eq. 5 / eq. 7), flown through the manoeuvre's schedule at 50 Hz; yields at 10 Hz
    (t, u*, ψ*, measured speed with GPS-like noise, ψ, ψ̇)."""
    rng = np.random.default_rng(seed)
    dt = 0.02
    u, psi = 0.0, math.radians(m.course_deg + m.amplitude_deg)
    for k in range(int(schedule_duration_s(m) / dt)):
        t = k * dt
        u_ref, psi_ref = schedule(m, np.array([t]))
        u_ref, psi_ref = (1.0, psi) if constant else (float(u_ref[0]), float(psi_ref[0]))
        rate = heading_rate_ps * math.remainder(psi_ref - psi, 2 * math.pi)
        if k % 5 == 0:
            yield t, u_ref, psi_ref, u + rng.normal(0, 0.005), psi, rate
        u += speed_rate_ps * (u_ref - u) * dt
        psi += rate * dt


def write_lag_tlog(path: Path, speed_rate_ps: float, heading_rate_ps: float, m: Manoeuvre = Manoeuvre(), **kw) -> Path:
    """:func:`lag_flight` as a tlog: the companion computer's SET_POSITION_TARGET_LOCAL_NED
    (velocity) and the boat's GLOBAL_POSITION_INT, VFR_HUD and ATTITUDE, each at 10 Hz."""
    boat, cc = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1), mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    t0 = 1.7e9
    with open(path, "wb") as f:
        def rec(msg, mav, t):
            f.write(struct.pack(">Q", int((t0 + t) * 1e6)) + msg.pack(mav))

        for t, u_ref, psi_ref, un, psi, rate in lag_flight(speed_rate_ps, heading_rate_ps, m, **kw):
            ms = int(t * 1000)
            rec(mavlink2.MAVLink_set_position_target_local_ned_message(
                ms, 1, 1, 1, 3559, 0, 0, 0, u_ref * math.cos(psi_ref), u_ref * math.sin(psi_ref), 0, 0, 0, 0, 0, 0), cc, t)
            hdg = int(round(math.degrees(psi) % 360 * 100)) % 36000
            rec(mavlink2.MAVLink_global_position_int_message(ms, 444056000, 89463000, 0, 0, int(round(100 * un * math.cos(psi))),
                                                             int(round(100 * un * math.sin(psi))), 0, hdg), boat, t)
            rec(mavlink2.MAVLink_vfr_hud_message(0.0, un, int(math.degrees(psi) % 360), 50, 0.0, 0.0), boat, t)
            rec(mavlink2.MAVLink_attitude_message(ms, 0, 0, math.remainder(psi, 2 * math.pi), 0, 0, rate), boat, t)
    return path


def write_lag_bin(path: Path, speed_rate_ps: float, heading_rate_ps: float, m: Manoeuvre = Manoeuvre()) -> Path:
    """:func:`lag_flight` as an ArduPilot DataFlash log (FMT records, then ATT with DesYaw/Yaw in
    degrees and PIDA with the speed controller's Tar/Act in m/s, as Rover logs them)."""
    fmts = {"ATT": (129, "Qff", "TimeUS,DesYaw,Yaw"), "PIDA": (130, "Qff", "TimeUS,Tar,Act")}

    def head(mid: int) -> bytes:
        return bytes([0xA3, 0x95, mid])

    with open(path, "wb") as f:
        for name, (mid, fmt, cols) in fmts.items():
            length = 3 + struct.calcsize("<" + fmt)
            f.write(head(0x80) + struct.pack("<BB4s16s64s", mid, length, name.encode(), fmt.encode(), cols.encode()))
        for t, u_ref, psi_ref, un, psi, _ in lag_flight(speed_rate_ps, heading_rate_ps, m):
            us = int(t * 1e6) + 1_000_000
            f.write(head(129) + struct.pack("<Qff", us, math.degrees(psi_ref) % 360, math.degrees(psi) % 360))
            f.write(head(130) + struct.pack("<Qff", us, u_ref, un))
    return path


def test_emulator_loops_recovered_within_10_percent(tmp_path: Path) -> None:
    """The emulator (a real vehicle-sim process over UDP) with non-default loops, heading pole
    0.9 and ωn 0.35, flown through the manoeuvre: identify recovers each within 10 % of the
    mission's values. The emulator steps at 200 Hz here: at its default 50 Hz its semi-implicit
    Euler and the one step a setpoint waits move the loop itself to ωn ≈ 0.31 (poles −1.02 ±
    0.323j before the wait), which identify finds (0.306–0.320 in three runs). Measured at 200 Hz:
    σ 1.009 (+0.9 %), ωn 0.340 (−2.9 %), pole 0.902 (+0.2 %)."""
    mission = tmp_path / "boat.yaml"
    mission.write_text("name: ident\nfleet: {count: 1}\npath: {kind: course, course_deg: 0}\n"
                       "vehicle: {model: transfer_function, heading_loop_pole_rps: 0.9, speed_loop_omega_n_rps: 0.35, physics_dt_s: 0.005}\n")
    tlog = fly_manoeuvre(mission, tmp_path, speedup=10.0)
    out = tmp_path / "fit.json"
    r = _fleetctl("identify", str(tlog), "--json", str(out), "--out", str(tmp_path / "vehicle.yaml"))
    assert r.returncode == 0, r.stderr
    fit = json.loads(out.read_text())
    v = fit["vehicle"]
    assert v["speed_loop_sigma_ps"] == pytest.approx(1.0, rel=0.10)
    assert v["speed_loop_omega_n_rps"] == pytest.approx(0.35, rel=0.10)
    assert v["heading_loop_pole_rps"] == pytest.approx(0.9, rel=0.10)
    assert fit["speed_loop"]["vaf_held_out"] > 0.99 and fit["heading_loop"]["vaf_held_out"] > 0.99  # measured 1.000, 1.000
    assert "VAF held-out" in r.stdout and "-3 dB" in r.stdout
    # the written block is a mission file's vehicle section
    block = (tmp_path / "vehicle.yaml").read_text()
    m = parse_mission({"fleet": {"count": 1}, "path": {"kind": "course", "course_deg": 0}, **yaml.safe_load(block)})
    assert m.vehicle.heading_loop_pole_rps == v["heading_loop_pole_rps"]


@pytest.mark.parametrize("rate_ps, verdict", [(0.15, "lightly damped"), (0.6, "settles")])
def test_first_order_lag_boat(tmp_path: Path, rate_ps: float, verdict: str) -> None:
    """A boat whose loops are first-order lags a/(s + a): the fitted eq. 5 / eq. 7 loops have
    −3 dB bandwidths within 20 % of a, and the formation check with the identified block gives
    the verdict the true response gives (a stiff lattice, γ = 1, where the verdict depends on
    the boat). The eq. 5 / eq. 7 forms fitted alone miss the bandwidths by +36 % and +70–97 % (and
    the verdict: a limit cycle), so identify fits a first-order lag too and keeps the structure
    that predicts the held-out chunks better. Measured: bandwidths +0.7 %/+0.5 % (a = 0.15),
    +1.0 %/+2.1 % (a = 0.6); held-out VAF of eq. 7: 45 %/97 %, of the lag 100 %."""
    tlog = write_lag_tlog(tmp_path / "lag.tlog", rate_ps, rate_ps)
    out = tmp_path / "fit.json"
    r = _fleetctl("identify", str(tlog), "--json", str(out))
    assert r.returncode == 0, r.stderr
    fit = json.loads(out.read_text())
    assert fit["speed_bandwidth_rad_s"] == pytest.approx(rate_ps, rel=0.20)
    assert fit["heading_bandwidth_rad_s"] == pytest.approx(rate_ps, rel=0.20)
    assert fit["speed_loop"]["form"] == fit["heading_loop"]["form"] == "first-order lag"  # held-out VAF chose it
    base = yaml.safe_load(MIXED.read_text())
    del base["vehicles"]
    # stiff, with the packing band: a lattice whose verdict depends on the boat (ζ 0.075 at a = 0.15, 0.15
    # at 0.6); the default compact band's linearisation says "lightly damped" for both (docs/formation-safety.md)
    base["swarm"] = {"lattice_gain": 1.0, "cohesion_band": "packing"}
    true = check_formation(parse_mission(base, "true.yaml"), loops=[(first_order(rate_ps), first_order(rate_ps))] * 5)
    ident = parse_mission({**base, "vehicle": fit["vehicle"]}, "identified.yaml")
    assert true.verdict == verdict
    assert check_formation(ident).verdict == true.verdict


def test_dataflash_log(tmp_path: Path) -> None:
    """The same lag boat from a DataFlash .bin (read through pymavlink's DFReader): the same
    loops as from its tlog (measured: lags 0.301 and 0.299 1/s from the .bin, 0.302 and 0.303 from
    the tlog, for a = 0.3)."""
    r = identify([read_log(write_lag_bin(tmp_path / "lag.bin", 0.3, 0.3))])
    assert r.speed.form == r.heading.form == "first-order lag"
    assert r.speed.params["speed_lag_ps"] == pytest.approx(0.3, rel=0.05)
    assert r.heading.params["heading_lag_ps"] == pytest.approx(0.3, rel=0.05)


def test_too_little_excitation_refused(tmp_path: Path) -> None:
    """A log of a boat held at one heading (and one speed after the start from rest): refused,
    exit 2, the reason named; a log too short; a file that is no log."""
    tlog = write_lag_tlog(tmp_path / "flat.tlog", 0.5, 0.5, constant=True)
    r = _fleetctl("identify", str(tlog))
    assert r.returncode == 2
    assert "too little excitation of the heading loop" in r.stderr and str(tlog) in r.stderr
    with pytest.raises(IdentifyError, match="only .* s steered"):
        identify([read_log(write_lag_tlog(tmp_path / "short.tlog", 0.5, 0.5, Manoeuvre(hold_s=2.0)))])
    r = _fleetctl("identify", str(MIXED))
    assert r.returncode == 2 and "no GLOBAL_POSITION_INT" in r.stderr


def test_plan_writes_missions_one_boat_flies(tmp_path: Path) -> None:
    """--plan: one mission per speed level, each a feasible zig-zag for one boat that every
    command accepts (the band check: a lone boat has no swarm term)."""
    r = _fleetctl("identify", "--plan", str(tmp_path / "plan"), "--mission", str(MIXED), "--boat", "4")
    assert r.returncode == 0, r.stderr
    files = sorted((tmp_path / "plan").glob("*.yaml"))
    assert len(files) == 3
    for f in files:
        m = load_mission(f)
        check_mission(m)
        assert m.count == 1 and m.path.kind == "waypoints"
        assert m.boat(1) == load_mission(MIXED).boat(4)  # boat 4's own entry became boat 1
    assert {load_mission(f).guidance.speed_mps for f in files} == {0.7, 1.0, 1.3}
    assert write_plan(tmp_path / "p2", Manoeuvre(speeds_mps=(0.8,)))[0].exists()
