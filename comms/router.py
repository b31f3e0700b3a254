"""A Zenoh router for the fleet network, for hosts without ``zenohd`` (there is no zenohd
package on PyPI or Debian): ``python -m comms.router --zenoh-config pki/router/router.json5``, or on one
machine ``python -m comms.router --listen tcp/127.0.0.1:7447 [--connect EP ...]``.

A Python session opened in mode ``router`` routes for every client and peer that connects to
it; ``--zenoh-config`` adds a configuration file on top (`fleetctl pki`'s ``router.json5``: TLS,
access control, limits); plain ``tcp/`` beyond loopback needs ``--insecure``; the fleet's safe
defaults apply (multicast scouting and gossip off, explicit endpoints
only: comms/zenoh_config.py). Prints ``ROUTER READY <endpoints>`` once listening and runs until
SIGINT/SIGTERM, then closes the session (a bounded wait: it never hangs on exit).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from collections.abc import Sequence

import zenoh

from .zenoh_config import fleet_config, insecure_endpoints


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m comms.router", description=__doc__.split("\n\n")[0])
    ap.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                    help="e.g. tcp/127.0.0.1:7447 (repeatable; or the listen endpoints of --zenoh-config)")
    ap.add_argument("--connect", action="append", default=[], metavar="ENDPOINT", help="another router to join (repeatable)")
    ap.add_argument("--lease", type=float, default=2.5, help="Zenoh link lease, wall s (the fleet's default)")
    ap.add_argument("--zenoh-config", metavar="JSON5",
                    help="Zenoh configuration on top (file): `fleetctl pki`'s router/router.json5 (TLS, access control, limits)")
    ap.add_argument("--insecure", action="store_true", help="allow plain tcp/ or udp/ to an address beyond this machine")
    args = ap.parse_args(argv)
    try:
        cfg = fleet_config(listen=args.listen or ["tcp/127.0.0.1:7447"], connect=args.connect, mode="router", lease_s=args.lease,
                           overrides=args.zenoh_config)
    except Exception as exc:  # noqa: BLE001 - a bad file or setting: one line, exit 2
        print(f"python -m comms.router: {str(exc).splitlines()[0][:300]}", file=sys.stderr)
        return 2
    plain = insecure_endpoints(cfg)
    if plain and not args.insecure:
        print(f"python -m comms.router: {plain[0]}: plain text beyond this machine; use `fleetctl pki`'s router.json5 "
              "(--zenoh-config) or --insecure (docs/security.md)", file=sys.stderr)
        return 2
    listening = json.loads(cfg.get_json("listen/endpoints"))
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    session = zenoh.open(cfg)
    try:
        print("ROUTER READY " + " ".join(listening if isinstance(listening, list) else args.listen), flush=True)
        while not stop.wait(0.5):
            pass
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
