"""Stopping the fleet, and letting a yielded boat rejoin: the operator's side (docs/agent.md,
"Who commands a boat").

    fleetctl abort RUN_DIR [--action rtl|loiter|hold|disarm] [--boats 1,3]
    fleetctl rejoin RUN_DIR --boat N

From any terminal of the ground host, or typed on the supervisor's console (``abort [ACTION]
[BOATS]``, ``rejoin N``; a bare ``a`` is ``abort`` with ``failsafe.action``).

Two ways to the boats, both authenticated:

1. **Through the running supervisor** (``fleetctl mission``, launched or ``--no-launch``): it
   listens on a Unix stream socket in the abstract namespace named in ``fleet.json``
   (``control``) and takes requests only from a process of its own user (``SO_PEERCRED``: the
   kernel's word, no secret on disk). It sends every boat a sealed ``abort`` with the run's
   command key (fleetctl/ground/security.py: the fleet key or the run's in-memory key, which no other
   process has), waits for every ack, records an ``abort`` event, keeps recording until every
   boat reports the mode (at most :data:`ABORT_RECORD_S` emulated) and exits 1 naming the abort.
2. **Straight to the fleet** when no supervisor answers (it died; its agents' dead-man has put
   the boats in ``failsafe.action`` already) and the mission has ``security.fleet_key_file``:
   a Zenoh session to the endpoints in ``fleet.json``, the commands sealed with the fleet key.
   A run keyed per run has no key outside its processes: then only the supervisor can.

Each boat acknowledges (ok, the mode its autopilot accepted; or why not: no autopilot, or a
boat its pilot or autopilot has taken, which the operator's abort does not override).
"""

from __future__ import annotations

import json
import math
import os
import queue
import socket
import struct
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

from fleetctl.fleet_protocol import ABORT_ACTIONS, Ack, held_by_failsafe
from fleetctl.ground.inbox import Inbox
from fleetctl.onboard.autopilot_link import MODE_OF, mode_name
from missionfile import Mission


class SupervisorView(Protocol):
    """What the operator's channel needs of the running supervisor (fleetctl.ground.supervisor)."""

    inbox: Inbox
    mission: Mission
    fleet: str
    speedup: float
    t0_s: float | None

    def send(self, vids: list[int], verb: str, *, t0_s: float | None = None, timeout_wall_s: float = ...,
             action: str | None = None, on_ack: Any = None) -> dict[int, Ack | None]: ...

    def event(self, kind: str, boat: int | None = None, detail: str = "") -> None: ...

    def log(self, line: str) -> None: ...

    def mission_time(self) -> float: ...

ABORT_RECORD_S = 60.0  # emulated: after an abort the supervisor records at most this long for the modes
REQUEST_TIMEOUT_S = 20.0  # wall: a client waits this long for the supervisor's answer
ADOPTED_SOURCE = "straight to the boats"  # an abort seen in the boats' telemetry, not sent through us
# emulated: an adopted abort is recorded this long before its verdict, for every boat it reached
# to say so (telemetry at 2 Hz or more: a few samples of each)
ADOPT_GRACE_S = 2.0
# seqs of commands sent straight to the fleet: above any supervisor's (which count from 1), so
# an agent never takes one for a retry of a supervisor's command (fleetctl/onboard/agent.py, _done_seqs)
DIRECT_SEQ_BASE = 1 << 48


class OperatorError(RuntimeError):
    """A request that cannot be made (no fleet, no way in): one line, exit 2."""


def control_address(fleet: str, pid: int) -> str:
    """The supervisor's control socket (abstract namespace: no file to leave behind)."""
    return f"usvfleet-control-{fleet}-{pid}"


def abstract_name(name: str) -> str:
    return "\0" + name


def parse_boats(text: str | None, count: int) -> list[int]:
    """``"1,3-4"`` → [1, 3, 4] (None or "": every boat); OperatorError for ids outside 1..count."""
    if not text:
        return list(range(1, count + 1))
    out: set[int] = set()
    try:
        for part in text.split(","):
            a, _, b = part.strip().partition("-")
            lo, hi = int(a), int(b or a)
            out.update(range(lo, hi + 1))
    except ValueError:
        raise OperatorError(f"--boats: {text!r} is not a list of boat ids (1,3-4)") from None
    bad = sorted(v for v in out if not 1 <= v <= count)
    if bad:
        raise OperatorError(f"--boats: no boat {bad[0]} in a fleet of {count}")
    return sorted(out)


def action_mode(action: str) -> int | None:
    """The Rover mode an abort action leaves a boat in (None: disarm, any mode)."""
    return MODE_OF.get(action)


