"""Writes tests/hostile/*.yaml: one hostile mission per file, first line '# expect: KEY' (the
key path the one-line error must name; '-' for file-level errors)."""
from pathlib import Path

OUT = Path("tests/hostile")
BASE = """name: hostile
duration_s: 20
fleet:
  count: 2
  start: {kind: parallel, center_m: [0, 0], spacing_m: 8}
path: {kind: line, start_m: [0, 0], end_m: [30, 0]}
"""
def base(**sections):
    """BASE with top-level sections replaced/added (value: raw YAML text of the section)."""
    lines = {"name": "hostile", "duration_s": "20",
             "fleet": "\n  count: 2\n  start: {kind: parallel, center_m: [0, 0], spacing_m: 8}",
             "path": "{kind: line, start_m: [0, 0], end_m: [30, 0]}"}
    lines.update(sections)
    return "".join(f"{k}: {v}\n" for k, v in lines.items() if v is not None)

cases = {}
def case(name, expect, text): cases[name] = (expect, text)

# --- YAML itself
laughs = "a0: &a0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n" + "".join(
    f"a{i}: &a{i} [{', '.join([f'*a{i-1}'] * 9)}]\n" for i in range(1, 9))
case("yaml_billion_laughs", "-", laughs + base())
small = "b0: &b0 [x, x, x, x, x, x, x, x]\n" + "".join(f"b{i}: &b{i} [{', '.join([f'*b{i-1}'] * 8)}]\n" for i in range(1, 8))
case("yaml_alias_expansion", "-", base() + small)
case("yaml_deep_lists", "-", base() + "deep: " + "[" * 3000 + "]" * 3000 + "\n")
case("yaml_deep_mappings", "-", base() + "deep: " + "{a: " * 400 + "1" + "}" * 400 + "\n")
case("yaml_duplicate_top_key", "-", base() + "fleet: {count: 3}\n")
case("yaml_duplicate_nested_key", "-", base(swarm="{eta_m: 3, eta_m: 0.1}"))
case("yaml_python_tag", "-", base(name="!!python/object/apply:os.system [echo pwned]"))
case("yaml_syntax_error", "-", base() + "swarm: {eta_m: 3\n")
case("yaml_tabs", "-", "name: x\nfleet:\n\tcount: 2\n")
case("yaml_bad_timestamp", "-", base(seed="2020-13-45"))

