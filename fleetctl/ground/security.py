"""The mission launcher's side of docs/security.md: which keys each process gets, the
supervisor's command key, and the ``security`` block of summary.json.

Keys reach processes only as file paths (``--signing-key-file``, ``--command-key-file``; the
fleet key through the mission's ``security.fleet_key_file``, which each agent reads itself): a
command line is visible to every user of the machine (``ps``) and lands in logs.

Keys made for one run (MAVLink keys with ``security.mavlink_signing`` and no key in the
mission; the command key of a fleet without ``security.fleet_key_file``) never touch a disk:
each is an in-memory file (Linux ``memfd_create``: mode 0600, sealed read-only) that the
supervisor hands to the processes that need it as an inherited file descriptor, read by them
as ``/dev/fd/<n>``. It exists while some process of the fleet holds it and is gone when the
last one ends, however it ends: a ``kill -9`` of the supervisor and the agents' dead-man exit
leave no key behind (the per-run folder in /tmp this replaced did).
"""

from __future__ import annotations

import fcntl
import json
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from comms.auth import REJECT_REASONS, Keyring
from fleetctl.fleet_protocol import PROTOCOL_REJECT_REASONS
from fleetctl.keys import KeyringFile, generate_key, mission_fleet_key, read_key_file
from missionfile import Mission

__all__ = ["EMULATOR_COUNTERS", "RunKeys", "check_keys", "command_keyrings", "direct_keys", "memory_key_file", "provision", "security_summary"]

EMULATOR_COUNTERS = ("unsigned_rejected", "bad_signature", "replayed")
_SEALS = fcntl.F_SEAL_SHRINK | fcntl.F_SEAL_GROW | fcntl.F_SEAL_WRITE | fcntl.F_SEAL_SEAL


def memory_key_file(key: bytes, name: str = "usvfleet-key") -> int:
    """An in-memory key file holding ``key`` in the key-file format (fleetctl.keys): returns its
    descriptor (close-on-exec: only the children it is passed to get it, ``pass_fds``)."""
    fd = os.memfd_create(name, os.MFD_CLOEXEC | os.MFD_ALLOW_SEALING)
    try:
        os.fchmod(fd, 0o600)  # read_key_file refuses what others could read, as for a file on disk
        os.write(fd, (key.hex() + "\n").encode())
        fcntl.fcntl(fd, fcntl.F_ADD_SEALS, _SEALS)  # nobody holding it can change the key
    except BaseException:
        os.close(fd)
        raise
    return fd


def fd_path(fd: int) -> str:
    """How a child that inherited ``fd`` opens it (a fresh read from the start each time)."""
    return f"/dev/fd/{fd}"


@dataclass
class RunKeys:
    """The keys of one launched fleet.

    ``mavlink``: per boat, the key file its emulator and agent read (a mission's file, or an
    in-memory one's ``/dev/fd/<n>``; empty: signing off). ``command``: the key of the supervisor
    protocol (commands, acks, heartbeats, telemetry): the fleet key (bytes), or per boat its
    keyring (a run's own keys, `fleetctl pki`'s), or None (unauthenticated). ``command_files``:
    per boat, what its agent gets as ``--command-key-file`` (empty: agents use the fleet key they
    read themselves). ``command_source``: ``fleet_key``, ``per_run``, ``per_boat`` (keyrings from
    ``--command-keys``) or None. ``fds``: path → descriptor of the in-memory files."""

    mavlink: dict[int, str] = field(default_factory=dict)
    command: bytes | dict[int, Keyring] | None = None
    command_files: dict[int, str] = field(default_factory=dict)
    command_source: str | None = None
    fds: dict[str, int] = field(default_factory=dict)

    def signing_args(self, vehicle_id: int) -> list[str]:
        """``["--signing-key-file", PATH]`` for boat ``vehicle_id``'s processes, or ``[]``."""
        p = self.mavlink.get(vehicle_id)
        return [] if p is None else ["--signing-key-file", p]

    def command_args(self, vehicle_id: int) -> list[str]:
        """``["--command-key-file", PATH]`` for boat ``vehicle_id``'s agent (its own key only), or
        ``[]`` (it reads the fleet key)."""
        p = self.command_files.get(vehicle_id)
        return [] if p is None else ["--command-key-file", p]

    def pass_fds(self, role: str, vehicle_ids: Iterable[int]) -> tuple[int, ...]:
        """The descriptors a ``role`` process (``vehicle-sim`` or ``agent``) of these boats reads."""
        vids = list(vehicle_ids)
        paths = [self.mavlink.get(v) for v in vids] + ([self.command_files.get(v) for v in vids] if role == "agent" else [])
        return tuple(sorted({self.fds[p] for p in paths if p in self.fds}))

    def close(self) -> None:
        """Drop the supervisor's descriptors (the children keep theirs while they run)."""
        for fd in self.fds.values():
            try:
                os.close(fd)
            except OSError:
                pass
        self.fds = {}


