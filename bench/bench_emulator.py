"""Benchmark of the boat emulator (``vehicle-sim``): CPU per boat at 1×, and the highest
speedup one boat sustains. Real processes, real UDP, pymavlink as the peer.

    .venv/bin/python bench/bench_emulator.py [--seconds 20] [--json OUT.json] [--quick]

1. CPU at 1×: one emulator (50 Hz physics, default streams: GLOBAL_POSITION_INT and ATTITUDE
   at 10 Hz, GPS_RAW_INT and LOCAL_POSITION_NED 5 Hz, VFR_HUD 4 Hz, SYS_STATUS and HEARTBEAT
   1 Hz) with a peer that sends a speed+heading setpoint at 10 Hz and a heartbeat at 1 Hz, as
   an agent does. CPU = the process's utime+stime (/proc/PID/stat) over the window, after
   start-up, divided by the wall time of the window.
2. Highest speedup: the same set-up with ``--duration D`` at increasing F; F is sustained when
   the run's emulated time keeps up with the wall clock (wall ≤ 1.05 · D/F + 0.15 s after
   start-up, and the loop never more than 0.1 wall s behind its deadline). Telemetry and setpoints scale with F too.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import select
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from comms.mavlink import open_connection  # noqa: E402  (sets MAVLINK20 before pymavlink loads)

CLK = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK  # utime, stime


def start(speedup: float, stats: Path, extra: list[str]) -> tuple[subprocess.Popen, int]:
    cmd = [sys.executable, "-m", "vehicle_sim", "--sysid", "1", "--mavlink", "udpin:127.0.0.1:0", "--speedup", str(speedup), "--stats-file", str(stats), *extra]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, cwd=REPO)
    assert p.stdout is not None
    r, _, _ = select.select([p.stdout], [], [], 30)
    line = p.stdout.readline().decode().split() if r else []
    if not line or line[0] != "READY":
        p.kill()
        raise RuntimeError("emulator did not start")
    return p, int(line[1].rsplit(":", 1)[1])


class Agent:
    """A peer that behaves like a guidance agent: 10 Hz setpoints, 1 Hz heartbeat (emulated rates)."""

    def __init__(self, port: int, speedup: float) -> None:
        self.conn = open_connection(f"udpout:127.0.0.1:{port}", 1, 191)
        self.speedup = speedup
        self.received = 0
        self.conn.mav.heartbeat_send(18, 8, 0, 0, 0)

    def drive(self, wall_s: float, proc: subprocess.Popen | None = None) -> None:
        mav = self.conn.mav
        end = time.monotonic() + wall_s
        next_sp = next_hb = time.monotonic()
        while time.monotonic() < end and (proc is None or proc.poll() is None):
            now = time.monotonic()
            if now >= next_sp:
                mav.set_position_target_local_ned_send(0, 1, 1, 1, 3559, 0, 0, 0, 0.0, 1.0, 0, 0, 0, 0, 0, 0)  # velocity only, as agents send it
                next_sp += 0.1 / self.speedup
            if now >= next_hb:
                mav.heartbeat_send(18, 8, 0, 0, 0)
                next_hb += 1.0 / self.speedup
            while self.conn.recv_msg() is not None:
                self.received += 1
            self.conn.select(max(0.0, min(next_sp, next_hb, end) - time.monotonic()))

    def command(self, cmd: int, *p: float) -> None:
        args = list(p) + [0.0] * (7 - len(p))
        self.conn.mav.command_long_send(1, 1, cmd, 0, *args)


def cpu_at_1x(seconds: float, tmp: Path) -> dict:
    proc, port = start(1.0, tmp / "cpu.json", [])
    try:
        a = Agent(port, 1.0)
        a.drive(1.5)  # past INITIALISING and start-up
        a.command(176, 1, 15)
        a.command(400, 1)
        a.drive(1.0)
        c0, w0, r0 = cpu_s(proc.pid), time.monotonic(), a.received
        a.drive(seconds)
        c1, w1, r1 = cpu_s(proc.pid), time.monotonic(), a.received
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(10)
    return {
        "window_s": round(w1 - w0, 2),
        "cpu_percent_of_core": round(100 * (c1 - c0) / (w1 - w0), 2),
        "telemetry_msgs_per_s": round((r1 - r0) / (w1 - w0), 1),
        "stats": json.loads((tmp / "cpu.json").read_text()),
    }


def sustains(speedup: float, duration: float, tmp: Path) -> dict:
    stats = tmp / f"speed-{speedup:g}.json"
    proc, port = start(speedup, stats, ["--duration", str(duration)])
    a = Agent(port, speedup)
    t0 = time.monotonic()
    c0 = cpu_s(proc.pid)
    c1 = c0
    try:
        while proc.poll() is None and time.monotonic() - t0 < 3 * duration / speedup + 10:
            c1 = cpu_s(proc.pid)
            a.drive(0.2, proc)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)
    wall = time.monotonic() - t0
    s = json.loads(stats.read_text())
    ideal = duration / speedup
    # kept pace on average, and never more than 0.1 wall s behind (a shared machine stalls a little)
    ok = wall <= 1.05 * ideal + 0.15 and s["max_lag_s"] / speedup <= 0.1 and s["t_emulated_s"] >= duration - 0.05
    return {
        "speedup": speedup,
        "duration_emulated_s": duration,
        "wall_s": round(wall, 3),
        "ideal_wall_s": round(ideal, 3),
        "max_lag_emulated_s": s["max_lag_s"],
        "max_lag_wall_s": round(s["max_lag_s"] / speedup, 4),
        "cpu_percent_of_core": round(100 * (c1 - c0) / max(wall, 1e-9), 1),
        "sustained": ok,
    }


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0, help="CPU window at 1× (wall s)")
    ap.add_argument("--json", help="write the figures here")
    ap.add_argument("--quick", action="store_true", help="short smoke run")
    args = ap.parse_args()
    seconds = 3.0 if args.quick else args.seconds
    out: dict = {"machine": {"cores": os.cpu_count(), "python": platform.python_version(), "load_avg": os.getloadavg()}}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        out["cpu_1x"] = cpu_at_1x(seconds, tmp)
        print(f"1x: {out['cpu_1x']['cpu_percent_of_core']} % of a core, {out['cpu_1x']['telemetry_msgs_per_s']} telemetry msg/s", flush=True)
        runs = []
        best = None
        for f in ([10, 50, 100] if args.quick else [10, 25, 50, 75, 100, 150, 200, 300, 400]):
            r = sustains(float(f), duration=max(30.0, f * 4.0), tmp=tmp)
            runs.append(r)
            print(f"{f:>5}x: wall {r['wall_s']} s (ideal {r['ideal_wall_s']}), lag {r['max_lag_emulated_s']} s, cpu {r['cpu_percent_of_core']} %, sustained={r['sustained']}", flush=True)
            if r["sustained"]:
                best = f
            else:
                break
        out["speedup_runs"] = runs
        out["highest_sustained_speedup"] = best
    out["machine"]["load_avg_end"] = os.getloadavg()
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    print(f"highest sustained speedup: {best}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
