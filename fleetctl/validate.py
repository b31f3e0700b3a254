"""One validation for every command: the mission file's schema (missionfile) and what only the
fleet side can check, so `simulate`, `check-path`, `montecarlo`, `mission` and `agent` refuse
the same files with the same one-line `FILE: key.path: what is wrong` (exit 2).

missionfile checks every key, its bounds and the bounds derived from what the code can run
(physics step against the loops' poles, int32 coordinates, rates against timeouts, starts
outside 2η, safe names); here: the path built as the fleet flies it (finite, and a waypoint
turn that fits), and connection strings parsed by the one MAVLink grammar (comms.mavlink).
"""

from __future__ import annotations

import math
import re

from missionfile import ConfigError, Mission
from missionfile.schema import NAME_RE

__all__ = ["check_mission", "check_area_before_sailing", "check_name", "check_endpoint", "ZENOH_ENDPOINT_RE"]

# RFC 1123 host names: dot-separated labels of letters, digits and inner hyphens
HOST_RE = re.compile(r"^(?=.{1,253}$)([A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)(\.[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*$")
# Zenoh locators the fleet uses: PROTO/HOST:PORT (an IPv6 host in brackets)
ZENOH_ENDPOINT_RE = re.compile(r"^(tcp|udp|tls|quic)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})$")


def check_mission(mission: Mission):
    """Raise ConfigError for what the schema alone cannot see; returns the mission's path."""
    from comms.mavlink import parse_connection
    from fleetctl.sim.batch import path_for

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
    try:
        path = path_for(mission)
    except (ValueError, ArithmeticError) as exc:
        key = "path.turn_radius_m" if mission.path.kind == "waypoints" else "path"
        raise ConfigError(mission.source, key, str(exc)) from None
    if not (math.isfinite(path.length_m) and path.length_m > 0) or not math.isfinite(path.max_curvature_per_m):
        raise ConfigError(mission.source, "path", f"length {path.length_m:g} m, max curvature {path.max_curvature_per_m:g} 1/m: "
                          "not a path the fleet can follow")
    return path


def check_area_before_sailing(mission: Mission, path) -> None:
    """ConfigError naming the first point of the path or the starts that leaves the operating
    area (fleetctl/area_check.py); nothing without an area."""
    from fleetctl.area_check import check_area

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


def check_endpoint(ep: str, what: str) -> str | None:
    """None if ``ep`` is a Zenoh endpoint we can open (``tcp/127.0.0.1:7447``), else why not."""
    m = ZENOH_ENDPOINT_RE.match(ep)
    if not m or not 0 <= int(m.group(3)) <= 65535:
        return f"{what}: {ep[:60]!r}: expected a Zenoh endpoint like tcp/127.0.0.1:7447"
    return None
