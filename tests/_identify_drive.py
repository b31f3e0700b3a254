"""Fly the identification manoeuvre (fleetctl.identify.plan.schedule) on a real emulator process
over MAVLink, as a companion computer would, and return its tlog (both directions). The
emulator is started and ended by pid here; loopback only."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from fleetctl.identify.plan import Manoeuvre, schedule, schedule_duration_s
from fleetctl.onboard.autopilot_link import MODE_GUIDED, MODE_INITIALISING, AutopilotLink
from missionfile import load_mission

REPO = Path(__file__).resolve().parent.parent
MSG_VFR_HUD, MSG_ATTITUDE = 74, 30


def fly_manoeuvre(mission_file: Path, tmp: Path, m: Manoeuvre = Manoeuvre(), speedup: float = 10.0, rate_hz: float = 10.0) -> Path:
    """Run the schedule of ``m`` against ``vehicle-sim --mission mission_file``; the tlog's path."""
    tlog = tmp / "boat.tlog"
    cmd = [sys.executable, "-m", "vehicle_sim", "--sysid", "1", "--speedup", str(speedup), "--mission", str(mission_file),
           "--mavlink", "udpin:127.0.0.1:0", "--tlog", str(tlog), "--start", "0,0,20", "--die-with-parent"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=REPO)
    link = None
    try:
        port = _ready_port(proc)
        link = AutopilotLink(f"udpout:127.0.0.1:{port}", 1, load_mission(mission_file).home, speedup=speedup)
        # ready for GUIDED as Rover is: past INITIALISING, with an EKF position (a first position
        # alone is not enough: on a busy machine GUIDED was refused, COMMAND_ACK FAILED, before it)
        end = time.monotonic() + 10
        while not (link.own is not None and link.mode not in (-1, MODE_INITIALISING) and link.position_healthy) and time.monotonic() < end:
            link.heartbeat(0.2)
            link.pump()
            time.sleep(0.01)
        for msg_id in (MSG_VFR_HUD, MSG_ATTITUDE):  # float speed and yaw at the setpoint rate (docs/identification.md)
            link.set_message_interval(msg_id, rate_hz)
        link.set_mode(MODE_GUIDED)
        link.arm()
        t0 = time.monotonic()
        period = 1.0 / (rate_hz * speedup)
        k, duration = 0, schedule_duration_s(m)
        while True:
            t_emul = (time.monotonic() - t0) * speedup
            if t_emul >= duration:
                break
            u, psi = schedule(m, np.array([t_emul]))
            link.send_speed_heading(float(u[0]), float(psi[0]))
            link.heartbeat(1.0 / speedup)
            link.pump()
            k += 1
            time.sleep(max(0.0, t0 + k * period - time.monotonic()))
    finally:
        if link is not None:
            link.close()
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(5)
        for f in (proc.stdout, proc.stderr):
            if f is not None:
                f.close()
    return tlog


def _ready_port(proc: subprocess.Popen, timeout: float = 20.0) -> int:
    assert proc.stdout is not None
    end, buf = time.monotonic() + timeout, b""
    while time.monotonic() < end and proc.poll() is None:
        r, _, _ = select.select([proc.stdout], [], [], 0.1)
        if r:
            buf += os.read(proc.stdout.fileno(), 4096)
            if b"\n" in buf:
                line = buf.split(b"\n", 1)[0].decode()
                assert line.startswith("READY "), line
                return int(line.split()[1].rsplit(":", 1)[1])
    raise AssertionError(f"no READY line from the emulator: rc={proc.poll()}")
