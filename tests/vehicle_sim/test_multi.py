"""Several boats in one emulator process (vehicle_sim.multi): the group step keeps each boat's
own order, and the one vectorised geodetic conversion equals each boat's own."""

from __future__ import annotations

import pymap3d
import pytest

from vehicle_sim.__main__ import build, parser
from vehicle_sim.multi import Boat, PlantGroup


@pytest.fixture
def group():
    boats = []
    for sysid, start in ((1, "0,0,0"), (2, "30,-12,90"), (3, "-250,400,200")):
        a = parser().parse_args(["--sysid", str(sysid), f"--start={start}", "--mavlink", "udpin:127.0.0.1:0"])
        vehicle, plant, endpoints, tlog, wall0 = build(a)
        boats.append(Boat(vehicle, plant, endpoints, tlog, wall0, None))
    yield PlantGroup(boats)
    for b in boats:
        for e in b.endpoints:
            e.close()


def test_group_geodetic_equals_each_boats_own(group: PlantGroup) -> None:
    for _ in range(120):
        group.step()
    first = group.boats[0].vehicle._lat_lon_alt()  # fills every boat of the group at this step
    assert all(b.vehicle._geo_k == group.k for b in group.boats)
    for b in group.boats:
        x, y = b.plant.position_ne
        lat, lon, alt = pymap3d.ned2geodetic(x, y, 0.0, b.vehicle.origin.lat, b.vehicle.origin.lon, b.vehicle.origin.alt_m)
        got = b.vehicle._lat_lon_alt()
        assert got[0] == pytest.approx(float(lat), abs=1e-12) and got[1] == pytest.approx(float(lon), abs=1e-12)
        assert abs(got[2] - float(alt)) < 1e-6
    assert first == group.boats[0].vehicle._lat_lon_alt()
    group.step()  # a new step: stale until asked again
    assert all(b.vehicle._geo_k == group.k - 1 for b in group.boats)
