"""GUIDED setpoints: SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT (frames, type_mask rules)
(GCS_MAVLINK_Rover::handle_set_position_target_*)."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"  # MAVLink 2 framing: before pymavlink is imported

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ..autopilot import GuidedTarget, Mode, decode_position_target
from .commands import Commands

SETPOINT_FRAMES_LOCAL = (
    mavlink.MAV_FRAME_LOCAL_NED,
    mavlink.MAV_FRAME_LOCAL_OFFSET_NED,
    mavlink.MAV_FRAME_BODY_NED,
    mavlink.MAV_FRAME_BODY_OFFSET_NED,
)


SETPOINT_FRAMES_GLOBAL = (
    mavlink.MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    mavlink.MAV_FRAME_GLOBAL_INT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
)


class Setpoints(Commands):
    """Setpoints in GUIDED, refused (and counted) anywhere else."""

    # ---- setpoints ------------------------------------------------------------------------------
    def setpoint(self, msg: mavlink.MAVLink_message, t_s: float) -> None:
        """GCS_MAVLINK_Rover::handle_set_position_target_*: GUIDED only (armed or not), LOCAL_NED
        only once the EKF origin is set, the supported frames, then Rover's type_mask rules."""
        ap = self.ap
        if ap.mode != Mode.GUIDED:
            ap.reject_setpoint()
            return
        pos, psi = self.nav_ne, self.plant.heading_rad
        frame, mask = msg.coordinate_frame, msg.type_mask
        body = False
        local_ned = msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
        if local_ned:
            if not ap.ekf_origin_set or frame not in SETPOINT_FRAMES_LOCAL:
                ap.reject_setpoint()
                return
            x, y = float(msg.x), float(msg.y)
            if frame in (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED):
                body = True
                c, s = math.cos(psi), math.sin(psi)
                x, y = pos[0] + x * c - y * s, pos[1] + x * s + y * c  # Rover: both body frames offset from here
            elif frame == mavlink.MAV_FRAME_LOCAL_OFFSET_NED:
                x, y = pos[0] + x, pos[1] + y
        else:
            if frame not in SETPOINT_FRAMES_GLOBAL:
                ap.reject_setpoint()
                return
            x = y = 0.0
            if not mask & 3:  # position used: degE7 → local NED about the origin (pymap3d, not by hand)
                local = self.to_local(msg.lat_int, msg.lon_int)
                if local is None:
                    ap.reject_setpoint()
                    return
                x, y = local
        target = decode_position_target(
            mask, body, psi, x, y, float(msg.vx), float(msg.vy), float(msg.yaw), float(msg.yaw_rate), ap.speed_default_mps
        )
        if target is None or isinstance(target, str):
            if target == "non-finite field":
                self.c.nan_fields += 1
            elif target == "acceleration":
                name = "SET_POSITION_TARGET_LOCAL_NED" if local_ned else "SET_POSITION_TARGET_GLOBAL_INT"
                self.statustext(6, f"Ignoring {name}; set ACC_IGNORE in mask", t_s)
            ap.reject_setpoint()
            return
        self._take(target, t_s)

    def _take(self, target: GuidedTarget, t_s: float) -> None:
        if target.speed_mps < 0:
            self.c.setpoints_astern += 1
        self.ap.guided_setpoint(target, t_s)
