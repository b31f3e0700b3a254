"""Geographic points ↔ the mission's local plane (North, East metres about ``home``).

The one conversion of the project's lat/lon: pymap3d's geodetic ↔ NED about home, at home's
altitude, the same call the emulator makes for every position it reports
(vehicle_sim/endpoint.py), so a waypoint given in degrees lands where the boat's GPS would put
it. Pure functions over numpy arrays (docs/operating-area.md).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pymap3d

__all__ = ["to_deg", "to_local_m"]


def to_local_m(points_deg: Sequence[Sequence[float]] | np.ndarray, lat0: float, lon0: float, alt0_m: float = 0.0) -> np.ndarray:
    """``(m, 2)`` [lat, lon] degrees → ``(m, 2)`` [North, East] metres about (lat0, lon0, alt0)."""
    p = np.asarray(points_deg, float).reshape(-1, 2)
    n, e, _ = pymap3d.geodetic2ned(p[:, 0], p[:, 1], np.full(len(p), alt0_m), lat0, lon0, alt0_m)
    return np.stack([np.asarray(n, float), np.asarray(e, float)], axis=-1)


def to_deg(points_m: Sequence[Sequence[float]] | np.ndarray, lat0: float, lon0: float, alt0_m: float = 0.0) -> np.ndarray:
    """``(m, 2)`` [North, East] metres about (lat0, lon0, alt0) → ``(m, 2)`` [lat, lon] degrees
    (down 0, as the emulator reports positions)."""
    p = np.asarray(points_m, float).reshape(-1, 2)
    lat, lon, _ = pymap3d.ned2geodetic(p[:, 0], p[:, 1], np.zeros(len(p)), lat0, lon0, alt0_m)
    return np.stack([np.asarray(lat, float), np.asarray(lon, float)], axis=-1)
