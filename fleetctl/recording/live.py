"""``fleetctl mission --live [HOST:PORT]``: the recording's channels served over the Foxglove
WebSocket protocol (``foxglove.websocket.v1``) by the Foxglove SDK's server, while the fleet flies.

Loopback by default: the server has no authentication, so binding another interface is the
operator's explicit choice (docs/visualisation.md).
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import foxglove
from foxglove.websocket import ChannelView, Client, ServerListener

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


class Viewers(ServerListener):
    """The live viewers' open subscriptions, counted from the server's callbacks (on its own
    threads); ``on_first`` is called when the first opens."""

    def __init__(self, on_first: Callable[[], None] = lambda: None) -> None:
        self.open = 0
        self._on_first = on_first
        self._lock = threading.Lock()

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        with self._lock:
            self.open += 1
            first = self.open == 1
        if first:
            self._on_first()

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        with self._lock:
            self.open = max(0, self.open - 1)


def start_live(spec: str, context: foxglove.Context, name: str = "usvfleet", viewers: Viewers | None = None) -> foxglove.WebSocketServer:
    """A Foxglove WebSocket server for every channel of ``context`` (port 0: any free port;
    ``server.port()`` tells which); ``viewers`` counts its subscriptions."""
    host, port = parse_host_port(spec)
    return foxglove.start_server(name=name, host=host, port=port, context=context, server_listener=viewers)


def check_live(spec: str) -> tuple[str, int]:
    """``--live``'s argument parsed, and its address free to listen on now (ValueError: why not)."""
    import socket

    host, port = parse_host_port(spec)
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise ValueError(f"{spec}: unknown host ({exc.strerror})") from None
    fam, _, _, _, addr = infos[0]
    with socket.socket(fam, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(addr)
        except OSError as exc:
            raise ValueError(f"{spec}: cannot listen there: {exc.strerror or exc}") from None
    return host, port
