"""COMMAND_LONG / COMMAND_INT as Rover answers them (arm, modes, reposition, home, message
intervals and requests), each with its COMMAND_ACK result."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"  # MAVLink 2 framing: before pymavlink is imported


import pymap3d
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from missionfile import Home

from ..autopilot import FORCE_ARM_MAGIC, Mode, Result
from .link import Endpoint, finite
from .stream_table import STREAMS
from .streams import Streams


class Commands(Streams):
    """MAV_CMD_* handling (GCS_MAVLINK_Rover::handle_command_*)."""

    # ---- commands -------------------------------------------------------------------------------
    def command(self, cmd: int, p: tuple[float, ...], lat_lon: tuple[int, int] | None, ep: Endpoint, t_s: float) -> Result:
        ap = self.ap
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if not finite(p[0]):
                self.c.nan_fields += 1
                return Result.FAILED
            force = finite(p[1]) and int(p[1]) == FORCE_ARM_MAGIC
            if p[0] == 1.0:
                return ap.arm(True, t_s, force=force)
            if p[0] == 0.0:
                return ap.arm(False, t_s, force=force)
            return Result.UNSUPPORTED
        if cmd == mavlink.MAV_CMD_DO_SET_MODE:
            if not finite(p[0], p[1]):
                self.c.nan_fields += 1
                return Result.FAILED
            if not int(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return Result.UNSUPPORTED
            return ap.set_mode(int(p[1]), t_s)
        if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            if not finite(p[0], p[1]):
                self.c.nan_fields += 1
                return Result.FAILED
            return self.set_interval(int(p[0]), p[1], ep, t_s)
        if cmd == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            if not finite(p[0]):
                self.c.nan_fields += 1
                return Result.FAILED
            name = STREAMS.get(int(p[0]))
            if name is None:
                return Result.UNSUPPORTED
            iv = ep.interval_s[name]
            ep.send(ep.mav.message_interval_encode(int(p[0]), -1 if iv is None else int(round(iv * 1e6))), t_s)
            return Result.ACCEPTED
        if cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            if not finite(p[0]):
                self.c.nan_fields += 1
                return Result.FAILED
            msg = self.one_off(int(p[0]), ep, t_s)
            if msg is None:
                return Result.UNSUPPORTED
            ep.send(msg, t_s)
            return Result.ACCEPTED
        if cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            version = self.one_off(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, ep, t_s)
            if version is not None:
                ep.send(version, t_s)
            return Result.ACCEPTED
        if cmd == mavlink.MAV_CMD_GET_HOME_POSITION:
            if not ap.home_set:
                return Result.FAILED
            ep.send(self._home_position(ep, t_s), t_s)
            return Result.ACCEPTED
        if cmd == mavlink.MAV_CMD_DO_REPOSITION:
            return self.do_reposition(p, lat_lon, t_s)
        if cmd == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            if not finite(p[0], p[1]):
                self.c.nan_fields += 1
                return Result.FAILED
            if int(p[0]) in (mavlink.SPEED_TYPE_CLIMB_SPEED, mavlink.SPEED_TYPE_DESCENT_SPEED) or int(p[0]) > 3:
                return Result.DENIED
            return Result.ACCEPTED if ap.set_desired_speed(p[1]) else Result.FAILED
        if cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return Result.ACCEPTED if ap.set_mode(Mode.RTL, t_s) == Result.ACCEPTED else Result.FAILED
        if cmd == mavlink.MAV_CMD_MISSION_START:
            if finite(p[0], p[1]) and (p[0] != 0 or p[1] != 0):
                return Result.DENIED  # first/last item not supported (Rover)
            return Result.ACCEPTED if ap.set_mode(Mode.AUTO, t_s) == Result.ACCEPTED else Result.FAILED
        if cmd == mavlink.MAV_CMD_DO_SET_HOME:
            return self.do_set_home(p, lat_lon, t_s)
        return Result.UNSUPPORTED

    def do_reposition(self, p: tuple[float, ...], lat_lon: tuple[int, int] | None, t_s: float) -> Result:
        """GCS_MAVLINK_Rover::handle_command_int_do_reposition: DENIED out of GUIDED without the
        CHANGE_MODE flag or at (0, 0); GUIDED entered if asked; param1 > 0 sets the speed."""
        ap = self.ap
        change = finite(p[1]) and int(p[1]) & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
        if ap.mode != Mode.GUIDED and not change:
            return Result.DENIED
        if lat_lon is None or lat_lon == (0, 0):
            return Result.DENIED
        local = self.to_local(*lat_lon)
        if local is None:
            return Result.DENIED
        if ap.mode != Mode.GUIDED and ap.set_mode(Mode.GUIDED, t_s) != Result.ACCEPTED:
            return Result.FAILED
        speed = p[0] if finite(p[0]) and p[0] > 0 else None
        return Result.ACCEPTED if ap.go_to(local[0], local[1], t_s, speed) else Result.FAILED

    def do_set_home(self, p: tuple[float, ...], lat_lon: tuple[int, int] | None, t_s: float) -> Result:
        """MAV_CMD_DO_SET_HOME: param1 1 = here, else the given point. The EKF origin stays."""
        if finite(p[0]) and int(p[0]) == 1:
            x, y = self.nav_ne
            lat, lon, _ = pymap3d.ned2geodetic(x, y, 0.0, self.origin.lat, self.origin.lon, self.origin.alt_m)
        elif lat_lon is not None and lat_lon != (0, 0) and self.to_local(*lat_lon) is not None:
            lat, lon = lat_lon[0] * 1e-7, lat_lon[1] * 1e-7
        else:
            return Result.FAILED
        self.home = Home(lat=float(lat), lon=float(lon), alt_m=self.home.alt_m)
        local = self.to_local(int(round(lat * 1e7)), int(round(lon * 1e7)))
        assert local is not None
        self.ap.set_home(local, lock=True)  # Rover's set_home(loc, lock=true)
        self._home_version = self.ap.home_version
        self._home_announced = False  # HOME_POSITION goes out again
        return Result.ACCEPTED
