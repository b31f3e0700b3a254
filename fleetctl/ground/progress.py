"""Progress of a flying mission: a rich live table on a terminal, a line every 10 s otherwise."""

from __future__ import annotations

import math
import sys
from typing import Any

from rich.console import Console
from rich.live import Live
from rich.table import Table

from missionfile import Mission


class MissionProgress:
    def __init__(self, mission: Mission, every_s: float = 10.0) -> None:
        self.mission = mission
        self.console = Console(stderr=True)
        self.tty = sys.stderr.isatty()
        self.every_s = every_s
        self._next = 0.0
        self._live: Live | None = None
        self._last: dict[str, Any] | None = None

    def __enter__(self) -> MissionProgress:
        if self.tty:
            self._live = Live(self._table(None), console=self.console, refresh_per_second=4, transient=False)
            self._live.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._live is not None:
            self._live.__exit__(None, None, None)

    def _table(self, s: dict[str, Any] | None) -> Table:
        t = Table(title=f"fleetctl mission {self.mission.name}", expand=False)
        for col in ("time [s]", "path progress", "cross-track [m]", "min distance [m]", "link quality", "boats alive"):
            t.add_column(col, justify="right")
        if s is not None:
            t.add_row(
                f"{s['t_s']:.1f} / {self.mission.duration_s:g}", f"{100 * s['progress']:.0f} %", _f(s["cross_track_m"]),
                _f(s["min_distance_m"]), "n/a" if math.isnan(s["link_quality"]) else f"{100 * s['link_quality']:.0f} %",
                f"{s['alive']} / {s['count']}",
            )
        return t

    def update(self, s: dict[str, Any]) -> None:
        self._last = s
        if self._live is not None:
            self._live.update(self._table(s))
        elif s["t_s"] >= self._next:
            self._next = s["t_s"] + self.every_s
            print(
                f"t {s['t_s']:6.1f} s  progress {100 * s['progress']:3.0f} %  cross-track {_f(s['cross_track_m'])} m  "
                f"min distance {_f(s['min_distance_m'])} m  boats {s['alive']}/{s['count']}",
                file=sys.stderr, flush=True,
            )

    def log(self, line: str) -> None:
        self.console.print(line, markup=False, highlight=False)


def _f(v: float) -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.2f}"
