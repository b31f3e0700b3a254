"""`fleetctl pki DIR --boats N --router ENDPOINT`: the fleet's certificates and Zenoh configurations
(docs/security.md, "Zenoh TLS and access control"; docs/deployment.md).

- ``DIR/ca.pem``, ``DIR/ca.key``: the fleet's certificate authority (ECDSA P-256). Its key
  stays in DIR, on the ground host: whoever holds it can make a boat.
- per role a folder, the bundle to copy onto that computer: ``router/``, ``supervisor/``,
  ``boat-<i>/``, each with the CA's certificate, the role's certificate and key (its common name
  the role: ``router``, ``supervisor``, ``boat-<i>``; the router's also names the router's host
  name or IP, which boats check: ``verify_name_on_connect``) and ``<role>.json5``, a Zenoh
  configuration ready for ``--zenoh-config``: ``tls/`` endpoints only, mutual TLS
  (``enable_mtls``), ``close_link_on_expiration``, multicast scouting and gossip off. Paths in
  it are relative to its own folder (comms/zenoh_config.py resolves them), so a bundle works
  wherever it is copied.
- the router's configuration adds Zenoh's ``access_control`` (fleetctl/ground/acl.py): default
  deny; a boat may put only its own state, ack and telemetry and hold only its own liveliness
  token; only ``supervisor`` may put commands and heartbeats and hold the supervisor's token;
  ``max_sessions`` n + 2; size and rate limits on the fleet's keys.

Keys and certificates are written owner-only (0600 in folders of 0700), never over existing
files without ``overwrite``. Uses the ``cryptography`` package (the ``[ground]`` extra: the
boats only read the files).
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import re
from dataclasses import dataclass
from pathlib import Path

from fleetctl.keys import write_private

__all__ = ["Pki", "boat_role", "parse_router", "write_pki"]

CERT_DAYS = 365
_HOST_RE = re.compile(r"^(tls/)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})$")


def boat_role(vehicle_id: int) -> str:
    """``boat-<i>``: the common name of boat i's certificate and its bundle's folder."""
    return f"boat-{vehicle_id}"


def parse_router(endpoint: str) -> tuple[str, int]:
    """``tls/HOST:PORT`` (or ``HOST:PORT``) → (HOST, PORT); ValueError with one line."""
    m = _HOST_RE.match(endpoint)
    if not m or not 0 < int(m.group(3)) < 65536:
        raise ValueError(f"--router: {endpoint[:60]!r}: expected tls/HOST:PORT, e.g. tls/192.168.1.10:7447")
    return m.group(2).strip("[]"), int(m.group(3))


@dataclass(frozen=True)
class Pki:
    """What :func:`write_pki` wrote: the folder, the router's endpoint and each role's config file."""

    root: Path
    endpoint: str
    configs: dict[str, Path]


def _name(cn: str):
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "usvfleet"), x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _issue(ca_key, ca_cert, cn: str, hosts: tuple[str, ...], days: int):
    """A role's key and certificate, signed by the CA; ``hosts``: its DNS names / IPs (subjectAltName)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID

    key = ec.generate_private_key(ec.SECP256R1())
    now = datetime.datetime.now(datetime.UTC)
    b = (x509.CertificateBuilder().subject_name(_name(cn)).issuer_name(ca_cert.subject).public_key(key.public_key())
         .serial_number(x509.random_serial_number())
         .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=days))
         .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
         .add_extension(x509.KeyUsage(digital_signature=True, key_encipherment=False, content_commitment=False, data_encipherment=False,
                                      key_agreement=True, key_cert_sign=False, crl_sign=False, encipher_only=False, decipher_only=False),
                        critical=True)
         # every role is a TLS client of the router; the router (and a supervisor that is its own router) a server too
         .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
         .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False))
    names: list = []
    for h in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            names.append(x509.DNSName(h))
    if names:
        b = b.add_extension(x509.SubjectAlternativeName(names), critical=False)
    return key, b.sign(ca_key, hashes.SHA256())


def _ca(days: int):
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import ec

    key = ec.generate_private_key(ec.SECP256R1())
    now = datetime.datetime.now(datetime.UTC)
    cert = (x509.CertificateBuilder().subject_name(_name("usvfleet fleet CA")).issuer_name(_name("usvfleet fleet CA"))
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True, content_commitment=False,
                                         key_encipherment=False, data_encipherment=False, key_agreement=False, encipher_only=False,
                                         decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
            .sign(key, hashes.SHA256()))
    return key, cert


def _pem(obj) -> bytes:
    from cryptography.hazmat.primitives import serialization

    if hasattr(obj, "public_bytes") and not hasattr(obj, "private_bytes"):
        return obj.public_bytes(serialization.Encoding.PEM)
    return obj.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())


