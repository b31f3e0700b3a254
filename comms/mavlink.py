"""MAVLink link helpers shared by both ends of a boat's link: the emulator (``vehicle_sim``)
and the guidance agent (``fleetctl``), or any ground-station tool.

- connection strings in pymavlink form (``udpin:HOST:PORT`` listens and answers whoever talks
  to it; ``udpout:HOST:PORT`` pushes to a listener) and the default port of a boat;
- opening a MAVLink 2 connection (dialect ``ardupilotmega``) with a given source system and
  component;
- MAVLink 2 signing from a 32-byte key (hex on the command line, or a key file), with an
  ``allow_unsigned`` callback that refuses every unsigned message.

It imports neither ``fleetctl`` nor ``vehicle_sim`` (the package rule: docs/conventions.md).

Port rule: boat ``sysid`` listens on UDP ``14550 + 10·sysid + offset`` (offset 0..9), so boat 1
is on 14560, boat 2 on 14570, ...; offset 0 is the onboard computer's (agent's) endpoint, the
other offsets are free for extra endpoints of the same boat (e.g. a ground station on +1). Port
14550 itself stays free for a ground station (its conventional port).
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")  # MAVLink 2 framing; must precede the import of mavutil
# the dialect every connection here names (Rover's); without it mavutil loads its "all" dialect at
# import as well, start-up time of every process for messages no boat sends
os.environ.setdefault("MAVLINK_DIALECT", "ardupilotmega")

import errno
import hashlib
import hmac
import re
import socket
import struct
import sys
import time
import types
from collections.abc import Callable
from pathlib import Path

from pymavlink import mavutil

from missionfile.errors import BadInput

__all__ = [
    "BASE_PORT",
    "COMP_AUTOPILOT",
    "COMP_ONBOARD",
    "GCS_SYSID",
    "KEY_BYTES",
    "SigningError",
    "allow_unsigned_never",
    "boat_port",
    "default_connection",
    "free_udp_port",
    "load_key_file",
    "local_address",
    "open_connection",
    "parse_connection",
    "parse_datagram",
    "restrict_to_peer",
    "parse_key_hex",
    "enable_kernel_timestamps",
    "recv_stamped",
    "setup_signing",
    "signature_matches",
    "signing_timestamp",
]

BASE_PORT = 14550
PORT_STRIDE = 10
COMP_AUTOPILOT = 1  # MAV_COMP_ID_AUTOPILOT1
COMP_ONBOARD = 191  # MAV_COMP_ID_ONBOARD_COMPUTER: the guidance agent
# SET_POSITION_TARGET_LOCAL_NED type_mask values, for both sides (ArduPilot Rover/defines.h bit
# groups; docs/emulator.md, "Setpoints"): the one definition the agents send and the emulator decodes
MASK_VELOCITY = 3559  # vx, vy only: Rover drives forward at ‖v‖, heading atan2(vy, vx) (what the agents send)
MASK_VELOCITY_YAW = 2535  # vx, vy + yaw: a negative vx drives ASTERN (Rover's speed_dir = −1)
MASK_POSITION = 3580  # x, y only
MASK_YAW = 2559  # yaw only: heading, speed 0
GCS_SYSID = 255
KEY_BYTES = 32  # MAVLink 2 signing secret: 32 bytes (SHA-256 key)

_CONN_RE = re.compile(r"^(udpin|udpout):([^:\s]+):(\d{1,5})$")
_SIGNING_EPOCH_S = 1420070400  # 2015-01-01T00:00:00Z, the MAVLink signing time origin
_NEW_STREAM_SLACK = 6_000_000  # 60 s in 10 µs units: how far behind ours a new stream may start (pymavlink's)


class SigningError(BadInput):
    """A signing key that is not 32 bytes of hex, or an unreadable key file."""


def boat_port(sysid: int, offset: int = 0) -> int:
    """Default UDP port of boat ``sysid`` (1..254): ``14550 + 10·sysid + offset``, offset 0..9."""
    if not 1 <= sysid <= 254:
        raise ValueError(f"system id must be in 1..254, got {sysid}")
    if not 0 <= offset < PORT_STRIDE:
        raise ValueError(f"port offset must be in 0..{PORT_STRIDE - 1}, got {offset}")
    return BASE_PORT + PORT_STRIDE * sysid + offset


def default_connection(sysid: int, host: str = "127.0.0.1", offset: int = 0) -> str:
    """The emulator's listening endpoint when none is given, e.g. ``udpin:127.0.0.1:14560``."""
    return f"udpin:{host}:{boat_port(sysid, offset)}"


