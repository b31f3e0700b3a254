"""A fleet laid out as docs/deployment.md says, on loopback, for the security tests: a router,
the boats' emulators and agents started by hand, `fleetctl mission --no-launch`; every process
real, in its own session, its output in a log file, ended by its pid."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import threading
import time
from pathlib import Path

from _support import PYTHON, REPO, cli_env


class Procs:
    """Processes started by a test, ended (SIGTERM, then SIGKILL) by pid."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, *args: str, ready: str | None = None, timeout_s: float = 40.0) -> subprocess.Popen:
        """``python ARGS``, its output in ``tmp/name.log``; with ``ready``, wait until the log says it."""
        log = (self.tmp / f"{name}.log").open("wb")
        p = subprocess.Popen([PYTHON, *args], cwd=REPO, env=cli_env(), stdout=log, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, start_new_session=True)
        self.procs[name] = p
        if ready is not None:
            self.wait_log(name, ready, timeout_s)
        return p

    def log(self, name: str) -> str:
        return (self.tmp / f"{name}.log").read_text(errors="replace")

    def wait_log(self, name: str, pattern: str, timeout_s: float) -> re.Match:
        end = time.time() + timeout_s
        while True:
            m = re.search(pattern, self.log(name), re.M)
            if m is not None:
                return m
            p = self.procs[name]
            assert p.poll() is None, f"{name} exited {p.returncode}: {self.log(name)[-2000:]}"
            assert time.time() < end, f"{name}: no {pattern!r} after {timeout_s:g} s: {self.log(name)[-2000:]}"
            time.sleep(0.05)

    def stop(self, name: str, sig: int = signal.SIGTERM, timeout_s: float = 5.0) -> int:
        p = self.procs[name]
        if p.poll() is None:
            os.kill(p.pid, sig)
        try:
            return p.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            os.kill(p.pid, signal.SIGKILL)
            return p.wait(timeout=5)

    def end(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                os.kill(p.pid, signal.SIGTERM)
        deadline = time.time() + 5
        for p in self.procs.values():
            try:
                p.wait(timeout=max(0.1, deadline - time.time()))
            except subprocess.TimeoutExpired:
                os.kill(p.pid, signal.SIGKILL)
                p.wait(timeout=5)


def start_boats(procs: Procs, mission: Path, boats: list[int], zenoh: list[str], *, agent_args: dict[int, list[str]] | None = None,
                pki: Path | None = None, speedup: float = 1.0, epoch: float | None = None) -> dict[int, int]:
    """Each boat's emulator (one process, starts from the mission, a tlog each) and its own agent
    process, a Zenoh client of ``zenoh`` or, with ``pki`` (a folder of `fleetctl pki`), with its
    bundle as docs/deployment.md says (TLS, its command keys, the fleet key, MAVLink signing with
    its autopilot); ``speedup`` and ``epoch``: the fleet clock of every process (default: Unix
    time, 1×). Returns the MAVLink ports; waits for every READY."""
    from comms.mavlink import free_udp_port

    ports = {b: free_udp_port() for b in boats}
    fast = ["--speedup", f"{speedup:g}"]
    clock = fast + ([] if epoch is None else ["--epoch", repr(epoch)])
    emu: list[str] = ["-m", "vehicle_sim.multi"]
    for k, b in enumerate(boats):
        emu += [":::"] * (k > 0) + ["--sysid", str(b), "--mission", str(mission), "--mavlink", f"udpin:127.0.0.1:{ports[b]}",
                                    "--tlog", str(procs.tmp / f"vehicle_{b}.tlog"), *fast]
        if pki is not None:
            emu += ["--signing-key-file", str(pki / f"boat-{b}" / "mavlink.key")]
    procs.start("emulators", *emu, ready="READY")
    for b in boats:
        cmd = ["-m", "fleetctl", "agent", "--mission", str(mission), "--boat", str(b), "--mavlink", f"udpout:127.0.0.1:{ports[b]}",
               "--stats-file", str(procs.tmp / f"agent_{b}.stats.json"), *clock]
        if pki is not None:
            bundle = pki / f"boat-{b}"
            cmd += ["--zenoh-config", str(bundle / f"boat-{b}.json5"), "--command-key-file", str(bundle / "command.keys"),
                    "--fleet-key-file", str(bundle / "fleet.key"), "--signing-key-file", str(bundle / "mavlink.key")]
        else:
            cmd += ["--zenoh-mode", "client"] + [a for ep in zenoh for a in ("--zenoh-connect", ep)]
        procs.start(f"agent{b}", *cmd, *(agent_args or {}).get(b, []))
    for b in boats:
        procs.wait_log(f"agent{b}", rf"AGENT {b} READY", 40.0)
    return ports


def events(run: Path) -> list[dict]:
    import json

    p = run / "events.jsonl"
    return [json.loads(line) for line in p.read_text().splitlines() if line.strip()] if p.exists() else []


def wait_for(pred, timeout_s: float, step_s: float = 0.05) -> bool:
    end = time.time() + timeout_s
    while time.time() < end:
        if pred():
            return True
        time.sleep(step_s)
    return bool(pred())


class Relay:
    """A TCP relay 127.0.0.1:port → 127.0.0.1:target that keeps every byte both ways."""

    def __init__(self, target: int) -> None:
        self.target, self.captured = target, bytearray()
        self.srv = socket.create_server(("127.0.0.1", 0))
        self.port = self.srv.getsockname()[1]
        self.lock = threading.Lock()
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                a, _ = self.srv.accept()
            except OSError:
                return
            b = socket.create_connection(("127.0.0.1", self.target))
            for x, y in ((a, b), (b, a)):
                threading.Thread(target=self._pump, args=(x, y), daemon=True).start()

    def _pump(self, x: socket.socket, y: socket.socket) -> None:
        try:
            while data := x.recv(65536):
                with self.lock:
                    self.captured += data
                y.sendall(data)
        except OSError:
            pass
        finally:
            for s in (x, y):
                try:
                    s.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass

    def close(self) -> None:
        self.srv.close()
