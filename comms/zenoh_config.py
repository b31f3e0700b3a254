"""Zenoh configuration for the fleet: safe defaults, and any user configuration on top.

Safe defaults (docs/network.md, "Configuration"):

- ``mode: peer``; explicit ``listen`` / ``connect`` endpoints (loopback TCP by default);
- multicast scouting and gossip off. Zenoh's own defaults turn multicast scouting on, which
  sends packets onto the machine's real network; we never do, and refuse a user configuration
  that tries (peers find each other through their explicit endpoints instead);
- a short lease (``transport/link/tx/lease``, wall-clock, 2–3 s): a silent boat's liveliness
  token disappears within about one lease;
- fast connection retries, so a peer that starts later, or comes back after a partition, is
  reconnected within about a second.

Anything else Zenoh understands (other hosts' endpoints, client mode behind a router, TLS,
user/password) comes from a JSON5 file or a mapping, applied key by key over the defaults.
"""

from __future__ import annotations

import json
import socket
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import zenoh

from missionfile.errors import BadInput

__all__ = ["ConfigRefused", "fleet_config", "free_tcp_port", "insecure_endpoints", "loopback_endpoint", "make_config", "safe_defaults"]

_SCOUTING_OFF: dict[str, Any] = {
    "multicast": {"enabled": False},
    "gossip": {"enabled": False},
}


class ConfigRefused(BadInput):
    """A user configuration asked for something the fleet never does (multicast scouting, gossip)."""


def loopback_endpoint(port: int, host: str = "127.0.0.1") -> str:
    """A Zenoh TCP locator, e.g. ``tcp/127.0.0.1:7447``."""
    return f"tcp/{host}:{port}"


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port free right now on ``host`` (the OS picks it; tests use one per session)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def safe_defaults(
    *,
    mode: str = "peer",
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    lease_s: float = 2.5,
) -> dict[str, Any]:
    """The fleet's default configuration as a mapping (JSON-serialisable).

    ``listen`` / ``connect``: Zenoh locators such as ``tcp/127.0.0.1:7447``. With neither given
    the session listens on a free loopback port (reachable only by sessions that connect to it).
    ``lease_s``: Zenoh's link lease [wall s]; keep-alives are sent four times per lease.
    """
    if mode not in ("peer", "client", "router"):
        raise ValueError(f"mode must be peer, client or router, got {mode!r}")
    retry = {"period_init_ms": 200, "period_max_ms": 1000, "period_increase_factor": 1.5}
    return {
        "mode": mode,
        "listen": {"endpoints": list(listen) or ([] if mode == "client" else [loopback_endpoint(0)])},
        "connect": {"endpoints": list(connect), "timeout_ms": -1, "exit_on_failure": False, "retry": retry},
        "scouting": dict(_SCOUTING_OFF),
        "transport": {"link": {"tx": {"lease": int(lease_s * 1000), "keep_alive": 4}}},
    }


def _leaves(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}, "c/d": [2]}`` → ``{"a/b": 1, "c/d": [2]}`` (lists and scalars are leaves)."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        path = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            out.update(_leaves(value, path + "/"))
        else:
            out[path] = value
    return out


def _read_overrides(overrides: Mapping[str, Any] | str | Path | None) -> dict[str, Any]:
    """The user's settings as ``{zenoh/config/path: value}`` leaves."""
    if overrides is None:
        return {}
    if isinstance(overrides, Mapping):
        return _leaves(overrides)
    # A JSON5 file: Zenoh parses it (comments, unquoted keys, trailing commas) and fills in its
    # own defaults; the user's settings are the leaves that differ from those defaults.
    user = _leaves(json.loads(str(zenoh.Config.from_file(str(overrides)))))
    zenoh_default = _leaves(json.loads(str(zenoh.Config())))
    missing = object()
    here = Path(overrides).resolve().parent
    return {k: _beside(here, k, v) for k, v in user.items() if zenoh_default.get(k, missing) != v}


def _beside(folder: Path, key: str, value: Any) -> Any:
    """A relative file path in a configuration file (a certificate, a key: ``..._certificate``,
    ``..._private_key``, ``..._file``) read from the file's own folder, so that a bundle of
    `fleetctl pki` works wherever it is copied; anything else as it is."""
    if isinstance(value, str) and value and key.rsplit("/", 1)[-1].endswith(_FILE_KEYS) and not Path(value).is_absolute():
        return str(folder / value)
    return value


_FILE_KEYS = ("_certificate", "_private_key", "_file")


def _check_scouting(cfg: zenoh.Config) -> None:
    scouting = json.loads(cfg.get_json("scouting"))
    for what in ("multicast", "gossip"):
        if (scouting.get(what) or {}).get("enabled") is not False:
            raise ConfigRefused(f"scouting/{what}/enabled must stay false in the fleet's configuration")


def make_config(base: Mapping[str, Any], overrides: Mapping[str, Any] | str | Path | None = None) -> zenoh.Config:
    """A :class:`zenoh.Config` from ``base`` with ``overrides`` applied key by key.

    ``overrides``: a mapping of Zenoh configuration paths to values (``{"mode": "client",
    "connect/endpoints": ["tcp/10.0.0.1:7447"]}``; nested mappings are flattened, so only the
    leaves given replace the defaults'), or the path of a JSON5 configuration file (its settings
    that differ from Zenoh's own defaults are applied the same way). Raises
    :class:`ConfigRefused` if the result would turn multicast scouting or gossip on.
    """
    cfg = zenoh.Config.from_json5(json.dumps(base))
    for key, value in _read_overrides(overrides).items():
        cfg.insert_json5(key, json.dumps(value))
    _check_scouting(cfg)
    return cfg


def fleet_config(
    *,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    mode: str = "peer",
    lease_s: float = 2.5,
    overrides: Mapping[str, Any] | str | Path | None = None,
) -> zenoh.Config:
    """:func:`safe_defaults` with ``overrides`` on top, as a :class:`zenoh.Config`."""
    return make_config(safe_defaults(mode=mode, listen=listen, connect=connect, lease_s=lease_s), overrides)


_PLAIN = ("tcp/", "udp/")  # tls/ and quic/ are encrypted; unixsock/ never leaves the machine


def _loopback(host: str) -> bool:
    import ipaddress

    if host in ("localhost", "localhost.localdomain"):
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def insecure_endpoints(cfg: zenoh.Config) -> list[str]:
    """The listen and connect endpoints of ``cfg`` that carry the fleet's traffic in plain text
    beyond this machine: ``tcp/`` or ``udp/`` to an address that is not loopback (``0.0.0.0``
    included: it listens on every interface). Processes refuse them unless told ``--insecure``
    (docs/security.md)."""
    out = []
    for what in ("listen", "connect"):
        eps = json.loads(cfg.get_json(f"{what}/endpoints"))
        if isinstance(eps, dict):  # per mode: {router: [...], peer: [...]}
            eps = [e for v in eps.values() for e in (v or [])]
        for ep in eps or []:
            ep = str(ep).split("#", 1)[0]
            if ep.startswith(_PLAIN) and not _loopback(ep.split("/", 1)[1].rsplit(":", 1)[0]):
                out.append(ep)
    return out
