"""The supervisor ↔ agent protocol over Zenoh (beside comms' boat-to-boat state messages).

The mission supervisor never talks MAVLink to a boat: each autopilot has one MAVLink peer, its
agent (docs/agent.md). The supervisor commands agents and listens to them on these key expressions:

- ``usvfleet/<fleet>/cmd/<id>`` — supervisor → agent: ``{"seq", "verb", "t_s", ...}``; verbs
  ``arm`` (GUIDED + arm, ACKs checked), ``go`` (start guidance; carries ``t0_s``, the fleet
  clock's mission start), ``hold`` (HOLD, setpoints stop), ``disarm``, ``quit``; ``abort`` (carries ``action``:
  ``rtl``, ``loiter``, ``hold`` or ``disarm``: the operator's stop, never taken back by the
  agent), ``rejoin`` (an operator's word that a boat its agent yielded may fly the formation
  again: refused while the boat is disarmed or in a mode its pilot chose; docs/agent.md);
- ``usvfleet/<fleet>/supervisor/heartbeat/<id>`` — supervisor → agent, at least 4× per
  ``failsafe.supervisor_timeout_s``: ``{"seq", "t_s"}`` sealed with boat id's command key
  (:class:`Heartbeat`). The dead-man (fleetctl/onboard/deadman.py): an agent counts its supervisor
  present only while its last *verified* heartbeat is fresh, and puts its boat in
  ``failsafe.action`` after ``supervisor_timeout_s`` without one;
- ``usvfleet/<fleet>/supervisor/alive`` — the supervisor's liveliness token, held while it
  runs: its loss ends the supervisor's presence at once, its presence never stands for one (any
  session may declare the same key);
- ``usvfleet/<fleet>/ack/<id>`` — agent → supervisor: ``{"seq", "verb", "ok", "detail", "t_s"}``;
- ``usvfleet/<fleet>/telemetry/<id>`` — agent → supervisor, at the guidance rate: what the agent
  sees and commands (:class:`Telemetry`), the source of the run folder's recordings;
- ``usvfleet/<fleet>/telemetry/group/<first>-<last>`` — a process holding the agents of boats
  first..last: a JSON list of their telemetry, one message per round of ticks instead of one
  per boat (at 64 boats the per-message cost of 640 telemetry messages a second was ≈ a tenth
  of a core between the agents and the supervisor).

Payloads are small JSON objects: commands are rare and telemetry is for people and recorders,
so readability beats bytes here (the 10 Hz boat-to-boat state stays binary, comms/payload.py).
Every decoder validates and returns None for anything malformed: a stranger's garbage is
counted by the caller, never a crash.

Commands, acks, heartbeats and telemetry are authenticated (:class:`ProtocolAuth`, docs/security.md "Supervisor
commands"): each one sealed with a MAC (comms.auth.MessageAuthenticator) bound to the fleet,
the boat and the direction, over a body holding ``seq`` and the sender's fleet clock ``t_s`` at
that very send (a re-send is sealed afresh). An agent refuses, and counts, a command without a
valid tag, outside the time window or not newer than the last one it took; the supervisor
refuses acks the same way. ``t_s`` is the fleet clock (comms.link.EmulatedClock) both sides share.
"""

from __future__ import annotations

import json
import math
import threading
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from comms.auth import (
    ACK_DOMAIN,
    COMMAND_DOMAIN,
    DEFAULT_WINDOW_S,
    HEARTBEAT_DOMAIN,
    KEY_BYTES,
    REJECT_REASONS,
    TELEMETRY_DOMAIN,
    Keyring,
    KeySource,
    MessageAuthenticator,
)
from comms.link import KEY_ROOT

VERBS = ("arm", "go", "hold", "disarm", "quit", "abort", "rejoin")
ABORT_ACTIONS = ("rtl", "loiter", "hold", "disarm")
# what a side refuses a command or an ack for: comms.auth's reasons, and a body that is not one
PROTOCOL_REJECT_REASONS = REJECT_REASONS + ("malformed", "unknown_key")
MAX_GROUP_ITEMS = 256  # boats in one group telemetry message (a process holds a few dozen at most)
# yielded: the pilot or the autopilot took the boat (docs/agent.md); aborted: the operator's abort
PHASES = ("connecting", "ready", "arming", "armed", "flying", "holding", "disarmed", "lost_autopilot", "yielded", "aborted")


def held_by_failsafe(phase: str, detail: str) -> bool:
    """A boat its own agent's failsafe stopped (the dead-man, an area breach): holding or disarmed
    with the failsafe's reason in ``detail`` ("supervisor lost: LOITER"). The end of a mission
    holds boats with no reason (docs/agent.md, "Who commands a boat")."""
    return phase in ("holding", "disarmed") and bool(detail)


