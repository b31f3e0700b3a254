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

from .reader import ConfigError, Section, load_yaml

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
# The boat (paper §V; Otter-class stand-in parameters, SPEC.md)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BoatParams:
    """Surge/yaw plant of eq. 3 and the inner-loop design of eqs 4–7.

    Drag coefficients are the k_ξ, k_ξ|ξ| of eq. 3 and are negative (they oppose motion).
    Defaults: Fossen's Otter USV with 25 kg payload (a public stand-in for Charlie, whose
    identified coefficients are not published); the quadratic surge drag and the yaw-moment
    limit are our choices (docs/mission-file.md says why).
    """

    model: str = "dynamic"  # "dynamic" (eq. 3 + loops 4–7) or "transfer_function" (closed loops only)
    physics_dt_s: float = 0.02  # fixed step of the plant and the inner loops (50 Hz, an autopilot's loop rate)
    surge_mass_kg: float = 85.5  # m_u incl. added mass
    surge_linear_drag_nspm: float = -77.6  # k_u  [N s/m]
    surge_quadratic_drag_ns2pm2: float = -20.0  # k_u|u| [N s²/m²]
    max_thrust_n: float = 239.0  # forward thrust saturation
    max_reverse_thrust_n: float = 120.0  # astern thrust saturation (propellers are less efficient astern)
    yaw_inertia_kgm2: float = 42.7  # I_r incl. added inertia
    yaw_linear_drag_nmsprad: float = -42.7  # k_r  [N m s/rad]
    yaw_quadratic_drag_nms2prad2: float = -426.5  # k_r|r| [N m s²/rad²]
    max_yaw_moment_nm: float = 120.0  # differential-thrust moment limit
    speed_loop_sigma_ps: float = 1.0  # σ of eq. 5 [1/s]
    speed_loop_omega_n_rps: float = 0.5  # ω_n of eq. 5 [rad/s]
    heading_loop_pole_rps: float = 1.5  # triple real pole p of eq. 7: a3=1/p³, a2=3/p², a1=3/p
    max_speed_mps: float = 1.5  # setpoints are clamped to [0, max_speed_mps] (paper §IX band top)
    setpoint_timeout_s: float = 3.0  # Rover GUID_TIMEOUT: no setpoint for this long → stop

    @property
    def max_yaw_rate_rps(self) -> float:
        """Steady yaw rate at full moment: k_r r + k_r|r| r² + N_max = 0 (eq. 3 at rest)."""
        a, b, c = -self.yaw_quadratic_drag_nms2prad2, -self.yaw_linear_drag_nmsprad, self.max_yaw_moment_nm
        if a <= 0:
            return c / b
        return (-b + math.sqrt(b * b + 4 * a * c)) / (2 * a)


@dataclass(frozen=True)
class Current:
    speed_mps: float = 0.0
    direction_rad: float = 0.0  # direction the water flows towards, from North towards East

    @property
    def velocity_ne(self) -> tuple[float, float]:
        return (self.speed_mps * math.cos(self.direction_rad), self.speed_mps * math.sin(self.direction_rad))


@dataclass(frozen=True)
class Disturbance:
    """Noise and sea current acting on the kinematics (paper §IX, experiments 3–5 and Table I)."""

    speed_sigma_mps: float = 0.0  # σu, added to the surge speed in the kinematics
    heading_sigma_rad: float = 0.0  # σψ, added to the heading in the kinematics
    position_sigma_m: float = 0.0  # σd of Table I: per-draw position perturbation, each axis
    noise_period_s: float = 0.1  # how often the disturbances are drawn (held in between)
    current: Current = field(default_factory=Current)


