"""One MAVLink UDP endpoint of the boat (``udpin`` answers whoever talks to it, ``udpout``
pushes to a listener) and the counters of what came in. Each datagram is parsed on its own
(``comms.mavlink.parse_datagram``); whatever does not make a valid frame (garbage, truncated
frames, bad CRC, failed signature) is counted and dropped, never raised."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"  # MAVLink 2 framing: before pymavlink is imported

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from comms.mavlink import (
    COMP_AUTOPILOT,
    local_address,
    open_connection,
    parse_connection,
    parse_datagram,
    signature_matches,
)

from ..recordings import Tlog

__all__ = ["Counters", "Endpoint", "finite"]
from .stream_table import DEFAULT_RATES_HZ


@dataclass
class Counters:
    """What the stats file reports (counts since start)."""

    rx_messages: int = 0  # valid messages received (all endpoints)
    tx_messages: int = 0
    garbage: int = 0  # bytes that do not start a frame, malformed headers
    bad_crc: int = 0
    truncated: int = 0  # a datagram ending inside a frame
    unknown_msg: int = 0  # valid framing, message id not in the dialect
    nan_fields: int = 0  # NaN or infinite values in fields that are read
    unsigned_rejected: int = 0  # signing on: unsigned frames dropped
    bad_signature: int = 0  # signing on: signed with another key (or forged)
    replayed: int = 0  # signing on: our key's signature with an old timestamp (a replay)
    wrong_target: int = 0  # commands/setpoints for another system or component, ignored
    commands: int = 0  # COMMAND_LONG/COMMAND_INT/SET_MODE handled
    setpoints_accepted: int = 0
    setpoints_ignored: int = 0  # not in GUIDED, no EKF origin, unsupported mask/frame, NaN
    setpoints_astern: int = 0  # accepted setpoints that drive the boat backwards (speed_dir −1)
    setpoint_timeouts: int = 0
    handler_errors: int = 0  # exceptions while handling a valid message (a bug; first one on stderr)


def finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


class Endpoint:
    """One MAVLink UDP endpoint of the boat, with its own stream intervals (like Rover's SRn_*)."""

    def __init__(self, conn_str: str, sysid: int, counters: Counters, tlog: Tlog | None, peer_timeout_s: float = 5.0) -> None:
        self.kind, host, _ = parse_connection(conn_str)
        self.conn = open_connection(conn_str, sysid, COMP_AUTOPILOT, udp_timeout_s=peer_timeout_s)
        self.mav: mavlink.MAVLink = self.conn.mav
        if self.kind == "udpin":
            h, port = local_address(self.conn)
            self.address = f"udpin:{h}:{port}"
        else:
            self.address = conn_str
        self.counters = counters
        self.tlog = tlog
        self.interval_s: dict[str, float | None] = {name: None if hz is None else 1.0 / hz for name, hz in DEFAULT_RATES_HZ.items()}
        self.next_due: dict[str, float] = {name: 0.0 for name in DEFAULT_RATES_HZ}
        self.aligned = False  # stream schedule not yet started (no peer so far)

    def fileno(self) -> int:
        return self.conn.port.fileno()

    @property
    def has_peer(self) -> bool:
        """udpin sends only once someone has talked to it; udpout always has its destination."""
        return self.kind == "udpout" or bool(self.conn.clients)

    def close(self) -> None:
        try:
            self.conn.close()
        except OSError:
            pass

    # ---- sending -----------------------------------------------------------------------------
    def send(self, msg: mavlink.MAVLink_message, t_s: float) -> None:
        if not self.has_peer:
            return
        self.mav.send(msg)
        self.counters.tx_messages += 1
        if self.tlog is not None:
            self.tlog.write(msg.get_msgbuf(), t_s)

    # ---- receiving ---------------------------------------------------------------------------
    def receive(self, t_s: float, max_datagrams: int = 256) -> list[mavlink.MAVLink_message]:
        """Every valid message in the datagrams waiting now (bounded, non-blocking)."""
        out: list[mavlink.MAVLink_message] = []
        for _ in range(max_datagrams):
            try:
                data = self.conn.recv()
            except OSError:
                break
            if not data:
                break
            out.extend(self._parse(bytes(data), t_s))
        return out

    def _parse(self, data: bytes, t_s: float) -> list[mavlink.MAVLink_message]:
        mav, c = self.mav, self.counters
        msgs, truncated = parse_datagram(mav, data)
        if truncated:
            c.truncated += 1
        good = []
        for m in msgs:
            kind = m.get_type()
            if kind == "BAD_DATA":
                reason = str(getattr(m, "reason", ""))
                if "signature" in reason:
                    raw = bytes(m.data)
                    signed = len(raw) > 2 and raw[0] == mavlink.PROTOCOL_MARKER_V2 and raw[2] & mavlink.MAVLINK_IFLAG_SIGNED
                    if signed and mav.signing.secret_key and signature_matches(raw, mav.signing.secret_key):
                        c.replayed += 1  # our key's signature, an old timestamp: a recording played back
                    elif signed:
                        c.bad_signature += 1
                    else:
                        c.unsigned_rejected += 1
                elif "CRC" in reason:
                    c.bad_crc += 1
                else:
                    c.garbage += 1
            elif kind == "UNKNOWN" or m.get_msgId() < 0 or isinstance(m, mavlink.MAVLink_unknown):
                c.unknown_msg += 1
            else:
                c.rx_messages += 1
                if self.tlog is not None:
                    self.tlog.write(m.get_msgbuf(), t_s)
                good.append(m)
        return good