def cmd_key(fleet: str, vehicle_id: int | str) -> str:
    return f"{KEY_ROOT}/{fleet}/cmd/{vehicle_id}"


def supervisor_key(fleet: str) -> str:
    """The supervisor's liveliness token: agents that lose it go to HOLD (docs/agent.md, "Dead-man")."""
    return f"{KEY_ROOT}/{fleet}/supervisor/alive"


def heartbeat_key(fleet: str, vehicle_id: int | str) -> str:
    """The supervisor's sealed heartbeat to boat ``vehicle_id`` (the dead-man's evidence)."""
    return f"{KEY_ROOT}/{fleet}/supervisor/heartbeat/{vehicle_id}"


def ack_key(fleet: str, vehicle_id: int | str) -> str:
    return f"{KEY_ROOT}/{fleet}/ack/{vehicle_id}"


def telemetry_key(fleet: str, vehicle_id: int | str) -> str:
    return f"{KEY_ROOT}/{fleet}/telemetry/{vehicle_id}"


def telemetry_group_key(fleet: str, first: int | str, last: int | str | None = None) -> str:
    """The group telemetry key of boats first..last (``"*"`` as first: subscribe to all)."""
    return f"{KEY_ROOT}/{fleet}/telemetry/group/{first}" + ("" if last is None else f"-{last}")


def group_range(key: str) -> tuple[int, int] | None:
    """(first, last) from a group telemetry key, or None."""
    try:
        first, last = (int(v) for v in str(key).rsplit("/", 1)[-1].split("-"))
    except ValueError:
        return None
    return (first, last) if first <= last else None


def key_id(key: str) -> int | None:
    """The boat id at the end of a key expression, or None."""
    try:
        return int(str(key).rsplit("/", 1)[-1])
    except ValueError:
        return None


@dataclass(frozen=True)
class Command:
    seq: int
    verb: str
    t0_s: float | None = None  # "go": mission start on the fleet clock [emulated s]
    t_s: float | None = None  # the supervisor's fleet clock at this send [emulated s] (freshness)
    action: str | None = None  # "abort": one of ABORT_ACTIONS; "hold": the mode (hold, loiter, rtl; None: hold)

    def encode(self) -> bytes:
        return json.dumps(asdict(self)).encode()

    @staticmethod
    def decode(buf: bytes) -> Command | None:
        d = _json(buf)
        if d is None or d.get("verb") not in VERBS or not _int(d.get("seq")):
            return None
        t0, t, action = d.get("t0_s"), d.get("t_s"), d.get("action")
        if (t0 is not None and not _finite(t0)) or (t is not None and not _finite(t)):
            return None
        if d["verb"] == "abort" and action not in ABORT_ACTIONS:
            return None
        if d["verb"] == "hold" and action not in (None, "hold", "loiter", "rtl"):  # the end of a mission: failsafe.end_action
            return None
        if d["verb"] not in ("abort", "hold") and action is not None:
            return None
        return Command(seq=d["seq"], verb=d["verb"], t0_s=t0, t_s=t, action=action)


@dataclass(frozen=True)
class Ack:
    seq: int
    verb: str
    ok: bool
    detail: str = ""
    t_s: float | None = None  # the agent's fleet clock at this send [emulated s] (freshness)

    def encode(self) -> bytes:
        return json.dumps(asdict(self)).encode()

    @staticmethod
    def decode(buf: bytes) -> Ack | None:
        d = _json(buf)
        if d is None or not _int(d.get("seq")) or not isinstance(d.get("ok"), bool):
            return None
        t = d.get("t_s")
        if t is not None and not _finite(t):
            return None
        return Ack(seq=d["seq"], verb=str(d.get("verb", "")), ok=d["ok"], detail=str(d.get("detail", ""))[:500], t_s=t)


@dataclass(frozen=True)
class Heartbeat:
    """The supervisor's "I am here" to one boat: its own sequence and its fleet clock at the send."""

    seq: int
    t_s: float

    def encode(self) -> bytes:
        return json.dumps(asdict(self)).encode()

    @staticmethod
    def decode(buf: bytes) -> Heartbeat | None:
        d = _json(buf)
        if d is None or not _int(d.get("seq")) or not _finite(d.get("t_s")):
            return None
        return Heartbeat(seq=d["seq"], t_s=float(d["t_s"]))


