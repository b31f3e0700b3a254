"""Authenticated fleet states: a MAC in the payload trailer, and a replay / freshness guard.

A boat that holds the fleet key appends to every state message (docs/network.md, "Payload")

    68  16 bytes  tag = HMAC-SHA256(key, DOMAIN ‖ fleet ‖ 0x00 ‖ block)[:16]

where ``block`` is the 68-byte state block (it carries the sender id, its sequence number and
the sample time ``t_s``, so all three are authenticated). The fleet name is bound into the MAC so
a state recorded in one fleet cannot be replayed into another fleet that shares the key; the
domain string keeps these tags apart from any other use of the same key.

Receivers (:class:`StateAuthenticator`) drop, and count under a reason:

- ``unauthenticated``: no trailer, or one of the wrong length;
- ``bad_mac``: the tag does not match (a stranger without the key, or a corrupted message);
- ``time_window``: ``t_s`` further than ``window_s`` (emulated) from the receiver's clock, in
  either direction: a replay of an old recording, or a sender whose clock is wrong;
- ``replayed``: not newer than the last authenticated state of that sender. Newer means a later
  ``t_s``, or the same ``t_s`` with a higher sequence number. A restarted agent counts its
  sequence from 0 again, but its ``t_s`` is later, so it is accepted; a recorded message of the
  current run has an earlier ``t_s`` (or the same one and the same sequence) and is refused.

Only a message that passed the MAC updates the guard, so forgeries cannot poison it. Pure
functions and a small state machine: no sockets, no clocks (the caller passes ``now_s``).

The supervisor protocol's messages (fleetctl/fleet_protocol.py: commands to an agent, its acks)
are sealed the same way (:class:`MessageAuthenticator`): the wire is the message body (JSON,
which never holds a raw NUL byte) followed by ``0x00``, the 4-byte id of the key and the 16-byte tag

    tag = HMAC-SHA256(key, domain ‖ fleet ‖ 0x00 ‖ str(vehicle_id) ‖ 0x00 ‖ kid ‖ body)[:16]

where the key is the boat's own (:class:`Keyring`: per boat, with a previous id accepted through a
rotation's window; a boat holds only its own, the supervisor every boat's)

with one domain per kind of message (:data:`COMMAND_DOMAIN`, :data:`ACK_DOMAIN`, the supervisor's
heartbeat :data:`HEARTBEAT_DOMAIN`, an agent's :data:`TELEMETRY_DOMAIN`): an ack cannot be
passed off as a command, a command to boat 1 cannot be replayed to boat 2 (the boat id is the
one of the key expression, bound in), nor one fleet's into another's. The body carries the
sender's ``seq`` and its clock ``t_s`` at that send, checked by the same :class:`ReplayGuard`.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from .payload import BASE_SIZE

__all__ = [
    "ACK_DOMAIN",
    "COMMAND_DOMAIN",
    "DOMAIN",
    "HEARTBEAT_DOMAIN",
    "KEY_BYTES",
    "KID_BYTES",
    "KeyEntry",
    "Keyring",
    "KeySource",
    "MessageAuthenticator",
    "REJECT_REASONS",
    "TAG_BYTES",
    "DEFAULT_WINDOW_S",
    "ReplayGuard",
    "StateAuthenticator",
    "TELEMETRY_DOMAIN",
    "key_id",
    "message_tag",
    "split_sealed",
    "state_tag",
]

DOMAIN = b"usvfleet-state-v1\x00"
KEY_BYTES = 32  # the fleet key: 32 random bytes (HMAC-SHA256 wants at least its 32-byte output)
TAG_BYTES = 16  # 128-bit truncated tag (NIST SP 800-107: truncation to >= 64 bits is fine)
KID_BYTES = 4  # a protocol message's key id (before its tag): which of the boat's keys sealed it
DEFAULT_WINDOW_S = 5.0  # emulated seconds; several times stale_after_s, far below a replay's age
REJECT_REASONS = ("unauthenticated", "bad_mac", "time_window", "replayed")
COMMAND_DOMAIN = b"usvfleet-command-v1\x00"
ACK_DOMAIN = b"usvfleet-ack-v1\x00"
HEARTBEAT_DOMAIN = b"usvfleet-heartbeat-v1\x00"  # supervisor → agent: the dead-man's "I am here"
TELEMETRY_DOMAIN = b"usvfleet-telemetry-v1\x00"  # agent → supervisor: what it sees and commands
_SEAL = b"\x00"  # between a sealed message's body and its tag


def state_tag(key: bytes, fleet: str, block: bytes) -> bytes:
    """The :data:`TAG_BYTES`-byte tag of a 68-byte state ``block`` in ``fleet``."""
    return hmac.digest(key, DOMAIN + fleet.encode() + b"\x00" + block, "sha256")[:TAG_BYTES]  # one-shot: the C fast path


@dataclass
class ReplayGuard:
    """Per sender, the (t_s, seq) of its last authenticated state; decides what is new.

    ``window_s``: largest |t_s − now_s| accepted [emulated s].
    """

    window_s: float = DEFAULT_WINDOW_S

    def __post_init__(self) -> None:
        if not self.window_s > 0:
            raise ValueError(f"window_s must be > 0, got {self.window_s}")
        self._last: dict[int, tuple[float, int]] = {}

    def check(self, sender: int, seq: int, t_s: float, now_s: float) -> str | None:
        """None if the state is fresh and new (and remember it), else the reason to drop it."""
        if abs(t_s - now_s) > self.window_s:
            return "time_window"
        last = self._last.get(sender)
        if last is not None and (t_s, seq) <= last:
            return "replayed"
        self._last[sender] = (t_s, seq)
        return None


class StateAuthenticator:
    """Signs outgoing state blocks and checks incoming ones for one fleet. Not thread-safe on
    its own: the receive side runs under the link's lock."""

    def __init__(self, key: bytes, fleet: str, window_s: float = DEFAULT_WINDOW_S) -> None:
        if len(key) != KEY_BYTES:
            raise ValueError(f"fleet key must be {KEY_BYTES} bytes, got {len(key)}")
        self._key = bytes(key)
        self.fleet = fleet
        self.guard = ReplayGuard(window_s)

    def trailer(self, block: bytes) -> bytes:
        """The trailer to append to ``block`` (the encoded 68-byte state)."""
        return state_tag(self._key, self.fleet, block[:BASE_SIZE])

    def verify(self, block: bytes, trailer: bytes) -> str | None:
        """None if ``trailer`` is the right tag for ``block``, else ``unauthenticated`` / ``bad_mac``."""
        if len(trailer) != TAG_BYTES:
            return "unauthenticated"
        if not hmac.compare_digest(trailer, state_tag(self._key, self.fleet, block[:BASE_SIZE])):
            return "bad_mac"
        return None

    def check(self, buf: bytes, sender: int, seq: int, t_s: float, now_s: float) -> str | None:
        """MAC first (forgeries never reach the guard), then freshness and order."""
        return self.verify(buf[:BASE_SIZE], buf[BASE_SIZE:]) or self.guard.check(sender, seq, t_s, now_s)


