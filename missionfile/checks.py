"""What a mission's keys cannot say one by one: the physics step against the loops, rates against
timeouts, and the mission's extent about home (int32 latitude and longitude, no pole, no
antimeridian). Each raises ConfigError naming the key to change."""

from __future__ import annotations

import math

from .reader import ConfigError, Section
from .schema import (
    HEADING_POLE_DT_STABLE,
    M_PER_DEG,
    MAX_RANGE_M,
    STABILITY_MARGIN,
    BoatParams,
    Disturbance,
    FleetStart,
    GuidanceParams,
    Home,
    NetworkParams,
    PathSpec,
    Security,
    VehicleOverride,
)

__all__ = ["check_extent", "check_step", "check_timing"]


def check_step(s: Section, b: BoatParams) -> None:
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


def check_timing(top: Section, g: GuidanceParams, n: NetworkParams, sec: Security, dist: Disturbance,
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


def check_extent(top: Section, home: Home, st: FleetStart, p: PathSpec, g: GuidanceParams, duration_s: float, count: int) -> None:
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
