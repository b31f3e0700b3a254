"""A TCP relay as its own process, keeping every byte it passes: a packet capture of one link
(tests/ground/test_key_rotation.py). ``python tests/_relay.py TARGET_PORT CAPTURE_FILE`` prints
``RELAY READY <port>``; on SIGTERM it writes the capture and exits."""

from __future__ import annotations

import signal
import sys
import threading
from pathlib import Path

from _deployment import Relay

if __name__ == "__main__":
    relay = Relay(int(sys.argv[1]))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    print(f"RELAY READY {relay.port}", flush=True)
    stop.wait()
    relay.close()
    with relay.lock:
        Path(sys.argv[2]).write_bytes(bytes(relay.captured))
