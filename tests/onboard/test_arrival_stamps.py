"""A position's arrival is the kernel's, not the parse's (issue 27, "honest figures").

The agent stamps each datagram from its autopilot with the kernel's receive time
(SO_TIMESTAMPNS: comms/mavlink.py ``recv_stamped``): a GLOBAL_POSITION_INT that waited in the
socket while the agent was busy is as old as it is, in the guidance's own-state age and in
the latency figures of docs/benchmarks.md. Real UDP sockets on loopback, a real pymavlink sender.
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("MAVLINK20", "1")

from comms.mavlink import free_udp_port, open_connection  # noqa: E402
from fleetctl.onboard.autopilot_link import AutopilotLink  # noqa: E402
from missionfile import Home  # noqa: E402

WAIT_S = 0.3  # what the position waits in the socket before the agent reads it


def _kernel_stamping(link: AutopilotLink, boat: object, timeout_s: float = 5.0) -> bool:
    """Wait until the kernel stamps this socket's datagrams on arrival. Linux switches receive
    stamping on for the whole machine when the first socket asks (SO_TIMESTAMPNS), through a
    deferred work item: until it has run, a datagram gets the time it is read instead (seen once,
    with the machine busy: a 0.3 s wait stamped 0.3 s late). So: a position at a time, until one
    that waited 50 ms is stamped before it was read."""
    end = time.time() + timeout_s
    while time.time() < end:
        boat.mav.global_position_int_send(900, 444056000, 89463000, 0, 0, 100, 0, 0, 9000)  # type: ignore[attr-defined]
        time.sleep(0.05)
        read = time.time()
        if link.pump() == 1 and link.own is not None and read - link.own.received_wall_s > 0.03:
            return True
    return False


def test_a_position_that_waited_in_the_socket_is_stamped_when_it_arrived() -> None:
    port = free_udp_port()
    link = AutopilotLink(f"udpin:127.0.0.1:{port}", 1, Home())
    boat = open_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    try:
        assert _kernel_stamping(link, boat), "the kernel never stamped a datagram on arrival"
        sent = time.time()
        boat.mav.global_position_int_send(1000, 444056000, 89463000, 0, 0, 100, 0, 0, 9000)
        time.sleep(WAIT_S)  # the agent busy elsewhere
        read = time.time()
        assert link.pump() == 1
        own = link.own
        assert own is not None
        # the kernel's stamp: within a few ms of the send, not at the read 0.3 s later
        assert abs(own.received_wall_s - sent) < 0.05, (own.received_wall_s - sent, read - sent)
        assert read - own.received_wall_s > WAIT_S - 0.05
    finally:
        boat.close()
        link.mav.close()
