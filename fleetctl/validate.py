"""One validation for every command: the mission file's schema (missionfile) and what only the
fleet side can check, so `simulate`, `check-path`, `montecarlo`, `mission` and `agent` refuse
the same files with the same one-line `FILE: key.path: what is wrong` (exit 2).

missionfile checks every key, its bounds and the bounds derived from what the code can run
(physics step against the loops' poles, int32 coordinates, rates against timeouts, starts
outside 2η, safe names); here: the path built as the fleet flies it (finite, and a waypoint
turn that fits), and connection strings parsed by the one MAVLink grammar (comms.mavlink).
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import TYPE_CHECKING

from missionfile import ConfigError, Mission, load_mission
from missionfile.errors import BadInput
from missionfile.schema import MAX_SEED, NAME_RE

if TYPE_CHECKING:
    from fleetctl.guidance.feasibility import Feasibility
    from fleetctl.guidance.paths import Path

__all__ = [
    "check_mission", "check_area_before_sailing", "check_name", "check_endpoint",
    "check_transport", "check_speed_band", "feasibility", "load_checked", "read_fleet_key",
    "swarm_speed_bound_mps", "ZENOH_ENDPOINT_RE",
]

# RFC 1123 host names: dot-separated labels of letters, digits and inner hyphens
HOST_RE = re.compile(r"^(?=.{1,253}$)([A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)(\.[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*$")
# Zenoh locators the fleet uses: PROTO/HOST:PORT (an IPv6 host in brackets)
ZENOH_ENDPOINT_RE = re.compile(r"^(tcp|udp|tls|quic)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})$")


def load_checked(path: str, seed: int | None = None) -> Mission:
    """The mission file, checked once for every command (the schema, then :func:`check_mission`);
    ``seed`` overrides the file's (``--seed``)."""
    mission = load_mission(path)
    if seed is not None:
        if not 0 <= seed <= MAX_SEED:
            raise BadInput(f"--seed: must be in 0..{MAX_SEED}, got {str(seed)[:40]}")
        mission = dataclasses.replace(mission, seed=seed)
    check_mission(mission)
    return mission


def feasibility(mission: Mission, allow_infeasible: bool = False, area: bool = True) -> tuple[Path, Feasibility]:
    """The path and the curvature check of §VIII; ConfigError when the fleet cannot follow the path
    (unless ``allow_infeasible``). A boat's computer refuses such a path as the ground does.
    ``area``: also the operating area before sailing (docs/operating-area.md), whatever
    ``allow_infeasible`` says; the agents leave it to the supervisor."""
    from fleetctl.guidance.feasibility import check

    path = check_mission(mission)
    if area:
        check_area_before_sailing(mission, path)
    feas = check(mission, path)
    if not feas.feasible and not allow_infeasible:
        raise ConfigError(
            mission.source,
            "path",
            f"infeasible for this fleet: max curvature {feas.max_curvature_per_m:.4f} 1/m exceeds the limit "
            f"{feas.limit_per_m:.4f} 1/m (boat {feas.boat_max_curvature_per_m:.4f} 1/m, formation radius "
            f"{feas.formation_radius_m:.2f} m); use --allow-infeasible to fly it anyway",
        )
    return path, feas


def read_fleet_key(path: str | None, what: str = "fleet key") -> bytes | None:
    """A fleet key (states, or the supervisor's commands) from its file (None: no file given)."""
    from fleetctl.keys import KeyFileError, read_key_file

    if path is None:
        return None
    try:
        return read_key_file(path)
    except KeyFileError as exc:
        raise BadInput(f"{what}: {exc}") from None


def check_mission(mission: Mission) -> Path:
    """Raise ConfigError for what the schema alone cannot see; returns the mission's path."""
    from comms.mavlink import parse_connection
    from fleetctl.guidance.paths import path_for

    for i, v in enumerate(mission.vehicles):
        if v.mavlink is not None:
            try:
                _, host, _ = parse_connection(v.mavlink)
            except ValueError as exc:
                raise ConfigError(mission.source, f"vehicles[{i}].mavlink", str(exc)) from None
            if not (HOST_RE.match(host) or _is_ip(host)):
                raise ConfigError(mission.source, f"vehicles[{i}].mavlink", f"{host[:60]!r} is neither an IP address nor a host name")
    if mission.home_source == "default" and any(v.mavlink is not None for v in mission.vehicles):
        i = next(i for i, v in enumerate(mission.vehicles) if v.mavlink is not None)
        raise ConfigError(mission.source, "home", f"is required: vehicles[{i}].mavlink drives a real autopilot "
                          "(the default home is Genoa harbour)")
    check_speed_band(mission)
    try:
        path = path_for(mission)
    except (ValueError, ArithmeticError) as exc:
        key = "path.turn_radius_m" if mission.path.kind == "waypoints" else "path"
        raise ConfigError(mission.source, key, str(exc)) from None
    if not (math.isfinite(path.length_m) and path.length_m > 0) or not math.isfinite(path.max_curvature_per_m):
        raise ConfigError(mission.source, "path", f"length {path.length_m:g} m, max curvature {path.max_curvature_per_m:g} 1/m: "
                          "not a path the fleet can follow")
    return path