def parse_connection(conn: str) -> tuple[str, str, int]:
    """``'udpin:127.0.0.1:14560'`` → ``('udpin', '127.0.0.1', 14560)``; ValueError otherwise.

    Only the two UDP forms are accepted: they are what the fleet uses, and refusing the rest
    here gives one clear message instead of a pymavlink error deep inside."""
    m = _CONN_RE.match(conn.strip())
    if not m:
        raise ValueError(f"bad MAVLink connection {conn!r}: expected udpin:HOST:PORT or udpout:HOST:PORT")
    kind, host, port = m.group(1), m.group(2), int(m.group(3))
    low = 0 if kind == "udpin" else 1  # udpin:HOST:0 lets the kernel choose a free port
    if not low <= port <= 65535:
        raise ValueError(f"bad MAVLink connection {conn!r}: port must be in {low}..65535")
    return kind, host, port


def local_address(conn: mavutil.mavfile) -> tuple[str, int]:
    """The (host, port) a UDP connection is bound to (the real port of ``udpin:HOST:0``)."""
    return conn.port.getsockname()[:2]


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port the kernel says is free now (for tests and launchers; racy by nature)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def open_connection(
    conn: str, source_system: int, source_component: int, udp_timeout_s: float = 0.0
) -> mavutil.mavfile:
    """Open a MAVLink 2 (``ardupilotmega``) connection sending as (source_system, source_component).

    Raises ValueError for a bad string and OSError (errno EADDRINUSE) when a ``udpin`` port is
    taken: pymavlink binds with SO_REUSEADDR, which on Linux lets two UDP sockets share a port
    silently, so the port is probed first with a plain bind. ``udp_timeout_s`` (wall seconds,
    udpin only): stop sending to a peer silent for that long, as long as another one talks
    (0: answer every peer ever heard). The socket is non-blocking; ``robust_parsing`` makes
    garbage come back as BAD_DATA rather than as exceptions."""
    kind, host, port = parse_connection(conn)
    if kind == "udpin" and port != 0:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.bind((host, port))
    m = mavutil.mavlink_connection(
        conn,
        source_system=source_system,
        source_component=source_component,
        dialect="ardupilotmega",
        robust_parsing=True,
        udp_timeout=udp_timeout_s,
    )
    m.robust_parsing = True
    m.mav.robust_parsing = True
    return m


def restrict_to_peer(conn: mavutil.mavfile) -> None:
    """Connect a ``udpout`` socket to its destination, so the kernel delivers only datagrams
    from that address: a boat's onboard computer talks to its own autopilot, and a datagram
    from any other sender (a stray ground station, a spoofer on the LAN) never reaches it."""
    dest = getattr(conn, "destination_addr", None)
    if dest is None or getattr(conn, "udp_server", True):
        raise ValueError("restrict_to_peer needs a udpout connection")
    conn.port.connect((socket.gethostbyname(dest[0]), int(dest[1])))


# Linux's SO_TIMESTAMPNS (asm-generic/socket.h; the same on x86-64 and arm64); Python's socket
# module does not export it. The kernel stamps each datagram when it arrives, CLOCK_REALTIME in
# a struct timespec: the time a message waited in the socket's buffer is then in its age.
_SO_TIMESTAMPNS = 35