def role_config(role: str, endpoint: str, *, listen: bool, extra: dict | None = None) -> dict:
    """The Zenoh configuration of one role (paths relative to its bundle's folder)."""
    side = "listen" if listen else "connect"
    cfg: dict = {
        "mode": "router" if listen else "client",
        "listen": {"endpoints": [endpoint] if listen else []},
        "connect": {"endpoints": [] if listen else [endpoint]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"link": {
            "protocols": ["tls"],  # nothing in plain text: a tcp/ endpoint in the same process is refused
            "tls": {
                "root_ca_certificate": "ca.pem", f"{side}_certificate": f"{role}.pem", f"{side}_private_key": f"{role}.key",
                "enable_mtls": True, "verify_name_on_connect": True, "close_link_on_expiration": True,
            },
        }},
    }
    return _merge(cfg, extra or {})


def _merge(a: dict, b: dict) -> dict:
    """``a`` with ``b`` on top, mapping by mapping."""
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def write_pki(out: str | Path, boats: int, router: str, *, fleet: str = "default", days: int = CERT_DAYS,
              overwrite: bool = False, state_rate_hz: float = 10.0, guidance_rate_hz: float = 10.0,
              supervisor_timeout_s: float = 3.0, speedup: float = 1.0) -> Pki:
    """The CA, every role's certificate and configuration in ``out`` (module docstring).

    ``router``: the router's endpoint as the boats will dial it (``tls/HOST:PORT``); HOST goes
    into the router's certificate. The rates size the router's limits (fleetctl/ground/acl.py)."""
    from fleetctl.ground.acl import router_extras

    if not 1 <= boats <= 254:
        raise ValueError(f"--boats: must be in 1..254 (MAVLink system ids), got {boats}")
    if not 1 <= days <= 3650:
        raise ValueError(f"--days: must be in 1..3650, got {days}")
    host, port = parse_router(router)
    endpoint = f"tls/{host if ':' not in host else f'[{host}]'}:{port}"
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True, mode=0o700)
    ca_key, ca_cert = _ca(days)
    write_private(root / "ca.key", _pem(ca_key), overwrite=overwrite)
    write_private(root / "ca.pem", _pem(ca_cert), overwrite=overwrite)
    roles = {"router": (host,), "supervisor": ()} | {boat_role(i): () for i in range(1, boats + 1)}
    configs = {}
    for role, hosts in roles.items():
        folder = root / role
        key, cert = _issue(ca_key, ca_cert, role, hosts, days)
        write_private(folder / "ca.pem", _pem(ca_cert), overwrite=overwrite)
        write_private(folder / f"{role}.pem", _pem(cert), overwrite=overwrite)
        write_private(folder / f"{role}.key", _pem(key), overwrite=overwrite)
        extra = router_extras(fleet, boats, state_rate_hz, guidance_rate_hz, supervisor_timeout_s, speedup) if role == "router" else None
        doc = role_config(role, endpoint, listen=role == "router", extra=extra)
        configs[role] = folder / f"{role}.json5"
        text = f"// {role} of fleet {fleet!r}: `fleetctl pki` (docs/security.md)\n" + json.dumps(doc, indent=2) + "\n"
        write_private(configs[role], text.encode(), overwrite=overwrite)
    write_fleet_keys(root, boats, overwrite)
    return Pki(root, endpoint, configs)


def write_fleet_keys(root: Path, boats: int, overwrite: bool) -> None:
    """The fleet's keys, each where it is needed (fleetctl.keys formats, mode 0600):

    - ``boat-<i>/command.keys`` and ``supervisor/keys/boat-<i>.keys``: boat i's keyring of the
      supervisor protocol (commands, acks, heartbeats, telemetry): boat i holds its own only,
      the supervisor every boat's; ``fleetctl keys rotate --out DIR`` rotates both copies;
    - ``fleet.key`` and ``boat-<i>/fleet.key``: the fleet's state key (boat-to-boat states,
      which every boat checks from every boat);
    - ``boat-<i>/mavlink.key``: boat i's MAVLink 2 signing key, for its agent and its autopilot.
    """
    from fleetctl.keys import generate_key, new_entry, write_key_file, write_keyring

    fleet_key = generate_key()
    write_key_file(root / "fleet.key", fleet_key, overwrite=overwrite)
    for i in range(1, boats + 1):
        ring = [new_entry()]
        write_keyring(root / boat_role(i) / "command.keys", ring, overwrite=overwrite)
        write_keyring(root / "supervisor" / "keys" / f"{boat_role(i)}.keys", ring, overwrite=overwrite)
        write_key_file(root / boat_role(i) / "fleet.key", fleet_key, overwrite=overwrite)
        write_key_file(root / boat_role(i) / "mavlink.key", generate_key(), overwrite=overwrite)


def keyring_copies(root: str | Path) -> list[list[Path]]:
    """Per boat, every keyring file of `fleetctl pki`'s folder that holds its keys (the
    supervisor's copy first): what ``fleetctl keys rotate`` rewrites together."""
    r = Path(root)
    sup = sorted((r / "supervisor" / "keys").glob("boat-*.keys"), key=lambda p: int(p.stem.split("-")[1]))
    return [[p] + [q for q in [r / p.stem / "command.keys"] if q.exists()] for p in sup]
