"""Key files: generate, write (owner-only), read (refusing files others can read).

A key file holds one 32-byte key as 64 hex digits and a newline, mode 0600, in a folder of mode
0700. The same format serves MAVLink 2 signing (``vehicle-sim --signing-key-file``,
``fleetctl agent --signing-key-file``) and the fleet state MAC (``security.fleet_key_file``).

    fleetctl keys fleet --out keys/            # keys/fleet.key   (MAC of fleet states)
    fleetctl keys boats --count 4 --out keys/  # keys/boat_1.key .. boat_4.key (MAVLink, per boat)

Keys are never printed, logged or copied into a run folder; processes get them by file path.
"""

from __future__ import annotations

import os
import secrets
import stat
from pathlib import Path

from comms.mavlink import KEY_BYTES, SigningError, load_key_file
from missionfile import Mission
from missionfile.errors import BadInput

__all__ = [
    "FLEET_KEY_NAME", "KeyFileError", "boat_key_name", "generate_key", "mission_fleet_key", "read_key_file", "write_boat_keys",
    "write_fleet_key", "write_key_file",
]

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
    p = Path(path)
    if len(key) != KEY_BYTES:
        raise KeyFileError(f"a key is {KEY_BYTES} bytes, got {len(key)}")
    _private_dir(p.parent)
    if overwrite and p.exists():
        p.unlink()
    try:
        # O_EXCL + mode at creation: the file is owner-only from its first byte (umask can only narrow it)
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise KeyFileError(f"{p} exists (use --force to replace it)") from None
    with os.fdopen(fd, "w") as fh:
        fh.write(key.hex() + "\n")
    return p


def read_key_file(path: str | Path) -> bytes:
    """The 32-byte key in ``path``; refuses a file that group or others may read or write (as
    ssh does with private keys)."""
    p = Path(path)
    try:
        mode = p.stat().st_mode
    except OSError as exc:
        raise KeyFileError(f"cannot read key file {p}: {exc.strerror or exc}") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise KeyFileError(f"key file {p} is accessible by others (mode {stat.S_IMODE(mode):04o}); chmod 600 it")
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