def check_keys(mission: Mission) -> None:
    """Read every key file the mission names (fleet key; MAVLink key or per-boat keys): raises
    :class:`fleetctl.keys.KeyFileError` for a missing, malformed or world-readable one, so a
    mission fails before any process is launched rather than in every agent."""
    sec = mission.security
    paths = [sec.fleet_key_file] + [sec.mavlink_key_path(i) for i in range(1, mission.count + 1)]
    for p in dict.fromkeys(p for p in paths if p is not None):
        read_key_file(p)


def command_keyrings(folder: str | Path, vehicle_ids: Iterable[int]) -> dict[int, Keyring]:
    """The supervisor's keyrings of every boat, ``folder/boat-<i>.keys`` (`fleetctl pki`'s
    ``supervisor/keys/``), each following its file (a rotation in flight); KeyFileError if one is
    missing or readable by others."""
    return {v: KeyringFile(Path(folder) / f"boat-{v}.keys") for v in vehicle_ids}


def direct_keys(fleet_doc: dict[str, Any], mission: Mission) -> tuple[bytes | dict[int, Keyring] | None, str | None]:
    """What `fleetctl abort --direct` seals with and connects by, from a run's ``fleet.json``:
    the supervisor's ``command_keys`` folder (`fleetctl pki`'s keyrings) and ``zenoh_config``
    when it had them, else the mission's fleet key and no configuration. Raises KeyFileError."""
    folder = fleet_doc.get("command_keys")
    if folder:
        return command_keyrings(folder, range(1, mission.count + 1)), fleet_doc.get("zenoh_config")
    return mission_fleet_key(mission), fleet_doc.get("zenoh_config")


