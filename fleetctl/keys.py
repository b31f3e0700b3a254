"""Key files: generate, write (owner-only), read (refusing files others can read).

A key file holds one 32-byte key as 64 hex digits and a newline, mode 0600, in a folder of mode
0700. The same format serves MAVLink 2 signing (``vehicle-sim --signing-key-file``,
``fleetctl agent --signing-key-file``) and the fleet state MAC (``security.fleet_key_file``).

    fleetctl keys fleet --out keys/            # keys/fleet.key   (MAC of fleet states)
    fleetctl keys boats --count 4 --out keys/  # keys/boat_1.key .. boat_4.key (MAVLink, per boat)

Keys are never printed, logged or copied into a run folder; processes get them by file path.

A *keyring* file (one boat's keys of the supervisor protocol, with ids: `fleetctl pki` writes
``boat-<i>/command.keys`` and the supervisor's copies ``supervisor/keys/boat-<i>.keys``) holds
a comment line and one key a line::

    # usvfleet keyring: id key seals-from accepted-until (Unix s; - = open)
    9f3c01aa 3e5f...64 hex...  -           -

`fleetctl keys rotate DIR` adds the next key (sealing from ``--lead`` s ahead) and ends the
current one ``--window`` s after that; every process re-reads its keyring when the file
changes (:class:`KeyringFile`), so a fleet rotates in flight. ``--command-key-file`` takes a
keyring or a plain key file.
"""

from __future__ import annotations

import math
import os
import secrets
import threading
import time
from pathlib import Path

from comms.auth import KeyEntry, Keyring
from comms.mavlink import KEY_BYTES, SigningError, check_private, load_key_file
from missionfile import Mission
from missionfile.errors import BadInput

__all__ = [
    "FLEET_KEY_NAME", "KeyFileError", "KeyringFile", "boat_key_name", "generate_key", "mission_fleet_key", "read_key_file", "read_keyring",
    "rotate_keyrings", "write_boat_keys", "write_fleet_key", "write_key_file", "write_keyring",
]
KEYRING_HEADER = "# usvfleet keyring: id key seals-from accepted-until (Unix s; - = open)"
RELOAD_S = 1.0  # a keyring file is looked at again at most this often (its mtime)

FLEET_KEY_NAME = "fleet.key"


class KeyFileError(BadInput):
    """A key file that cannot be written or read safely (one line for the user)."""


def boat_key_name(vehicle_id: int) -> str:
    """``boat_<id>.key``: the file name ``security.mavlink_key_dir`` expects for boat ``id``."""
    return f"boat_{vehicle_id}.key"


def generate_key() -> bytes:
    """32 bytes from the operating system's CSPRNG."""
    return secrets.token_bytes(KEY_BYTES)


def _private_dir(folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True, mode=0o700)


def write_key_file(path: str | Path, key: bytes, *, overwrite: bool = False) -> Path:
    """Write ``key`` as hex to ``path``, created with mode 0600 (never briefly wider).

    Refuses an existing file unless ``overwrite`` (a key silently replaced locks the boats out
    of each other)."""
    if len(key) != KEY_BYTES:
        raise KeyFileError(f"a key is {KEY_BYTES} bytes, got {len(key)}")
    return write_private(path, (key.hex() + "\n").encode(), overwrite=overwrite)


def write_private(path: str | Path, data: bytes, *, overwrite: bool = False) -> Path:
    """``data`` in a new file only its owner may read (0600, in a folder of 0700); an existing
    file is refused unless ``overwrite`` (KeyFileError). Key files, certificates' keys."""
    p = Path(path)
    _private_dir(p.parent)
    if overwrite and p.exists():
        p.unlink()
    try:
        # O_EXCL + mode at creation: the file is owner-only from its first byte (umask can only narrow it)
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise KeyFileError(f"{p} exists (use --force to replace it)") from None
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
    return p


def _owner_only(p: Path) -> None:
    try:
        check_private(p)  # the one check, shared with vehicle-sim (comms.mavlink)
    except SigningError as exc:
        raise KeyFileError(str(exc)) from None


def read_key_file(path: str | Path) -> bytes:
    """The 32-byte key in ``path``; refuses a file that group or others may read or write (as
    ssh does with private keys)."""
    p = Path(path)
    _owner_only(p)
    try:
        return load_key_file(p)
    except SigningError as exc:
        raise KeyFileError(str(exc)) from None


def write_fleet_key(out: str | Path, *, overwrite: bool = False) -> Path:
    """A new fleet key in ``out/fleet.key``."""
    return write_key_file(Path(out) / FLEET_KEY_NAME, generate_key(), overwrite=overwrite)


