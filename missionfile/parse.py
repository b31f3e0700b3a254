"""The mission file read: YAML → the frozen dataclasses of missionfile.schema, every key
checked (its declaration in schema.py: missionfile.fields), every error one line
``FILE: key.path: what is wrong``. Every package reads missions through :func:`load_mission`
(or :func:`parse_mission` for a mapping already loaded)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

from .checks import check_extent, check_step, check_timing
from .fields import read_fields
from .geography import area_section, deg_point, deg_points, plan_file, require_home
from .reader import ConfigError, Section, load_yaml
from .schema import (
    MAX_SEED,
    NAME_RE,
    PAPER_K_MPS,
    STABILITY_MARGIN,
    BoatParams,
    BurstLoss,
    Current,
    Disturbance,
    Failsafe,
    Fault,
    FleetStart,
    GuidanceParams,
    Home,
    LinkOverride,
    Mission,
    NetworkParams,
    Partition,
    PathSpec,
    Security,
    SwarmParams,
    VehicleOverride,
)

__all__ = ["load_mission", "parse_mission"]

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
    plan = plan_file(top, file)  # path.file first: its home is the mission's unless `home:` is given
    if plan is not None and plan.home_deg is not None and not home_given:
        home = Home(lat=plan.home_deg[0], lon=plan.home_deg[1], alt_m=plan.home_deg[2])
    require_home(top, home_given or (plan is not None and plan.home_deg is not None))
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
    area = area_section(top.sub("area"), home, plan, file) if top.has("area") or (plan and (plan.keep_in_deg or plan.keep_out_deg)) else None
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
    check_timing(top, guidance, network, security, disturbance, vehicle, vehicles)
    check_extent(top, home, start, path, guidance, duration, count)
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
    law = s.choice("law", ("lattice", "paper"), SwarmParams.law)
    base = replace(SwarmParams(), law=law, k_mps=PAPER_K_MPS if law == "paper" else SwarmParams.k_mps)  # the paper's k with its law
    p = SwarmParams(**read_fields(SwarmParams, s, base))
    s.done()
    return p


def _guidance(s: Section) -> GuidanceParams:
    g = GuidanceParams(**read_fields(GuidanceParams, s))
    s.done()
    return g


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
            ends = deg_points(s, "points_deg", home, 2)
            if len(ends) != 2:
                raise s.error("points_deg", f"a line has 2 points (start, end), got {len(ends)}")
            start, end = ends
        else:
            start = s.floats("start_m", length=2)
            end = s.floats("end_m", length=2)
        if math.dist(start, end) <= 0:
            raise s.error("end_m", "must differ from start_m")
        p = PathSpec(kind=kind, start_m=start, end_m=end)
    elif kind == "arc":
        p = PathSpec(
            kind=kind,
            center_m=deg_point(s, "center_deg", home) if s.has("center_deg") else s.floats("center_m", length=2),
            radius_m=s.float("radius_m", gt=0),
            start_rad=math.radians(s.float("start_deg", 0.0)),
            sweep_rad=math.radians(s.float("sweep_deg", ge=-3600, le=3600)),  # ten turns at most
        )
        if p.sweep_rad == 0:
            raise s.error("sweep_deg", "must not be 0")
    elif kind == "waypoints":
        key = "points_deg" if s.has("points_deg") else "points_m"
        pts = deg_points(s, key, home, 2) if key == "points_deg" else s.points("points_m", min_len=2)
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


def _start(s: Section, count: int, swarm: SwarmParams, home: Home = Home()) -> FleetStart:
    kind = s.choice("kind", START_KINDS, "random")
    d = FleetStart()
    line = s.optional_float("line_deg")
    st = FleetStart(
        kind=kind,
        center_m=deg_point(s, "center_deg", home) if s.has("center_deg") else s.floats("center_m", d.center_m, length=2),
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
    check_step(s, b)
    s.done()
    return b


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