class ProtocolAuth:
    """One side's MAC of the supervisor protocol: seals what it sends, opens (checks, decodes,
    counts) what it receives. ``key`` None: an unauthenticated fleet, everything taken as it
    comes; a key (bytes) or a :class:`comms.auth.Keyring` seals and opens every boat's messages
    (an agent: its own; a fleet key); a mapping boat → keyring is the supervisor's, which holds
    every boat's. ``rejected``: per reason (:data:`PROTOCOL_REJECT_REASONS`), the commands or acks this
    side refused; ``heartbeats_rejected`` and ``telemetry_rejected`` the same for those."""

    def __init__(self, key: bytes | KeySource | None, fleet: str, window_s: float = DEFAULT_WINDOW_S) -> None:
        if isinstance(key, (bytes, bytearray)):
            if len(key) != KEY_BYTES:
                raise ValueError(f"fleet key must be {KEY_BYTES} bytes, got {len(key)}")
            key = Keyring.of(bytes(key))
        self.commands = MessageAuthenticator(key, fleet, COMMAND_DOMAIN, window_s)
        self.acks = MessageAuthenticator(key, fleet, ACK_DOMAIN, window_s)
        self.heartbeats = MessageAuthenticator(key, fleet, HEARTBEAT_DOMAIN, window_s)
        self.telemetry = MessageAuthenticator(key, fleet, TELEMETRY_DOMAIN, window_s)
        self.rejected = dict.fromkeys(PROTOCOL_REJECT_REASONS, 0)
        self.heartbeats_rejected = dict.fromkeys(PROTOCOL_REJECT_REASONS, 0)
        self.telemetry_rejected = dict.fromkeys(PROTOCOL_REJECT_REASONS, 0)
        self._lock = threading.Lock()  # Zenoh callbacks may run on several threads

    def seal_command(self, vehicle_id: int, c: Command) -> bytes:
        return self.commands.seal(vehicle_id, c.encode())

    def seal_ack(self, vehicle_id: int, a: Ack) -> bytes:
        return self.acks.seal(vehicle_id, a.encode())

    def open_command(self, vehicle_id: int, buf: bytes, now_s: float) -> tuple[Command | None, str | None]:
        """``(command, None)``, or ``(None, reason)`` counted in :attr:`rejected`."""
        return self._open(self.commands, Command.decode, vehicle_id, buf, now_s)

    def open_ack(self, vehicle_id: int, buf: bytes, now_s: float) -> tuple[Ack | None, str | None]:
        return self._open(self.acks, Ack.decode, vehicle_id, buf, now_s)

    def seal_telemetry(self, vehicle_id: int, t: Telemetry) -> bytes:
        return self.telemetry.seal(vehicle_id, t.encode())

    def open_telemetry(self, vehicle_id: int, buf: bytes, now_s: float) -> tuple[Telemetry | None, str | None]:
        """As :meth:`open_command`, counted in :attr:`telemetry_rejected`; a body that speaks for
        another boat than the one of its key expression (which its tag binds) is ``malformed``."""
        return self._open(self.telemetry, _telemetry_of(vehicle_id), vehicle_id, buf, now_s, self.telemetry_rejected)

    def seal_heartbeat(self, vehicle_id: int, h: Heartbeat) -> bytes:
        return self.heartbeats.seal(vehicle_id, h.encode())

    def open_heartbeat(self, vehicle_id: int, buf: bytes, now_s: float) -> tuple[Heartbeat | None, str | None]:
        """As :meth:`open_command`, counted in :attr:`heartbeats_rejected`."""
        return self._open(self.heartbeats, Heartbeat.decode, vehicle_id, buf, now_s, self.heartbeats_rejected)

    def _open(self, auth: MessageAuthenticator, decode: Any, vehicle_id: int, buf: bytes, now_s: float,
              counts: dict[str, int] | None = None) -> tuple[Any, str | None]:
        body, why = auth.verify(vehicle_id, buf)  # the MAC before parsing a stranger's JSON
        msg = decode(body) if why is None else None
        if why is None and msg is None:
            why = "malformed"
        with self._lock:
            if why is None:
                assert msg is not None  # opened: a message, or a reason why not
                why = auth.fresh(vehicle_id, msg.seq, msg.t_s, now_s)
            if why is not None:
                (self.rejected if counts is None else counts)[why] += 1
                return None, why
        return msg, None


