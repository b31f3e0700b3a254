"""The mission file: YAML → frozen dataclasses, in one place.

Every package reads missions through :func:`load_mission` (or :func:`parse_mission` for an
already-loaded mapping): ``fleetctl`` for the whole mission, ``vehicle_sim`` for its boat and
disturbances, ``comms`` for the network model. Angles are degrees in YAML and radians here
(fields ending in ``_rad``). Every key, its default, unit and source is in docs/mission-file.md.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from .fields import key, read_fields
from .reader import ConfigError, Section, _check_number, load_yaml

__all__ = [
    "BoatParams",
    "BurstLoss",
    "ConfigError",
    "Current",
    "Disturbance",
    "Failsafe",
    "Fault",
    "FleetStart",
    "GuidanceParams",
    "Home",
    "Area",
    "LinkOverride",
    "Mission",
    "NetworkParams",
    "Partition",
    "PathSpec",
    "Security",
    "SwarmParams",
    "VehicleOverride",
    "load_mission",
    "parse_mission",
    "NAME_RE",
    "MAX_SEED",
    "MAX_RANGE_M",
    "HEADING_POLE_DT_STABLE",
    "KEY_SECTIONS",
]

# Names become Zenoh key-expression chunks (usvfleet/<fleet>/...): no '/', '*', '$', '#', '?',
# spaces or empty chunks; letters, digits, '_', '.', '-' only, starting with a letter or digit.
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
MAX_SEED = 2**32 - 1  # run seeds add up to ~1e9 (fleetctl.sim.batch.run_seeds_for): int64-safe
# How far any point of a mission (path, starts, a course's end) may be from home. The local NED
# plane is a flat-Earth frame about home and positions go to the autopilot as int32 degE7:
# 200 km keeps the plane's error small and every latitude and longitude well inside int32.
MAX_RANGE_M = 200_000.0
M_PER_DEG = 111_320.0  # metres per degree of latitude (and of longitude at the equator)
# Semi-implicit Euler on the triple-pole heading loop of eq. 7 (vehicle_sim.model.step) is stable
# only for p·dt < 0.5199 (spectral radius of the 3×3 step map reaches 1; tests/test_failsafe.py
# recomputes it). Missions must stay stable at twice their step (margin 2): p·dt ≤ 0.26.
HEADING_POLE_DT_STABLE = 0.5199
STABILITY_MARGIN = 2.0


# --------------------------------------------------------------------------------------------
# The boat (paper §V; Otter-class stand-in parameters, docs/conventions.md)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BoatParams:
    """Surge/yaw plant of eq. 3 and the inner-loop design of eqs 4–7.

    Drag coefficients are the k_ξ, k_ξ|ξ| of eq. 3 and are negative (they oppose motion).
    Defaults: Fossen's Otter USV with 25 kg payload (a public stand-in for Charlie, whose
    identified coefficients are not published); the quadratic surge drag and the yaw-moment
    limit are our choices (docs/mission-file.md says why).
    """

    model: str = key("dynamic", choices=("dynamic", "transfer_function"), source="docs/conventions.md",
                     doc="`dynamic`: eq. 3 plant with the loops of eqs 4–7; `transfer_function`: the closed loops only (the paper's own simulation, §IX)")
    # ≥ 1 ms: the emulator steps in Python on the wall clock (× speedup) and the simulator steps
    # duration / dt times; an autopilot's own loop is 50-400 Hz
    physics_dt_s: float = key(0.02, unit="s", ge=0.001, le=0.05, source="a 50 Hz autopilot loop",
                              doc="fixed step of the plant and the loops (semi-implicit Euler)")
    surge_mass_kg: float = key(85.5, unit="kg", gt=0, doc="m_u (with added mass)", source="Otter")
    surge_linear_drag_nspm: float = key(-77.6, unit="N·s/m", le=0, doc="k_u of eq. 3 (negative: it opposes motion)", source="Otter")
    surge_quadratic_drag_ns2pm2: float = key(-20.0, unit="N·s²/m²", le=0, doc="k_u\\|u\\| of eq. 3",
                                             source="our choice: ~25 % of the drag at 1 m/s")
    max_thrust_n: float = key(239.0, unit="N", gt=0, doc="forward thrust saturation", source="Otter")
    max_reverse_thrust_n: float = key(120.0, unit="N", ge=0, doc="astern saturation",
                                      source="our choice: propellers are about half as effective astern")
    yaw_inertia_kgm2: float = key(42.7, unit="kg·m²", gt=0, doc="I_r (with added inertia)", source="Otter")
    yaw_linear_drag_nmsprad: float = key(-42.7, unit="N·m·s/rad", le=0, doc="k_r of eq. 3", source="Otter")
    yaw_quadratic_drag_nms2prad2: float = key(-426.5, unit="N·m·s²/rad²", le=0, doc="k_r\\|r\\| of eq. 3", source="Otter")
    max_yaw_moment_nm: float = key(120.0, unit="N·m", gt=0, doc="differential-thrust moment limit; gives r_max ≈ 0.48 rad/s",
                                   source="our choice")
    speed_loop_sigma_ps: float = key(1.0, unit="1/s", gt=0, doc="σ of eq. 5", source="docs/conventions.md")
    speed_loop_omega_n_rps: float = key(0.5, unit="rad/s", ge=0, doc="ωn of eq. 5", source="docs/conventions.md")
    heading_loop_pole_rps: float = key(1.5, unit="rad/s", gt=0, doc="triple real pole p of eq. 7: a3 = 1/p³, a2 = 3/p², a1 = 3/p",
                                       source="docs/conventions.md")
    # model transfer_function only: a loop that is a first-order lag a/(s + a) instead of eq. 5 /
    # eq. 7 (a boat identified so by `fleetctl identify`, docs/identification.md)
    speed_loop_lag_ps: float | None = key(None, unit="1/s", gt=0, source="`fleetctl identify`",
                                          doc="`transfer_function` only: u/u* = a/(s + a) instead of eq. 5; null = eq. 5")
    heading_loop_lag_ps: float | None = key(None, unit="1/s", gt=0, source="`fleetctl identify`",
                                            doc="`transfer_function` only: ψ/ψ* = a/(s + a) instead of eq. 7; null = eq. 7")
    max_speed_mps: float = key(1.5, unit="m/s", gt=0, doc="speed setpoints clamped to [0, this]; eq. 30's band top: u* + k (+ c) ≤ this",
                               source="paper §IX (operative band 0.5–1.5)")
    min_speed_mps: float = key(0.5, unit="m/s", ge=0, doc="the slowest speed the boat still steers at: eq. 30's band bottom, u* − k (− c) ≥ this",
                               source="paper §IX (operative band 0.5–1.5)")
    setpoint_timeout_s: float = key(3.0, unit="s", gt=0, doc="no setpoint for this long → the boat stops",
                                    source="ArduPilot Rover `GUID_TIMEOUT`")
    speed_over_ground: bool = key(True, source="Rover's AR_AttitudeControl (docs/emulator.md); configs/paper: false",
                                  doc="the speed loop holds the speed over ground along the heading, as Rover does; false: "
                                      "through the water (the paper's eq. 3)")
    # the battery (vehicle_sim/battery.py): a 4S LiPo pack sized so a mission never drains it
    battery_capacity_mah: float = key(10000.0, unit="mAh", gt=0, doc="pack capacity (Rover's BATT_CAPACITY)",
                                      source="our choice: a 10 Ah pack, ≈ 29 min at full speed")
    battery_cells: int = key(4, ge=1, le=24, doc="cells in series (BATT_LOW_VOLT 14.0 / BATT_CRT_VOLT 13.6 V are a 4S pack's)",
                             source="our choice")
    battery_resistance_ohm: float = key(0.02, unit="Ω", ge=0, doc="internal resistance: voltage under load = resting − I·R",
                                        source="our choice (a 10 Ah LiPo's order)")
    battery_idle_current_a: float = key(0.5, unit="A", ge=0, doc="drawn with the motors stopped", source="our choice")
    battery_full_throttle_current_a: float = key(20.0, unit="A", ge=0, doc="the motors' extra draw at max_speed_mps (∝ speed³)",
                                                 source="our choice")

    @property
    def max_yaw_rate_rps(self) -> float:
        """Steady yaw rate at full moment: k_r r + k_r|r| r² + N_max = 0 (eq. 3 at rest)."""
        a, b, c = -self.yaw_quadratic_drag_nms2prad2, -self.yaw_linear_drag_nmsprad, self.max_yaw_moment_nm
        if a <= 0:
            return c / b
        return (-b + math.sqrt(b * b + 4 * a * c)) / (2 * a)


@dataclass(frozen=True)
class Current:
    speed_mps: float = key(0.0, unit="m/s", ge=0, le=5, doc="sea current", source="paper exp. 4: 0.25")
    direction_rad: float = key(0.0, unit="deg", yaml="direction_deg", deg=True,
                               doc="direction the water flows towards (from North towards East)", source="paper exp. 4: North")

    @property
    def velocity_ne(self) -> tuple[float, float]:
        return (self.speed_mps * math.cos(self.direction_rad), self.speed_mps * math.sin(self.direction_rad))


@dataclass(frozen=True)
class Disturbance:
    """Noise and sea current acting on the kinematics (paper §IX, experiments 3–5 and Table I)."""

    speed_sigma_mps: float = key(0.0, unit="m/s", ge=0, le=2, doc="σu, Gaussian noise added to the surge speed in the kinematics",
                                 source="paper exp. 3: 0.05")
    heading_sigma_rad: float = key(0.0, unit="rad", ge=0, le=1, doc="σψ, Gaussian noise added to the heading in the kinematics",
                                   source="paper exp. 3: 0.01")
    position_sigma_m: float = key(0.0, unit="m", ge=0, le=5, doc="σd of Table I: position perturbation per draw, each axis",
                                  source="Table I")
    noise_period_s: float = key(0.1, unit="s", gt=0, le=10, doc="how often the disturbances are drawn (held in between)",
                                source="one guidance period; docs/reproduction.md")
    current: Current = field(default_factory=Current)


# --------------------------------------------------------------------------------------------
# Guidance (paper §VI–VIII)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SwarmParams:
    """Eqs 9, 14, 33, 34. ``inner`` picks the model inside 2η (docs/conventions.md)."""

    alpha: float = key(1.0, unit="1/s", gt=0, doc="attraction ga = α (eq. 9)", source="paper §IX")
    beta: float = key(2.0, unit="m/s", ge=0, doc="repulsion gr = β/(d − 2η) (eq. 9)", source="paper §IX")
    eta_m: float = key(3.0, unit="m", gt=0, doc="safety radius η; a collision is d ≤ 2η", source="paper §IX")
    # with the lattice law's cohesion c the swarm term is below k + c = 0.5 m/s, so u* ± 0.5 stays
    # in the default boat's band [0.5, 1.5] m/s (eq. 30; fleetctl.validate.check_speed_band)
    k_mps: float = key(0.35, unit="m/s", gt=0, doc="saturation gain k of eq. 14; u* ± (k + c) must stay in every boat's band (eq. 30)",
                       source="eq. 30 in the default boat's band (configs/paper: the paper's 0.5)")
    inner: str = key("barrier", choices=("paper", "barrier"), source="docs/conventions.md",
                     doc="model inside 2η: `paper` (eq. 33 only outside 2η) or `barrier` (β / max(d − 2η, ε_r))")
    epsilon_r_m: float = key(0.05, unit="m", gt=0, doc="ε_r of the barrier model", source="docs/conventions.md")
    range_m: float | None = key(None, unit="m", gt=0, doc="visibility range R (§III); null = every boat sees every other")
    law: str = key("lattice", choices=("lattice", "paper"), source="docs/formation-safety.md",
                   doc="`lattice` (eqs L1–L3, safe on the default boat at any fleet size) or `paper` (eqs 9, 14 as published; "
                       "configs/paper and Table I)")
    lattice_gain: float = key(0.07, gt=0, le=10, source="docs/formation-safety.md (γ·k ≈ 0.025: the same small-signal stiffness as 0.05 at k = 0.5)",
                              doc="γ: eq. 9 scaled so the formation's fastest mode stays below the default boat's loop bandwidth")
    lattice_range_factor: float = key(1.6, gt=1, le=10, source="docs/formation-safety.md",
                                      doc="r = f d_eq: beyond r a pair does not interact; f < √3 keeps second neighbours out "
                                          "(no compression with n)")
    cohesion_mps: float = key(0.15, unit="m/s", ge=0, source="eq. 30: k + c ≤ 0.5 m/s in the default band",
                              doc="c of eq. L2: pull towards the centroid outside the formation's radius; k + c must be < u* (eq. 30)")
    cohesion_ramp_m: float = key(2.0, unit="m", gt=0, le=1000, source="docs/formation-safety.md (5 m left boats creeping for 60 s)",
                                 doc="w of eq. L2: the pull ramps up (tanh) over this distance outside R_f")
    cohesion_band: str = key("compact", choices=("compact", "packing"), source="docs/formation-safety.md (issue 28: sparse fleets)",
                             doc="where eq. L2's dead band ends: `compact` the radius of the compact lattice of n boats plus "
                                 "`cohesion_margin_m` (no sparse rest exists); `packing` the earlier bound R_f = d_eq (0.525 √n + 0.5), "
                                 "which left sparse fleets at rest in pieces")
    cohesion_margin_m: float = key(0.0, unit="m", ge=0, le=1000, source="docs/formation-safety.md",
                                   doc="beyond the compact lattice's radius, where the pull starts (> 0 lets sparse rests exist)")
    # remembered obstacles (docs/formation-safety.md, eq. L3)
    memory_s: float = key(30.0, unit="s", ge=0, le=3600, source="docs/formation-safety.md (a 20 s partition)",
                          doc="eq. L3: a boat not heard for longer than `network.stale_after_s` stays a repulsive obstacle and in "
                              "the centroid this long; 0 = forget (the paper)")
    memory_growth_mps: float = key(0.0, unit="m/s", ge=0, le=20, source="measured: 0.05–0.25 made partitions worse",
                                   doc="eq. L3: the remembered boat's distance is shortened by this × its age (dead-reckoning uncertainty)")

    @property
    def d_eq_m(self) -> float:
        """Pairwise equilibrium distance, where ga = gr: 2η + β/α."""
        return 2 * self.eta_m + self.beta / self.alpha

    @property
    def interaction_range_m(self) -> float | None:
        """The farthest distance at which a pair interacts: R (visibility), and for the lattice law
        also its cut-off r = lattice_range_factor · d_eq. None: unbounded (the paper's law, no R)."""
        r = self.lattice_range_factor * self.d_eq_m if self.law == "lattice" else None
        if self.range_m is None:
            return r
        return self.range_m if r is None else min(r, self.range_m)


@dataclass(frozen=True)
class GuidanceParams:
    """Eqs 24, 27, 29 and the agent's timing."""

    speed_mps: float = key(1.0, unit="m/s", gt=0, le=20, doc="u*, the formation's speed along the path", source="paper §IX")
    k_rho: float = key(1.0, unit="1/s", ge=0, doc="Kρ of eq. 24", source="paper §IX")
    k_nu: float = key(0.3, unit="1/m", gt=0, doc="Kν of eq. 27", source="paper §IX")
    approach_angle_rad: float = key(math.pi / 3, unit="deg", yaml="approach_angle_deg", deg=True, gt=0, lt=90,
                                    doc="ψa of eq. 27", source="paper §IX (π/3)")
    rate_hz: float = key(10.0, unit="Hz", gt=0, le=200, doc="setpoint rate of each agent; guidance rate of the batch simulator",
                         source="ArduPilot companion-computer practice (GUIDED setpoints at 10 Hz, well inside the 3 s timeout)")
    centroid_velocity: str = key("measured", choices=("measured", "commanded"), source="docs/conventions.md",
                                 doc="U and β of eq. 24 from the boats' reported velocities (`measured`) or the commanded ones")
    course_control: bool = key(True, source="docs/formation-safety.md (exp4 current: cross-track 0.61 → 0.23 m RMS)",
                               doc="steer the course over ground: each heading setpoint corrected by the boat's crab angle "
                                   "(ground course − compass heading, clipped to ±30°, off below 0.3 m/s); false = steer the heading")
    end_tolerance_m: float = key(3.0, unit="m", gt=0, source="η: a boat's safety radius",
                                 doc="the path is done when the target is at its end and the centroid this close to it")
    # the mission's operating area (its `area:` section, not a guidance key): set by parse_mission
    # so the one law (fleetctl.guidance.combined.command) sees it wherever it runs
    area: "Area | None" = None


@dataclass(frozen=True)
class PathSpec:
    """The reference path. Only the fields of its ``kind`` are meaningful."""

    kind: str  # polynomial | line | arc | waypoints | course
    x: tuple[float, ...] = ()  # polynomial: x(τ) = Σ c_k τ^k, τ ∈ [0, 1]
    y: tuple[float, ...] = ()
    start_m: tuple[float, float] = (0.0, 0.0)  # line
    end_m: tuple[float, float] = (0.0, 0.0)
    center_m: tuple[float, float] = (0.0, 0.0)  # arc
    radius_m: float = 0.0
    start_rad: float = 0.0
    sweep_rad: float = 0.0  # > 0: clockwise seen from above (North → East)
    points_m: tuple[tuple[float, float], ...] = ()  # waypoints
    turn_radius_m: float = 10.0  # waypoints: corners rounded by tangent arcs of this radius
    course_rad: float = 0.0  # course: constant ug, no path following
    notes: tuple[str, ...] = ()  # path.file: what the reader skipped (missionfile.planfiles), for check / import


@dataclass(frozen=True)
class FleetStart:
    kind: str = "random"  # random | parallel | aligned | explicit
    center_m: tuple[float, float] = (0.0, 0.0)
    radius_m: float = 15.0  # random: disc radius
    min_separation_m: float | None = None  # random: default 2η + 1 m
    spacing_m: float = 8.0  # parallel/aligned: distance between neighbours
    heading_rad: float = 0.0  # initial heading for random/parallel/aligned
    line_rad: float | None = None  # parallel/aligned: direction of the line of boats (default: see docs)
    positions_m: tuple[tuple[float, float], ...] = ()  # explicit
    headings_rad: tuple[float, ...] = ()


@dataclass(frozen=True)
class Home:
    """Origin of the local NED frame (WGS-84)."""

    # the poles: a degree of longitude is 0 m there
    lat: float = key(44.4056, unit="deg", ge=-89, le=89, doc="latitude of the local frame's origin",
                     source="Genoa harbour (CNR-ISSIA, the paper's lab)")
    lon: float = key(8.9463, unit="deg", ge=-180, le=180, doc="longitude of the local frame's origin", source="Genoa harbour")
    alt_m: float = key(0.0, unit="m", ge=-1000, le=10000, doc="altitude (GLOBAL_POSITION_INT: int32 mm)", source="sea level")


@dataclass(frozen=True)
class Area:
    """The operating area (docs/operating-area.md): one keep-in polygon (none: open water) and
    keep-out polygons, as given in degrees and in the local plane about home (North, East m).

    The check before sailing keeps the path, the formation's footprint and the starts
    ``margin_m`` inside; in flight a barrier acts inside that margin, up to ``repulsion_mps``
    (fleetctl.guidance.area); a boat outside the area is an ``area_breach``."""

    keep_in_deg: tuple[tuple[float, float], ...] = ()  # [lat, lon] vertices, open ring
    keep_out_deg: tuple[tuple[tuple[float, float], ...], ...] = ()
    keep_in_m: tuple[tuple[float, float], ...] = ()  # the same about home [m North, m East]
    keep_out_m: tuple[tuple[tuple[float, float], ...], ...] = ()
    margin_m: float = key(3.0, unit="m", gt=0, le=1000, source="η, swarm.eta_m's default",
                          doc="the band kept clear along every edge: the path, the formation's footprint and the starts stay this far "
                              "inside; the barrier (eq. A1) acts within it")
    repulsion_mps: float = key(1.0, unit="m/s", gt=0, le=20, source="u*, guidance.speed_mps's default",
                               doc="k_a: the barrier's saturation (eq. A1, fleetctl/guidance/area.py), enough to cancel the cruise velocity towards the edge")


# --------------------------------------------------------------------------------------------
# Network (the degradation model of comms/; HIL, and optionally the batch simulator's masks)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BurstLoss:
    """Gilbert–Elliott two-state loss, per directed link, one transition per message."""

    p_good_to_bad: float = key(0.0, ge=0, le=1, doc="per message: good → bad (required)")
    p_bad_to_good: float = key(1.0, gt=0, le=1, doc="per message: bad → good (required)")
    loss_in_bad: float = key(1.0, ge=0, le=1, doc="loss probability in the bad state", source="Gilbert's model")
    loss_in_good: float = key(0.0, ge=0, le=1, doc="loss probability in the good state", source="Gilbert's model")


@dataclass(frozen=True)
class Partition:
    from_s: float
    to_s: float
    groups: tuple[tuple[int, ...], ...]  # boats in different groups hear nothing of each other


@dataclass(frozen=True)
class LinkOverride:
    """Per-link settings for messages sent by ``src`` and received by ``dst`` (either may be '*' = None)."""

    src: int | None
    dst: int | None
    dropout: float | None = None
    latency_ms: float | None = None
    jitter_ms: float | None = None
    burst: BurstLoss | None = None


@dataclass(frozen=True)
class NetworkParams:
    dropout: float = key(0.0, ge=0, le=1, doc="Bernoulli probability that a state message is lost, per directed link")
    burst: BurstLoss | None = None  # `burst:` (BurstLoss's keys): Gilbert–Elliott loss
    latency_ms: float = key(0.0, unit="ms (emulated)", ge=0, le=60000, doc="mean one-way latency added on receipt")
    jitter_ms: float = key(0.0, unit="ms (emulated)", ge=0, le=60000,
                           doc="standard deviation of a Gaussian added to the latency (not below 0)")
    range_m: float | None = key(None, unit="m", gt=0, doc="nothing delivered beyond this distance")
    range_loss_start_m: float | None = key(None, unit="m", ge=0, doc="radio-like: loss rises linearly from here to `range_m`")
    partitions: tuple[Partition, ...] = ()  # `partitions: [{from_s, to_s, groups}]`
    links: tuple[LinkOverride, ...] = ()  # `links: [{from, to, dropout, latency_ms, jitter_ms, burst}]`
    state_rate_hz: float = key(10.0, unit="Hz", gt=0, le=200, doc="how often each agent publishes its state",
                               source="the guidance rate")
    stale_after_s: float = key(1.0, unit="s (emulated)", gt=0, doc="a neighbour's state older than this is not used",
                               source="ten state periods")
    lease_s: float = key(2.5, unit="s (wall)", ge=0.5, le=60, source="docs/conventions.md, measured (2–3 s)",
                         doc="Zenoh liveliness lease; 2–3 s detects a silent boat in ≈ 2 s with no false alarms at 20 % loss")
    seed: int | None = key(None, ge=0, kind="int", doc="seed of the degradation model; null = derived from the mission seed")


@dataclass(frozen=True)
class Security:
    """Who may steer a boat and who may speak for one (docs/security.md).

    Key paths are resolved against the mission file's folder. With ``mavlink_signing`` and no
    key given, the mission launcher makes fresh per-boat keys for the run (outside the run folder).
    """

    mavlink_signing: bool = key(False, doc="agents sign every setpoint and command; autopilots reject unsigned, wrongly signed "
                                           "and replayed ones (counted in summary.json `security`)")
    mavlink_key_file: str | None = key(None, kind="str", unit="path",
                                       doc="one MAVLink key file for every boat (needs `mavlink_signing: true`)")
    mavlink_key_dir: str | None = key(None, kind="str", unit="path",
                                      doc="per-boat keys `<dir>/boat_<id>.key` (`fleetctl keys boats`); with neither key given, "
                                          "the launcher makes per-boat keys for the run (outside the run folder)")
    fleet_key_file: str | None = key(None, kind="str", unit="path",
                                     doc="the fleet key (`fleetctl keys fleet`): every state message carries an HMAC-SHA256 tag")
    fleet_time_window_s: float = key(5.0, unit="s (emulated)", gt=0, le=3600, source="five guidance-rate staleness windows",
                                     doc="a state whose `t_s` is further than this from the receiver's clock is dropped")

    def mavlink_key_path(self, vehicle_id: int) -> str | None:
        """The MAVLink key file of boat ``vehicle_id`` (None: not given in the mission)."""
        if self.mavlink_key_dir is not None:
            return str(Path(self.mavlink_key_dir) / f"boat_{vehicle_id}.key")
        return self.mavlink_key_file


FAILSAFE_ACTIONS = ("loiter", "rtl", "hold")


@dataclass(frozen=True)
class Failsafe:
    """What an agent does on its own when it loses its supervisor (docs/agent.md, "Dead-man").

    The supervisor holds a Zenoh liveliness token; an agent that has not seen it for
    ``supervisor_timeout_s`` (emulated) puts its boat in HOLD, and disarms it if ``disarm``.
    """

    supervisor_timeout_s: float = key(3.0, unit="s (emulated)", gt=0, le=3600, source="just above the Zenoh lease (2.5 s)",
                                      doc="an agent that has not seen the supervisor this long puts its boat in `action`; an agent launched by "
                                          "`fleetctl mission` (`--exit-without-supervisor`) then exits")
    disarm: bool = key(False, doc="after the failsafe's HOLD, also disarm (needs `action: hold`)")
    # docs/agent.md, "Who commands a boat"
    action: str = key("loiter", choices=FAILSAFE_ACTIONS, source="Rover boats station-keep in LOITER (docs/agent.md)",
                      doc="the Rover mode an agent leaves its boat in on the dead-man, a lost link or when it stops, and an operator's "
                          "`fleetctl abort` by default: `loiter` (station-keeping within LOIT_RADIUS), `rtl` (home at WP_SPEED, "
                          "then loiter), `hold` (motors at zero: the boat drifts)")
    end_action: str | None = key(None, choices=FAILSAFE_ACTIONS, kind="str",
                                 doc="the mode every boat still commanded by its agent gets at the end of the mission (path done, "
                                     "`duration_s`); null = `action`; `hold`: HOLD then disarm (the old landing)")
    fell_behind_m: float = key(30.0, unit="m", gt=0, le=1e6, source="a few formation widths (d_eq 8 m); a chosen bound, not Rover's",
                               doc="a flying boat whose along-path position lags the fleet's shared target by more than this is "
                                   "reported (`fell_behind`) and leaves the formation: the fleet does not wait for it")

    @property
    def end_mode(self) -> str:
        return self.end_action or self.action


@dataclass(frozen=True)
class VehicleOverride:
    id: int
    mavlink: str | None = None  # drive this autopilot instead of launching an emulator
    boat: BoatParams | None = None  # per-boat plant (None: the mission's vehicle section)


@dataclass(frozen=True)
class Fault:
    at_s: float
    action: str  # kill_vehicle | restart_vehicle | kill_agent | restart_agent
    target: int


@dataclass(frozen=True)
class Mission:
    name: str
    count: int
    duration_s: float = 90.0
    seed: int = 0
    home: Home = field(default_factory=Home)
    start: FleetStart = field(default_factory=FleetStart)
    swarm: SwarmParams = field(default_factory=SwarmParams)
    guidance: GuidanceParams = field(default_factory=GuidanceParams)
    path: PathSpec = field(default_factory=lambda: PathSpec(kind="course", course_rad=math.pi / 2))
    vehicle: BoatParams = field(default_factory=BoatParams)
    disturbance: Disturbance = field(default_factory=Disturbance)
    network: NetworkParams = field(default_factory=NetworkParams)
    security: Security = field(default_factory=Security)
    failsafe: Failsafe = field(default_factory=Failsafe)
    vehicles: tuple[VehicleOverride, ...] = ()
    area: Area | None = None  # the operating area (`area:`, or a path file's fence / polygons)
    home_source: str = "default"  # where home came from: "mission" (`home:`), "file" (path.file) or "default"
    faults: tuple[Fault, ...] = ()
    source: str = "<memory>"  # the file it came from (for messages)

    def boat(self, vehicle_id: int) -> BoatParams:
        for v in self.vehicles:
            if v.id == vehicle_id and v.boat is not None:
                return v.boat
        return self.vehicle

    def with_seed(self, seed: int) -> "Mission":
        return replace(self, seed=seed)


# --------------------------------------------------------------------------------------------
# Parsing
# --------------------------------------------------------------------------------------------
PATH_KINDS = ("polynomial", "line", "arc", "waypoints", "course")
START_KINDS = ("random", "parallel", "aligned", "explicit")
FAULT_ACTIONS = ("kill_vehicle", "restart_vehicle", "kill_agent", "restart_agent")


def load_mission(path: str | Path) -> Mission:
    """Read and validate a mission file. Raises :class:`ConfigError` with a one-line message."""
    p = Path(path)
    name = str(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(name, "", "no such file") from None
    except IsADirectoryError:
        raise ConfigError(name, "", "is a folder, not a mission file") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(name, "", f"cannot read: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise ConfigError(name, "", f"cannot read: {exc.strerror or exc}") from None
    return parse_mission(load_yaml(text, name), name)


def parse_mission(raw: Any, file: str = "<memory>") -> Mission:
    top = Section(raw, "", file)
    name = top.str("name", Path(file).stem if file != "<memory>" else "mission")
    if not NAME_RE.match(name):
        bad = "the file name (the default)" if not top.has("name") else repr(name[:40])
        raise top.error("name", f"{bad}: use 1-64 letters, digits, '_', '.', '-' starting with a letter or digit "
                                "(it names the fleet's Zenoh keys)")
    duration = top.float("duration_s", 90.0, gt=0, le=86400)
    seed = top.int("seed", 0, ge=0, le=MAX_SEED)
    home_given = top.has("home")
    home = _home(top.sub("home"))
    plan = _plan_file(top, file)  # path.file first: its home is the mission's unless `home:` is given
    if plan is not None and plan.home_deg is not None and not home_given:
        home = Home(lat=plan.home_deg[0], lon=plan.home_deg[1], alt_m=plan.home_deg[2])
    _require_home(top, home_given or (plan is not None and plan.home_deg is not None))
    fleet = top.sub("fleet")
    count = fleet.int("count", ge=1, le=1000)
    swarm = _swarm(top.sub("swarm"))
    start = _start(fleet.sub("start"), count, swarm, home)
    fleet.done()
    guidance = _guidance(top.sub("guidance"))
    if swarm.k_mps >= guidance.speed_mps:
        # eq. 30: ‖us_i‖ ≤ k < ‖ug‖ keeps every commanded velocity in ug's half-plane
        raise top.sub("swarm").error(
            "k_mps", f"must be < guidance.speed_mps ({guidance.speed_mps:g}) for forward motion (eq. 30), got {swarm.k_mps:g}"
        )
    if swarm.law == "lattice" and swarm.k_mps + swarm.cohesion_mps >= guidance.speed_mps:
        # eq. 30 again: the lattice law's swarm term is bounded by k + cohesion, not k
        raise top.sub("swarm").error(
            "cohesion_mps",
            f"k_mps + cohesion_mps ({swarm.k_mps:g} + {swarm.cohesion_mps:g}) must be < guidance.speed_mps "
            f"({guidance.speed_mps:g}) for forward motion (eq. 30)",
        )
    path = _path(top.sub("path"), home, plan)
    area = _area(top.sub("area"), home, plan, file) if top.has("area") or (plan and (plan.keep_in_deg or plan.keep_out_deg)) else None
    top._seen.add("area")
    guidance = replace(guidance, area=area)
    vehicle = _boat(top.sub("vehicle"), BoatParams())
    disturbance = _disturbance(top.sub("disturbance"))
    network = _network(top.sub("network"), count)
    security = _security(top.sub("security"), file)
    failsafe = _failsafe(top.sub("failsafe"), network)
    vehicles = tuple(_vehicle_override(top.item("vehicles", i, v), count, vehicle) for i, v in enumerate(top.list("vehicles")))
    ids = [v.id for v in vehicles]
    if len(set(ids)) != len(ids):
        raise top.error("vehicles", f"boat ids must be unique, got {ids}")
    faults = tuple(_fault(top.item("faults", i, f), count, duration) for i, f in enumerate(top.list("faults")))
    top.done()
    _check_timing(top, guidance, network, security, disturbance, vehicle, vehicles)
    _check_extent(top, home, start, path, guidance, duration, count)
    return Mission(
        name=name,
        count=count,
        duration_s=duration,
        seed=seed,
        home=home,
        start=start,
        swarm=swarm,
        guidance=guidance,
        path=path,
        vehicle=vehicle,
        disturbance=disturbance,
        network=network,
        security=security,
        failsafe=failsafe,
        vehicles=vehicles,
        faults=faults,
        area=area,
        home_source="mission" if home_given else ("file" if plan is not None and plan.home_deg is not None else "default"),
        source=file,
    )


def _home(s: Section) -> Home:
    h = Home(**read_fields(Home, s))
    s.done()
    return h



def _swarm(s: Section) -> SwarmParams:
    p = SwarmParams(**read_fields(SwarmParams, s))
    s.done()
    return p



def _guidance(s: Section) -> GuidanceParams:
    g = GuidanceParams(**read_fields(GuidanceParams, s))
    s.done()
    return g



def _plan_file(top: Section, file: str) -> Any:
    """``path: {file: F}``: the plan file read (missionfile.planfiles.PlanData), F relative to the
    mission file; None without one."""
    raw = top.raw.get("path")
    if not isinstance(raw, dict) or raw.get("file") is None:
        return None
    from .planfiles import PlanFileError, read_plan_file

    s = Section(raw, "path", file)
    f = s.str("file")
    base = Path(file).parent if file != "<memory>" else Path.cwd()
    try:
        plan = read_plan_file(base / Path(f).expanduser())
    except PlanFileError as exc:
        raise s.error("file", f"{f}: {exc}") from None
    if len(plan.points_deg) < 2:
        raise s.error("file", f"{f}: the path needs at least 2 waypoints, the file has {len(plan.points_deg)}")
    return plan


def _geographic_keys(top: Section) -> str | None:
    """The first key of the mission given in degrees (a point that needs home), or None."""
    path, fleet = top.raw.get("path"), top.raw.get("fleet")
    for where, sec in (("path", path), ("fleet.start", fleet.get("start") if isinstance(fleet, dict) else None)):
        if isinstance(sec, dict):
            for k in ("file", "points_deg", "center_deg"):
                if sec.get(k) is not None:
                    return f"{where}.{k}"
    if top.raw.get("area") is not None:
        return "area"
    return None  # a real autopilot without home: fleetctl/validate.py, once its connection string is known good


def _require_home(top: Section, home_known: bool) -> None:
    """A mission with points in degrees, or flown against real boats, needs a home of its own:
    the default one (Genoa harbour) would put them somewhere else silently."""
    key = _geographic_keys(top)
    if key is not None and not home_known:
        raise top.error("home", f"is required: {key} is in degrees and no file gives a home (the default home is Genoa harbour)")


def _deg_points(s: Section, name: str, home: Home, min_len: int) -> tuple[tuple[float, float], ...]:
    """``name: [[lat, lon], ...]`` → points about home [m North, m East] (pymap3d, missionfile.geo)."""
    from .geo import to_local_m

    pts = s.points(name, min_len=min_len)
    for i, (lat, lon) in enumerate(pts):
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise s.error(f"{name}[{i}]", f"[{lat:g}, {lon:g}] is not a latitude, longitude")
    return tuple((float(n), float(e)) for n, e in to_local_m(pts, home.lat, home.lon, home.alt_m))


def _deg_point(s: Section, name: str, home: Home) -> tuple[float, float]:
    """``name: [lat, lon]`` → the point about home [m North, m East]."""
    from .geo import to_local_m

    lat, lon = s.floats(name, length=2)
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise s.error(name, f"[{lat:g}, {lon:g}] is not a latitude, longitude")
    n, e = to_local_m([(lat, lon)], home.lat, home.lon, home.alt_m)[0]
    return float(n), float(e)


def _path(s: Section, home: Home = Home(), plan: Any = None) -> PathSpec:
    if plan is not None:  # path: {file: F, turn_radius_m: R}
        s._seen.add("file")
        from .geo import to_local_m

        if s.raw.get("kind", "waypoints") != "waypoints":
            raise s.error("kind", "a path file gives waypoints: drop kind or write kind: waypoints")
        s._seen.add("kind")
        pts = tuple((float(n), float(e)) for n, e in to_local_m(plan.points_deg, home.lat, home.lon, home.alt_m))
        _check_waypoints(s, "file", pts)
        p = PathSpec(kind="waypoints", points_m=pts, turn_radius_m=s.float("turn_radius_m", PathSpec.turn_radius_m, ge=0), notes=plan.notes)
        s.done()
        return p
    kind = s.choice("kind", PATH_KINDS)
    if kind == "polynomial":
        x = s.floats("x", min_len=1, max_len=7)
        y = s.floats("y", min_len=1, max_len=7)
        if len(x) < 2 and len(y) < 2:
            raise s.error("x", "a polynomial path needs at least one non-constant coordinate")
        p = PathSpec(kind=kind, x=x, y=y)
    elif kind == "line":
        if s.has("points_deg"):
            ends = _deg_points(s, "points_deg", home, 2)
            if len(ends) != 2:
                raise s.error("points_deg", f"a line has 2 points (start, end), got {len(ends)}")
            start, end = ends
        else:
            start = s.floats("start_m", length=2)
            end = s.floats("end_m", length=2)
        if math.dist(start, end) <= 0:
            raise s.error("end_m", "must differ from start_m")
        p = PathSpec(kind=kind, start_m=start, end_m=end)  # type: ignore[arg-type]
    elif kind == "arc":
        p = PathSpec(
            kind=kind,
            center_m=_deg_point(s, "center_deg", home) if s.has("center_deg") else s.floats("center_m", length=2),  # type: ignore[arg-type]
            radius_m=s.float("radius_m", gt=0),
            start_rad=math.radians(s.float("start_deg", 0.0)),
            sweep_rad=math.radians(s.float("sweep_deg", ge=-3600, le=3600)),  # ten turns at most
        )
        if p.sweep_rad == 0:
            raise s.error("sweep_deg", "must not be 0")
    elif kind == "waypoints":
        key = "points_deg" if s.has("points_deg") else "points_m"
        pts = _deg_points(s, key, home, 2) if key == "points_deg" else s.points("points_m", min_len=2)
        _check_waypoints(s, key, pts)
        p = PathSpec(kind=kind, points_m=pts, turn_radius_m=s.float("turn_radius_m", PathSpec.turn_radius_m, ge=0))
    else:
        p = PathSpec(kind=kind, course_rad=math.radians(s.float("course_deg")))
    s.done()
    return p


def _check_waypoints(s: Section, key: str, pts: tuple[tuple[float, float], ...]) -> None:
    if len(pts) > 1000:
        raise s.error(key, f"at most 1000 waypoints, got {len(pts)}")
    for i in range(1, len(pts)):
        if math.dist(pts[i - 1], pts[i]) <= 0:
            raise s.error(f"{key}[{i}]", "repeats the previous point")


def _area(s: Section, home: Home, plan: Any, file: str) -> Area:
    """``area: {keep_in: [[lat, lon], ...] | {file: F}, keep_out: [[[lat, lon], ...], ...], margin_m}``;
    without ``area:`` (or without its polygons) those of the path file (a plan's geoFence)."""
    from .geo import to_local_m
    from .planfiles import PlanFileError, read_plan_file

    def ring(key: str, raw: Any) -> tuple[tuple[float, float], ...]:
        if not isinstance(raw, list) or len(raw) < 3:
            raise s.error(key, "must be a polygon: a list of at least 3 [lat, lon] vertices")
        pts = []
        for i, v in enumerate(raw):
            if not isinstance(v, list) or len(v) != 2:
                raise s.error(f"{key}[{i}]", "must be a [lat, lon] pair")
            pts.append((_check_number(s, f"{key}[{i}][0]", v[0]), _check_number(s, f"{key}[{i}][1]", v[1])))
        if len(pts) >= 4 and pts[0] == pts[-1]:
            pts = pts[:-1]
        if len(pts) < 3:
            raise s.error(key, "a polygon needs at least 3 vertices")
        for i, (lat, lon) in enumerate(pts):
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                raise s.error(f"{key}[{i}]", f"[{lat:g}, {lon:g}] is not a latitude, longitude")
        return tuple(pts)

    keep_in: tuple[tuple[float, float], ...] = plan.keep_in_deg if plan is not None else ()
    keep_out: tuple[tuple[tuple[float, float], ...], ...] = plan.keep_out_deg if plan is not None else ()
    raw_in = s._get("keep_in", None)
    if isinstance(raw_in, dict):
        f = Section(raw_in, s.key("keep_in"), file)
        name = f.str("file")
        f.done()
        base = Path(file).parent if file != "<memory>" else Path.cwd()
        try:
            other = read_plan_file(base / Path(name).expanduser())
        except PlanFileError as exc:
            raise s.error("keep_in.file", f"{name}: {exc}") from None
        if not other.keep_in_deg:
            raise s.error("keep_in.file", f"{name}: no keep-in polygon in it")
        keep_in, keep_out = other.keep_in_deg, keep_out + other.keep_out_deg
    elif raw_in is not None:
        keep_in = ring("keep_in", raw_in)
    raw_out = s.list("keep_out")
    if raw_out:
        keep_out = tuple(ring(f"keep_out[{i}]", r) for i, r in enumerate(raw_out))
    if not keep_in and not keep_out:
        raise s.error("keep_in", "an area needs a keep_in polygon or keep_out polygons")

    def local(r: tuple[tuple[float, float], ...]) -> tuple[tuple[float, float], ...]:
        return tuple((float(n), float(e)) for n, e in to_local_m(r, home.lat, home.lon, home.alt_m))

    a = Area(
        keep_in_deg=keep_in, keep_out_deg=keep_out, keep_in_m=local(keep_in) if keep_in else (),
        keep_out_m=tuple(local(r) for r in keep_out),
        **read_fields(Area, s),
    )
    for where, r in [("keep_in", a.keep_in_m)] + [(f"keep_out[{i}]", r) for i, r in enumerate(a.keep_out_m)]:
        far = max((abs(v) for pt in r for v in pt), default=0.0)
        if far > MAX_RANGE_M:
            raise s.error(where, f"reaches {far / 1000:.4g} km from home: keep within {MAX_RANGE_M / 1000:g} km")
    s.done()
    return a


def _start(s: Section, count: int, swarm: SwarmParams, home: Home = Home()) -> FleetStart:
    kind = s.choice("kind", START_KINDS, "random")
    d = FleetStart()
    line = s.optional_float("line_deg")
    st = FleetStart(
        kind=kind,
        center_m=_deg_point(s, "center_deg", home) if s.has("center_deg") else s.floats("center_m", d.center_m, length=2),  # type: ignore[arg-type]
        radius_m=s.float("radius_m", d.radius_m, gt=0),
        min_separation_m=s.optional_float("min_separation_m", gt=0),
        spacing_m=s.float("spacing_m", d.spacing_m, gt=0),
        heading_rad=math.radians(s.float("heading_deg", 0.0)),
        line_rad=None if line is None else math.radians(line),
        positions_m=s.points("positions_m", ()),
        headings_rad=tuple(math.radians(h) for h in s.floats("headings_deg", ())),
    )
    if kind == "explicit":
        if len(st.positions_m) != count:
            raise s.error("positions_m", f"needs {count} positions (fleet.count), got {len(st.positions_m)}")
        if st.headings_rad and len(st.headings_rad) != count:
            raise s.error("headings_deg", f"needs {count} headings (fleet.count), got {len(st.headings_rad)}")
        # a pair at d <= 2η is a collision (eq. 33) before anything moved
        for i in range(count):
            for j in range(i + 1, count):
                dist = math.dist(st.positions_m[i], st.positions_m[j])
                if dist <= 2 * swarm.eta_m:
                    raise s.error(f"positions_m[{j}]", f"{dist:.2f} m from positions_m[{i}]: boats must start more than "
                                                      f"2*eta = {2 * swarm.eta_m:g} m apart (a collision otherwise)")
    if kind in ("parallel", "aligned") and count > 1 and st.spacing_m <= 2 * swarm.eta_m:
        raise s.error("spacing_m", f"must be > 2*eta = {2 * swarm.eta_m:g} m (a collision at the start otherwise), got {st.spacing_m:g}")
    if st.min_separation_m is not None and st.min_separation_m <= 2 * swarm.eta_m:
        raise s.error("min_separation_m", f"must be > 2*eta = {2 * swarm.eta_m:g} m (a collision at the start otherwise), got {st.min_separation_m:g}")
    if kind == "random":
        sep = st.min_separation_m if st.min_separation_m is not None else 2 * swarm.eta_m + 1.0
        # a disc of radius r holds about (r / (sep/2))² / 1.1 discs of diameter sep; refuse what cannot fit
        if count > 1 and (st.radius_m + sep / 2) ** 2 / (sep / 2) ** 2 * 0.5 < count:
            raise s.error("radius_m", f"{st.radius_m:g} m is too small for {count} boats at least {sep:g} m apart")
    s.done()
    return st


def _boat(s: Section, base: BoatParams) -> BoatParams:
    b = BoatParams(**read_fields(BoatParams, s, base))
    if b.surge_linear_drag_nspm == 0 and b.surge_quadratic_drag_ns2pm2 == 0:
        raise s.error("surge_linear_drag_nspm", "surge needs some drag (both drag terms are 0)")
    if b.yaw_linear_drag_nmsprad == 0 and b.yaw_quadratic_drag_nms2prad2 == 0:
        raise s.error("yaw_linear_drag_nmsprad", "yaw needs some drag (both drag terms are 0)")
    for name in ("speed_loop_lag_ps", "heading_loop_lag_ps"):
        lag = getattr(b, name)
        if lag is not None and b.model != "transfer_function":
            raise s.error(name, "a first-order lag is a closed loop: needs model: transfer_function")
        if lag is not None and lag * STABILITY_MARGIN * b.physics_dt_s >= 1.0:
            raise s.error(name, f"{lag:g} 1/s is too fast for physics_dt_s {b.physics_dt_s:g}: needs lag*dt < 0.5 (Euler stability with margin 2)")
    if b.min_speed_mps >= b.max_speed_mps:
        raise s.error("min_speed_mps", f"must be below max_speed_mps ({b.max_speed_mps:g}), got {b.min_speed_mps:g}")
    _check_step(s, b)
    s.done()
    return b


def _check_step(s: Section, b: BoatParams) -> None:
    """The fixed step must integrate the boat's fastest dynamics stably, with margin 2
    (vehicle_sim.model.step is semi-implicit Euler; every bound is 'stable at twice dt')."""
    h = STABILITY_MARGIN * b.physics_dt_s
    dt = b.physics_dt_s
    # heading: triple pole p of eq. 7 (both models: the dynamic model's I-PD is placed there too)
    if b.heading_loop_pole_rps * h >= HEADING_POLE_DT_STABLE:
        raise s.error("heading_loop_pole_rps", f"{b.heading_loop_pole_rps:g} rad/s is too fast for physics_dt_s {dt:g}: "
                      f"needs pole*dt <= {HEADING_POLE_DT_STABLE / STABILITY_MARGIN:.3f} (Euler stability with margin 2), "
                      f"i.e. pole <= {HEADING_POLE_DT_STABLE / h:.3g} rad/s or a smaller physics_dt_s")
    # speed: eq. 5's s² + 2σs + ω0², ω0² = σ² + ωn². Its Euler step map has trace 2 − ω0²h² − 2σh and
    # determinant 1 − 2σh; Jury: stable iff σh < 1 and ω0²h² + 4σh < 4
    sig, w0sq = b.speed_loop_sigma_ps, b.speed_loop_sigma_ps**2 + b.speed_loop_omega_n_rps**2
    if not (sig * h < 1 and w0sq * h * h + 4 * sig * h < 4):
        raise s.error("speed_loop_sigma_ps", f"sigma {sig:g} 1/s, omega_n {b.speed_loop_omega_n_rps:g} rad/s are too fast for "
                      f"physics_dt_s {dt:g} (Euler stability with margin 2: sigma*dt < 0.5 and "
                      f"omega0²dt² + 2 sigma dt < 1, omega0² = sigma² + omega_n²)")
    if b.model == "dynamic":
        # the plant's own drag poles (eq. 3 linearised at the fastest speed / yaw rate): rate·h < 2
        surge = (-b.surge_linear_drag_nspm - 2 * b.surge_quadratic_drag_ns2pm2 * b.max_speed_mps) / b.surge_mass_kg
        if surge * h >= 2:
            raise s.error("surge_mass_kg", f"surge drag rate {surge:.3g} 1/s (drag / mass) is too fast for physics_dt_s {dt:g}: "
                          f"needs rate*dt < 1 (Euler stability with margin 2)")
        r_max = b.max_yaw_rate_rps
        yaw = (-b.yaw_linear_drag_nmsprad - 2 * b.yaw_quadratic_drag_nms2prad2 * r_max) / b.yaw_inertia_kgm2
        if not math.isfinite(yaw) or yaw * h >= 2:
            raise s.error("yaw_inertia_kgm2", f"yaw drag rate {yaw:.3g} 1/s (drag / inertia) is too fast for physics_dt_s {dt:g}: "
                          f"needs rate*dt < 1 (Euler stability with margin 2)")
    if b.setpoint_timeout_s < 2 * dt:
        raise s.error("setpoint_timeout_s", f"must be at least two physics steps ({2 * dt:g} s), got {b.setpoint_timeout_s:g}")


def _disturbance(s: Section) -> Disturbance:
    c = s.sub("current")
    current = Current(**read_fields(Current, c))
    c.done()
    d = Disturbance(**read_fields(Disturbance, s), current=current)
    s.done()
    return d



def _burst(s: Section) -> BurstLoss:
    if not s.has("p_good_to_bad") or not s.has("p_bad_to_good"):
        raise s.error("p_good_to_bad" if not s.has("p_good_to_bad") else "p_bad_to_good", "is required")
    b = BurstLoss(**read_fields(BurstLoss, s))
    s.done()
    return b



def _boat_id(s: Section, name: str, count: int, allow_any: bool = False) -> int | None:
    if allow_any and s.raw.get(name) == "*":
        s._seen.add(name)
        return None
    return s.int(name, ge=1, le=count)


def _network(s: Section, count: int) -> NetworkParams:
    burst = _burst(s.sub("burst")) if s.has("burst") else None
    if not s.has("burst"):
        s._seen.add("burst")
    parts = []
    for i, raw in enumerate(s.list("partitions")):
        ps = s.item("partitions", i, raw)
        frm, to = ps.float("from_s", ge=0), ps.float("to_s", gt=0)
        if to <= frm:
            raise ps.error("to_s", f"must be after from_s ({frm:g}), got {to:g}")
        groups_raw = ps.list("groups")
        groups: list[tuple[int, ...]] = []
        seen: set[int] = set()
        for gi, g in enumerate(groups_raw):
            if not isinstance(g, list) or not g:
                raise ps.error(f"groups[{gi}]", "must be a non-empty list of boat ids")
            for b in g:
                if isinstance(b, bool) or not isinstance(b, int) or not 1 <= b <= count:
                    raise ps.error(f"groups[{gi}]", f"boat ids must be integers in 1..{count}, got {b!r}")
                if b in seen:
                    raise ps.error(f"groups[{gi}]", f"boat {b} is in two groups")
                seen.add(b)
            groups.append(tuple(g))
        if len(groups) < 2:
            raise ps.error("groups", "a partition needs at least two groups")
        ps.done()
        parts.append(Partition(from_s=frm, to_s=to, groups=tuple(groups)))
    links = []
    for i, raw in enumerate(s.list("links")):
        ls = s.item("links", i, raw)
        lb = _burst(ls.sub("burst")) if ls.has("burst") else None
        if not ls.has("burst"):
            ls._seen.add("burst")
        links.append(
            LinkOverride(
                src=_boat_id(ls, "from", count, allow_any=True),
                dst=_boat_id(ls, "to", count, allow_any=True),
                dropout=ls.optional_float("dropout", ge=0, le=1),
                latency_ms=ls.optional_float("latency_ms", ge=0),
                jitter_ms=ls.optional_float("jitter_ms", ge=0),
                burst=lb,
            )
        )
        ls.done()
    v = read_fields(NetworkParams, s)
    if v["range_loss_start_m"] is not None and (v["range_m"] is None or v["range_loss_start_m"] >= v["range_m"]):
        raise s.error("range_loss_start_m", "needs range_m set and must be below it")
    n = NetworkParams(**v, burst=burst, partitions=tuple(parts), links=tuple(links))
    s.done()
    return n


def _security(s: Section, file: str) -> Security:
    base = Path(file).parent if file != "<memory>" else Path.cwd()

    v = read_fields(Security, s)
    for name in ("mavlink_key_file", "mavlink_key_dir", "fleet_key_file"):
        # relative to the mission file, so the agents (which re-read it) find the same file
        if v[name] is not None:
            v[name] = str((base / Path(v[name]).expanduser()).resolve())
    sec = Security(**v)
    if sec.mavlink_key_file and sec.mavlink_key_dir:
        raise s.error("mavlink_key_dir", "give mavlink_key_file (one key) or mavlink_key_dir (per boat), not both")
    if (sec.mavlink_key_file or sec.mavlink_key_dir) and not sec.mavlink_signing:
        raise s.error("mavlink_signing", "a MAVLink key is given but mavlink_signing is false")
    s.done()
    return sec


def _failsafe(s: Section, network: NetworkParams) -> Failsafe:
    f = Failsafe(**read_fields(Failsafe, s))
    if f.disarm and f.action != "hold":
        raise s.error("disarm", f"disarm after the failsafe needs action: hold (a boat in {f.action.upper()} disarmed would drift)")
    s.done()
    return f


def _check_timing(top: Section, g: GuidanceParams, n: NetworkParams, sec: Security, dist: Disturbance,
                  vehicle: BoatParams, vehicles: tuple[VehicleOverride, ...]) -> None:
    """Rates against timeouts: a timeout shorter than the period it waits for fires every period."""
    period = 1.0 / g.rate_hz
    for where, b in [("vehicle", vehicle)] + [(f"vehicles[{i}].boat", v.boat) for i, v in enumerate(vehicles) if v.boat is not None]:
        if b.setpoint_timeout_s < 3 * period:
            # the autopilot stops a boat that misses its setpoints this long: allow 2 late ones
            raise ConfigError(top.file, f"{where}.setpoint_timeout_s", f"{b.setpoint_timeout_s:g} s is shorter than three guidance "
                              f"periods ({3 * period:g} s at guidance.rate_hz {g.rate_hz:g}): every boat would stop")
        if period < b.physics_dt_s:
            raise ConfigError(top.file, "guidance.rate_hz", f"{g.rate_hz:g} Hz is faster than the physics step "
                              f"({where}.physics_dt_s {b.physics_dt_s:g} s): at most {1 / b.physics_dt_s:g} Hz")
        if dist.noise_period_s < b.physics_dt_s:
            raise ConfigError(top.file, "disturbance.noise_period_s", f"{dist.noise_period_s:g} s is shorter than the physics "
                              f"step ({where}.physics_dt_s {b.physics_dt_s:g} s)")
    state_period = 1.0 / n.state_rate_hz
    if n.stale_after_s < 2 * state_period:
        raise ConfigError(top.file, "network.stale_after_s", f"{n.stale_after_s:g} s is shorter than two state periods "
                          f"({2 * state_period:g} s at network.state_rate_hz {n.state_rate_hz:g}): every neighbour would go stale")
    if sec.fleet_time_window_s < n.stale_after_s:
        raise ConfigError(top.file, "security.fleet_time_window_s", f"{sec.fleet_time_window_s:g} s is shorter than "
                          f"network.stale_after_s ({n.stale_after_s:g} s): usable states would be refused")


def _poly_extent(c: tuple[float, ...]) -> float:
    """max |Σ c_k τ^k| over τ ∈ [0, 1], sampled (a bound on how far the path goes)."""
    return max(abs(sum(ck * (k / 256) ** j for j, ck in enumerate(c))) for k in range(257)) if c else 0.0


def _check_extent(top: Section, home: Home, st: FleetStart, p: PathSpec, g: GuidanceParams, duration_s: float, count: int) -> None:
    """Every point of the mission within MAX_RANGE_M of home, so every latitude / longitude the
    boats report fits GLOBAL_POSITION_INT's int32 degE7 and stays on this side of a pole or the
    antimeridian."""
    reach: list[tuple[str, float]] = []  # (key, farthest distance from home along an axis [m])
    if p.kind == "polynomial":
        reach.append(("path.x", _poly_extent(p.x)))
        reach.append(("path.y", _poly_extent(p.y)))
    elif p.kind == "line":
        reach.append(("path.start_m", max(map(abs, p.start_m))))
        reach.append(("path.end_m", max(map(abs, p.end_m))))
    elif p.kind == "arc":
        reach.append(("path.radius_m", max(map(abs, p.center_m)) + p.radius_m))
    elif p.kind == "waypoints":
        reach.append(("path.points_m", max(abs(v) for pt in p.points_m for v in pt)))
    if st.kind == "explicit":
        origin = max((abs(v) for pt in st.positions_m for v in pt), default=0.0)
        reach.append(("fleet.start.positions_m", origin))
    else:
        half = st.radius_m if st.kind == "random" else (count - 1) / 2 * st.spacing_m
        origin = max(map(abs, st.center_m)) + half
        reach.append(("fleet.start.center_m", origin))
    if p.kind == "course":
        # fleetctl.sim.batch.path_for: a course runs from the start's centre for u*·T·1.5 + 10 m
        reach.append(("duration_s", origin + g.speed_mps * duration_s * 1.5 + 10.0))
    for where, r in reach:
        if not r <= MAX_RANGE_M:
            raise ConfigError(top.file, where, f"reaches {r / 1000:.4g} km from home: every point of a mission must be within "
                              f"{MAX_RANGE_M / 1000:g} km of home (local NED plane, int32 lat/lon)")
    far = max((r for _, r in reach), default=0.0)
    lat_max = abs(home.lat) + far / M_PER_DEG
    if lat_max > 89.5:
        raise ConfigError(top.file, "home.lat", f"{home.lat:g}: the mission reaches latitude {lat_max:.2f}; keep within 89.5")
    lon_reach = far / (M_PER_DEG * math.cos(math.radians(lat_max)))
    if abs(home.lon) + lon_reach > 180:
        raise ConfigError(top.file, "home.lon", f"{home.lon:g}: the mission crosses the antimeridian (reaches "
                          f"{abs(home.lon) + lon_reach:.2f} deg); move home or the path")


def _vehicle_override(s: Section, count: int, base: BoatParams) -> VehicleOverride:
    vid = s.int("id", ge=1, le=count)
    conn = s.str("mavlink", None)
    boat = _boat(s.sub("boat"), base) if s.has("boat") else None
    if not s.has("boat"):
        s._seen.add("boat")
    s.done()
    return VehicleOverride(id=vid, mavlink=conn, boat=boat)


def _fault(s: Section, count: int, duration: float) -> Fault:
    at = s.float("at_s", ge=0)
    actions = [a for a in FAULT_ACTIONS if a in s.raw]
    if len(actions) != 1:
        raise ConfigError(s.file, s.path, f"needs exactly one of {', '.join(FAULT_ACTIONS)}")
    target = s.int(actions[0], ge=1, le=count)
    if at > duration:
        raise s.error("at_s", f"{at:g} s is after the mission's duration_s ({duration:g})")
    s.done()
    return Fault(at_s=at, action=actions[0], target=target)


# --------------------------------------------------------------------------------------------
# The key table (missionfile.fields): `fleetctl schema`, docs/mission-file.md
# --------------------------------------------------------------------------------------------
# every section whose keys are declared by missionfile.fields.key, by its YAML path
KEY_SECTIONS: tuple[tuple[str, type], ...] = (
    ("home", Home),
    ("swarm", SwarmParams),
    ("guidance", GuidanceParams),
    ("vehicle", BoatParams),
    ("disturbance", Disturbance),
    ("disturbance.current", Current),
    ("network", NetworkParams),
    ("network.burst", BurstLoss),
    ("security", Security),
    ("failsafe", Failsafe),
    ("area", Area),
)
