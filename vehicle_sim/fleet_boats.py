"""Mixed fleets in one batch: every boat's plant and loop parameters as arrays over the boats.

:func:`vehicle_sim.model.step` is numpy over any leading shape, so the parameters of eq. 3 and
eqs 4–7 may themselves be arrays ``(n,)`` that broadcast against the states ``(B, n)``: boat i
of every run then flies its own plant. :func:`fleet_params` gives that, or the one shared
:class:`BoatParams` itself when every boat is the same (the homogeneous fleet keeps its scalar
arithmetic, bit for bit).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

from missionfile import BoatParams

__all__ = ["BoatArrays", "fleet_params", "mission_boats"]

_OPTIONAL = ("speed_loop_lag_ps", "heading_loop_lag_ps")  # None in BoatParams: NaN here (that boat's eqs 5, 7)
# what the batch plant reads: the emulator's own (speed over ground aside, the battery) stay per process
_EMULATOR_ONLY = ("battery_capacity_mah", "battery_cells", "battery_resistance_ohm", "battery_idle_current_a",
                  "battery_full_throttle_current_a", "speed_over_ground")
_NUMERIC = tuple(f.name for f in fields(BoatParams) if f.name != "model" and f.name not in _OPTIONAL + _EMULATOR_ONLY)


@dataclass(frozen=True, eq=False)
class BoatArrays:
    """The fields of :class:`BoatParams`, each an array ``(n,)`` over the boats (same units);
    ``model`` is one string when every boat uses the same, else an array ``(n,)`` of strings.
    ``physics_dt_s`` is one float: a batch steps every boat at the same instants (the smallest
    step of the fleet, at which every boat's loops are stable: missionfile checks each at its own)."""

    model: str | np.ndarray
    physics_dt_s: float
    surge_mass_kg: np.ndarray
    surge_linear_drag_nspm: np.ndarray
    surge_quadratic_drag_ns2pm2: np.ndarray
    max_thrust_n: np.ndarray
    max_reverse_thrust_n: np.ndarray
    yaw_inertia_kgm2: np.ndarray
    yaw_linear_drag_nmsprad: np.ndarray
    yaw_quadratic_drag_nms2prad2: np.ndarray
    max_yaw_moment_nm: np.ndarray
    speed_loop_sigma_ps: np.ndarray
    speed_loop_omega_n_rps: np.ndarray
    heading_loop_pole_rps: np.ndarray
    max_speed_mps: np.ndarray
    min_speed_mps: np.ndarray
    setpoint_timeout_s: np.ndarray
    max_yaw_rate_rps: np.ndarray  # each boat's BoatParams.max_yaw_rate_rps
    speed_over_ground: np.ndarray | bool = False  # (n,) bool: each boat's speed loop over ground (vehicle_sim.model.step)
    speed_loop_lag_ps: np.ndarray | None = None  # (n,), NaN where the boat has none; None: no boat has one
    heading_loop_lag_ps: np.ndarray | None = None

    def select(self, model: str) -> np.ndarray:
        """``(n,)`` bool: the boats whose ``model`` is ``model``."""
        return np.asarray(self.model) == model


def fleet_params(boats: Sequence[BoatParams]) -> BoatParams | BoatArrays:
    """The parameters of boats 1..n: the shared :class:`BoatParams` when all are equal, else
    :class:`BoatArrays` (fields ``(n,)``)."""
    first = boats[0]
    if all(b == first for b in boats[1:]):
        return first
    models = np.array([b.model for b in boats])
    cols = {name: np.array([getattr(b, name) for b in boats], float) for name in _NUMERIC}
    return BoatArrays(
        model=str(models[0]) if (models == models[0]).all() else models,
        physics_dt_s=float(cols.pop("physics_dt_s").min()),
        max_yaw_rate_rps=np.array([b.max_yaw_rate_rps for b in boats], float),
        speed_over_ground=np.array([b.speed_over_ground for b in boats], bool),
        speed_loop_lag_ps=_optional(boats, "speed_loop_lag_ps"),
        heading_loop_lag_ps=_optional(boats, "heading_loop_lag_ps"),
        **cols,
    )


def _optional(boats: Sequence[BoatParams], name: str) -> np.ndarray | None:
    """An optional field over the boats: None when no boat has it, else ``(n,)`` with NaN where one has none."""
    if all(getattr(b, name) is None for b in boats):
        return None
    return np.array([np.nan if getattr(b, name) is None else getattr(b, name) for b in boats], float)


def mission_boats(mission) -> list[BoatParams]:
    """Each boat's :class:`BoatParams` in id order 1..n (its ``vehicles[].boat`` or ``vehicle``)."""
    return [mission.boat(i) for i in range(1, mission.count + 1)]
