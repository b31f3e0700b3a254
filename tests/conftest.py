"""The suite's one rule for the fast subset (`make test-fast`): a test is ``slow`` when it flies
real processes (in real time, or in lockstep) — emulators, agents, supervisors, routers, ground-station clients —
whatever its own module says. Those modules are listed here (docs/architecture.md, "Tests"), so a
new real-time test lands in the right subset by where it lives, not by remembering a marker."""

from __future__ import annotations

import pytest

REAL_TIME_MODULES = {
    # flights: fleetctl mission, emulators and agents as processes over MAVLink and Zenoh
    "tests/ground/test_mission_hil.py", "tests/ground/test_formation_hil.py", "tests/ground/test_scale.py",
    "tests/ground/test_security_rogue.py", "tests/ground/test_garbage_flight.py", "tests/ground/test_run_keys.py",
    "tests/ground/test_key_rotation.py",
    "tests/onboard/test_clock.py", "tests/onboard/test_failsafe.py", "tests/onboard/test_command_auth.py",
    "tests/onboard/test_yield_abort.py", "tests/onboard/test_deadman_auth.py", "tests/recording/test_live.py", "tests/recording/test_mcap.py",
    "tests/recording/test_report_html.py", "tests/test_docs_run.py", "tests/test_deploy_netns.py",
    "tests/identify/test_identify.py", "tests/missionfile/test_hostile_missions.py", "tests/sim/test_simulate_cli.py",
    "tests/sim/test_sweep.py", "tests/sim/test_mixed_fleet.py",
    # the emulator and the network as processes
    "tests/vehicle_sim/test_emulator.py", "tests/vehicle_sim/test_gcs_clients.py", "tests/vehicle_sim/test_rover_protocols.py",
    "tests/vehicle_sim/test_pilot_and_failsafes.py", "tests/vehicle_sim/test_fence.py", "tests/comms/test_link_processes.py",
    "tests/comms/test_netns_kernel.py", "tests/comms/test_pki_acl.py", "tests/vehicle_sim/test_lockstep_setpoints.py",
    # flights in lockstep: real processes, fleet time as fast as the CPU allows (a minute or two)
    "tests/ground/test_lockstep.py",
    # clocks: agents' clock exchange over real sessions, a short flight with one computer 2 s ahead
    "tests/onboard/test_clock_sync.py",
    # before sailing, through the command line (a process a check): seconds each
    "tests/ground/test_operating_area.py",
}
# single tests of the fast modules that take ten seconds or more (measured: --durations)
LONG_TESTS = {
    "tests/guidance/test_lattice.py::test_remembered_boats_keep_a_partitioned_fleet_apart",
    "tests/guidance/test_lattice.py::test_equilibrium_spacing_does_not_shrink_with_the_fleet",
    "tests/guidance/test_lattice.py::test_check_exits_2_for_the_paper_law_on_the_default_boat",
    "tests/guidance/test_gathering.py::test_eight_boats_from_a_60_m_disc_gather_in_time_with_the_shared_band",
}


# Tests whose figures depend on the machine keeping up with the wall clock: flights in real time
# (`--speedup`, `--no-launch`), and the process tests that measure rates, latencies or timeouts.
# `make test` runs them as their own pass (`-m wall_clock`) at normal priority, beside the logic
# pass (`-m "not wall_clock"`, pytest-xdist two at a time) under `nice` (tests/run_passes.py): a
# lockstep flight, a batch or a unit test gives the same answer with less CPU, a real-time flight
# does not (docs/architecture.md, "Tests").
WALL_CLOCK_MODULES = {
    "tests/vehicle_sim/test_emulator.py", "tests/vehicle_sim/test_gcs_clients.py", "tests/vehicle_sim/test_rover_protocols.py",
    "tests/vehicle_sim/test_pilot_and_failsafes.py", "tests/vehicle_sim/test_fence.py", "tests/vehicle_sim/test_agent_link.py",
    "tests/vehicle_sim/test_lockstep_setpoints.py",
    "tests/comms/test_link_processes.py", "tests/comms/test_netns_kernel.py", "tests/comms/test_pki_acl.py",
    "tests/onboard/test_clock.py", "tests/onboard/test_clock_sync.py",
    "tests/onboard/test_deadman_auth.py", "tests/onboard/test_arrival_stamps.py",
    "tests/ground/test_key_rotation.py",
    "tests/ground/test_run_keys.py", "tests/ground/test_rig.py", "tests/ground/test_security_units.py",
    "tests/recording/test_live.py", "tests/test_deploy_netns.py",
}
WALL_CLOCK_TESTS = {
    "tests/onboard/test_failsafe.py::test_kill_9_of_the_supervisor_leaves_every_boat_holding_and_nothing_running",
    "tests/onboard/test_failsafe.py::test_a_stalled_supervisor_leaves_every_agent_up_and_its_boat_seen",
    "tests/ground/test_mission_hil.py::test_exp2_flown_over_mavlink_and_zenoh_matches_simulate",
    "tests/ground/test_mission_hil.py::test_ctrl_c_external_autopilot_and_gcs_forwarding",
    "tests/ground/test_operating_area.py::test_agents_upload_the_fence_and_a_boat_without_its_agent_stops_at_it",
    "tests/ground/test_scale.py::test_emulators_bind_their_own_ports",
    "tests/onboard/test_yield_abort.py::test_abort_straight_to_the_boats_with_the_fleet_key",
    "tests/identify/test_identify.py::test_emulator_loops_recovered_within_10_percent",
    "tests/missionfile/test_hostile_missions.py::test_real_processes_on_a_sample",
    "tests/missionfile/test_hostile_missions.py::test_out_under_a_file_is_bad_input_in_one_line",
    "tests/test_docs_run.py::test_deployment_doc_flies_as_written",
    "tests/test_docs_run.py::test_deployment_plan_flies_in_namespaces",
}


