"""The lockstep protocol: the supervisor steps fleet time, every process reports each step done.

Key expressions (``<fleet>`` as in comms.link):

- ``usvfleet/<fleet>/clock/step`` — the supervisor's :class:`Step`: step number ``k``, fleet
  time ``t_s`` and the sequence number of every boat's last published state (``seqs``);
- ``usvfleet/<fleet>/clock/done/<proc>`` — a process's :class:`Done` of step ``k`` (with, from
  an agent process, the last state sequence number of each of its boats and the boats it sent a
  setpoint to in the step).

One step, one round trip (docs/architecture.md, "The clock"): every process gets the step at
once. The emulators drain their sockets (the setpoints of the last step are in them), advance
their physics to ``t_s``, send the telemetry that fell due and then a SYSTEM_TIME stamped
``t_s``, the step's mark, and report done. Each agent waits for its autopilot's mark (so every
message of the step is in its socket: one UDP socket keeps its order) and for every neighbour
state the step's ``seqs`` name, then ticks, publishes, sends its setpoint and reports done. A
done is sent only after everything the step produced has left the process — but a datagram that
has left is not yet in its receiver's socket: on a loaded machine the kernel hands loopback
traffic on later (its softirq deferred to ksoftirqd). So the next step names the boats whose
agent sent a setpoint (``setpoints``), and each emulator waits for that setpoint before it
advances, as the agent waits for the emulator's mark: the flight does not depend on which
process ran first, nor on when the kernel delivered.

A step is re-published until every expected process has answered (a step sent before a
process's subscription was up is not lost), and a process that sees a step again answers it
again without acting twice. JSON payloads: a step is a few hundred bytes for 64 boats.
Unauthenticated: the lockstep is for emulated fleets on one machine (docs/architecture.md, "The clock").
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field

import zenoh

from .link import KEY_ROOT

__all__ = ["Done", "Step", "StepDriver", "StepFollower", "StepTimeout", "done_key", "proc_name", "step_key"]

ROLES = ("vehicle-sim", "agent")
RESEND_WALL_S = 0.5  # a step not answered by everyone is published again after this long


def step_key(fleet: str) -> str:
    return f"{KEY_ROOT}/{fleet}/clock/step"


def done_key(fleet: str, proc: str) -> str:
    """``proc``: :func:`proc_name` (``"*"`` for a subscription to all)."""
    return f"{KEY_ROOT}/{fleet}/clock/done/{proc}"


def proc_name(role: str, first_boat: int) -> str:
    """A process's name in the protocol: its role and the first boat it holds (``agent-3``)."""
    return f"{role}-{first_boat}"


@dataclass(frozen=True)
class Step:
    k: int
    t_s: float  # fleet time to advance to [emulated s]
    seqs: Mapping[int, int] = field(default_factory=dict)  # boat → its last published state's seq (agents)
    # boats whose autopilot is not stepped (a fault killed its emulator): their agents wait for no mark
    down: tuple[int, ...] = ()
    # boats whose agent sent its autopilot a setpoint in the last step: their emulators wait for it
    setpoints: tuple[int, ...] = ()

    def encode(self) -> bytes:
        return json.dumps({"k": self.k, "t": self.t_s, "q": {str(v): s for v, s in self.seqs.items()}, "d": list(self.down),
                           "s": list(self.setpoints)}).encode()

    @classmethod
    def decode(cls, buf: bytes) -> Step | None:
        try:
            d = json.loads(buf)
            return cls(int(d["k"]), float(d["t"]), {int(v): int(s) for v, s in d.get("q", {}).items()},
                       tuple(int(v) for v in d.get("d", ())), tuple(int(v) for v in d.get("s", ())))
        except (ValueError, KeyError, TypeError, AttributeError):
            return None


@dataclass(frozen=True)
class Done:
    proc: str
    k: int
    seqs: Mapping[int, int] = field(default_factory=dict)
    setpoints: tuple[int, ...] = ()  # an agent process's boats that sent their autopilot a setpoint in the step

    def encode(self) -> bytes:
        return json.dumps({"p": self.proc, "k": self.k, "q": {str(v): s for v, s in self.seqs.items()}, "s": list(self.setpoints)}).encode()

    @classmethod
    def decode(cls, buf: bytes) -> Done | None:
        try:
            d = json.loads(buf)
            return cls(str(d["p"]), int(d["k"]), {int(v): int(s) for v, s in d.get("q", {}).items()},
                       tuple(int(v) for v in d.get("s", ())))
        except (ValueError, KeyError, TypeError, AttributeError):
            return None


