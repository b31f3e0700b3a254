"""``fleetctl mission --live [HOST:PORT]``: the recording's channels served over the Foxglove
WebSocket protocol (``foxglove.websocket.v1``) by the Foxglove SDK's server, while the fleet flies.

Loopback by default: the server has no authentication, so binding another interface is the
operator's explicit choice (docs/visualisation.md).
"""

from __future__ import annotations

import foxglove

DEFAULT_LIVE = "127.0.0.1:8765"


def parse_host_port(spec: str) -> tuple[str, int]:
    """``HOST:PORT`` (or ``PORT``, or ``[v6]:PORT``) → (host, port); ValueError with a reason."""
    spec = spec.strip()
    if spec.isdigit():
        host, port_s = "127.0.0.1", spec
    else:
        host, sep, port_s = spec.rpartition(":")
        if not sep or not host:
            raise ValueError(f"expected HOST:PORT like {DEFAULT_LIVE}, got {spec!r}")
        host = host.strip("[]")
    try:
        port = int(port_s)
    except ValueError:
        raise ValueError(f"port must be a number, got {port_s!r}") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"port must be in 0..65535, got {port}")
    return host, port


def start_live(spec: str, context: foxglove.Context, name: str = "usvfleet") -> foxglove.WebSocketServer:
    """A Foxglove WebSocket server for every channel of ``context`` (port 0: any free port;
    ``server.port()`` tells which)."""
    host, port = parse_host_port(spec)
    return foxglove.start_server(name=name, host=host, port=port, context=context)