# Of the wall-clock tests, those that each take a good part of a core against the wall clock (a
# real-time flight at 2x or more, a live view; measured: CPU over wall 0.5-1.2) or that make network
# namespaces: one worker flies them one after another, while the other runs the rest (timeouts,
# rates of a single emulator or link, 1x flights: CPU over wall 0.03-0.47). So `make test`'s
# wall-clock pass runs two at a time too (-n 2) and no two of these ever meet (docs/architecture.md, "Tests").
HEAVY_GROUP = "wall_clock_heavy"
HEAVY_WALL_CLOCK_MODULES = {
    "tests/onboard/test_clock_sync.py", "tests/ground/test_key_rotation.py", "tests/test_deploy_netns.py",
    "tests/comms/test_netns_kernel.py", "tests/recording/test_live.py",
}
HEAVY_WALL_CLOCK_TESTS = {
    "tests/ground/test_mission_hil.py::test_exp2_flown_over_mavlink_and_zenoh_matches_simulate",
    "tests/ground/test_mission_hil.py::test_ctrl_c_external_autopilot_and_gcs_forwarding",
    "tests/ground/test_operating_area.py::test_agents_upload_the_fence_and_a_boat_without_its_agent_stops_at_it",
    "tests/ground/test_rig.py::test_a_starved_real_time_flight_names_the_rig",
    "tests/test_docs_run.py::test_deployment_plan_flies_in_namespaces",
    "tests/identify/test_identify.py::test_emulator_loops_recovered_within_10_percent",
    "tests/onboard/test_yield_abort.py::test_abort_straight_to_the_boats_with_the_fleet_key",
    "tests/missionfile/test_hostile_missions.py::test_real_processes_on_a_sample",
    "tests/ground/test_scale.py::test_emulators_bind_their_own_ports",
    "tests/onboard/test_failsafe.py::test_a_stalled_supervisor_leaves_every_agent_up_and_its_boat_seen",
}


def _module_scoped(item: pytest.Item) -> bool:
    """Whether the test uses a fixture set up once a module (a flight its tests share)."""
    defs = getattr(item, "_fixtureinfo", None)
    return defs is not None and any(d.scope == "module" for ds in defs.name2fixturedefs.values() for d in ds)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        where = item.nodeid.split("::", 1)[0]
        test = item.nodeid.split("[", 1)[0]
        if where in REAL_TIME_MODULES or test in LONG_TESTS:
            item.add_marker(pytest.mark.slow)
        if where in WALL_CLOCK_MODULES or test in WALL_CLOCK_TESTS:
            item.add_marker(pytest.mark.wall_clock)
        if where in HEAVY_WALL_CLOCK_MODULES or test in HEAVY_WALL_CLOCK_TESTS:
            assert item.get_closest_marker("wall_clock") is not None, f"{item.nodeid}: heavy but not wall_clock"
            item.add_marker(pytest.mark.xdist_group(HEAVY_GROUP))
        elif _module_scoped(item):
            # one worker for the module, so its shared flight flies once (xdist's --dist loadgroup)
            item.add_marker(pytest.mark.xdist_group(where))
    # the long first, so neither worker is left with one at the end while the other idles: xdist's
    # loadgroup hands out its units biggest group first (the heavy group leads the wall-clock pass),
    # then the single tests in this order, which puts the slow ones (flights) before the rest
    items.sort(key=lambda it: it.get_closest_marker("slow") is None)