def message_tag(key: bytes, domain: bytes, fleet: str, vehicle_id: int, body: bytes, kid: bytes = b"") -> bytes:
    """The :data:`TAG_BYTES`-byte tag of a supervisor-protocol ``body`` to or from boat ``vehicle_id``,
    under the key whose id is ``kid`` (bound in: a tag cannot be moved to another key's id)."""
    return hmac.digest(key, domain + fleet.encode() + b"\x00" + str(int(vehicle_id)).encode() + b"\x00" + kid + body, "sha256")[:TAG_BYTES]


def split_sealed(buf: bytes) -> tuple[bytes, bytes | None]:
    """``(body, tag)`` of a sealed message (the tag: key id and MAC); ``(buf, None)`` for a bare
    body (no ``0x00``)."""
    i = buf.find(_SEAL)
    return (buf, None) if i < 0 else (buf[:i], buf[i + 1 :])


def key_id(key: bytes) -> bytes:
    """A lone key's :data:`KID_BYTES`-byte id: a fingerprint (SHA-256 under a domain string; it
    says which key, never the key)."""
    return hashlib.sha256(b"usvfleet-key-id-v1\x00" + key).digest()[:KID_BYTES]


@dataclass(frozen=True)
class KeyEntry:
    """One key of a :class:`Keyring`: its id, the key, from when it seals and until when it is
    accepted (Unix s, wall clock: rotations are scheduled in real time on every computer)."""

    kid: bytes
    key: bytes
    seals_from: float = -math.inf
    accepted_until: float = math.inf


