"""The emulator's geofence (vehicle_sim/fence.py), over real UDP with pymavlink as the ground
station: a FENCE upload listed back, and a boat driven at the edge stops there in HOLD when the
fence is enabled (FENCE_ACTION 2), crosses it when not."""

from __future__ import annotations

import pymap3d
import pytest
from test_rover_protocols import download, local_pos, upload

from missionfile import Home

HOLD, GUIDED = 4, 15
FENCE = 1  # MAV_MISSION_TYPE_FENCE
INCLUSION, EXCLUSION = 5001, 5002
EDGE_N_M = 25.0  # the inclusion square: ±25 m about home


def e7(north: float, east: float) -> tuple[int, int]:
    h = Home()
    lat, lon, _ = pymap3d.ned2geodetic(north, east, 0.0, h.lat, h.lon, h.alt_m)
    return int(round(lat * 1e7)), int(round(lon * 1e7))


def fence_items() -> list[tuple[int, int, int, tuple]]:
    square = [(-EDGE_N_M, -EDGE_N_M), (EDGE_N_M, -EDGE_N_M), (EDGE_N_M, EDGE_N_M), (-EDGE_N_M, EDGE_N_M)]
    pier = [(-20.0, 10.0), (-10.0, 10.0), (-10.0, 20.0)]
    return [(INCLUSION, *e7(*p), (4, 0, 0, 0)) for p in square] + [(EXCLUSION, *e7(*p), (3, 0, 0, 0)) for p in pier]


@pytest.mark.parametrize("enable", [1, 0])
def test_fence_listed_and_a_runaway_boat_stops_at_the_edge(emulator, enable: int) -> None:
    e = emulator(speedup=10)
    g = e.gcs()
    assert g.wait("HEARTBEAT", lambda m: m.custom_mode == HOLD, 10) is not None
    assert upload(g, fence_items(), FENCE) == 0
    listed = download(g, FENCE)
    assert [(m.command, int(m.param1)) for m in listed] == [(INCLUSION, 4)] * 4 + [(EXCLUSION, 3)] * 3
    for name, value in (("FENCE_ACTION", 2), ("FENCE_ENABLE", enable)):
        g.mav.param_set_send(1, 1, name.encode(), float(value), 2)
        assert g.wait("PARAM_VALUE", lambda m, n=name: m.param_id == n, 2).param_value == value
    g.guided_armed()
    # a controller gone wrong: full speed due North, streamed for 50 s emulated (5 s wall)
    msgs = g.collect(5.0, every=lambda: g.speed_heading(1.5, 0.0))
    x, _ = local_pos(g)
    modes = [m.custom_mode for m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1]
    texts = [m.text for m in msgs if m.get_type() == "STATUSTEXT"]
    if enable:
        assert any(t.startswith("Fence breached") for t in texts), texts
        assert modes[-1] == HOLD
        # HOLD cuts the motors at the first 10 Hz check outside: the boat coasts to a stop just
        # beyond the edge (measured 1.5 m at 1.5 m/s), not 50 m on
        print(f"stopped at {x:.2f} m")
        assert EDGE_N_M < x < EDGE_N_M + 2.5, x
    else:
        assert not any(t.startswith("Fence breached") for t in texts)
        assert modes[-1] == GUIDED and x > EDGE_N_M + 20, x
