"""Initial placement of the fleet (mission ``fleet.start``), one draw per run seed.

Here, not in fleetctl, so that every process placing a boat draws the same: `fleetctl simulate`
and `montecarlo` (per run seed), `fleetctl mission` (the mission seed), and an emulator started
by hand on a boat's own computer (`vehicle-sim --mission M --sysid N`, vehicle_sim/__main__.py).
"""

from __future__ import annotations

import math

import numpy as np

from .schema import Mission


def initial_poses(mission: Mission, run_seeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions ``(B, n, 2)`` and headings ``(B, n)`` for runs with seeds ``(B,)``.

    ``random``: uniform in a disc, boats at least ``min_separation_m`` apart (default 2η + 1 m,
    since a pair starting inside 2η would count as a collision before anything happened);
    ``parallel``: abreast on a line across the heading; ``aligned``: in a column along it;
    ``explicit``: as given.
    """
    st, n = mission.start, mission.count
    seeds = np.atleast_1d(np.asarray(run_seeds))
    pos = np.empty((len(seeds), n, 2))
    head = np.full((len(seeds), n), st.heading_rad)
    centre = np.asarray(st.center_m, float)
    if st.kind == "explicit":
        pos[:] = np.asarray(st.positions_m, float)
        if st.headings_rad:
            head[:] = np.asarray(st.headings_rad)
        return pos, head
    if st.kind in ("parallel", "aligned"):
        default_line = st.heading_rad + (math.pi / 2 if st.kind == "parallel" else 0.0)
        ang = st.line_rad if st.line_rad is not None else default_line
        offsets = (np.arange(n) - (n - 1) / 2) * st.spacing_m
        pos[:] = centre + offsets[:, None] * np.array([math.cos(ang), math.sin(ang)])
        return pos, head
    sep = st.min_separation_m if st.min_separation_m is not None else 2 * mission.swarm.eta_m + 1.0
    for b, seed in enumerate(seeds):
        rng = np.random.default_rng([int(seed), 0x57A27])
        pos[b] = random_disc(rng, n, st.radius_m, sep) + centre
    return pos, head


def start_pose(mission: Mission, vehicle_id: int) -> tuple[float, float, float]:
    """Boat ``vehicle_id``'s start in the mission's own run (its ``seed``): North, East [m] and
    heading [deg from North], as `fleetctl mission` starts it. Raises ValueError for an id
    outside 1..fleet.count."""
    if not 1 <= vehicle_id <= mission.count:
        raise ValueError(f"boat {vehicle_id} is not in the fleet (fleet.count {mission.count})")
    pos, head = initial_poses(mission, np.array([mission.seed]))
    k = vehicle_id - 1
    return float(pos[0, k, 0]), float(pos[0, k, 1]), math.degrees(float(head[0, k]))


def random_disc(rng: np.random.Generator, n: int, radius: float, sep: float) -> np.ndarray:
    """``(n, 2)`` points uniform in a disc of ``radius`` about 0, each pair ≥ ``sep`` apart
    (ValueError when they do not fit)."""
    for _attempt in range(200):
        pts: list[np.ndarray] = []
        for _ in range(2000):
            r = radius * math.sqrt(rng.random())
            th = 2 * math.pi * rng.random()
            p = np.array([r * math.cos(th), r * math.sin(th)])
            if all(np.hypot(*(p - q)) >= sep for q in pts):
                pts.append(p)
                if len(pts) == n:
                    return np.array(pts)
    raise ValueError(f"cannot place {n} boats {sep:g} m apart in a disc of radius {radius:g} m")