def provision(mission: Mission, vehicle_ids: Iterable[int], launch: bool = True, command_keys: str | Path | None = None) -> RunKeys:
    """The keys of a run (module docstring); raises like :func:`check_keys`.

    The command keys: every boat's keyring in ``command_keys`` (`fleetctl pki`), else the fleet
    key when the mission names one, else (``launch``: the supervisor starts every agent, so it
    can hand each its own) a fresh key per boat for this run; without any (``--no-launch`` and
    no key: the CLI refuses that unless ``--insecure``) commands go unauthenticated."""
    sec = mission.security
    ids = list(vehicle_ids)
    check_keys(mission)
    keys = RunKeys()
    try:
        fleet_key = mission_fleet_key(mission)
        if command_keys is not None:
            keys.command, keys.command_source = command_keyrings(command_keys, ids), "per_boat"
        elif fleet_key is not None:
            keys.command, keys.command_source = fleet_key, "fleet_key"
        elif launch:
            keys.command, keys.command_source = {}, "per_run"
            for i in ids:  # boat i's agent holds boat i's key only; the supervisor every one
                k = generate_key()
                keys.command[i] = Keyring.of(k)
                fd = memory_key_file(k, f"usvfleet-boat-{i}-command-key")
                keys.command_files[i] = fd_path(fd)
                keys.fds[keys.command_files[i]] = fd
        if sec.mavlink_signing:
            if sec.mavlink_key_file is None and sec.mavlink_key_dir is None:
                for i in ids:  # independent keys: a stolen boat's opens that boat only
                    fd = memory_key_file(generate_key(), f"usvfleet-boat-{i}-key")
                    keys.mavlink[i] = fd_path(fd)
                    keys.fds[keys.mavlink[i]] = fd
            else:
                keys.mavlink = {i: str(sec.mavlink_key_path(i)) for i in ids}
    except BaseException:
        keys.close()
        raise
    return keys


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def security_summary(
    out: Path, mission: Mission, vehicle_ids: Iterable[int], *, command_source: str | None = None,
    acks_rejected: dict[str, int] | None = None, telemetry_rejected: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Rejection counters from the run folder's stats files.

    ``mavlink``: per boat and in total, what its emulator(s) refused (``vehicle_<i>.stats.json``
    and those of restarts, ``vehicle_<i>.restart<k>.stats.json``). ``fleet_states``: per boat and
    in total, the states its agent dropped as ``unauthenticated`` / ``bad_mac`` /
    ``time_window`` / ``replayed`` (``agent_<i>.stats.json``). ``commands_rejected``: the same for
    the supervisor's commands (and ``malformed``), per agent; ``acks_rejected``: the acks the
    supervisor refused (None when not known, e.g. rebuilt from disk); ``telemetry_rejected``
    likewise the agents' telemetry it refused (fleetctl.ground.inbox); ``heartbeats_rejected``:
    per agent, the supervisor heartbeats it refused (a stranger's, for the dead-man). ``command_key``:
    ``fleet_key``, ``per_run`` or None (commands unauthenticated)."""
    sec = mission.security
    vids = list(vehicle_ids)
    mav: dict[str, dict[str, int]] = {}
    states: dict[str, dict[str, int]] = {}
    cmds: dict[str, dict[str, int]] = {}
    beats: dict[str, dict[str, int]] = {}
    for vid in vids:
        docs = [d for f in sorted(out.glob(f"vehicle_{vid}.*stats.json")) if (d := _read_json(f)) is not None]
        mav[str(vid)] = {k: sum(int(d.get(k, 0)) for d in docs) for k in EMULATOR_COUNTERS}
        agent = _read_json(out / f"agent_{vid}.stats.json") or {}
        states[str(vid)] = {k: int(agent.get("invalid", {}).get(k, 0)) for k in REJECT_REASONS}
        cmds[str(vid)] = {k: int((agent.get("commands_rejected") or {}).get(k, 0)) for k in PROTOCOL_REJECT_REASONS}
        beats[str(vid)] = {k: int((agent.get("heartbeats_rejected") or {}).get(k, 0)) for k in PROTOCOL_REJECT_REASONS}

    def total(per: dict[str, dict[str, int]], keys: tuple[str, ...]) -> dict[str, int]:
        return {k: sum(v[k] for v in per.values()) for k in keys}

    return {
        "mavlink_signing": sec.mavlink_signing,
        "fleet_auth": sec.fleet_key_file is not None,
        "fleet_time_window_s": sec.fleet_time_window_s,
        "commands_auth": command_source is not None,
        "command_key": command_source,
        "mavlink_rejected": {**total(mav, EMULATOR_COUNTERS), "per_boat": mav},
        "fleet_states_rejected": {**total(states, REJECT_REASONS), "per_boat": states},
        "commands_rejected": {**total(cmds, PROTOCOL_REJECT_REASONS), "per_boat": cmds},
        "acks_rejected": None if acks_rejected is None else dict(acks_rejected),
        "telemetry_rejected": None if telemetry_rejected is None else dict(telemetry_rejected),
        "heartbeats_rejected": {**total(beats, PROTOCOL_REJECT_REASONS), "per_boat": beats},
    }