@dataclass(frozen=True)
class Telemetry:
    """One agent's view at one guidance tick. Times on the fleet clock (emulated)."""

    vehicle_id: int
    t_s: float
    phase: str
    x_m: float = math.nan
    y_m: float = math.nan
    vn_mps: float = math.nan
    ve_mps: float = math.nan
    heading_rad: float = math.nan
    speed_ref_mps: float = math.nan
    heading_ref_rad: float = math.nan
    s_m: float = math.nan
    s_dot_mps: float = 0.0
    heard: tuple[int, ...] = ()  # fresh neighbours used this tick (the communication graph)
    armed: bool = False
    mode: int = -1  # the autopilot's custom_mode (Rover numbers) in its last HEARTBEAT
    setpoints_sent: int = 0
    autopilot_age_s: float = math.inf  # how old the newest autopilot position is [emulated s]
    link: dict[str, Any] = field(default_factory=dict)  # FleetLink.stats_dict(), every few seconds
    # why the boat is out of the formation (yielded: "<mode>, <who>"; aborted; fell behind), "" if not
    detail: str = ""
    no_fix: bool = False  # its autopilot has no usable position (x, y: the last good fix)
    seq: int = 0  # the agent's count of its telemetry messages (with t_s: the replay guard's order)

    def to_dict(self) -> dict[str, Any]:
        # shallow (not dataclasses.asdict, which deep-copies the link statistics every tick)
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}

    def encode(self) -> bytes:
        return json.dumps(self.to_dict()).encode()

    @staticmethod
    def decode(buf: bytes) -> Telemetry | None:
        return Telemetry.from_dict(_json(buf))

    @staticmethod
    def encode_group(items: Sequence[Telemetry | tuple[int, bytes]]) -> bytes:
        """Several boats' telemetry in one message: per item its boat id (2 bytes, big-endian),
        its length (4 bytes) and the item as it would be sent alone (``(boat, sealed bytes)``, or
        a bare :class:`Telemetry`): a receiver checks each item's MAC before it parses anything."""
        out = bytearray()
        for t in items:
            vid, b = (t.vehicle_id, t.encode()) if isinstance(t, Telemetry) else (t[0], bytes(t[1]))
            out += int(vid).to_bytes(2, "big") + len(b).to_bytes(4, "big") + b
        return bytes(out)

    @staticmethod
    def decode_group(buf: bytes) -> list[tuple[int, bytes]] | None:
        """The ``(boat, item)`` pairs of :meth:`encode_group`, each to be opened on its own; None
        when the framing does not add up, or holds more than :data:`MAX_GROUP_ITEMS` items."""
        buf, i = bytes(buf), 0
        items: list[tuple[int, bytes]] = []
        while i < len(buf):
            if i + 6 > len(buf) or len(items) >= MAX_GROUP_ITEMS:
                return None
            vid, n = int.from_bytes(buf[i : i + 2], "big"), int.from_bytes(buf[i + 2 : i + 6], "big")
            if i + 6 + n > len(buf):
                return None
            items.append((vid, buf[i + 6 : i + 6 + n]))
            i += 6 + n
        return items

    @staticmethod
    def from_dict(d: Any) -> Telemetry | None:
        if not isinstance(d, dict):
            return None
        try:
            num = {k: (math.nan if d.get(k) is None else float(d[k])) for k in (
                "x_m", "y_m", "vn_mps", "ve_mps", "heading_rad", "speed_ref_mps", "heading_ref_rad", "s_m")}
            return Telemetry(
                vehicle_id=int(d["vehicle_id"]),
                t_s=float(d["t_s"]),
                phase=str(d["phase"]),
                s_dot_mps=float(d.get("s_dot_mps") or 0.0),
                heard=tuple(int(v) for v in d.get("heard", ())),
                armed=bool(d.get("armed", False)),
                mode=int(d.get("mode", -1)),
                setpoints_sent=int(d.get("setpoints_sent", 0)),
                autopilot_age_s=math.inf if d.get("autopilot_age_s") is None else float(d["autopilot_age_s"]),
                link=d["link"] if isinstance(d.get("link"), dict) else {},
                detail=str(d.get("detail") or "")[:200],
                no_fix=bool(d.get("no_fix", False)),
                seq=int(d.get("seq") or 0),
                **num,
            )
        except (KeyError, TypeError, ValueError):
            return None


def _telemetry_of(vehicle_id: int) -> Any:
    """A decoder of boat ``vehicle_id``'s telemetry: another boat's body is malformed here."""
    def decode(buf: bytes) -> Telemetry | None:
        t = Telemetry.decode(buf)
        return t if t is not None and t.vehicle_id == vehicle_id else None
    return decode


def _json(buf: bytes) -> dict | None:
    try:
        d = json.loads(bytes(buf).decode())
    except (UnicodeDecodeError, ValueError):
        return None
    return d if isinstance(d, dict) else None


def _int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and 0 <= v < 2**63


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
