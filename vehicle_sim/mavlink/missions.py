"""The mission protocol (waypoints, fence, rally; item 0 is home) and a MAVLink FTP that says no
at once, so QGroundControl and MAVProxy fall back to the parameter protocol instead of timing
out. ArduPilot: libraries/GCS_MAVLink/MissionItemProtocol*.cpp, GCS_FTP.cpp. Replies go to the
endpoint the request came from, addressed to its sender."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"  # MAVLink 2 framing: before pymavlink is imported

from dataclasses import dataclass, field
from typing import Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ..autopilot import Autopilot, MissionItem
from .link import Endpoint

__all__ = ["MissionProtocol", "ftp_reply"]


class MissionHost(Protocol):
    """What the mission protocol needs of the vehicle."""

    ap: Autopilot

    def home_item(self) -> MissionItem: ...

    def set_mission(self, items: list[MissionItem]) -> None: ...

    def send_mission_current(self, t_s: float) -> None: ...

    def guided_go_to(self, lat_e7: int, lon_e7: int, t_s: float, speed_mps: float | None = None) -> bool: ...

    def statustext(self, severity: int, text: str, t_s: float) -> None: ...




MISSION, FENCE, RALLY = 0, 1, 2  # MAV_MISSION_TYPE


MAV_MISSION_ACCEPTED, MAV_MISSION_ERROR, MAV_MISSION_UNSUPPORTED, MAV_MISSION_INVALID_SEQUENCE = 0, 1, 3, 13


UPLOAD_TIMEOUT_S = 8.0  # emulated s without the next item: the upload is abandoned (ArduPilot: 8 s)
# emulated s: the item wanted is asked for again (ArduPilot: 1 s plus the link's stream slowdown)
REREQUEST_S = 1.0


FTP_OPEN_FILE_RO, FTP_TERMINATE_SESSION, FTP_RESET_SESSIONS = 4, 1, 3


FTP_ACK, FTP_NAK = 128, 129


FTP_ERR_FILE_NOT_FOUND = 10


def ftp_reply(msg: mavlink.MAVLink_message, ep: Endpoint) -> mavlink.MAVLink_message:
    """MAVLink FTP: ACK a session reset/terminate, NAK everything else with FileNotFound (no
    file system here), so a ground station falls back to the parameter protocol at once."""
    p = list(msg.payload) + [0] * (251 - len(msg.payload))
    seq = (p[0] | p[1] << 8) + 1
    opcode = p[3]
    out = [0] * 251
    out[0], out[1], out[2] = seq & 0xFF, (seq >> 8) & 0xFF, p[2]
    out[5] = opcode  # req_opcode
    if opcode in (FTP_TERMINATE_SESSION, FTP_RESET_SESSIONS):
        out[3], out[4] = FTP_ACK, 0
    else:
        out[3], out[4], out[12] = FTP_NAK, 1, FTP_ERR_FILE_NOT_FOUND
    return ep.mav.file_transfer_protocol_encode(0, msg.get_srcSystem(), msg.get_srcComponent(), out)


@dataclass
class _Upload:
    mission_type: int
    count: int
    src: tuple[int, int]
    ep: Endpoint
    last_s: float
    items: list[MissionItem] = field(default_factory=list)
    requested_s: float = -1e9  # when the item wanted was last asked for


class MissionProtocol:
    """Upload and download of MISSION_ITEM(_INT) for waypoints (item 0 = home), fences and
    rally points; MISSION_CLEAR_ALL, MISSION_SET_CURRENT; MISSION_ITEM(_INT) with current=2 is
    a GUIDED go-to (``handle_guided_request``)."""

    def __init__(self, vehicle: MissionHost) -> None:
        self.v = vehicle
        self.stored: dict[int, list[MissionItem]] = {FENCE: [], RALLY: []}
        self.upload: _Upload | None = None

    def items(self, mission_type: int) -> list[MissionItem]:
        """What a download sends: for waypoints home first, then the autopilot's items."""
        if mission_type == MISSION:
            return [self.v.home_item()] + list(self.v.ap.mission)
        return self.stored.get(mission_type, [])

    def _ack(self, ep: Endpoint, to: tuple[int, int], result: int, mission_type: int, t_s: float) -> None:
        ep.send(ep.mav.mission_ack_encode(to[0], to[1], result, mission_type), t_s)

    def _request(self, up: _Upload, t_s: float) -> None:
        seq = len(up.items)
        up.requested_s = t_s
        up.ep.send(up.ep.mav.mission_request_int_encode(up.src[0], up.src[1], seq, up.mission_type), t_s)

    def handle(self, msg: mavlink.MAVLink_message, ep: Endpoint, t_s: float) -> bool:
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = int(getattr(msg, "mission_type", 0))
        if kind == "MISSION_REQUEST_LIST":
            ep.send(ep.mav.mission_count_encode(src[0], src[1], len(self.items(mtype)), mtype), t_s)
            return True
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            items = self.items(mtype)
            if not 0 <= msg.seq < len(items):
                self._ack(ep, src, MAV_MISSION_INVALID_SEQUENCE, mtype, t_s)
                return True
            it = items[msg.seq]
            current = 1 if (mtype == MISSION and msg.seq == self.v.ap.mission_current) else 0
            if kind == "MISSION_REQUEST_INT":
                out = ep.mav.mission_item_int_encode(
                    src[0], src[1], it.seq, it.frame, it.command, current, it.autocontinue, *it.params, it.lat_e7, it.lon_e7, it.alt_m, mtype
                )
            else:
                out = ep.mav.mission_item_encode(
                    src[0], src[1], it.seq, it.frame, it.command, current, it.autocontinue, *it.params,
                    it.lat_e7 * 1e-7, it.lon_e7 * 1e-7, it.alt_m, mtype,
                )
            ep.send(out, t_s)
            return True
        if kind == "MISSION_COUNT":
            if mtype not in (MISSION, FENCE, RALLY):
                self._ack(ep, src, MAV_MISSION_UNSUPPORTED, mtype, t_s)
                return True
            if msg.count == 0:
                self._commit(mtype, [])
                self._ack(ep, src, MAV_MISSION_ACCEPTED, mtype, t_s)
                return True
            self.upload = _Upload(mtype, int(msg.count), src, ep, t_s)
            self._request(self.upload, t_s)
            return True
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            if kind == "MISSION_ITEM_INT":
                lat_e7, lon_e7 = int(msg.x), int(msg.y)
            else:
                lat_e7, lon_e7 = int(round(msg.x * 1e7)), int(round(msg.y * 1e7))
            if msg.current == 2:  # guided go-to: GCS_MAVLINK::handle_mission_item → handle_guided_request
                ok = self.v.guided_go_to(lat_e7, lon_e7, t_s)
                self._ack(ep, src, MAV_MISSION_ACCEPTED if ok else MAV_MISSION_ERROR, mtype, t_s)
                return True
            if msg.current == 3:  # change altitude only: nothing for a boat
                self._ack(ep, src, MAV_MISSION_ACCEPTED, mtype, t_s)
                return True
            up = self.upload
            if up is None or up.mission_type != mtype or src != up.src:
                self._ack(ep, src, MAV_MISSION_ERROR, mtype, t_s)
                return True
            if msg.seq != len(up.items):
                self._request(up, t_s)  # out of order or repeated: ask again for the one we need
                return True
            up.items.append(MissionItem(
                seq=int(msg.seq), frame=int(msg.frame), command=int(msg.command),
                params=(float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4)),
                lat_e7=lat_e7, lon_e7=lon_e7, alt_m=float(msg.z), autocontinue=int(msg.autocontinue),
            ))
            up.last_s = t_s
            if len(up.items) < up.count:
                self._request(up, t_s)
                return True
            self.upload = None
            self._commit(mtype, up.items)
            self._ack(ep, src, MAV_MISSION_ACCEPTED, mtype, t_s)
            return True
        if kind == "MISSION_CLEAR_ALL":
            self._commit(mtype, [])
            self._ack(ep, src, MAV_MISSION_ACCEPTED, mtype, t_s)
            return True
        if kind == "MISSION_SET_CURRENT":
            if self.v.ap.set_mission_current(int(msg.seq), t_s):
                self.v.send_mission_current(t_s)
            else:
                self._ack(ep, src, MAV_MISSION_INVALID_SEQUENCE, MISSION, t_s)
            return True
        if kind == "MISSION_ACK":
            return True  # the end of a download: nothing to do
        return False

    def expire(self, t_s: float) -> None:
        """Abandon an upload whose next item has not come for UPLOAD_TIMEOUT_S; until then ask
        again for it every REREQUEST_S, as ArduPilot's MissionItemProtocol::update does (a
        request lost on the way, a ground station's full socket, no longer ends the upload)."""
        up = self.upload
        if up is None:
            return
        if t_s - up.last_s > UPLOAD_TIMEOUT_S:
            self.upload = None
        elif t_s - up.requested_s >= REREQUEST_S:
            self._request(up, t_s)

    def _commit(self, mission_type: int, items: list[MissionItem]) -> None:
        if mission_type == MISSION:
            # item 0 is home: ArduPilot keeps its own home, the plan starts at item 1
            self.v.set_mission([it for it in items if it.seq > 0])
        else:
            self.stored[mission_type] = list(items)
