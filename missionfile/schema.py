"""The mission file: YAML → frozen dataclasses, in one place.

Every package reads missions through :func:`load_mission` (or :func:`parse_mission` for an
already-loaded mapping): ``fleetctl`` for the whole mission, ``vehicle_sim`` for its boat and
disturbances, ``comms`` for the network model. Angles are degrees in YAML and radians here
(fields ending in ``_rad``). Every key, its default, unit and source is in docs/mission-file.md.

Why this module is long: it is the one table of the mission's keys (issue 26: each key declared
once, with its default, unit, bounds, meaning and source, from which the parser, `fleetctl
schema` and docs/mission-file.md come); the parsing that is not a key's lives in parse.py and
checks.py.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

from .fields import key
from .reader import ConfigError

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
# only for p·dt < 0.5199 (spectral radius of the 3×3 step map reaches 1; tests/onboard/test_failsafe.py
# recomputes it). Missions must stay stable at twice their step (margin 2): p·dt ≤ 0.26.
HEADING_POLE_DT_STABLE = 0.5199
STABILITY_MARGIN = 2.0
PAPER_K_MPS = 0.5  # swarm.k_mps's default with law: paper (paper §IX: k = 0.5 gives the band 0.5..1.5 m/s)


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
    k_mps: float = key(0.35, unit="m/s", gt=0, doc="saturation gain k of eq. 14 (with `law: paper` the default is the paper's 0.5); u* ± (k + c) must stay in "
                           "every boat's band (eq. 30)",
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
    # the pull yields to the nearest boat (heard or remembered): its part towards that boat fades
    # (smoothstep) to 0 as the boat comes from d_eq to cohesion_gate_factor · d_eq (eq. L2')
    cohesion_gate_factor: float = key(0.9, ge=0, lt=1,
                                      source="docs/formation-safety.md, \"Gathering\" (without it: 251 entries in 122 runs of 4 boats in a line)",
                                      doc="eq. L2': the part of the pull towards the nearest boat (heard or remembered) fades (smoothstep) to 0 "
                                          "as that boat comes from d_eq to this × d_eq, so the cohesion cannot squeeze a pair below it")
    cohesion_margin_m: float = key(0.0, unit="m", ge=0, le=1000, source="docs/formation-safety.md",
                                   doc="beyond the compact lattice's radius, where the pull starts (> 0 lets sparse rests exist)")
    # eq. L2'': the blocked part of the pull turns into a slide round the nearest boat (issue 28: lines)
    cohesion_slide: str = key("chains", choices=("none", "ends", "chains", "all"),
                              source="docs/formation-safety.md, \"Gathering\" (issue 28: lines of 3 or more boats; `chains` since "
                                     "it gathers as `all` does up to 12 boats without churning 64)",
                              doc="eq. L2'': the part of the pull towards the nearest boat that eq. L2' takes away turns into a slide "
                                  "across that boat (no longer than the pull), on the side of the centroid, so a blocked boat goes "
                                  "round its neighbour instead of stopping behind it: `chains` a boat with at most two neighbours within r "
                                  "(fading in over `cohesion_share_ramp_m` as the third goes beyond r: any boat of a chain, not "
                                  "the rim of a formed fleet), `ends` only a boat with one (a chain's end), `all` every blocked "
                                  "boat (its rim too: it churns a big fleet's edge), `none` = L2' alone")
    cohesion_slide_bias: float = key(0.1, ge=0, le=1, source="docs/formation-safety.md (a tie-break, not tuned)",
                                     doc="eq. L2'': the across part of the pull is moved this × ‖uc‖ towards "
                                         "`cohesion_slide_side_deg` before its side is read, so that a boat right behind its "
                                         "neighbour (a straight line) picks the same side as every other")
    cohesion_slide_side_rad: float = key(math.radians(60.0), unit="deg", yaml="cohesion_slide_side_deg", deg=True, ge=-360, le=360,
                                         source="docs/formation-safety.md (a tie-break, not tuned)",
                                         doc="eq. L2'': the world direction (from North towards East) that breaks the tie of the slide's "
                                             "side: the slide goes to the side of the line through the two boats that it points to")
    # eq. L2'' (far out): a boat well beyond the dead band slides whatever its neighbours (issue 28: strips)
    cohesion_slide_far_m: float | None = key(None, unit="m", ge=0, le=1000,
                                             source="docs/formation-safety.md, \"Eq. L2'' far out\" (opt-in: 1 m gathers lines of 12 "
                                                    "boats, 0.00 → 0.50, but doubles 32 boats' heading std)",
                                             doc="eq. L2'' with `ends` / `chains`: a boat more than this beyond the dead band slides "
                                                 "too, whatever its neighbours (fading in over `cohesion_slide_far_ramp_m`): nobody of a "
                                                 "compact formation is beyond it, so what slides is the rim of a shape that is not "
                                                 "compact (a strip, a folded chain); null = off")
    cohesion_slide_far_ramp_m: float = key(3.0, unit="m", gt=0, le=1000, source="docs/formation-safety.md, \"Eq. L2'' far out\"",
                                           doc="eq. L2'' far out: the distance over which the slide of a boat beyond "
                                               "`cohesion_slide_far_m` fades in (smoothstep)")
    # eq. L2''': eq. 30's band k + c shared by need: a boat with nobody within r pulls with up to k + c
    cohesion_share: str = key("far", choices=("none", "lone", "far"), source="docs/formation-safety.md, \"Gathering\" (issue 28: sparse discs)",
                              doc="eq. L2''': eq. 30's band k + c shared by need, c_eff = min(c + k σ, k + c − ‖us_i‖): `lone` σ fades in "
                                  "(smoothstep over `cohesion_share_ramp_m`) as the nearest boat (heard or remembered) goes beyond "
                                  "r = `lattice_range_factor` · d_eq, so a boat next to any other keeps c; `far` also as the boat goes more "
                                  "than r beyond the dead band (a piece of the fleet on its way in; it closes on a nearest boat within r at no more than c); "
                                  "`none` c_eff = c (not `off`: YAML reads that as false)")
    cohesion_share_ramp_m: float = key(4.0, unit="m", gt=0, le=1000, source="docs/formation-safety.md (d_eq / 2)",
                                       doc="eq. L2''': the distance beyond r over which the shared pull fades in")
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
    area: Area | None = None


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

    The supervisor sends each boat a heartbeat sealed with its command key; an agent that has
    verified none for ``supervisor_timeout_s`` (emulated) puts its boat in ``action``, and
    disarms it if ``disarm`` (docs/security.md, "The dead-man").
    """

    supervisor_timeout_s: float = key(3.0, unit="s (emulated)", gt=0, le=3600, source="just above the Zenoh lease (2.5 s)",
                                      doc="an agent that has not seen the supervisor this long puts its boat in `action`; an agent launched by "
                                          "`fleetctl mission` (`--exit-without-supervisor`) exits once that supervisor is gone (its token, or its process), "
                                          "not while it is only late")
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

    def with_seed(self, seed: int) -> Mission:
        return replace(self, seed=seed)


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