def enable_kernel_timestamps(conn: mavutil.mavfile) -> bool:
    """Ask the kernel to stamp each datagram of a UDP connection on arrival (SO_TIMESTAMPNS);
    False where it cannot (not Linux, not UDP): :func:`recv_stamped` then gives no stamp."""
    sock = getattr(conn, "port", None)
    if not sys.platform.startswith("linux") or not isinstance(sock, socket.socket) or sock.type != socket.SOCK_DGRAM:
        return False
    try:
        sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
    except OSError:
        return False
    return True


def recv_stamped(conn: mavutil.mavfile) -> tuple[bytes, float | None]:
    """One datagram of a UDP connection and the kernel's time of its arrival (Unix s; None when
    the socket was not set up by :func:`enable_kernel_timestamps`); ``b""`` when none is waiting.
    Does what pymavlink's ``mavudp.recv`` does with the sender (a ``udpin`` answers every client)."""
    try:
        data, anc, _flags, addr = conn.port.recvmsg(_UDP_MAX, socket.CMSG_SPACE(16))
    except OSError as e:
        if e.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
            return b"", None
        raise
    if getattr(conn, "udp_server", False):
        conn.clients.add(addr)
        conn.clients_last_alive[addr] = time.time()
    elif getattr(conn, "broadcast", False):
        conn.last_address = addr
    stamp = None
    for level, kind, raw in anc:
        if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(raw) >= 8:
            sec, nsec = struct.unpack("qq", raw[:16]) if len(raw) >= 16 else struct.unpack("ii", raw[:8])
            stamp = sec + nsec * 1e-9
    return data, stamp


_UDP_MAX = 65535


def parse_datagram(mav: object, data: bytes) -> tuple[list, bool]:
    """The messages of one UDP datagram, parsed on its own: ``(messages, truncated)``.

    A datagram carries whole frames; bytes left in the parser at its end are a truncated frame,
    which would otherwise swallow the start of the next datagram (and with it valid messages).
    So the parser is emptied after every datagram. ``messages`` includes pymavlink's BAD_DATA
    entries (garbage, bad CRC, refused signatures) for the caller to count; the parser never
    raises here (robust parsing, and any exception counts as one bad datagram)."""
    try:
        msgs = mav.parse_buffer(data) or []  # type: ignore[attr-defined]
        truncated = mav.buf_len() > 0  # type: ignore[attr-defined]
    except Exception:  # noqa: BLE001 - a parser crash must not sink the link
        msgs, truncated = [], True
    mav.buf, mav.buf_index = bytearray(), 0  # type: ignore[attr-defined]
    mav.expected_length = mavutil.mavlink.HEADER_LEN_V1 + 2  # type: ignore[attr-defined]
    mav.have_prefix_error = False  # type: ignore[attr-defined]
    return msgs, truncated


def parse_key_hex(text: str) -> bytes:
    """A 32-byte signing key from 64 hex digits (optionally ``0x``-prefixed, spaces ignored)."""
    t = "".join(text.split()).lower()
    if t.startswith("0x"):
        t = t[2:]
    try:
        key = bytes.fromhex(t)
    except ValueError:
        raise SigningError("signing key must be hexadecimal (64 hex digits = 32 bytes)") from None
    if len(key) != KEY_BYTES:
        raise SigningError(f"signing key must be {KEY_BYTES} bytes (64 hex digits), got {len(key)} bytes")
    return key


def check_private(path: str | Path) -> None:
    """Refuse (SigningError) a key file that group or others may read or write, as ssh does
    with private keys: every process that reads a key checks it (docs/security.md)."""
    import stat

    try:
        mode = Path(path).stat().st_mode
    except OSError as exc:
        raise SigningError(f"cannot read key file {path}: {exc.strerror or exc}") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise SigningError(f"key file {path} is accessible by others (mode {stat.S_IMODE(mode):04o}); chmod 600 it")


def load_private_key_file(path: str | Path) -> bytes:
    """:func:`load_key_file` of a file only its owner may read (:func:`check_private`)."""
    check_private(path)
    return load_key_file(path)


