"""Process harness for the emulator tests: a real ``vehicle-sim`` process on a free UDP port,
pymavlink as the ground station, everything bounded in time and every process ended by pid.

Fixtures:
- ``emulator(*args, speedup=..)`` → :class:`Emulator` (started, READY line read);
- ``Emulator.gcs(...)`` → :class:`Gcs`, a pymavlink ``udpout`` to the boat's ``udpin``.
"""

from __future__ import annotations

import json
import math
import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from comms.mavlink import open_connection, setup_signing  # sets MAVLINK20 before mavutil loads

REPO = Path(__file__).resolve().parents[2]
GUIDED, HOLD = 15, 4


class Gcs:
    """A pymavlink ground station (or agent) talking to one emulator."""

    def __init__(self, port: int, sysid: int = 255, compid: int = 190, key: bytes | None = None, target: int = 1) -> None:
        self.conn = open_connection(f"udpout:127.0.0.1:{port}", sysid, compid)
        if key is not None:
            setup_signing(self.conn, key, allow_unsigned=None)
        self.mav = self.conn.mav
        self.target = target
        self.last: dict[str, object] = {}
        self.t_boot_ms = 0
        self.heartbeat()

    def heartbeat(self) -> None:
        self.mav.heartbeat_send(6, 8, 0, 0, 0)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID

    def poll(self) -> list:
        """Every message waiting now."""
        out = []
        for _ in range(10000):
            m = self.conn.recv_msg()
            if m is None:
                break
            if m.get_type() == "BAD_DATA":
                continue
            self.last[m.get_type()] = m
            if hasattr(m, "time_boot_ms"):
                self.t_boot_ms = max(self.t_boot_ms, m.time_boot_ms)
            out.append(m)
        return out

    def wait(self, kind: str, cond: Callable[[object], bool] = lambda m: True, timeout: float = 5.0):
        """The first ``kind`` message satisfying ``cond`` within ``timeout`` wall s, or None."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for m in self.poll():
                if m.get_type() == kind and cond(m):
                    return m
            self.conn.select(0.02)
        return None

    def collect(self, seconds: float, every: Callable[[], None] | None = None, period: float = 0.05) -> list:
        """All messages during ``seconds`` wall s, calling ``every()`` each ``period`` (e.g. to stream setpoints)."""
        out: list = []
        end = time.monotonic() + seconds
        nxt = time.monotonic()
        while time.monotonic() < end:
            if every is not None and time.monotonic() >= nxt:
                every()
                nxt += period
            out.extend(self.poll())
            self.conn.select(0.01)
        return out

    def command(self, cmd: int, *params: float, target: int | None = None, timeout: float = 3.0):
        """COMMAND_LONG and wait for its COMMAND_ACK (None if no answer)."""
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(self.target if target is None else target, 1, cmd, 0, *p)
        return self.wait("COMMAND_ACK", lambda m: m.command == cmd, timeout)

    def guided_armed(self) -> None:
        assert self.wait("HEARTBEAT", lambda m: m.custom_mode != 16, 10) is not None, "boat never left INITIALISING"
        assert self.command(176, 1, GUIDED).result == 0
        assert self.command(400, 1).result == 0

    def speed_heading(self, speed: float, heading_rad: float) -> None:
        """Velocity-only setpoint (type_mask 3559), as our agents send it: Rover drives forward."""
        self.mav.set_position_target_local_ned_send(
            0, self.target, 1, 1, 3559, 0, 0, 0, speed * math.cos(heading_rad), speed * math.sin(heading_rad), 0, 0, 0, 0, 0, 0
        )

    def speed_heading_with_yaw(self, speed: float, heading_rad: float) -> None:
        """World-frame velocity + yaw (type_mask 2535): the agents' old encoding, which Rover
        drives astern whenever vx < 0 (|heading| > 90°)."""
        self.mav.set_position_target_local_ned_send(
            0, self.target, 1, 1, 2535, 0, 0, 0, speed * math.cos(heading_rad), speed * math.sin(heading_rad), 0, 0, 0, 0, heading_rad, 0
        )

    def close(self) -> None:
        self.conn.close()


class Emulator:
    """One ``python -m vehicle_sim`` process; ended by pid in teardown."""

    def __init__(self, args: list[str], tmp: Path, sysid: int = 1, speedup: float = 5.0, ready_timeout: float = 20.0) -> None:
        self.sysid = sysid
        self.speedup = speedup
        self.stats_path = tmp / f"stats-{sysid}.json"
        self.tlog_path = tmp / f"boat-{sysid}.tlog"
        base = ["--sysid", str(sysid), "--speedup", str(speedup), "--stats-file", str(self.stats_path), "--tlog", str(self.tlog_path)]
        if not any(a == "--mavlink" for a in args):
            base += ["--mavlink", "udpin:127.0.0.1:0"]
        self.cmd = [sys.executable, "-m", "vehicle_sim", *base, *args]
        self.proc = subprocess.Popen(self.cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=REPO)
        self.gcss: list[Gcs] = []
        self.ready = self._read_ready(ready_timeout)
        self.port = int(self.ready[0].rsplit(":", 1)[1]) if self.ready else 0
        self.t_ready = time.monotonic()

    def _read_ready(self, timeout: float) -> list[str]:
        assert self.proc.stdout is not None
        end = time.monotonic() + timeout
        buf = b""
        while time.monotonic() < end and self.proc.poll() is None:
            r, _, _ = select.select([self.proc.stdout], [], [], 0.1)
            if r:
                chunk = os.read(self.proc.stdout.fileno(), 4096)
                buf += chunk
                if b"\n" in buf:
                    line = buf.split(b"\n", 1)[0].decode()
                    assert line.startswith("READY "), line
                    return line.split()[1:]
        raise AssertionError(f"no READY line: rc={self.proc.poll()} stderr={self.stderr()}")

    def stderr(self) -> str:
        if self.proc.poll() is None:
            return "(running)"
        assert self.proc.stderr is not None
        return self.proc.stderr.read().decode(errors="replace")[-2000:]

    def gcs(self, **kw) -> Gcs:
        g = Gcs(self.port, target=self.sysid, **kw)
        self.gcss.append(g)
        return g

    def stats(self) -> dict:
        return json.loads(self.stats_path.read_text())

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 10.0) -> int:
        if self.proc.poll() is None:
            os.kill(self.proc.pid, sig)
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            os.kill(self.proc.pid, signal.SIGKILL)
            self.proc.wait(5)
            raise

    def close(self) -> None:
        for g in self.gcss:
            g.close()
        if self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGKILL)
            self.proc.wait(5)
        for f in (self.proc.stdout, self.proc.stderr):
            if f is not None:
                f.close()


@pytest.fixture
def emulator(tmp_path: Path) -> Iterator[Callable[..., Emulator]]:
    started: list[Emulator] = []

    def start(*args: str, sysid: int = 1, speedup: float = 5.0) -> Emulator:
        e = Emulator(list(args), tmp_path, sysid=sysid, speedup=speedup)
        started.append(e)
        return e

    yield start
    for e in started:
        e.close()


@pytest.fixture
def run_cli() -> Callable[..., subprocess.CompletedProcess]:
    """Run ``python -m vehicle_sim`` to completion (bad-input cases: it must exit by itself)."""

    def run(*args: str, timeout: float = 20.0) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "vehicle_sim", *args], capture_output=True, text=True, timeout=timeout, cwd=REPO)

    return run