# --------------------------------------------------------------------------------------------
# Guidance (paper §VI–VIII)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SwarmParams:
    """Eqs 9, 14, 33, 34. ``inner`` picks the model inside 2η (SPEC.md)."""

    alpha: float = 1.0  # ga = α  [1/s]
    beta: float = 2.0  # gr = β/(d − 2η)  [m/s]
    eta_m: float = 3.0  # η: safety radius; collision when d ≤ 2η
    k_mps: float = 0.5  # saturation gain k of eq. 14
    inner: str = "barrier"  # "paper" | "barrier"
    epsilon_r_m: float = 0.05  # barrier model: gr = β / max(d − 2η, ε_r)
    range_m: float | None = None  # visibility range R; None = every boat sees every other
    # "lattice" (default, docs/formation-safety.md): g of eq. 9 scaled by lattice_gain and cut
    # off smoothly between d_eq and lattice_range_factor·d_eq, plus a cohesion term that acts
    # only outside the formation's expected radius. "paper": eqs 9, 14 as published.
    law: str = "lattice"
    lattice_gain: float = 0.05  # γ: scale of g (stiffness ≈ 0.1 1/s per pair, below the boat's loops)
    lattice_range_factor: float = 1.6  # r = factor · d_eq: beyond r a pair does not interact (< √3)
    cohesion_mps: float = 0.3  # speed of the pull towards the centroid for boats outside the formation
    cohesion_ramp_m: float = 2.0  # distance outside the formation over which that pull ramps up (tanh)
    # where the cohesion's dead band ends (docs/formation-safety.md, eq. L2): "compact" (default)
    # the radius of the compact lattice of n boats plus cohesion_margin_m, so that no sparse
    # rest exists; "packing" the earlier bound R_f = d_eq (0.525 √n + 0.5), which left sparse
    # fleets at rest in pieces (issue 28)
    cohesion_band: str = "compact"
    # the pull yields to the nearest boat (heard or remembered): its part towards that boat fades
    # (smoothstep) to 0 as the boat comes from d_eq to cohesion_gate_factor · d_eq, so the
    # cohesion cannot squeeze a pair below that; the part across stays (fleets fold, not squeeze)
    cohesion_gate_factor: float = 0.9
    cohesion_margin_m: float = 0.0  # m beyond the compact lattice's radius where the pull starts (> 0 lets sparse rests exist)
    # remembered obstacles (docs/formation-safety.md, eq. L3): a boat not heard for longer than
    # network.stale_after_s stays a repulsive-only obstacle, dead-reckoned, its distance reduced
    # by memory_growth_mps × age (the dead reckoning's uncertainty), for memory_s; 0 = forget
    memory_s: float = 30.0
    memory_growth_mps: float = 0.0  # measured: any growth > 0 made partitions worse (docs/formation-safety.md)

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

    speed_mps: float = 1.0  # u*
    k_rho: float = 1.0  # Kρ of eq. 24
    k_nu: float = 0.3  # Kν of eq. 27
    approach_angle_rad: float = math.pi / 3  # ψa of eq. 27
    rate_hz: float = 10.0  # setpoint rate of each agent (and guidance rate of the batch simulator)
    centroid_velocity: str = "measured"  # U, β of eq. 24 from the boats' measured or commanded velocity
    # steer the course over ground, not the heading: each boat's heading setpoint is corrected by
    # its crab angle (ground course − heading, from its own GPS velocity and compass), so a
    # current no longer leaves the steady cross-track offset of eq. 27 (docs/formation-safety.md)
    course_control: bool = True
    end_tolerance_m: float = 3.0  # mission done: target at the path's end and centroid this close to it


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
    turn_radius_m: float = 0.0
    course_rad: float = 0.0  # course: constant ug, no path following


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
    lat: float = 44.4056
    lon: float = 8.9463
    alt_m: float = 0.0


# --------------------------------------------------------------------------------------------
# Network (the degradation model of comms/; HIL, and optionally the batch simulator's masks)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BurstLoss:
    """Gilbert–Elliott two-state loss, per directed link, one transition per message."""

    p_good_to_bad: float
    p_bad_to_good: float
    loss_in_bad: float = 1.0
    loss_in_good: float = 0.0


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
    dropout: float = 0.0  # Bernoulli loss probability per message and link
    burst: BurstLoss | None = None
    latency_ms: float = 0.0  # mean one-way latency added on receipt
    jitter_ms: float = 0.0  # std of a Gaussian added to the latency (truncated at 0)
    range_m: float | None = None  # nothing delivered beyond this distance
    range_loss_start_m: float | None = None  # radio-like: loss rises linearly from here to range_m
    partitions: tuple[Partition, ...] = ()
    links: tuple[LinkOverride, ...] = ()
    state_rate_hz: float = 10.0  # how often each agent publishes its state
    stale_after_s: float = 1.0  # a neighbour's state older than this is not used
    lease_s: float = 2.5  # Zenoh liveliness lease (2–3 s: SPEC.md measured facts)
    seed: int | None = None  # None = derived from the mission seed


