"""The boat as its MAVLink peers see it: the glue between the endpoints, the
:class:`~vehicle_sim.autopilot.Autopilot` state machine, the GPS and the plant. Each received
message is dispatched to its service (streams, commands, setpoints, parameters, missions, FTP);
no loop and no clock of its own: every call takes the emulated time."""

from __future__ import annotations

import logging
import os

os.environ["MAVLINK20"] = "1"  # MAVLink 2 framing: before pymavlink is imported

import struct
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from comms.mavlink import COMP_AUTOPILOT, setup_signing

from ..autopilot import Mode, Result, decode_attitude_target
from .link import Endpoint, finite
from .missions import MissionProtocol, ftp_reply
from .parameters import ParamProtocol
from .setpoints import Setpoints

log = logging.getLogger("vehicle_sim")
__all__ = ["MavlinkVehicle"]


class MavlinkVehicle(Setpoints):
    """The boat as its MAVLink peers see it: telemetry out, commands and setpoints in."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.params_proto = ParamProtocol(self)
        self.missions = MissionProtocol(self)

    def hold_before_exit(self, t_s: float) -> None:
        """The emulator is about to end with its launcher (``--die-with-parent``): the boat stops
        in HOLD, as Rover's failsafe would leave it, and says so in a heartbeat on every link, so
        the tlog ends in HOLD and a ground station sees the last mode."""
        self.ap.set_mode(int(Mode.HOLD), t_s, reason="exit")
        for ep in self.endpoints:
            hb = self._build("HEARTBEAT", ep, t_s)
            if hb is not None:
                ep.send(hb, t_s)

    # ---- receiving ----------------------------------------------------------------------------
    def handle_readable(self, t_s: float, fds: set[int] | None = None) -> None:
        for ep in self.endpoints:
            if fds is not None and ep.fileno() not in fds:
                continue
            for msg in ep.receive(t_s):
                try:
                    self.handle(msg, ep, t_s)
                except (ValueError, OverflowError, TypeError, struct.error):
                    self.c.garbage += 1  # a field we could not use (out of range for a reply...)
                except Exception as exc:  # a bug must not sink the boat: count it, say it once
                    self.c.handler_errors += 1
                    if self.c.handler_errors == 1:
                        log.warning("%s not handled: %r", msg.get_type(), exc)

    def _for_us(self, msg: mavlink.MAVLink_message) -> bool:
        ok = msg.target_system in (0, self.sysid) and getattr(msg, "target_component", 0) in (0, COMP_AUTOPILOT)
        if not ok:
            self.c.wrong_target += 1
        return ok

    TARGETED = frozenset({
        "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET", "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT",
        "MISSION_REQUEST", "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT",
        "MISSION_ACK", "REQUEST_DATA_STREAM", "SETUP_SIGNING", "SET_ATTITUDE_TARGET",
        "SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT", "COMMAND_LONG", "COMMAND_INT",
        "RC_CHANNELS_OVERRIDE",
    })

    def handle(self, msg: mavlink.MAVLink_message, ep: Endpoint, t_s: float) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            # Rover's GCS failsafe counts only SYSID_MYGCS's heartbeats (GCS_Common: sysid_myggcs_seen)
            if msg.get_srcSystem() == int(self.params["SYSID_MYGCS"]):
                self.ap.gcs_heartbeat(t_s)
            return
        if kind == "TIMESYNC":
            if msg.tc1 == 0:  # a request: answer with our time (ns), echoing theirs
                ep.send(ep.mav.timesync_encode(int(t_s * 1e9) + 1, msg.ts1), t_s)
            return
        if kind == "FILE_TRANSFER_PROTOCOL":
            if msg.target_system in (0, self.sysid):
                ep.send(ftp_reply(msg, ep), t_s)
            return
        if kind in self.TARGETED and not self._for_us(msg):
            return
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self.c.commands += 1
            if kind == "COMMAND_LONG":
                params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
                lat_lon = (int(round(msg.param5 * 1e7)), int(round(msg.param6 * 1e7))) if finite(msg.param5, msg.param6) else None
            else:
                params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
                lat_lon = (int(msg.x), int(msg.y))
            result = self.command(msg.command, params, lat_lon, ep, t_s)
            ep.send(ep.mav.command_ack_encode(msg.command, int(result), 0, 0, msg.get_srcSystem(), msg.get_srcComponent()), t_s)
            return
        if kind == "SET_MODE":
            if msg.target_system != self.sysid:  # SET_MODE has no target component
                self.c.wrong_target += 1
                return
            self.c.commands += 1
            if msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                result = self.ap.set_mode(msg.custom_mode, t_s)
            else:
                result = Result.UNSUPPORTED
            # ArduPilot answers SET_MODE with a COMMAND_ACK whose command is the message id (11)
            ep.send(ep.mav.command_ack_encode(mavlink.MAVLINK_MSG_ID_SET_MODE, int(result), 0, 0, msg.get_srcSystem(), msg.get_srcComponent()), t_s)
            return
        if kind in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"):
            self.setpoint_since_mark = True  # lockstep: the step's setpoint is in (vehicle_sim/lockstep.py)
            self.setpoint(msg, t_s)
            return
        if kind == "RC_CHANNELS_OVERRIDE":  # handle_rc_channels_override: only from SYSID_MYGCS (vehicle_sim/rc.py)
            if msg.get_srcSystem() == int(self.params["SYSID_MYGCS"]):
                self.ap.rc_override([getattr(msg, f"chan{i}_raw") for i in range(1, 19)], t_s)
            return
        if kind == "SET_ATTITUDE_TARGET":
            if self.ap.mode != Mode.GUIDED:
                self.ap.reject_setpoint()
                return
            target = decode_attitude_target(msg.type_mask, tuple(msg.q), msg.body_yaw_rate, msg.thrust, self.ap.speed_default_mps)
            if target is None:
                self.ap.reject_setpoint()
                return
            self._take(target, t_s)
            return
        if kind == "REQUEST_DATA_STREAM":
            self.request_data_stream(msg.req_stream_id, msg.req_message_rate, msg.start_stop, ep, t_s)
            return
        if kind == "SETUP_SIGNING":
            key = bytes(msg.secret_key)
            for e in self.endpoints:
                if any(key):
                    setup_signing(e.conn, key, initial_timestamp=msg.initial_timestamp or None)
                else:
                    e.conn.disable_signing()  # an all-zero key turns signing off (MAVLink spec)
            self.statustext(6, "Signing on" if any(key) else "Signing off", t_s)
            return
        if self.params_proto.handle(msg, ep, t_s):
            return
        self.missions.handle(msg, ep, t_s)