class StepFollower:
    """A process's side: the steps meant for its role as they arrive (Zenoh's thread), a pipe
    that becomes readable when one is waiting (for a ``select()`` beside the MAVLink sockets),
    and :meth:`done`."""

    def __init__(self, session: zenoh.Session, fleet: str, role: str, proc: str) -> None:
        if role not in ROLES:
            raise ValueError(f"role must be one of {ROLES}, got {role!r}")
        self.role, self.proc = role, proc
        self._lock = threading.Lock()
        self._pending: list[Step] = []
        self._rfd, self._wfd = os.pipe()
        os.set_blocking(self._rfd, False)
        self.last_done: Done | None = None
        self._pub = session.declare_publisher(done_key(fleet, proc))
        self._sub = session.declare_subscriber(step_key(fleet), self._on_step)

    def _on_step(self, sample: zenoh.Sample) -> None:
        st = Step.decode(sample.payload.to_bytes())
        if st is None:
            return
        with self._lock:
            self._pending.append(st)
        try:
            os.write(self._wfd, b"s")
        except OSError:  # closed, or a full pipe: there is a step waiting either way
            pass

    def fileno(self) -> int:
        return self._rfd

    def poke(self) -> None:
        """Wake whoever waits on :meth:`fileno` (something besides a step needs the loop)."""
        try:
            os.write(self._wfd, b"p")
        except OSError:
            pass

    def next_step(self) -> Step | None:
        """The next step to act on, or None. A step already done is answered again here (its
        done was lost or came before the supervisor listened) and not returned."""
        try:
            while os.read(self._rfd, 4096):
                pass
        except (BlockingIOError, OSError):
            pass
        with self._lock:
            pending, self._pending = self._pending, []
        nxt: Step | None = None
        last = self.last_done.k if self.last_done is not None else -1
        for st in pending:
            if st.k <= last:
                if self.last_done is not None and st.k == last:
                    self._pub.put(self.last_done.encode())
            elif nxt is None or st.k < nxt.k:
                nxt = st
        if nxt is not None:
            with self._lock:  # a later step than this one stays for the next call
                self._pending = [s for s in pending if s.k > nxt.k] + self._pending
        return nxt

    def done(self, k: int, seqs: Mapping[int, int] | None = None, setpoints: Iterable[int] = ()) -> None:
        self.last_done = Done(self.proc, k, dict(seqs or {}), tuple(setpoints))
        self._pub.put(self.last_done.encode())

    def close(self) -> None:
        for e in (self._sub, self._pub):
            try:
                e.undeclare()
            except Exception:  # noqa: BLE001 - closing goes on
                pass
        for fd in (self._rfd, self._wfd):
            try:
                os.close(fd)
            except OSError:
                pass


class StepTimeout(Exception):
    """Some processes did not finish a step: ``missing`` names them; ``dead``, what exited (the
    cause, said first: the one that died may have sent its done just before, while another was
    still computing) or ``why`` the wait ended."""

    def __init__(self, k: int, missing: list[str], why: str = "", dead: str | None = None) -> None:
        self.k, self.missing = k, missing
        if dead is not None:
            super().__init__(f"step {k}: {dead}" + (f" (no done yet from {', '.join(missing)})" if missing else ""))
        else:
            super().__init__(f"step {k}: no done from {', '.join(missing)}{': ' + why if why else ''}")


class StepDriver:
    """The supervisor's side: publish a step, wait (bounded, wall clock) until every expected
    process of its role has reported it done; re-publish meanwhile (module doc)."""

    def __init__(self, session: zenoh.Session, fleet: str) -> None:
        self._cv = threading.Condition()
        self._done: dict[str, Done] = {}
        self._pub = session.declare_publisher(step_key(fleet))
        self._sub = session.declare_subscriber(done_key(fleet, "*"), self._on_done)

    def _on_done(self, sample: zenoh.Sample) -> None:
        d = Done.decode(sample.payload.to_bytes())
        if d is None:
            return
        with self._cv:
            prev = self._done.get(d.proc)
            if prev is None or d.k >= prev.k:
                self._done[d.proc] = d
                self._cv.notify_all()

    def step(self, st: Step, procs: Iterable[str], timeout_wall_s: float,
             dead: Callable[[], str | None] = lambda: None) -> dict[str, Done]:
        """Publish ``st`` and wait for every one of ``procs`` to report it; their dones. Raises
        :class:`StepTimeout` after ``timeout_wall_s`` of silence, or as soon as ``dead()``
        names a reason (a process that exited)."""
        want = set(procs)
        payload = st.encode()
        self._pub.put(payload)
        start = last_sent = time.monotonic()
        with self._cv:
            while True:
                got = {p: d for p in want if (d := self._done.get(p)) is not None and d.k >= st.k}
                if len(got) == len(want):
                    return got
                now = time.monotonic()
                why = dead() if now - start > 0.1 else None  # a slow step only: a poll of every process costs
                if why is not None or now - start >= timeout_wall_s:
                    missing = sorted(want - set(got))
                    raise StepTimeout(st.k, missing, f"silent for {timeout_wall_s:g} s", dead=why)
                if now - last_sent >= RESEND_WALL_S:
                    self._pub.put(payload)
                    last_sent = now
                self._cv.wait(min(0.05, RESEND_WALL_S))

    def close(self) -> None:
        for e in (self._sub, self._pub):
            try:
                e.undeclare()
            except Exception:  # noqa: BLE001 - closing goes on
                pass