@dataclass(frozen=True)
class Security:
    """Who may steer a boat and who may speak for one (docs/security.md).

    Key paths are resolved against the mission file's folder. With ``mavlink_signing`` and no
    key given, the mission launcher makes fresh per-boat keys for the run (outside the run folder).
    """

    mavlink_signing: bool = False  # agents sign setpoints and commands; autopilots refuse the rest
    mavlink_key_file: str | None = None  # one MAVLink key for every boat
    mavlink_key_dir: str | None = None  # per-boat keys: <dir>/boat_<id>.key (`fleetctl keys boats`)
    fleet_key_file: str | None = None  # the fleet key: every state message carries a MAC
    fleet_time_window_s: float = 5.0  # emulated: a state further than this from the receiver's clock is dropped

    def mavlink_key_path(self, vehicle_id: int) -> str | None:
        """The MAVLink key file of boat ``vehicle_id`` (None: not given in the mission)."""
        if self.mavlink_key_dir is not None:
            return str(Path(self.mavlink_key_dir) / f"boat_{vehicle_id}.key")
        return self.mavlink_key_file


@dataclass(frozen=True)
class Failsafe:
    """What an agent does on its own when it loses its supervisor (docs/agent.md, "Dead-man").

    The supervisor holds a Zenoh liveliness token; an agent that has not seen it for
    ``supervisor_timeout_s`` (emulated) puts its boat in HOLD, and disarms it if ``disarm``.
    """

    supervisor_timeout_s: float = 3.0  # emulated; > the Zenoh lease would only delay the verdict
    disarm: bool = False  # after HOLD, also disarm (a boat drifting disarmed vs holding position)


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
    home = _home(top.sub("home"))
    fleet = top.sub("fleet")
    count = fleet.int("count", ge=1, le=1000)
    swarm = _swarm(top.sub("swarm"))
    start = _start(fleet.sub("start"), count, swarm)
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
    path = _path(top.sub("path"))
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
        source=file,
    )


def _home(s: Section) -> Home:
    h = Home(
        lat=s.float("lat", Home.lat, ge=-89, le=89),  # the poles: a degree of longitude is 0 m there
        lon=s.float("lon", Home.lon, ge=-180, le=180),
        alt_m=s.float("alt_m", 0.0, ge=-1000, le=10000),  # GLOBAL_POSITION_INT: int32 mm
    )
    s.done()
    return h


def _swarm(s: Section) -> SwarmParams:
    d = SwarmParams()
    p = SwarmParams(
        alpha=s.float("alpha", d.alpha, gt=0),
        beta=s.float("beta", d.beta, ge=0),
        eta_m=s.float("eta_m", d.eta_m, gt=0),
        k_mps=s.float("k_mps", d.k_mps, gt=0),
        inner=s.choice("inner", ("paper", "barrier"), d.inner),
        epsilon_r_m=s.float("epsilon_r_m", d.epsilon_r_m, gt=0),
        range_m=s.optional_float("range_m", gt=0),
        law=s.choice("law", ("lattice", "paper"), d.law),
        lattice_gain=s.float("lattice_gain", d.lattice_gain, gt=0, le=10),
        lattice_range_factor=s.float("lattice_range_factor", d.lattice_range_factor, gt=1, le=10),
        cohesion_mps=s.float("cohesion_mps", d.cohesion_mps, ge=0),
        cohesion_ramp_m=s.float("cohesion_ramp_m", d.cohesion_ramp_m, gt=0, le=1000),
        cohesion_band=s.choice("cohesion_band", ("compact", "packing"), d.cohesion_band),
        cohesion_gate_factor=s.float("cohesion_gate_factor", d.cohesion_gate_factor, ge=0, lt=1),
        cohesion_margin_m=s.float("cohesion_margin_m", d.cohesion_margin_m, ge=0, le=1000),
        memory_s=s.float("memory_s", d.memory_s, ge=0, le=3600),
        memory_growth_mps=s.float("memory_growth_mps", d.memory_growth_mps, ge=0, le=20),
    )
    s.done()
    return p