case("yaml_not_utf8", "-", None)  # written as bytes below
case("yaml_top_level_list", "(top level)", "- name: x\n- fleet: {count: 2}\n")
case("yaml_top_level_scalar", "(top level)", "just a string\n")
case("yaml_non_string_key", "(top level)", base() + "1: 2\n")
case("yaml_unhashable_key", "-", base() + "? [a, b]\n: 1\n")
case("empty_file", "fleet.count", "")
# --- numbers
case("seed_5001_digits", "seed", base(seed="9" * 5001))
case("seed_2_pow_70", "seed", base(seed=str(2**70)))
case("seed_negative", "seed", base(seed="-1"))
case("seed_date", "seed", base(seed="2020-01-01"))
case("count_40_digits", "fleet.count", base(fleet="\n  count: " + "1" * 40))
case("count_bool", "fleet.count", base(fleet="\n  count: true"))
case("count_zero", "fleet.count", base(fleet="\n  count: 0"))
case("eta_1e400", "swarm.eta_m", base(swarm="{eta_m: 1e400}"))
case("eta_1e+400_overflows", "swarm.eta_m", base(swarm="{eta_m: 1.0e+400}"))
case("eta_nan", "swarm.eta_m", base(swarm="{eta_m: .nan}"))
case("eta_int_400_digits", "swarm.eta_m", base(swarm="{eta_m: " + "7" * 400 + "}"))
case("speed_minus_inf", "guidance.speed_mps", base(guidance="{speed_mps: -.inf}"))
case("duration_string", "duration_s", base(duration_s='"90"'))
case("fault_at_inf", "faults[0].at_s", base(faults="[{at_s: .inf, kill_vehicle: 1}]"))
case("latency_1e9", "network.latency_ms", base(network="{latency_ms: 1.0e+9}"))
case("set_tag", "swarm.eta_m", base(swarm="{eta_m: !!set {3: null}}"))
# --- the physics step against the loops (semi-implicit Euler)
case("physics_dt_1e-7", "vehicle.physics_dt_s", base(vehicle="{physics_dt_s: 1.0e-7}"))
case("tf_heading_pole_60", "vehicle.heading_loop_pole_rps", base(vehicle="{model: transfer_function, heading_loop_pole_rps: 60}"))
case("dynamic_heading_pole_30", "vehicle.heading_loop_pole_rps", base(vehicle="{heading_loop_pole_rps: 30}"))
case("speed_sigma_200", "vehicle.speed_loop_sigma_ps", base(vehicle="{model: transfer_function, speed_loop_sigma_ps: 200}"))
case("speed_omega_100", "vehicle.speed_loop_sigma_ps", base(vehicle="{speed_loop_omega_n_rps: 100}"))
case("yaw_inertia_tiny", "vehicle.yaw_inertia_kgm2", base(vehicle="{yaw_inertia_kgm2: 0.001}"))
case("surge_mass_tiny", "vehicle.surge_mass_kg", base(vehicle="{surge_mass_kg: 0.01}"))
case("override_boat_pole", "vehicles[0].boat.heading_loop_pole_rps", base(vehicles="[{id: 1, boat: {heading_loop_pole_rps: 40}}]"))
# --- geometry: int32 lat/lon, infinite lengths
case("poly_coeff_1e300", "path.x", base(path="{kind: polynomial, x: [0, 1.0e+300], y: [0, 60]}"))
case("poly_coeff_inf", "path.x[1]", base(path="{kind: polynomial, x: [0, .inf], y: [0, 60]}"))
case("line_end_1e12", "path.end_m", base(path="{kind: line, start_m: [0, 0], end_m: [1.0e+12, 0]}"))
case("arc_radius_1e9", "path.radius_m", base(path="{kind: arc, center_m: [0, 0], radius_m: 1.0e+9, sweep_deg: 90}"))
case("arc_sweep_1e9", "path.sweep_deg", base(path="{kind: arc, center_m: [0, 0], radius_m: 100, sweep_deg: 1.0e+9}"))
case("waypoints_far", "path.points_m", base(path="{kind: waypoints, points_m: [[0, 0], [0, 5.0e+6]]}"))
case("waypoints_5000", "path.points_m", base(path="{kind: waypoints, turn_radius_m: 0, points_m: [" + ", ".join(f"[{i}, {i % 2}]" for i in range(5000)) + "]}"))
case("home_lat_89_9", "home.lat", base(home="{lat: 89.9, lon: 0}"))
case("home_lat_100", "home.lat", base(home="{lat: 100, lon: 0}"))
case("antimeridian", "home.lon", base(home="{lat: 0, lon: 179.99}", path="{kind: line, start_m: [0, 0], end_m: [0, 20000]}"))
case("alt_1e7", "home.alt_m", base(home="{lat: 44, lon: 9, alt_m: 1.0e+7}"))
case("course_2600_km", "duration_s", base(duration_s="86400", guidance="{speed_mps: 20}", path="{kind: course, course_deg: 90}", swarm="{k_mps: 0.5}"))
case("start_centre_1e9", "fleet.start.center_m", base(fleet="\n  count: 2\n  start: {kind: parallel, center_m: [1.0e+9, 0], spacing_m: 8}"))
# --- starts inside 2η: collisions before anything moved
case("explicit_stacked", "fleet.start.positions_m[1]", base(fleet="\n  count: 4\n  start: {kind: explicit, positions_m: [[0, 0], [0, 0], [0, 0], [0, 0]]}"))
case("explicit_5m_eta3", "fleet.start.positions_m[1]", base(fleet="\n  count: 2\n  start: {kind: explicit, positions_m: [[0, 0], [5, 0]]}"))
case("parallel_spacing_2", "fleet.start.spacing_m", base(fleet="\n  count: 3\n  start: {kind: parallel, spacing_m: 2}"))
case("random_min_sep_1", "fleet.start.min_separation_m", base(fleet="\n  count: 3\n  start: {kind: random, radius_m: 20, min_separation_m: 1}"))
# --- rates against timeouts
case("setpoint_timeout_short", "vehicle.setpoint_timeout_s", base(vehicle="{setpoint_timeout_s: 0.05}"))
case("rate_faster_than_physics", "guidance.rate_hz", base(guidance="{rate_hz: 200}"))
case("rate_1e-300", "vehicle.setpoint_timeout_s", base(guidance="{rate_hz: 1.0e-300}"))
case("stale_shorter_than_period", "network.stale_after_s", base(network="{stale_after_s: 0.05}"))
case("window_shorter_than_stale", "security.fleet_time_window_s", base(security="{fleet_time_window_s: 0.5}"))
case("noise_faster_than_physics", "disturbance.noise_period_s", base(disturbance="{noise_period_s: 0.001}"))
case("supervisor_timeout_negative", "failsafe.supervisor_timeout_s", base(failsafe="{supervisor_timeout_s: -1}"))
case("failsafe_typo", "failsafe.disram", base(failsafe="{disram: true}"))
# --- names Zenoh forbids
case("name_slash", "name", base(name='"a/b"'))
case("name_star", "name", base(name='"fleet*"'))
case("name_dollar", "name", base(name='"x$y"'))
case("name_space", "name", base(name='"my fleet"'))
case("name_200_chars", "name", base(name="n" * 200))
case("name_newline", "name", base(name='"a\\nb"'))
case("name_unicode", "name", base(name='"bateau-é"'))
# --- vehicles[].mavlink connection strings
case("mavlink_tcp", "vehicles[0].mavlink", base(vehicles='[{id: 1, mavlink: "tcp:127.0.0.1:5760"}]'))
case("mavlink_port_99999", "vehicles[0].mavlink", base(vehicles='[{id: 1, mavlink: "udpin:127.0.0.1:99999"}]'))
case("mavlink_shell", "vehicles[0].mavlink", base(vehicles='[{id: 1, mavlink: "udpout:$(reboot):1"}]'))
case("mavlink_host_garbage", "vehicles[0].mavlink", base(vehicles='[{id: 1, mavlink: "udpin:ex..ample:14550"}]'))
case("mavlink_list", "vehicles[0].mavlink", base(vehicles='[{id: 1, mavlink: [udpin, 1]}]'))
# --- the rest
case("exponent_without_sign", "path.end_m[0]", base(path="{kind: line, start_m: [0, 0], end_m: [1.0e12, 0]}"))
case("k_not_below_speed", "swarm.k_mps", base(swarm="{k_mps: 2}"))
case("link_from_0", "network.links[0].from", base(network="{links: [{from: 0, to: 1, dropout: 0.5}]}"))
case("partition_boat_9", "network.partitions[0].groups[1]", base(network="{partitions: [{from_s: 1, to_s: 2, groups: [[1], [9]]}]}"))

for name, (expect, text) in cases.items():
    f = OUT / f"{name}.yaml"
    head = f"# expect: {expect}\n"
    if text is None:
        f.write_bytes(head.encode() + b"name: \xff\xfe\x00bad\nfleet: {count: 2}\n")
    else:
        f.write_text(head + text, encoding="utf-8")
print(len(cases))