def write_boat_keys(count: int, out: str | Path, *, overwrite: bool = False) -> list[Path]:
    """New, independent MAVLink keys ``out/boat_1.key .. boat_<count>.key``: a stolen boat's key
    then opens that boat only."""
    if not 1 <= count <= 254:
        raise KeyFileError(f"--count must be in 1..254 (MAVLink system ids), got {count}")
    return [write_key_file(Path(out) / boat_key_name(i), generate_key(), overwrite=overwrite) for i in range(1, count + 1)]


def mission_fleet_key(mission: Mission) -> bytes | None:
    """The key of the mission's ``security.fleet_key_file`` (None: fleet states unauthenticated)."""
    path = mission.security.fleet_key_file
    return None if path is None else read_key_file(path)


def _parse_keyring(text: str, where: str) -> list[KeyEntry]:
    out = []
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        f = line.split()
        try:
            if len(f) != 4:
                raise ValueError("expected: id key seals-from accepted-until")
            kid, key = bytes.fromhex(f[0]), bytes.fromhex(f[1])
            start = -math.inf if f[2] == "-" else float(f[2])
            end = math.inf if f[3] == "-" else float(f[3])
            out.append(KeyEntry(kid, key, start, end))
        except ValueError as exc:
            raise KeyFileError(f"keyring {where} line {n}: {exc}") from None
    if not out:
        raise KeyFileError(f"keyring {where}: no key")
    return out


def read_keyring(path: str | Path) -> Keyring:
    """The keyring in ``path`` (owner-only, as every key file); a plain key file is a keyring of
    that one key (its fingerprint its id)."""
    p = Path(path)
    _owner_only(p)
    try:
        text = p.read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as exc:
        raise KeyFileError(f"cannot read keyring {p}: {getattr(exc, 'strerror', None) or exc}") from None
    if not text.lstrip().startswith("#"):
        return Keyring.of(read_key_file(p))
    try:
        return Keyring(_parse_keyring(text, str(p)))
    except ValueError as exc:
        raise KeyFileError(f"keyring {p}: {exc}") from None


class KeyringFile(Keyring):
    """A keyring that follows its file: re-read (at most every :data:`RELOAD_S`) when its
    modification time changes; a file that cannot be read keeps the keys it had."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        ring = read_keyring(self.path)
        super().__init__(ring.entries())
        self._mtime = self._stat()
        self._checked = time.monotonic()
        self._lock = threading.Lock()

    def _stat(self) -> float:
        try:
            return self.path.stat().st_mtime_ns
        except OSError:
            return -1.0

    def entries(self) -> list[KeyEntry]:
        now = time.monotonic()
        if now - self._checked >= RELOAD_S:
            with self._lock:
                self._checked = now
                m = self._stat()
                if m != self._mtime:
                    try:
                        self._entries = read_keyring(self.path).entries()
                        self._mtime = m
                    except KeyFileError:
                        pass  # half-written or gone: the keys it had (a rotation writes by rename)
        return self._entries


def _fmt_time(t: float) -> str:
    return "-" if not math.isfinite(t) else f"{t:.3f}"


def write_keyring(path: str | Path, entries: list[KeyEntry], *, overwrite: bool = False) -> Path:
    """``entries`` as a keyring file, mode 0600; replacing one is atomic (a reader sees the old
    file or the new one, never half of one)."""
    p = Path(path)
    _private_dir(p.parent)
    text = KEYRING_HEADER + "\n" + "".join(f"{e.kid.hex()} {e.key.hex()} {_fmt_time(e.seals_from)} {_fmt_time(e.accepted_until)}\n"
                                             for e in entries)
    if p.exists() and not overwrite:
        raise KeyFileError(f"{p} exists (use --force to replace it)")
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(text)
    os.replace(tmp, p)
    return p


def new_entry() -> KeyEntry:
    """A new key with a random id."""
    return KeyEntry(secrets.token_bytes(4), generate_key())


def rotate_keyrings(copies: list[list[Path]], *, lead_s: float, window_s: float, now: float | None = None) -> None:
    """Rotate each boat's keyring: ``copies`` holds, per boat, every file that holds its keys (the
    boat's and the supervisor's), which get the same new key. The new key seals from ``now +
    lead_s`` (time for every process, and a copy to the boat, to have it); every key sealing now
    is accepted until ``lead_s + window_s`` after now; keys already past their end are dropped."""
    t = time.time() if now is None else now
    switch = t + lead_s
    for files in copies:
        old = read_keyring(files[0]).entries()
        nxt = KeyEntry(secrets.token_bytes(4), generate_key(), seals_from=switch)
        kept = [KeyEntry(e.kid, e.key, e.seals_from, min(e.accepted_until, switch + window_s)) for e in old if e.accepted_until > t]
        for f in files:
            write_keyring(f, [nxt, *kept], overwrite=True)
