"""An emulator in lockstep does not advance past a step that names its boat's setpoint until that
setpoint is in its socket (vehicle_sim/lockstep.py, comms.stepclock).

An agent reports a step done after sending its setpoint, but on a loaded machine the kernel can
hand a loopback datagram on after that (its softirq deferred): an emulator that drained its
socket and advanced at once would fly that step on the old setpoint, and two lockstep flights of
one mission would part (seen once: the six-boat degraded flight of tests/ground/test_lockstep.py
beside three test workers). Here the late delivery is made on purpose: a real emulator process,
a real Zenoh session stepping it (the supervisor's StepDriver), and this test as the boat's agent
sending its setpoint 0.4 s after the step that names it.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time

os.environ.setdefault("MAVLINK20", "1")

import pytest  # noqa: E402
import zenoh  # noqa: E402
from _support import REPO, cli_env  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from comms.mavlink import free_udp_port  # noqa: E402
from comms.stepclock import Step, StepDriver, proc_name  # noqa: E402
from comms.zenoh_config import fleet_config, free_tcp_port  # noqa: E402
from vehicle_sim.lockstep import SETPOINT_WAIT_WALL_S  # noqa: E402

FLEET = "lockstep-setpoints"
LATE_WALL_S = 0.4


@pytest.fixture
def stepped():
    """(driver, the agent's MAVLink connection) of a lockstep emulator."""
    zport, uport = free_tcp_port(), free_udp_port()
    session = zenoh.open(fleet_config(listen=[f"tcp/127.0.0.1:{zport}"]))
    driver = StepDriver(session, FLEET)
    emu = subprocess.Popen(
        [sys.executable, "-m", "vehicle_sim", "--sysid", "1", "--mavlink", f"udpin:127.0.0.1:{uport}",
         "--lockstep-connect", f"tcp/127.0.0.1:{zport}", "--lockstep-fleet", FLEET, "--lockstep-epoch", str(time.time()),
         "--die-with-parent"],
        cwd=REPO, env=cli_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    agent = mavutil.mavlink_connection(f"udpout:127.0.0.1:{uport}", source_system=1, source_component=191, dialect="ardupilotmega")
    try:
        driver.step(Step(0, 0.0), [proc_name("vehicle-sim", 1)], 20.0)  # up and subscribed
        yield driver, agent
    finally:
        agent.close()
        emu.terminate()
        try:
            emu.wait(timeout=10)
        except subprocess.TimeoutExpired:
            emu.kill()
            emu.wait()
        driver.close()
        session.close()


def _step_in_thread(driver: StepDriver, st: Step) -> tuple[threading.Thread, dict]:
    out: dict = {}

    def run() -> None:
        driver.step(st, [proc_name("vehicle-sim", 1)], 10.0)
        out["done_wall"] = time.monotonic()

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t, out


def _setpoint(agent: mavutil.mavfile) -> None:
    agent.mav.set_position_target_local_ned_send(0, 1, 1, 1, 3559, 0, 0, 0, 1.0, 0.0, 0, 0, 0, 0, 0.0, 0)


def test_a_step_waits_for_the_setpoint_it_names(stepped) -> None:
    driver, agent = stepped
    # a step that names no setpoint is done at once
    t0 = time.monotonic()
    driver.step(Step(1, 0.1), [proc_name("vehicle-sim", 1)], 10.0)
    at_once = time.monotonic() - t0
    # step 2 names boat 1's setpoint (its agent sent one in step 1), which arrives 0.4 s late
    th, out = _step_in_thread(driver, Step(2, 0.2, setpoints=(1,)))
    time.sleep(LATE_WALL_S)
    assert th.is_alive(), "the emulator advanced before the setpoint its step names was in"
    _setpoint(agent)
    sent = time.monotonic()
    th.join(timeout=5.0)
    assert not th.is_alive() and out["done_wall"] >= sent
    # a named setpoint that never comes: the step goes on after the bound, and says so
    t1 = time.monotonic()
    driver.step(Step(3, 0.3, setpoints=(1,)), [proc_name("vehicle-sim", 1)], 10.0)
    waited = time.monotonic() - t1
    driver.step(Step(4, 0.4), [proc_name("vehicle-sim", 1)], 10.0)
    print(f"done at once {at_once * 1000:.0f} ms; late setpoint waited for; missing one: {waited:.1f} s")
    assert at_once < 1.0 and SETPOINT_WAIT_WALL_S - 0.1 <= waited < SETPOINT_WAIT_WALL_S + 2.0

