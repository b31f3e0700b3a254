"""A ground station outside the fleet for tests: sysid 255 on the supervisor's ``--gcs`` port.

Every emulator pushes its MAVLink to that one UDP port (``fleetctl mission --gcs
udpout:127.0.0.1:PORT``); the ground station learns each boat's address from its HEARTBEATs and
commands one boat at a time, as QGroundControl or MAVProxy would (DO_SET_MODE, PARAM_SET,
arming, its own HEARTBEATs for the GCS failsafe)."""

from __future__ import annotations

import os
import socket
import threading
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

GCS_SYSID = 255


class GroundStation:
    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=190)
        self.mav.robust_parsing = True
        self.addr: dict[int, tuple[str, int]] = {}
        self.mode: dict[int, int] = {}
        self.armed: dict[int, bool] = {}
        self.acks: list[tuple[int, int, int]] = []  # (sysid, command, result)
        self.texts: list[tuple[int, str]] = []
        self._stop = threading.Event()
        self.heartbeat_to: set[int] = set()  # boats this station sends its 1 Hz HEARTBEAT to
        # in the boats' time (their time_boot_ms), as a ground station's 1 Hz is at sea: a fleet in
        # lockstep or at a speedup runs its clock faster than the wall's
        self.heartbeat_period_s = 1.0
        self.boat_s = 0.0  # the latest time_boot_ms heard from any boat's autopilot [s]
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @property
    def endpoint(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def _run(self) -> None:
        last_hb = -1e9
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65536)
            except TimeoutError:
                data = b""
            except OSError:
                return
            for msg in (self.mav.parse_buffer(data) or []) if data else []:
                sid, kind = msg.get_srcSystem(), msg.get_type()
                if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
                    self.addr[sid] = addr
                    self.mode[sid] = msg.custom_mode
                    self.armed[sid] = bool(msg.base_mode & 128)
                elif kind == "COMMAND_ACK":
                    self.acks.append((sid, msg.command, msg.result))
                elif kind == "STATUSTEXT":
                    self.texts.append((sid, msg.text))
                if msg.get_srcComponent() == 1 and hasattr(msg, "time_boot_ms"):
                    self.boat_s = max(self.boat_s, msg.time_boot_ms / 1000.0)
            if self.boat_s - last_hb >= self.heartbeat_period_s or self.boat_s < last_hb:
                last_hb = self.boat_s
                for sid in list(self.heartbeat_to):
                    self._send(sid, self.mav.heartbeat_encode(6, 8, 0, 0, 4))  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID

    def _send(self, sysid: int, msg) -> None:
        if sysid in self.addr:
            self.sock.sendto(msg.pack(self.mav), self.addr[sysid])

    def sleep_boat_s(self, dt_s: float, timeout_wall_s: float = 60.0) -> None:
        """Wait until the boats' clock has advanced ``dt_s`` (whatever the fleet's pace: real
        time, a speedup or lockstep); AssertionError after ``timeout_wall_s`` of wall time."""
        until = self.boat_s + dt_s
        end = time.time() + timeout_wall_s
        while self.boat_s < until:
            assert time.time() < end, f"the boats' clock stood at {self.boat_s:.1f} s, waiting for {until:.1f} s"
            time.sleep(0.01)

    def wait_boats(self, ids: set[int], timeout_s: float) -> bool:
        end = time.time() + timeout_s
        while time.time() < end and not ids <= set(self.addr):
            time.sleep(0.05)
        return ids <= set(self.addr)

    def command(self, sysid: int, command: int, *params: float, timeout_s: float = 3.0) -> int | None:
        """COMMAND_LONG to boat ``sysid``, re-sent until its COMMAND_ACK; the result (None: none)."""
        p = (list(params) + [0.0] * 7)[:7]
        n0 = len(self.acks)
        end = time.time() + timeout_s
        while time.time() < end:
            self._send(sysid, self.mav.command_long_encode(sysid, 1, command, 0, *p))
            t_try = time.time() + 0.3
            while time.time() < t_try:
                for s, c, r in self.acks[n0:]:
                    if s == sysid and c == command:
                        return r
                time.sleep(0.01)
        return None

    def set_mode(self, sysid: int, mode: int) -> int | None:
        return self.command(sysid, 176, 1, mode)  # MAV_CMD_DO_SET_MODE, custom mode

    def set_param(self, sysid: int, name: str, value: float) -> None:
        for _ in range(3):
            self._send(sysid, self.mav.param_set_encode(sysid, 1, name.encode(), value, 9))
            time.sleep(0.05)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.sock.close()