class Keyring:
    """One boat's keys of the supervisor protocol, by id: what seals now and what is accepted now.

    A rotation (fleetctl.keys.rotate_keyrings) adds the next key, sealing from a moment ahead (so
    that every computer has read it by then) and gives the current one an end a window after that:
    through the window both ids open, after it the old one is refused (``unknown_key``).
    Subclasses reload themselves (fleetctl.keys.KeyringFile): readers call :meth:`entries`."""

    def __init__(self, entries: list[KeyEntry]) -> None:
        for e in entries:
            if len(e.key) != KEY_BYTES or len(e.kid) != KID_BYTES:
                raise ValueError(f"a key is {KEY_BYTES} bytes and its id {KID_BYTES}")
        if len({e.kid for e in entries}) != len(entries):
            raise ValueError("two keys with one id")
        self._entries = list(entries)

    @staticmethod
    def of(key: bytes) -> Keyring:
        """A lone key (a fleet key, a run's key): its fingerprint as its id, for ever."""
        return Keyring([KeyEntry(key_id(bytes(key)), bytes(key))])

    def entries(self) -> list[KeyEntry]:
        return self._entries

    def sealing(self, now: float) -> KeyEntry | None:
        """The key to seal with at Unix time ``now``: the latest to start sealing, among those
        started and not ended."""
        live = [e for e in self.entries() if e.seals_from <= now < e.accepted_until]
        return max(live, key=lambda e: e.seals_from) if live else None

    def lookup(self, kid: bytes, now: float) -> bytes | None:
        """The key of id ``kid`` if it is accepted at ``now`` (a next key: already; an old one:
        until its end)."""
        for e in self.entries():
            if e.kid == kid and now < e.accepted_until:
                return e.key
        return None


KeySource = Keyring | Mapping[int, Keyring]  # one keyring for every boat, or a keyring per boat (the supervisor's)


class MessageAuthenticator:
    """Seals and checks one kind of message of the supervisor protocol (``domain``) in one fleet.

    The wire: ``body ‖ 0x00 ‖ kid ‖ tag`` (:data:`KID_BYTES` + :data:`TAG_BYTES`), ``tag`` =
    :func:`message_tag` under the key of id ``kid`` of the boat's keyring. ``keys``: a
    :class:`Keyring` for every boat (an agent's own; a fleet key), or one per boat (the
    supervisor, which holds every boat's: a boat without one opens nothing, ``unknown_key``);
    None: nothing is sealed and every message is taken as it comes (an unauthenticated fleet;
    a sealed message's tag is then stripped unchecked). ``wall``: the clock of the keys' validity
    (Unix s). Thread-safe only under the caller's lock (the guard's state)."""

    def __init__(self, keys: KeySource | None, fleet: str, domain: bytes, window_s: float = DEFAULT_WINDOW_S,
                 wall: Callable[[], float] = time.time) -> None:
        self._keys = keys
        self.fleet = fleet
        self.domain = domain
        self.guard = ReplayGuard(window_s)
        self._wall = wall

    def _ring(self, vehicle_id: int) -> Keyring | None:
        if isinstance(self._keys, Keyring):
            return self._keys
        return None if self._keys is None else self._keys.get(vehicle_id)

    def seal(self, vehicle_id: int, body: bytes) -> bytes:
        """``body`` as sent: with ``0x00``, the sealing key's id and its tag appended when there is a key."""
        if self._keys is None:
            return body
        if _SEAL in body:
            raise ValueError("a sealed body may not hold a NUL byte")
        ring = self._ring(vehicle_id)
        e = None if ring is None else ring.sealing(self._wall())
        if e is None:
            raise ValueError(f"no key to seal with for boat {vehicle_id}")
        return body + _SEAL + e.kid + message_tag(e.key, self.domain, self.fleet, vehicle_id, body, e.kid)

    def verify(self, vehicle_id: int, buf: bytes) -> tuple[bytes, str | None]:
        """``(body, None)`` if ``buf`` may be read, else ``(body, reason)``: ``unauthenticated`` (no
        tag, or a wrong-length one), ``unknown_key`` (an id this boat's keyring does not accept
        now: another fleet's, a key rotated out) or ``bad_mac``. Freshness is :meth:`fresh`'s,
        once the body is parsed."""
        body, tag = split_sealed(bytes(buf))
        if self._keys is None:
            return body, None
        if tag is None or len(tag) != KID_BYTES + TAG_BYTES:
            return body, "unauthenticated"
        ring = self._ring(vehicle_id)
        kid = tag[:KID_BYTES]
        key = None if ring is None else ring.lookup(kid, self._wall())
        if key is None:
            return body, "unknown_key"
        if not hmac.compare_digest(tag[KID_BYTES:], message_tag(key, self.domain, self.fleet, vehicle_id, body, kid)):
            return body, "bad_mac"
        return body, None

    def fresh(self, vehicle_id: int, seq: int, t_s: float | None, now_s: float) -> str | None:
        """After :meth:`verify`: None if the message is new (and remember it), else
        ``time_window`` / ``replayed``. Without a key every message is fresh."""
        if self._keys is None:
            return None
        if t_s is None:
            return "time_window"
        return self.guard.check(vehicle_id, seq, t_s, now_s)
