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
which never holds a raw NUL byte) followed by ``0x00`` and the 16-byte tag

    tag = HMAC-SHA256(key, domain ‖ fleet ‖ 0x00 ‖ str(vehicle_id) ‖ 0x00 ‖ body)[:16]

with one domain per kind of message (:data:`COMMAND_DOMAIN`, :data:`ACK_DOMAIN`, the supervisor's
heartbeat :data:`HEARTBEAT_DOMAIN`, an agent's :data:`TELEMETRY_DOMAIN`): an ack cannot be
passed off as a command, a command to boat 1 cannot be replayed to boat 2 (the boat id is the
one of the key expression, bound in), nor one fleet's into another's. The body carries the
sender's ``seq`` and its clock ``t_s`` at that send, checked by the same :class:`ReplayGuard`.
"""

from __future__ import annotations

import hmac
from dataclasses import dataclass

from .payload import BASE_SIZE

__all__ = [
    "ACK_DOMAIN",
    "COMMAND_DOMAIN",
    "DOMAIN",
    "HEARTBEAT_DOMAIN",
    "KEY_BYTES",
    "MessageAuthenticator",
    "REJECT_REASONS",
    "TAG_BYTES",
    "DEFAULT_WINDOW_S",
    "ReplayGuard",
    "StateAuthenticator",
    "TELEMETRY_DOMAIN",
    "message_tag",
    "split_sealed",
    "state_tag",
]

DOMAIN = b"usvfleet-state-v1\x00"
KEY_BYTES = 32  # the fleet key: 32 random bytes (HMAC-SHA256 wants at least its 32-byte output)
TAG_BYTES = 16  # 128-bit truncated tag (NIST SP 800-107: truncation to >= 64 bits is fine)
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


def message_tag(key: bytes, domain: bytes, fleet: str, vehicle_id: int, body: bytes) -> bytes:
    """The :data:`TAG_BYTES`-byte tag of a supervisor-protocol ``body`` to or from boat ``vehicle_id``."""
    return hmac.digest(key, domain + fleet.encode() + b"\x00" + str(int(vehicle_id)).encode() + b"\x00" + body, "sha256")[:TAG_BYTES]


def split_sealed(buf: bytes) -> tuple[bytes, bytes | None]:
    """``(body, tag)`` of a sealed message; ``(buf, None)`` for a bare body (no ``0x00``)."""
    i = buf.find(_SEAL)
    return (buf, None) if i < 0 else (buf[:i], buf[i + 1 :])


class MessageAuthenticator:
    """Seals and checks one direction of the supervisor protocol (``domain``) in one fleet.

    ``key`` None: nothing is sealed and every message is taken as it comes (an unauthenticated
    fleet); a sealed message's tag is then stripped unchecked. Thread-safe only under the
    caller's lock (the guard's state)."""

    def __init__(self, key: bytes | None, fleet: str, domain: bytes, window_s: float = DEFAULT_WINDOW_S) -> None:
        if key is not None and len(key) != KEY_BYTES:
            raise ValueError(f"fleet key must be {KEY_BYTES} bytes, got {len(key)}")
        self._key = None if key is None else bytes(key)
        self.fleet = fleet
        self.domain = domain
        self.guard = ReplayGuard(window_s)

    def seal(self, vehicle_id: int, body: bytes) -> bytes:
        """``body`` as sent: with ``0x00`` and its tag appended when there is a key."""
        if self._key is None:
            return body
        if _SEAL in body:
            raise ValueError("a sealed body may not hold a NUL byte")
        return body + _SEAL + message_tag(self._key, self.domain, self.fleet, vehicle_id, body)

    def verify(self, vehicle_id: int, buf: bytes) -> tuple[bytes, str | None]:
        """``(body, None)`` if ``buf`` may be read, else ``(body, reason)``: ``unauthenticated`` (no
        tag, or a wrong-length one) or ``bad_mac``. Freshness is :meth:`fresh`'s, once the body
        is parsed."""
        body, tag = split_sealed(bytes(buf))
        if self._key is None:
            return body, None
        if tag is None or len(tag) != TAG_BYTES:
            return body, "unauthenticated"
        if not hmac.compare_digest(tag, message_tag(self._key, self.domain, self.fleet, vehicle_id, body)):
            return body, "bad_mac"
        return body, None

    def fresh(self, vehicle_id: int, seq: int, t_s: float | None, now_s: float) -> str | None:
        """After :meth:`verify`: None if the message is new (and remember it), else
        ``time_window`` / ``replayed``. Without a key every message is fresh."""
        if self._key is None:
            return None
        if t_s is None:
            return "time_window"
        return self.guard.check(vehicle_id, seq, t_s, now_s)