# ------------------------------------------------------------------------------------------
# the supervisor's side
# ------------------------------------------------------------------------------------------
@dataclass
class AbortState:
    """An abort in progress: what, to whom, since when; per boat its ack and when it reported the mode."""

    action: str
    boats: list[int]
    source: str
    t_s: float  # mission time of the abort [emulated s]
    wall_s: float
    acks: dict[int, Ack | None] = field(default_factory=dict)
    ack_t_s: dict[int, float] = field(default_factory=dict)  # mission time of each ack [emulated s]
    reported_t_s: dict[int, float] = field(default_factory=dict)  # first telemetry in the mode [emulated s]

    def to_dict(self) -> dict[str, Any]:
        return {
            "action": self.action, "boats": self.boats, "source": self.source, "t_s": round(self.t_s, 2),
            "acks": {str(v): (None if a is None else {"ok": a.ok, "detail": a.detail}) for v, a in sorted(self.acks.items())},
            "ack_after_s": {str(v): round(t - self.t_s, 3) for v, t in sorted(self.ack_t_s.items())},
            "reported_after_s": {str(v): round(t - self.t_s, 3) for v, t in sorted(self.reported_t_s.items())},
        }


class Operator:
    """The supervisor's operator desk: the control socket, the console, and what they ask.

    Requests are queued by their threads and done by the supervisor's flying loop
    (:meth:`poll`), which alone sends commands. :meth:`poll` also turns the agents' telemetry
    into events: ``yielded``, ``fell_behind``, ``no_fix`` / ``fix_back``."""

    def __init__(self, sup: SupervisorView) -> None:
        self.sup = sup
        self.requests: queue.Queue[tuple[dict[str, Any], queue.Queue]] = queue.Queue()
        self.abort: AbortState | None = None
        self.address = control_address(sup.fleet, os.getpid())
        self._sock: socket.socket | None = None
        self._stop = threading.Event()
        self._detail: dict[int, str] = {}
        self._no_fix: dict[int, bool] = {}
        self.yielded: dict[int, str] = {}
        self.held: dict[int, str] = {}  # boats their agent's failsafe stopped, and why (event `held`)
        # the agent's clock at its rejoin ack: telemetry stamped before it still says "yielded"
        # (it was in flight, or the inbox's latest), and must not yield the boat again
        self._rejoined_t_s: dict[int, float] = {}
        self._closed_why = ""

    # ---- threads
    def start(self, console: bool = True) -> None:
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.bind(abstract_name(self.address))
        s.listen(4)
        s.settimeout(0.2)
        self._sock = s
        threading.Thread(target=self._serve, name="operator-socket", daemon=True).start()
        if console and sys.stdin is not None and not sys.stdin.closed:
            threading.Thread(target=self._console, name="operator-console", daemon=True).start()
            if sys.stdin.isatty():
                self.sup.log("console: type 'abort [rtl|loiter|hold|disarm] [BOATS]' (or 'a') to stop the fleet, 'rejoin N'")

    def close(self) -> None:
        self._stop.set()
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def _serve(self) -> None:
        while not self._stop.is_set() and self._sock is not None:
            try:
                conn, _ = self._sock.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            threading.Thread(target=self._answer, args=(conn,), daemon=True).start()

    def _answer(self, conn: socket.socket) -> None:
        with conn:
            conn.settimeout(REQUEST_TIMEOUT_S)
            _, uid, _ = struct.unpack("3i", conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i")))
            if uid != os.getuid():  # only the supervisor's own user may stop its fleet
                conn.sendall(json.dumps({"ok": False, "error": f"refused: uid {uid} is not this fleet's operator"}).encode() + b"\n")
                return
            try:
                req = json.loads(conn.makefile("rb").readline() or b"{}")
            except ValueError:
                req = {}
            conn.sendall(json.dumps(self.submit(req if isinstance(req, dict) else {}, source="fleetctl")).encode() + b"\n")

    def _console(self) -> None:
        """Lines typed on the supervisor's console: ``abort [ACTION] [BOATS]`` (``a``), ``rejoin N`` (``r N``)."""
        try:
            self._read_console()
        except (OSError, ValueError) as exc:  # a closed or captured stdin: the console is off, the socket stays
            self.sup.log(f"console: stdin unreadable ({exc.__class__.__name__}); use `fleetctl abort` / `fleetctl rejoin`")

    def _read_console(self) -> None:
        for line in sys.stdin:
            words = line.split()
            if not words:
                continue
            if words[0] in ("a", "abort"):
                req: dict[str, Any] = {"verb": "abort"}
                for w in words[1:]:
                    req["action" if w in ABORT_ACTIONS else "boats"] = w
            elif words[0] in ("r", "rejoin") and len(words) == 2:
                req = {"verb": "rejoin", "boat": words[1]}
            else:
                self.sup.log("console: abort [rtl|loiter|hold|disarm] [BOATS] | rejoin N")
                continue
            reply = self.submit(req, source="console")
            self.sup.log(f"console: {reply.get('error') or reply.get('summary')}")
            if self._stop.is_set():
                return

    def submit(self, req: dict[str, Any], source: str, timeout_s: float = REQUEST_TIMEOUT_S) -> dict[str, Any]:
        """Queue a request for the flying loop and wait for its answer."""
        if self._closed_why:
            return {"ok": False, "error": f"the supervisor is not flying any more: {self._closed_why}"}
        box: queue.Queue = queue.Queue(maxsize=1)
        self.requests.put(({**req, "source": source}, box))
        try:
            return box.get(timeout=timeout_s)
        except queue.Empty:
            return {"ok": False, "error": "the supervisor is not flying (no answer)"}

    # ---- the flying loop
    def poll(self) -> str | None:
        """Do the queued requests, turn telemetry into events; the abort's verdict once every
        boat reports its mode (or :data:`ABORT_RECORD_S` passed), else None."""
        while True:
            try:
                req, box = self.requests.get_nowait()
            except queue.Empty:
                break
            try:
                box.put(self._do(req))
            except OperatorError as exc:
                box.put({"ok": False, "error": str(exc)})
        self._watch()
        return self._abort_verdict()

    def refuse_pending(self, why: str) -> None:
        """The flight is over: no more requests (the socket closed: a late client is refused by
        the kernel and goes straight to the boats, or says so), and those waiting told why."""
        self._closed_why = why
        self.close()
        while True:
            try:
                _, box = self.requests.get_nowait()
            except queue.Empty:
                return
            box.put({"ok": False, "error": why})

    def _do(self, req: dict[str, Any]) -> dict[str, Any]:
        sup = self.sup
        verb = req.get("verb")
        if verb == "abort":
            action = str(req.get("action") or sup.mission.failsafe.action)
            if action not in ABORT_ACTIONS:
                raise OperatorError(f"--action: {action!r}, not one of {', '.join(ABORT_ACTIONS)}")
            boats = req.get("boats")
            vids = parse_boats(",".join(map(str, boats)) if isinstance(boats, list) else boats, sup.mission.count)
            return self._abort(action, vids, str(req.get("source", "?")))
        if verb == "rejoin":
            try:
                vid = int(req.get("boat"))  # type: ignore[arg-type]
            except (TypeError, ValueError):
                raise OperatorError("rejoin needs --boat N") from None
            parse_boats(str(vid), sup.mission.count)
            a = sup.send([vid], "rejoin", timeout_wall_s=3.0).get(vid)
            ok = a is not None and a.ok
            detail = "no answer" if a is None else a.detail
            sup.event("rejoin" if ok else "rejoin_refused", vid, f"by the operator ({req.get('source')}): {detail}")
            if ok:
                assert a is not None
                self.yielded.pop(vid, None)
                self._detail[vid] = ""
                self._rejoined_t_s[vid] = a.t_s if a.t_s is not None else sup.mission_time()
            return {"ok": ok, "summary": f"boat {vid}: {'rejoined' if ok else 'refused'}: {detail}"}
        raise OperatorError(f"unknown request {verb!r}")

    def _abort(self, action: str, vids: list[int], source: str) -> dict[str, Any]:
        sup = self.sup
        now = sup.mission_time()
        st = self.abort
        if st is None:
            st = self.abort = AbortState(action, vids, source, now, time.time())
        else:  # a second abort (say rtl after hold): the boats and the action of the latest
            st.action, st.boats, st.t_s, st.wall_s = action, sorted(set(st.boats) | set(vids)), now, time.time()
            st.reported_t_s.clear()
        sup.event("abort", detail=f"{action} by the operator ({source}), boat(s) {','.join(map(str, vids))}")
        acks = sup.send(vids, "abort", action=action, timeout_wall_s=5.0, on_ack=lambda v: st.ack_t_s.setdefault(v, sup.mission_time()))
        st.acks.update(acks)
        lines = [f"boat {v}: {'no answer' if a is None else ('' if a.ok else 'refused: ') + a.detail}" for v, a in sorted(acks.items())]
        sup.event("abort_acked", detail="; ".join(lines))
        return {"ok": all(a is not None and a.ok for a in acks.values()), "summary": "; ".join(lines), "acks": {
            str(v): None if a is None else {"ok": a.ok, "detail": a.detail} for v, a in acks.items()}}

    def _abort_verdict(self) -> str | None:
        st = self.abort
        if st is None:
            return None
        want = action_mode(st.action)
        with self.sup.inbox.lock:
            latest = dict(self.sup.inbox.latest)
        pending = []
        for v in st.boats:
            a = st.acks.get(v)
            if a is None or not a.ok:
                continue  # it said why (or nothing): not waited for
            t = latest.get(v)
            in_mode = t is not None and (not t.armed if want is None else t.mode == want)
            if in_mode and t is not None and t.t_s >= (self.sup.t0_s or 0.0) + st.t_s:
                st.reported_t_s.setdefault(v, t.t_s - (self.sup.t0_s or 0.0))
            if v not in st.reported_t_s:
                pending.append(v)
        since_s = self.sup.mission_time() - st.t_s  # fleet time: the step's in lockstep, not the wall's
        late = since_s > ABORT_RECORD_S
        if pending and not late:
            return None
        if st.source == ADOPTED_SOURCE and since_s < ADOPT_GRACE_S:
            # an abort sent around us reaches every boat at once, but their telemetry saying so
            # comes a tick or two apart: the first one seen is not the whole abort (a 3-boat
            # `--direct` abort was recorded as boat 2's alone and the flight ended)
            return None
        what = "disarmed" if want is None else mode_name(want)
        refused = [v for v in st.boats if (a := st.acks.get(v)) is None or not a.ok]
        tail = (f"; boat(s) {pending} not reported {what} within {ABORT_RECORD_S:g} s" if pending else "") + (
            f"; boat(s) {refused} did not take it" if refused else "")
        self.sup.event("abort_done", detail=f"{len(st.reported_t_s)} boat(s) {what}{tail}")
        return f"aborted by the operator ({st.source}): {st.action} at t = {st.t_s:.1f} s, boat(s) {','.join(map(str, st.boats))}{tail}"

    def _watch(self) -> None:
        """Events from what the agents report: yielded (with their "<mode>, <who>"), fell_behind, held (its
        failsafe, and why), no_fix."""
        with self.sup.inbox.lock:
            latest = dict(self.sup.inbox.latest)
        for v, t in latest.items():
            if t.t_s <= self._rejoined_t_s.get(v, -math.inf):
                continue  # from before the boat's rejoin
            if t.phase == "aborted" and (self.abort is None or v not in self.abort.boats):
                self._adopt(v, t)
            if t.detail != self._detail.get(v, ""):
                self._detail[v] = t.detail
                if t.phase == "yielded" and t.detail:
                    self.yielded[v] = t.detail
                    self.sup.event("yielded", v, t.detail)
                elif t.detail.startswith("fell behind"):
                    self.sup.event("fell_behind", v, t.detail.removeprefix("fell behind: "))
                elif held_by_failsafe(t.phase, t.detail):
                    self.held[v] = t.detail  # its agent's failsafe: "supervisor lost: LOITER", "area breach: HOLD"
                    self.sup.event("held", v, t.detail)
            if t.no_fix != self._no_fix.get(v, False):
                self._no_fix[v] = t.no_fix
                self.sup.event("no_fix" if t.no_fix else "fix_back", v,
                               "publishing its last fix and a growing uncertainty" if t.no_fix else "")

    def _adopt(self, vid: int, t: Any) -> None:
        """A boat aborted by a command that did not come through this supervisor (`fleetctl abort
        --direct`, another tool with the fleet key): recorded and waited for as its own abort."""
        action = t.detail.rsplit(": ", 1)[-1] if t.detail.startswith("aborted") else "hold"
        action = action if action in ABORT_ACTIONS else "hold"
        now = self.sup.mission_time()
        if self.abort is None:
            self.abort = AbortState(action, [vid], ADOPTED_SOURCE, now, time.time())
        else:
            self.abort.boats = sorted(set(self.abort.boats) | {vid})
        self.abort.acks[vid] = Ack(seq=0, verb="abort", ok=True, detail=f"seen in its telemetry: {t.detail}")
        self.sup.event("abort", vid, f"{action}, not through this supervisor: {t.detail}")

    def summary(self) -> dict[str, Any]:
        return {"abort": None if self.abort is None else self.abort.to_dict(), "yielded": {str(v): d for v, d in sorted(self.yielded.items())},
                "held": {str(v): d for v, d in sorted(self.held.items())}}


def out_of_formation(t: Any) -> bool:
    """A boat's telemetry says it is not flying the formation (yielded, aborted, behind, no fix)."""
    return t.phase in ("yielded", "aborted") or bool(t.detail) or bool(t.no_fix)


__all__ = [
    "ABORT_RECORD_S",
    "ADOPT_GRACE_S",
    "ADOPTED_SOURCE",
    "DIRECT_SEQ_BASE",
    "REQUEST_TIMEOUT_S",
    "AbortState",
    "Operator",
    "OperatorError",
    "abstract_name",
    "action_mode",
    "control_address",
    "out_of_formation",
    "parse_boats",
]
