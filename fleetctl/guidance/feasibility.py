"""Curvature feasibility of a path for a formation (paper §VIII, Figs 3–4).

The worst regular formation is a circle of n boats at the equilibrium spacing d_eq; its radius
is the circumradius of a regular n-gon, L = d_eq / (2 sin(π/n)) (the paper's printed formula is
garbled; docs/equations.md). The innermost boat then turns on radius Rp − L, so the path must satisfy
cc_p ≤ cc_max / (1 + L cc_max), cc_max the boat's own maximum curvature.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from missionfile import BoatParams, Mission

from .paths import Path


def formation_radius_m(n: int, d_eq_m: float) -> float:
    """L = d_eq / (2 sin(π/n)); 0 for a single boat."""
    return 0.0 if n < 2 else d_eq_m / (2.0 * math.sin(math.pi / n))


def path_curvature_limit(cc_max_per_m: float, formation_radius: float) -> float:
    """cc_p,max = cc_max / (1 + L cc_max) (§VIII)."""
    return cc_max_per_m / (1.0 + formation_radius * cc_max_per_m)


def boat_max_curvature(boat: BoatParams, speed_mps: float) -> float:
    """cc_max = r_max / u*: the tightest turn at the cruise speed. Conservative for the inner
    boats of a turning formation, which move slower than u*."""
    return boat.max_yaw_rate_rps / speed_mps


@dataclass(frozen=True)
class Feasibility:
    path_kind: str
    path_length_m: float
    max_curvature_per_m: float
    boat_max_curvature_per_m: float
    formation_radius_m: float
    limit_per_m: float
    boat_id: int = 1  # the least manoeuvrable boat (its cc_max is boat_max_curvature_per_m)

    @property
    def feasible(self) -> bool:
        return self.max_curvature_per_m <= self.limit_per_m

    def message(self) -> str:
        verdict = "feasible" if self.feasible else "INFEASIBLE"
        return (
            f"path curvature {self.max_curvature_per_m:.4f} 1/m "
            f"(radius {_radius(self.max_curvature_per_m)}), fleet limit {self.limit_per_m:.4f} 1/m "
            f"(radius {_radius(self.limit_per_m)}; boat {self.boat_id} {self.boat_max_curvature_per_m:.4f} 1/m, "
            f"formation radius {self.formation_radius_m:.2f} m): {verdict}"
        )


def _radius(cc: float) -> str:
    return "∞" if cc <= 0 else f"{1.0 / cc:.1f} m"


def check(mission: Mission, path: Path) -> Feasibility:
    """Feasibility of ``path`` for ``mission``'s fleet; the least manoeuvrable boat decides (each
    boat its own r_max: a mixed fleet's ``vehicles[].boat``)."""
    cc = [boat_max_curvature(mission.boat(i), mission.guidance.speed_mps) for i in range(1, mission.count + 1)]
    cc_boat = min(cc)
    radius = formation_radius_m(mission.count, mission.swarm.d_eq_m)
    return Feasibility(
        path_kind=path.kind,
        path_length_m=path.length_m,
        max_curvature_per_m=path.max_curvature_per_m,
        boat_max_curvature_per_m=cc_boat,
        formation_radius_m=radius,
        limit_per_m=path_curvature_limit(cc_boat, radius),
        boat_id=cc.index(cc_boat) + 1,
    )
