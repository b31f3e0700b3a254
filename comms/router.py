"""A Zenoh router for the fleet network, for hosts without ``zenohd`` (there is no zenohd
package on PyPI or Debian): ``python -m comms.router --listen tcp/0.0.0.0:7447 [--connect EP ...]``.

A Python session opened in mode ``router`` routes for every client and peer that connects to
it; the fleet's safe defaults apply (multicast scouting and gossip off, explicit endpoints
only: comms/zenoh_config.py). Prints ``ROUTER READY <endpoints>`` once listening and runs until
SIGINT/SIGTERM, then closes the session (a bounded wait: it never hangs on exit).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Sequence

import zenoh

from .zenoh_config import fleet_config


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m comms.router", description=__doc__.split("\n\n")[0])
    ap.add_argument("--listen", action="append", required=True, metavar="ENDPOINT", help="e.g. tcp/0.0.0.0:7447 (repeatable)")
    ap.add_argument("--connect", action="append", default=[], metavar="ENDPOINT", help="another router to join (repeatable)")
    ap.add_argument("--lease", type=float, default=2.5, help="Zenoh link lease, wall s (the fleet's default)")
    args = ap.parse_args(argv)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    session = zenoh.open(fleet_config(listen=args.listen, connect=args.connect, mode="router", lease_s=args.lease))
    try:
        print("ROUTER READY " + " ".join(args.listen), flush=True)
        while not stop.wait(0.5):
            pass
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