def _guidance(s: Section) -> GuidanceParams:
    d = GuidanceParams()
    g = GuidanceParams(
        speed_mps=s.float("speed_mps", d.speed_mps, gt=0, le=20),
        k_rho=s.float("k_rho", d.k_rho, ge=0),
        k_nu=s.float("k_nu", d.k_nu, gt=0),
        approach_angle_rad=math.radians(s.float("approach_angle_deg", 60.0, gt=0, lt=90)),
        rate_hz=s.float("rate_hz", d.rate_hz, gt=0, le=200),
        centroid_velocity=s.choice("centroid_velocity", ("measured", "commanded"), d.centroid_velocity),
        course_control=s.bool("course_control", d.course_control),
        end_tolerance_m=s.float("end_tolerance_m", d.end_tolerance_m, gt=0),
    )
    s.done()
    return g


def _path(s: Section) -> PathSpec:
    kind = s.choice("kind", PATH_KINDS)
    if kind == "polynomial":
        x = s.floats("x", min_len=1, max_len=7)
        y = s.floats("y", min_len=1, max_len=7)
        if len(x) < 2 and len(y) < 2:
            raise s.error("x", "a polynomial path needs at least one non-constant coordinate")
        p = PathSpec(kind=kind, x=x, y=y)
    elif kind == "line":
        start = s.floats("start_m", length=2)
        end = s.floats("end_m", length=2)
        if math.dist(start, end) <= 0:
            raise s.error("end_m", "must differ from start_m")
        p = PathSpec(kind=kind, start_m=start, end_m=end)  # type: ignore[arg-type]
    elif kind == "arc":
        p = PathSpec(
            kind=kind,
            center_m=s.floats("center_m", length=2),  # type: ignore[arg-type]
            radius_m=s.float("radius_m", gt=0),
            start_rad=math.radians(s.float("start_deg", 0.0)),
            sweep_rad=math.radians(s.float("sweep_deg", ge=-3600, le=3600)),  # ten turns at most
        )
        if p.sweep_rad == 0:
            raise s.error("sweep_deg", "must not be 0")
    elif kind == "waypoints":
        pts = s.points("points_m", min_len=2)
        if len(pts) > 1000:
            raise s.error("points_m", f"at most 1000 waypoints, got {len(pts)}")
        for i in range(1, len(pts)):
            if math.dist(pts[i - 1], pts[i]) <= 0:
                raise s.error(f"points_m[{i}]", "repeats the previous point")
        p = PathSpec(kind=kind, points_m=pts, turn_radius_m=s.float("turn_radius_m", 10.0, ge=0))
    else:
        p = PathSpec(kind=kind, course_rad=math.radians(s.float("course_deg")))
    s.done()
    return p


