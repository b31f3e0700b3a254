"""The agent's side of its boat's MAVLink link: what an onboard computer does with an ArduPilot
Rover (or our emulator, which must not be told apart): heartbeats, message intervals, GUIDED and
arming with COMMAND_ACKs checked and retried, speed-and-heading setpoints, and the boat's own
state from GLOBAL_POSITION_INT converted to the mission's local NED frame with pymap3d, used
only while the autopilot's EKF says its position is good (EKF_STATUS_REPORT).

The setpoint encoding (docs/emulator.md, "Setpoints"): SET_POSITION_TARGET_LOCAL_NED, frame
LOCAL_NED, type_mask 3559 — the velocity alone, vx = u cos ψ, vy = u sin ψ. Rover
(GCS_MAVLink_Rover.cpp, handle_set_position_target_local_ned) takes speed = ‖v‖ ≥ 0 (capped at
WP_SPEED) and heading = atan2(vy, vx), and sets speed_dir = −1 (astern) only when yaw or yaw
rate is used together with vx < 0: with yaw masked out the boat drives forward in every
heading. (Mask 2535, velocity + yaw, drove a real Rover astern whenever |ψ| > 90°.) A zero
vector would mean "heading North" to Rover, so a zero speed goes as yaw only (mask 2559).

The socket is connected to the autopilot's address (datagrams from anyone else are dropped by
the kernel) and each datagram is parsed on its own (comms.mavlink.parse_datagram).

Nothing here blocks for long: :meth:`AutopilotLink.pump` reads whatever has arrived; the command
helpers wait for their ACK for a bounded time, pumping meanwhile. Times that decide anything
(a position's receipt, the heartbeats') are comms.timebase's, so in lockstep they are the
supervisor's step; the ACK wait's bound is real wall time (the emulator answers while the
fleet's clock stands still).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import pymap3d
from pymavlink import mavutil  # noqa: E402  (comms.mavlink set MAVLink 2 before this import)

from comms import timebase
from comms.mavlink import (
    COMP_AUTOPILOT,
    COMP_ONBOARD,
    MASK_VELOCITY,
    MASK_YAW,
    enable_kernel_timestamps,
    open_connection,
    parse_connection,
    parse_datagram,
    recv_stamped,
    restrict_to_peer,
    setup_signing,
)
from missionfile import Home
from missionfile.errors import RunFailed

MODE_HOLD, MODE_LOITER, MODE_RTL, MODE_GUIDED = 4, 5, 11, 15  # Rover custom_mode numbers
# Rover's custom_mode numbers (Rover/mode.h, enum Number), for messages
MODE_NAMES = {0: "MANUAL", 1: "ACRO", 3: "STEERING", 4: "HOLD", 5: "LOITER", 6: "FOLLOW", 7: "SIMPLE", 8: "DOCK", 9: "CIRCLE",
              10: "AUTO", 11: "RTL", 12: "SMART_RTL", 15: "GUIDED", 16: "INITIALISING"}
MODE_INITIALISING = 16
MODE_OF = {"hold": MODE_HOLD, "loiter": MODE_LOITER, "rtl": MODE_RTL}  # failsafe / abort actions → Rover modes


def mode_name(mode: int) -> str:
    return MODE_NAMES.get(mode, f"mode {mode}")
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MSG_GLOBAL_POSITION_INT = 33
MSG_EKF_STATUS_REPORT = 193
MAV_FRAME_LOCAL_NED = 1
SAFETY_ARMED = 128
EKF_POS_HORIZ_ABS, EKF_CONST_POS_MODE = 16, 128
MIN_SPEED_MPS = 1e-3  # below this a velocity has no direction: send the heading alone


@dataclass(frozen=True)
class OwnState:
    """The boat as its autopilot reports it, in the mission's local NED frame."""

    x_m: float
    y_m: float
    vn_mps: float
    ve_mps: float
    heading_rad: float
    time_boot_ms: int
    # its datagram's arrival: the kernel's stamp in real time (SO_TIMESTAMPNS, time.time()'s
    # clock), the step's time in lockstep (comms.timebase.wall_s())
    received_wall_s: float


class CommandFailed(RunFailed):
    pass