def swarm_speed_bound_mps(mission: Mission) -> float:
    """The largest ‖us_i‖ the swarm term can ask for: k (eq. 14), plus the cohesion c for the
    lattice law (‖uc_i‖ < c, eq. L2); 0 for a single boat (no neighbour, its own centroid)."""
    sw = mission.swarm
    if mission.count < 2:
        return 0.0
    return sw.k_mps + (sw.cohesion_mps if sw.law == "lattice" else 0.0)


def check_speed_band(mission: Mission) -> None:
    """Eq. 30's band on every boat: the commanded speed ‖ug + us_i‖ lies in [u* − b, u* + b]
    (b: :func:`swarm_speed_bound_mps`), so u* + b ≤ max_speed_mps (else the plant clamps the
    catch-up term) and u* − b ≥ min_speed_mps (else the boat cannot steer; paper §IX: 0.5 and
    1.5 m/s with k = 0.5). ConfigError naming the first boat out of band and its key."""
    u, b = mission.guidance.speed_mps, swarm_speed_bound_mps(mission)
    terms = "k_mps" + (" + cohesion_mps" if mission.swarm.law == "lattice" else "")
    where = {v.id: f"vehicles[{i}].boat" for i, v in enumerate(mission.vehicles) if v.boat is not None}
    for vid in range(1, mission.count + 1):
        boat, key = mission.boat(vid), where.get(vid, "vehicle")
        if u + b > boat.max_speed_mps + 1e-9:
            raise ConfigError(mission.source, f"{key}.max_speed_mps", f"boat {vid}: guidance.speed_mps + swarm.{terms} = "
                              f"{u:g} + {b:g} = {u + b:g} m/s exceeds its max_speed_mps {boat.max_speed_mps:g} (eq. 30's band): "
                              f"lower the swarm gains or u*, or raise the boat's limit")
        if u - b < boat.min_speed_mps - 1e-9:
            raise ConfigError(mission.source, f"{key}.min_speed_mps", f"boat {vid}: guidance.speed_mps - swarm.{terms} = "
                              f"{u:g} - {b:g} = {u - b:g} m/s is below its min_speed_mps {boat.min_speed_mps:g} (eq. 30's band): "
                              f"lower the swarm gains or raise u*")


def check_area_before_sailing(mission: Mission, path) -> None:
    """ConfigError naming the first point of the path or the starts that leaves the operating
    area (fleetctl/guidance/area_check.py); nothing without an area."""
    from fleetctl.guidance.area_check import check_area

    c = check_area(mission, path)
    if c is not None and c.problem:
        raise ConfigError(mission.source, "area", c.problem)


def _is_ip(host: str) -> bool:
    import ipaddress

    try:
        ipaddress.ip_address(host)
    except ValueError:
        return False
    return True


def check_name(name: str, what: str) -> str | None:
    """None if ``name`` may be a Zenoh key chunk (a fleet name), else why not."""
    if not NAME_RE.match(name):
        return f"{what}: {name[:40]!r}: use 1-64 letters, digits, '_', '.', '-' starting with a letter or digit"
    return None


def check_transport(*, listen: list[str] | tuple[str, ...] = (), connect: list[str] | tuple[str, ...] = (), mode: str = "peer",
                    zenoh_config: str | None = None, insecure: bool = False, what: str = "") -> None:
    """The process's Zenoh configuration (its endpoints and ``--zenoh-config`` file) opens and
    carries nothing in plain text beyond this machine unless ``insecure`` (BadInput, one line)."""
    import os

    from comms.zenoh_config import fleet_config, insecure_endpoints

    if zenoh_config is not None and not os.path.isfile(zenoh_config):
        raise BadInput(f"--zenoh-config: {zenoh_config}: no such file")
    try:
        cfg = fleet_config(listen=listen, connect=connect, mode=mode, overrides=zenoh_config)
    except BadInput:  # ConfigRefused: multicast scouting or gossip on
        raise
    except Exception as exc:  # noqa: BLE001 - zenoh's parse errors: one line
        raise BadInput(f"--zenoh-config {zenoh_config}: {str(exc).splitlines()[0][:200]}") from None
    plain = insecure_endpoints(cfg)
    if plain and not insecure:
        raise BadInput(f"{what}{plain[0]}: plain {plain[0].split('/')[0]}/ beyond this machine: anyone on that network reads and "
                       f"writes the fleet's traffic; use the tls/ configurations of `fleetctl pki` (--zenoh-config) or --insecure "
                       f"(docs/security.md)")


def check_endpoint(ep: str, what: str) -> str | None:
    """None if ``ep`` is a Zenoh endpoint we can open (``tcp/127.0.0.1:7447``), else why not."""
    m = ZENOH_ENDPOINT_RE.match(ep)
    if not m or not 0 <= int(m.group(3)) <= 65535:
        return f"{what}: {ep[:60]!r}: expected a Zenoh endpoint like tcp/127.0.0.1:7447"
    return None
