"""Process harness for the comms tests: real Zenoh sessions in real processes, bounded in time."""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import pytest

from comms.zenoh_config import free_tcp_port, loopback_endpoint

NODE = Path(__file__).with_name("fleet_node.py")
REPO = Path(__file__).resolve().parents[2]


class Node:
    """One fleet_node.py process; its stdout JSON lines are read by a thread (never blocking)."""

    def __init__(self, spec: dict, prefix: Sequence[str] = ()) -> None:
        self.spec = spec
        self.lines: queue.Queue[dict] = queue.Queue()
        self.seen: list[dict] = []
        self.proc = subprocess.Popen(
            [*prefix, sys.executable, str(NODE), json.dumps(spec)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=REPO,
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            try:
                self.lines.put(json.loads(line))
            except json.JSONDecodeError:
                pass

    def wait_line(self, pred: Callable[[dict], bool], timeout: float) -> dict | None:
        """The first line (seen or coming) satisfying ``pred`` within ``timeout`` wall s."""
        for line in self.seen:
            if pred(line):
                return line
        end = time.time() + timeout
        while time.time() < end:
            try:
                line = self.lines.get(timeout=max(0.0, min(0.1, end - time.time())))
            except queue.Empty:
                continue
            self.seen.append(line)
            if pred(line):
                return line
        return None

    def events(self, kind: str | None = None, vid: int | None = None) -> list[dict]:
        self.drain()
        return [l for l in self.seen if "event" in l and kind in (None, l["event"]) and vid in (None, l["id"])]

    def drain(self) -> None:
        while True:
            try:
                self.seen.append(self.lines.get_nowait())
            except queue.Empty:
                return

    def final(self, timeout: float) -> dict:
        """Wait for the process's final statistics and its exit."""
        line = self.wait_line(lambda l: "final" in l, timeout)
        assert line is not None, f"no final report from node {self.spec.get('id')}: {self.stderr_tail()}"
        self.proc.wait(timeout=10)
        return line

    def stderr_tail(self) -> str:
        if self.proc.poll() is None:
            return "(still running)"
        assert self.proc.stderr is not None
        return self.proc.stderr.read()[-2000:]

    def kill(self, sig: int = signal.SIGKILL) -> None:
        if self.proc.poll() is None:
            os.kill(self.proc.pid, sig)

    def end(self) -> None:
        """Teardown: SIGTERM, then SIGKILL by pid if it does not go."""
        if self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                os.kill(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=5)


@pytest.fixture
def nodes() -> Iterator[Callable[..., Node]]:
    """``start(spec, prefix=())`` → Node; every node is ended by its pid at teardown."""
    started: list[Node] = []

    def start(spec: dict, prefix: Sequence[str] = ()) -> Node:
        node = Node(spec, prefix)
        started.append(node)
        return node

    yield start
    for node in started:
        node.end()


@pytest.fixture
def ports() -> Callable[[int], list[str]]:
    """``ports(k)``: k loopback TCP endpoints on ports free right now."""
    return lambda k: [loopback_endpoint(free_tcp_port()) for _ in range(k)]


def _mesh(ids: Sequence[int], endpoints: Sequence[str]) -> dict[int, dict]:
    return {vid: {"listen": [endpoints[k]], "connect": list(endpoints[:k])} for k, vid in enumerate(ids)}


@pytest.fixture
def mesh() -> Callable[[Sequence[int], Sequence[str]], dict[int, dict]]:
    """``mesh(ids, endpoints)``: listen/connect of a full mesh (boat k listens on its endpoint
    and connects to the lower ones)."""
    return _mesh