def _start(s: Section, count: int, swarm: SwarmParams) -> FleetStart:
    kind = s.choice("kind", START_KINDS, "random")
    d = FleetStart()
    line = s.optional_float("line_deg")
    st = FleetStart(
        kind=kind,
        center_m=s.floats("center_m", d.center_m, length=2),  # type: ignore[arg-type]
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
                d = math.dist(st.positions_m[i], st.positions_m[j])
                if d <= 2 * swarm.eta_m:
                    raise s.error(f"positions_m[{j}]", f"{d:.2f} m from positions_m[{i}]: boats must start more than "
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
    b = BoatParams(
        model=s.choice("model", ("dynamic", "transfer_function"), base.model),
        # ≥ 1 ms: the emulator steps in Python on the wall clock (× speedup) and the simulator
        # steps duration / dt times; an autopilot's own loop is 50-400 Hz
        physics_dt_s=s.float("physics_dt_s", base.physics_dt_s, ge=0.001, le=0.05),
        surge_mass_kg=s.float("surge_mass_kg", base.surge_mass_kg, gt=0),
        surge_linear_drag_nspm=s.float("surge_linear_drag_nspm", base.surge_linear_drag_nspm, le=0),
        surge_quadratic_drag_ns2pm2=s.float("surge_quadratic_drag_ns2pm2", base.surge_quadratic_drag_ns2pm2, le=0),
        max_thrust_n=s.float("max_thrust_n", base.max_thrust_n, gt=0),
        max_reverse_thrust_n=s.float("max_reverse_thrust_n", base.max_reverse_thrust_n, ge=0),
        yaw_inertia_kgm2=s.float("yaw_inertia_kgm2", base.yaw_inertia_kgm2, gt=0),
        yaw_linear_drag_nmsprad=s.float("yaw_linear_drag_nmsprad", base.yaw_linear_drag_nmsprad, le=0),
        yaw_quadratic_drag_nms2prad2=s.float("yaw_quadratic_drag_nms2prad2", base.yaw_quadratic_drag_nms2prad2, le=0),
        max_yaw_moment_nm=s.float("max_yaw_moment_nm", base.max_yaw_moment_nm, gt=0),
        speed_loop_sigma_ps=s.float("speed_loop_sigma_ps", base.speed_loop_sigma_ps, gt=0),
        speed_loop_omega_n_rps=s.float("speed_loop_omega_n_rps", base.speed_loop_omega_n_rps, ge=0),
        heading_loop_pole_rps=s.float("heading_loop_pole_rps", base.heading_loop_pole_rps, gt=0),
        max_speed_mps=s.float("max_speed_mps", base.max_speed_mps, gt=0),
        setpoint_timeout_s=s.float("setpoint_timeout_s", base.setpoint_timeout_s, gt=0),
    )
    if b.surge_linear_drag_nspm == 0 and b.surge_quadratic_drag_ns2pm2 == 0:
        raise s.error("surge_linear_drag_nspm", "surge needs some drag (both drag terms are 0)")
    if b.yaw_linear_drag_nmsprad == 0 and b.yaw_quadratic_drag_nms2prad2 == 0:
        raise s.error("yaw_linear_drag_nmsprad", "yaw needs some drag (both drag terms are 0)")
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
    current = Current(speed_mps=c.float("speed_mps", 0.0, ge=0, le=5), direction_rad=math.radians(c.float("direction_deg", 0.0)))
    c.done()
    d = Disturbance(
        speed_sigma_mps=s.float("speed_sigma_mps", 0.0, ge=0, le=2),
        heading_sigma_rad=s.float("heading_sigma_rad", 0.0, ge=0, le=1),
        position_sigma_m=s.float("position_sigma_m", 0.0, ge=0, le=5),
        noise_period_s=s.float("noise_period_s", 0.1, gt=0, le=10),
        current=current,
    )
    s.done()
    return d


def _burst(s: Section) -> BurstLoss:
    b = BurstLoss(
        p_good_to_bad=s.float("p_good_to_bad", ge=0, le=1),
        p_bad_to_good=s.float("p_bad_to_good", gt=0, le=1),
        loss_in_bad=s.float("loss_in_bad", 1.0, ge=0, le=1),
        loss_in_good=s.float("loss_in_good", 0.0, ge=0, le=1),
    )
    s.done()
    return b


def _boat_id(s: Section, name: str, count: int, allow_any: bool = False) -> int | None:
    if allow_any and s.raw.get(name) == "*":
        s._seen.add(name)
        return None
    return s.int(name, ge=1, le=count)


def _network(s: Section, count: int) -> NetworkParams:
    d = NetworkParams()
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
    range_m = s.optional_float("range_m", gt=0)
    loss_start = s.optional_float("range_loss_start_m", ge=0)
    if loss_start is not None and (range_m is None or loss_start >= range_m):
        raise s.error("range_loss_start_m", "needs range_m set and must be below it")
    seed = s.int("seed", None, ge=0) if s.has("seed") else None
    if not s.has("seed"):
        s._seen.add("seed")
    n = NetworkParams(
        dropout=s.float("dropout", 0.0, ge=0, le=1),
        burst=burst,
        latency_ms=s.float("latency_ms", 0.0, ge=0, le=60000),
        jitter_ms=s.float("jitter_ms", 0.0, ge=0, le=60000),
        range_m=range_m,
        range_loss_start_m=loss_start,
        partitions=tuple(parts),
        links=tuple(links),
        state_rate_hz=s.float("state_rate_hz", d.state_rate_hz, gt=0, le=200),
        stale_after_s=s.float("stale_after_s", d.stale_after_s, gt=0),
        lease_s=s.float("lease_s", d.lease_s, ge=0.5, le=60),
        seed=seed,
    )
    s.done()
    return n


def _security(s: Section, file: str) -> Security:
    base = Path(file).parent if file != "<memory>" else Path.cwd()

    def path(name: str) -> str | None:
        # relative to the mission file, so the agents (which re-read it) find the same file
        v = s.str(name, None)
        return None if v is None else str((base / Path(v).expanduser()).resolve())

    sec = Security(
        mavlink_signing=s.bool("mavlink_signing", False),
        mavlink_key_file=path("mavlink_key_file"),
        mavlink_key_dir=path("mavlink_key_dir"),
        fleet_key_file=path("fleet_key_file"),
        fleet_time_window_s=s.float("fleet_time_window_s", Security.fleet_time_window_s, gt=0, le=3600),
    )
    if sec.mavlink_key_file and sec.mavlink_key_dir:
        raise s.error("mavlink_key_dir", "give mavlink_key_file (one key) or mavlink_key_dir (per boat), not both")
    if (sec.mavlink_key_file or sec.mavlink_key_dir) and not sec.mavlink_signing:
        raise s.error("mavlink_signing", "a MAVLink key is given but mavlink_signing is false")
    s.done()
    return sec


def _failsafe(s: Section, network: NetworkParams) -> Failsafe:
    d = Failsafe()
    f = Failsafe(
        supervisor_timeout_s=s.float("supervisor_timeout_s", d.supervisor_timeout_s, gt=0, le=3600),
        disarm=s.bool("disarm", d.disarm),
    )
    s.done()
    return f


def _check_timing(top: Section, g: GuidanceParams, n: NetworkParams, sec: Security, dist: Disturbance,
                  vehicle: BoatParams, vehicles: tuple[VehicleOverride, ...]) -> None:
    """Rates against timeouts: a timeout shorter than the period it waits for fires every period."""
    period = 1.0 / g.rate_hz
    for key, b in [("vehicle", vehicle)] + [(f"vehicles[{i}].boat", v.boat) for i, v in enumerate(vehicles) if v.boat is not None]:
        if b.setpoint_timeout_s < 3 * period:
            # the autopilot stops a boat that misses its setpoints this long: allow 2 late ones
            raise ConfigError(top.file, f"{key}.setpoint_timeout_s", f"{b.setpoint_timeout_s:g} s is shorter than three guidance "
                              f"periods ({3 * period:g} s at guidance.rate_hz {g.rate_hz:g}): every boat would stop")
        if period < b.physics_dt_s:
            raise ConfigError(top.file, "guidance.rate_hz", f"{g.rate_hz:g} Hz is faster than the physics step "
                              f"({key}.physics_dt_s {b.physics_dt_s:g} s): at most {1 / b.physics_dt_s:g} Hz")
        if dist.noise_period_s < b.physics_dt_s:
            raise ConfigError(top.file, "disturbance.noise_period_s", f"{dist.noise_period_s:g} s is shorter than the physics "
                              f"step ({key}.physics_dt_s {b.physics_dt_s:g} s)")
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
    for key, r in reach:
        if not r <= MAX_RANGE_M:
            raise ConfigError(top.file, key, f"reaches {r / 1000:.4g} km from home: every point of a mission must be within "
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
