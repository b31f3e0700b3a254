"""The boat's MAVLink side, its state: what every service (streams, commands, setpoints,
parameters, missions) reads: the autopilot, the plant, the GPS, home and the EKF origin, the
endpoints, the counters; the position the autopilot believes and its geodetic form. One class
split by service across the files of this package, as ArduPilot's GCS_MAVLINK is
(GCS_Common.cpp, GCS_Param.cpp, MissionItemProtocol*.cpp); the chain is
core ← streams ← commands ← setpoints ← vehicle."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"  # MAVLink 2 framing: before pymavlink is imported

import math
from collections.abc import Callable, Collection
from dataclasses import asdict

import pymap3d
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from missionfile import Home

from ..autopilot import MAV_CMD_NAV_WAYPOINT, Autopilot, MissionItem, Mode, Result
from ..fence import Fence
from ..gps import Gps
from ..params import ParamTable
from ..recordings import TruthTrack
from ..sim_loop import Plant
from .link import Counters, Endpoint
from .missions import FENCE, MissionProtocol
from .parameters import ParamProtocol

SWELL_AMPLITUDE_M, SWELL_PERIOD_S = 0.05, 6.0  # the reported altitude heaves a little, as a GPS/EKF altitude does


SEA_OFFSET_M = 0.08  # ... about a level a little above home (never exactly 0 mm: DroneKit waits for a non-zero alt)


class VehicleCore:
    """The boat's state as its MAVLink services see it (no loop, no clock: every call takes the emulated time)."""

    def __init__(
        self,
        sysid: int,
        autopilot: Autopilot,
        plant: Plant,
        home: Home,
        endpoints: list[Endpoint],
        counters: Counters,
        params: ParamTable | None = None,
        gps: Gps | None = None,
    ) -> None:
        self.sysid = sysid
        self.ap = autopilot
        self.setpoint_since_mark = False  # lockstep: a setpoint came since the step's mark (vehicle_sim/lockstep.py)
        self.plant = plant
        self.origin = home  # the EKF origin: LOCAL_NED's (0, 0), fixed for the run
        self.home = home  # HOME_POSITION, where RTL goes (MAV_CMD_DO_SET_HOME moves it)
        self.endpoints = endpoints
        self.c = counters
        self.params = params if params is not None else autopilot.params
        self.gps = gps if gps is not None else Gps(self.params)
        # the protocol services, made by MavlinkVehicle once every service of the chain is there
        self.params_proto: ParamProtocol
        self.missions: MissionProtocol
        self.fence = Fence()  # the uploaded FENCE items, enforced (vehicle_sim/fence.py)
        self._geo_k = -1
        self._geo = (home.lat, home.lon, home.alt_m)
        # set by a process holding several boats: fills set_geodetic() of all of them at once
        self.geodetic_hook: Callable[[], None] | None = None
        self._last_ref = (0.0, plant.heading_rad)
        self.nav_ne = plant.position_ne  # the position the autopilot believes (GPS/EKF estimate)
        self.truth: TruthTrack | None = None  # set by the command line (--truth): the physics-rate true track
        self._home_announced = False
        self._home_version = 0

    def awaits_setpoint(self, named: Collection[int]) -> bool:
        """Lockstep: whether this boat is among the step's ``named`` (its agent sent a setpoint
        in the last step) and that setpoint has not come since the mark (vehicle_sim/lockstep.py)."""
        return self.sysid in named and not self.setpoint_since_mark

    # ---- state --------------------------------------------------------------------------------
    @property
    def nav_position_ne(self) -> tuple[float, float]:
        """The position the autopilot believes now: the truth plus the GPS error; without a fix
        the EKF holds its last position (constant-position mode)."""
        gps = self.gps
        if gps.has_fix:
            x, y = self.plant.position_ne
            en, ee = gps.error(self.plant.t_s)
            self.nav_ne = (x + en, y + ee)
        return self.nav_ne

    def control(self, t_s: float) -> tuple[float, float]:
        """The autopilot's references for the next physics step (called by the loop)."""
        s = self.plant.state
        ap = self.ap
        ap.position_ok = self.gps.has_fix
        ap.observe(self.nav_position_ne, self.plant.heading_rad, (float(s.vn_mps), float(s.ve_mps)))
        ap.battery.update(self.plant.dt_s, float(s.u_mps), self.plant.p.max_speed_mps, ap.armed)
        ap.tick(t_s)
        self._fence_check(t_s)
        self._last_ref = ap.references(t_s)
        self.plant.speed_over_ground = None if ap.speed_loop_closed else False  # HOLD/MANUAL/disarmed: no speed loop
        self.c.setpoints_accepted, self.c.setpoints_ignored = ap.setpoints_accepted, ap.setpoints_ignored
        return self._last_ref

    def _fence_check(self, t_s: float) -> None:
        """The uploaded FENCE items enforced as Rover does (vehicle_sim/fence.py): a new breach → FENCE_ACTION's mode."""
        f, ap, p = self.fence, self.ap, self.params
        if t_s < f.next_check_s:  # 10 Hz, as Rover: the physics steps in between cost one comparison
            return
        f.load(self.missions.stored[FENCE], self.to_local)
        mode = f.check(t_s, self.nav_ne, enabled=p["FENCE_ENABLE"] > 0, armed=ap.armed, action=int(p["FENCE_ACTION"]),
                       margin_m=p["FENCE_MARGIN"], home_set=ap.home_set, say=lambda sev, text: ap._say(t_s, sev, text))
        if mode is not None and ap.mode != mode and ap.set_mode(mode, t_s, reason="fence") != Result.ACCEPTED:
            ap.set_mode(Mode.HOLD, t_s, reason="fence")

    def set_geodetic(self, k: int, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        """The boat's (estimated) position at physics step ``k`` as latitude, longitude, altitude."""
        self._geo, self._geo_k = (lat_deg, lon_deg, alt_m), k

    def _lat_lon_alt(self) -> tuple[float, float, float]:
        if self._geo_k != self.plant.k and self.geodetic_hook is not None:
            self.geodetic_hook()  # the boats of a process: one pymap3d call for all (vehicle_sim.multi)
        if self._geo_k != self.plant.k:
            x, y = self.nav_position_ne
            o = self.origin
            lat, lon, alt = pymap3d.ned2geodetic(x, y, 0.0, o.lat, o.lon, o.alt_m)
            self._geo, self._geo_k = (float(lat), float(lon), float(alt)), self.plant.k
        return self._geo

    def to_local(self, lat_e7: int, lon_e7: int) -> tuple[float, float] | None:
        """degE7 → local NED metres about the EKF origin (pymap3d); None if out of range."""
        lat, lon = lat_e7 * 1e-7, lon_e7 * 1e-7
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            return None
        o = self.origin
        n, e, _ = pymap3d.geodetic2ned(lat, lon, o.alt_m, o.lat, o.lon, o.alt_m)
        return float(n), float(e)

    def _alt_m(self, t_s: float) -> float:
        """Altitude AMSL as a boat's EKF reports it: the sea surface with a little swell (never
        exactly the same value twice: DroneKit, for one, waits for a non-zero altitude)."""
        return self.home.alt_m + SEA_OFFSET_M + SWELL_AMPLITUDE_M * math.sin(2.0 * math.pi * t_s / SWELL_PERIOD_S)

    # ---- what the protocols ask of the vehicle ---------------------------------------------------
    def home_item(self) -> MissionItem:
        """Mission item 0: home (frame GLOBAL, NAV_WAYPOINT), as ArduPilot lists it."""
        h = self.home
        return MissionItem(0, mavlink.MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, (0.0, 0.0, 0.0, 0.0),
                           int(round(h.lat * 1e7)), int(round(h.lon * 1e7)), h.alt_m)

    def set_mission(self, items: list[MissionItem]) -> None:
        """A new waypoint plan (items 1..n) with each point in local NED."""
        plan = []
        for it in items:
            local = self.to_local(it.lat_e7, it.lon_e7) if (it.lat_e7 or it.lon_e7) else None
            x, y = local if local is not None else (0.0, 0.0)
            plan.append(MissionItem(it.seq, it.frame, it.command, it.params, it.lat_e7, it.lon_e7, it.alt_m, it.autocontinue, x, y))
        self.ap.mission = plan
        self.ap.mission_current = 1

    def guided_go_to(self, lat_e7: int, lon_e7: int, t_s: float, speed_mps: float | None = None) -> bool:
        local = self.to_local(lat_e7, lon_e7)
        return local is not None and self.ap.go_to(local[0], local[1], t_s, speed_mps)

    # ---- the stats file -----------------------------------------------------------------------
    def stats(self, t_s: float, extra: dict | None = None) -> dict:
        self.c.setpoints_accepted, self.c.setpoints_ignored = self.ap.setpoints_accepted, self.ap.setpoints_ignored
        b = self.ap.battery
        d = {"sysid": self.sysid, "t_emulated_s": round(t_s, 3), "mode": self.ap.mode.name, "armed": self.ap.armed,
             "mode_reason": self.ap.mode_reason, "battery_v": round(b.voltage_v, 3), "battery_used_mah": round(b.consumed_mah, 1)}
        d.update(asdict(self.c))
        if extra:
            d.update(extra)
        return d