class AutopilotLink:
    """One MAVLink 2 connection to boat ``sysid``'s autopilot, as its onboard computer (comp 191)."""

    def __init__(self, conn: str, sysid: int, home: Home, *, signing_key: bytes | None = None, speedup: float = 1.0) -> None:
        self.sysid = sysid
        self.home = home
        self.speedup = speedup
        self.mav = open_connection(conn, source_system=sysid, source_component=COMP_ONBOARD)
        # each datagram stamped by the kernel on arrival (issue 27): a position's age then counts
        # the time it waited in the socket while the agent was busy (a parse-time stamp hid it)
        self._kernel_stamps = enable_kernel_timestamps(self.mav)
        self._rx_wall_s = 0.0  # the arrival of the datagram being parsed
        if parse_connection(conn)[0] == "udpout":
            restrict_to_peer(self.mav)  # only our autopilot's datagrams reach us
        if signing_key is not None:
            # sign what we send; accept only signed messages from the autopilot
            setup_signing(self.mav, signing_key)
        self.own: OwnState | None = None
        self.heartbeat_wall_s = 0.0
        # mode and armed as the agent knows them: the last HEARTBEAT's, or a command's it saw accepted since
        self.mode = -1
        self.armed = False
        self.reported_mode, self.reported_armed = -1, False  # the last HEARTBEAT's alone
        self.system_status = 0
        self.statustext: list[str] = []
        self.statustext_wall: list[float] = []  # time.time() each of statustext arrived
        # the autopilot's boot clock went back (time_boot_ms): it restarted; counted, the caller clears
        self.restarts = 0
        self._last_boot_ms: int | None = None
        self.ekf_flags: int | None = None  # last EKF_STATUS_REPORT flags (None: none heard)
        self.datagrams = 0
        self.truncated = 0
        self.positions_received = 0  # GLOBAL_POSITION_INT decoded
        self._acks: dict[int, int] = {}  # command → last result
        self._last_hb_sent = 0.0
        self.heartbeats_sent = 0
        # the autopilot's last SYSTEM_TIME (time_boot_ms): in lockstep the emulator's mark of a
        # step's end (comms/stepclock.py, fleetctl/onboard/lockstep.py); None: none heard
        self.system_time_ms: int | None = None
        self.setpoints_sent = 0
        # every message of our autopilot is also given to this (fleetctl/onboard/fence_upload.py: the mission protocol)
        self.listener: Callable[[Any], None] | None = None

    # ------------------------------------------------------------------ receiving
    def pump(self, max_datagrams: int = 1000) -> int:
        """Read every datagram that has arrived (each parsed on its own); returns how many
        valid messages they held."""
        count = 0
        for _ in range(max_datagrams):
            try:
                if self._kernel_stamps:
                    data, stamp = recv_stamped(self.mav)
                else:
                    data, stamp = self.mav.recv(), None
            except OSError:
                break
            if not data:
                break
            # in lockstep the logic's clock is the step's, not the kernel's
            self._rx_wall_s = stamp if stamp is not None and not timebase.in_lockstep() else timebase.wall_s()
            self.datagrams += 1
            msgs, truncated = parse_datagram(self.mav.mav, bytes(data))
            self.truncated += truncated
            for msg in msgs:
                if msg.get_type() != "BAD_DATA":
                    count += 1
                    self._on_message(msg)
        return count

    def _on_message(self, msg: object) -> None:
        if msg.get_srcSystem() != self.sysid:  # type: ignore[attr-defined]
            return
        kind = msg.get_type()  # type: ignore[attr-defined]
        if self.listener is not None:
            self.listener(msg)
        if kind == "HEARTBEAT" and msg.get_srcComponent() == COMP_AUTOPILOT:  # type: ignore[attr-defined]
            self.heartbeat_wall_s = timebase.wall_s()
            self.mode = self.reported_mode = int(msg.custom_mode)  # type: ignore[attr-defined]
            self.armed = self.reported_armed = bool(msg.base_mode & SAFETY_ARMED)  # type: ignore[attr-defined]
            self.system_status = int(msg.system_status)  # type: ignore[attr-defined]
        elif kind == "GLOBAL_POSITION_INT":
            m = msg
            n, e, _ = pymap3d.geodetic2ned(m.lat * 1e-7, m.lon * 1e-7, self.home.alt_m, self.home.lat, self.home.lon, self.home.alt_m)  # type: ignore[attr-defined]
            hdg = math.radians(m.hdg / 100.0) if m.hdg != 65535 else math.atan2(m.vy, m.vx)  # type: ignore[attr-defined]
            self.positions_received += 1
            boot = int(m.time_boot_ms)  # type: ignore[attr-defined]
            if self._last_boot_ms is not None and boot + 2000 < self._last_boot_ms:
                self.restarts += 1  # a new boot: the same autopilot, restarted
            self._last_boot_ms = boot
            self.own = OwnState(
                x_m=float(n), y_m=float(e), vn_mps=m.vx / 100.0, ve_mps=m.vy / 100.0,  # type: ignore[attr-defined]
                heading_rad=math.atan2(math.sin(hdg), math.cos(hdg)), time_boot_ms=int(m.time_boot_ms),  # type: ignore[attr-defined]
                received_wall_s=self._rx_wall_s,
            )
        elif kind == "SYSTEM_TIME":
            self.system_time_ms = int(msg.time_boot_ms)  # type: ignore[attr-defined]
        elif kind == "EKF_STATUS_REPORT":
            self.ekf_flags = int(msg.flags)  # type: ignore[attr-defined]
        elif kind == "COMMAND_ACK":
            self._acks[int(msg.command)] = int(msg.result)  # type: ignore[attr-defined]
        elif kind == "STATUSTEXT":
            self.statustext.append(str(msg.text))  # type: ignore[attr-defined]
            self.statustext_wall.append(timebase.wall_s())
            del self.statustext[:-50], self.statustext_wall[:-50]

    @property
    def position_healthy(self) -> bool:
        """The autopilot's EKF has an absolute horizontal position (not dead-reckoning on a
        lost fix). An autopilot that never sends EKF_STATUS_REPORT is trusted."""
        f = self.ekf_flags
        return f is None or (bool(f & EKF_POS_HORIZ_ABS) and not f & EKF_CONST_POS_MODE)

    def forget(self) -> None:
        """The autopilot is gone (in lockstep: it missed a step's mark, fleetctl/onboard/lockstep.py):
        no position, no heartbeat, until it speaks again."""
        self.own = None
        self.heartbeat_wall_s = 0.0

    def autopilot_age_wall_s(self) -> float:
        """Wall seconds since the last autopilot heartbeat (inf before the first)."""
        return math.inf if self.heartbeat_wall_s == 0 else timebase.wall_s() - self.heartbeat_wall_s

    # ------------------------------------------------------------------ sending
    def heartbeat(self, period_wall_s: float = 1.0) -> None:
        """The onboard computer's HEARTBEAT, at most every ``period_wall_s`` (feeds FS_GCS-like failsafes)."""
        now = timebase.wall_s()
        if now - self._last_hb_sent >= period_wall_s:
            self.mav.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self._last_hb_sent = now
            self.heartbeats_sent += 1

    def _command(self, command: int, params: tuple[float, ...], timeout_wall_s: float) -> int | None:
        self._acks.pop(command, None)
        p = (list(params) + [0.0] * 7)[:7]
        self.mav.mav.command_long_send(self.sysid, COMP_AUTOPILOT, command, 0, *p)
        end = time.time() + timeout_wall_s
        while time.time() < end:
            self.pump()
            if command in self._acks:
                return self._acks.pop(command)
            time.sleep(0.005)
        return None

    def command(self, command: int, params: tuple[float, ...], *, retries: int = 5, timeout_wall_s: float | None = None) -> None:
        """COMMAND_LONG until ACCEPTED; CommandFailed naming the result (or the silence) otherwise."""
        timeout = timeout_wall_s if timeout_wall_s is not None else max(0.3, 1.0 / self.speedup)
        last: int | None = None
        for _ in range(retries):
            last = self._command(command, params, timeout)
            if last == 0:
                return
            if last in (2, 3):  # DENIED / UNSUPPORTED will not change by asking again
                break
        what = "no COMMAND_ACK" if last is None else f"COMMAND_ACK result {last}"
        # the autopilot says why in a STATUSTEXT ("PreArm: GPS 1: Bad fix", "Mode change ... failed")
        why = next((t for t in reversed(self.statustext) if t.startswith(("PreArm:", "Arm:")) or "failed" in t), None)
        raise CommandFailed(f"boat {self.sysid}: command {command} failed: {what}" + (f" ({why})" if why else ""))

    def set_mode(self, mode: int) -> None:
        self.command(MAV_CMD_DO_SET_MODE, (1, mode))  # param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        # accepted: the autopilot is in it now (its next HEARTBEAT says so; one sent before the
        # ACK was read before it: a datagram stream keeps its order on one socket)
        self.mode = mode

    def arm(self, arm: bool = True) -> None:
        self.command(MAV_CMD_COMPONENT_ARM_DISARM, (1.0 if arm else 0.0,))
        self.armed = arm

    def recent_text(self, since_wall_s: float) -> list[str]:
        """The STATUSTEXTs received since ``since_wall_s`` (time.time()), oldest first."""
        return [t for t, w in zip(self.statustext, self.statustext_wall) if w >= since_wall_s]

    def set_message_interval(self, msg_id: int, rate_hz: float) -> None:
        # the interval is in emulated time on our emulator (and wall time on a real boat)
        self.command(MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, 1e6 / rate_hz))

    def stop_stream(self, msg_id: int) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL with interval −1: this link stops receiving ``msg_id``."""
        self.command(MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, -1.0))

    def send_speed_heading(self, speed_mps: float, heading_rad: float, time_boot_ms: int = 0) -> None:
        """SET_POSITION_TARGET_LOCAL_NED, type_mask 3559: the velocity alone gives speed and
        heading, so Rover drives forward in every heading (module docstring); speed 0: yaw only."""
        if speed_mps >= MIN_SPEED_MPS:
            mask, vx, vy = MASK_VELOCITY, speed_mps * math.cos(heading_rad), speed_mps * math.sin(heading_rad)
        else:
            mask, vx, vy = MASK_YAW, 0.0, 0.0
        self.mav.mav.set_position_target_local_ned_send(
            time_boot_ms, self.sysid, COMP_AUTOPILOT, MAV_FRAME_LOCAL_NED, mask,
            0.0, 0.0, 0.0, vx, vy, 0.0, 0.0, 0.0, 0.0, heading_rad, 0.0,
        )
        self.setpoints_sent += 1

    def close(self) -> None:
        try:
            self.mav.close()
        except OSError:
            pass
