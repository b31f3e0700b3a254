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
    "tests/comms/test_netns_kernel.py", "tests/comms/test_pki_acl.py",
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


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        where = item.nodeid.split("::", 1)[0]
        if where in REAL_TIME_MODULES or item.nodeid.split("[", 1)[0] in LONG_TESTS:
            item.add_marker(pytest.mark.slow)