def load_key_file(path: str | Path) -> bytes:
    """A signing key from a file: 64 hex digits (text), or exactly 32 raw bytes."""
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise SigningError(f"cannot read signing key file {path}: {exc.strerror or exc}") from None
    if len(raw) == KEY_BYTES:
        try:
            return parse_key_hex(raw.decode("ascii"))
        except (UnicodeDecodeError, SigningError):
            return raw  # 32 raw bytes that are not hex text
    try:
        return parse_key_hex(raw.decode("ascii"))
    except UnicodeDecodeError:
        raise SigningError(f"signing key file {path}: neither 64 hex digits nor 32 raw bytes") from None


def signing_timestamp(now_s: float | None = None) -> int:
    """MAVLink signing timestamp: 10 µs units since 2015-01-01 UTC (wall clock)."""
    t = time.time() if now_s is None else now_s
    return max(0, int((t - _SIGNING_EPOCH_S) * 100_000))


def allow_unsigned_never(mav: object, msg_id: int) -> bool:
    """``allow_unsigned_callback`` that accepts nothing unsigned (nor badly signed)."""
    return False


def signature_matches(frame: bytes | bytearray, key: bytes) -> bool:
    """Whether a signed MAVLink 2 ``frame`` carries the right signature for ``key`` (its
    timestamp aside): SHA-256(key ‖ frame without the 6 signature bytes), first 6 bytes."""
    if len(frame) < 13 + 12:
        return False
    sig = hashlib.sha256(bytes(key) + bytes(frame[:-6])).digest()[:6]
    return hmac.compare_digest(sig, bytes(frame[-6:]))


def _check_signature(mav: object, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
    """MAVLink 2 signature check in the order of the MAVLink spec: signature, then timestamp.

    Replaces pymavlink's ``MAVLink.check_signature`` on our connections: pymavlink stores a
    stream's timestamp *before* checking the signature, so one forged frame carrying the agent's
    (link, system, component) and a far-future timestamp makes every genuine frame after it
    "old" — a stranger without the key could stop a boat. Here only a frame whose signature
    verifies moves the stream's timestamp. A valid signature with a timestamp not above the
    stream's last (or, for a new stream, more than 60 s behind ours) is a replay, counted in
    ``mav.signing.replayed``."""
    signing = mav.signing  # type: ignore[attr-defined]
    if not signature_matches(msgbuf, signing.secret_key):
        return False
    timestamp = int.from_bytes(bytes(msgbuf[-12:-6]), "little")
    stream = (msgbuf[-13], src_system, src_component)
    last = signing.stream_timestamps.get(stream)
    if (timestamp <= last) if last is not None else (timestamp + _NEW_STREAM_SLACK < signing.timestamp):
        signing.replayed = getattr(signing, "replayed", 0) + 1
        return False
    signing.stream_timestamps[stream] = timestamp
    signing.timestamp = max(signing.timestamp, timestamp)
    return True


def setup_signing(
    conn: mavutil.mavfile,
    key: bytes,
    *,
    sign_outgoing: bool = True,
    allow_unsigned: Callable[[object, int], bool] | None = allow_unsigned_never,
    link_id: int = 0,
    initial_timestamp: int | None = None,
) -> None:
    """Turn MAVLink 2 signing on for ``conn`` with a 32-byte ``key``.

    With the default ``allow_unsigned`` every unsigned or badly signed incoming message is
    dropped by the parser (it comes back as BAD_DATA 'Invalid signature') and counted in
    ``conn.mav.signing`` (``badsig_count``, ``reject_count``). ``allow_unsigned=None`` accepts
    unsigned messages (pymavlink's default) while still checking signed ones. Signatures are
    checked by :func:`_check_signature` (forged frames cannot move a stream's timestamp)."""
    if len(key) != KEY_BYTES:
        raise SigningError(f"signing key must be {KEY_BYTES} bytes, got {len(key)}")
    conn.mav.check_signature = types.MethodType(_check_signature, conn.mav)
    conn.setup_signing(
        bytes(key),
        sign_outgoing=sign_outgoing,
        allow_unsigned_callback=allow_unsigned,
        initial_timestamp=signing_timestamp() if initial_timestamp is None else initial_timestamp,
        link_id=link_id,
    )
