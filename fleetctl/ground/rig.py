"""The rig watching itself: could the machine keep up with a real-time flight? (issue 27)

A HIL flight in real time is only the fleet's when the rig keeps its clock: every agent ticking
at the guidance rate, every emulator stepping its physics on time. On a machine that cannot
(too many boats for its cores, a speedup beyond it, other load), the agents' ticks come late or
not at all and the emulators fall behind; the flight that results says what the *rig* did, and
its collisions are the rig's, not the fleet's. So after a real-time flight the supervisor reads
what the processes measured of themselves and names the rig when it could not keep up:

- **setpoints**: the agents' ticks (one setpoint each) per emulated second of steering, against
  ``guidance.rate_hz``, pooled over the fleet: each agent counts only while it steers its boat in the
  formation, so a boat held, taken by its pilot or autopilot, aborted or without a fix, and the
  seconds before the go and after a stop, say nothing of the rig;
- **ticks**: per agent, the longest gap between two consecutive guidance ticks; pooled over the
  fleet, the share of ticks that missed one (a gap over 1.9 periods) and, reported only, the share later than 1.5
  periods (fleetctl/onboard/agent.py, its telemetry's ``ticks``): a loaded machine makes ticks
  late at any speedup (6 % at 1× with the flight as good as ever), a starved one skips them;
- **emulators**: each emulator's largest lag of its physics behind its deadline
  (``vehicle_<i>.stats.json`` ``max_lag_s``, emulated s; vehicle_sim/sim_loop.py).

The thresholds (docs/benchmarks.md, "The rig watching itself", measured quiet, beside two CPU
hogs and starved) sit between what a loaded rig that still flies the fleet's flight shows and
what a starved one does. In lockstep the clock is the supervisor's step and none of this
applies (fleetctl/ground/lockstep.py).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = ["MAX_MISSED_SHARE", "MAX_TICK_GAP_PERIODS", "MIN_SETPOINT_SHARE", "MAX_EMULATOR_LAG_PERIODS", "VERDICT", "rig_summary"]

VERDICT = "the rig could not keep up"  # the verdict's first words (the summary's failure, the tests read it by them)

MIN_SETPOINT_SHARE = 0.90  # setpoints per emulated second / guidance.rate_hz
MAX_TICK_GAP_PERIODS = 10.0  # the longest gap between two ticks of one agent, in guidance periods
MAX_MISSED_SHARE = 0.03  # ticks that missed one (gap > 1.9 periods), share of all the agents' ticks
# an emulator's physics behind its deadline, in guidance periods: its largest lag over the whole
# run, start-up included, so one stall shows. Flights that flew well had 1.3–3.3 s (one stall of a
# loaded machine), a flight with 2 collisions 2.3 s, a starved one 69 s: below tens of seconds the
# lag does not tell them apart (the ticks do), so only a gross one counts (docs/benchmarks.md)
MAX_EMULATOR_LAG_PERIODS = 50.0


def _emulator_lags(out: Path, boats: tuple[int, ...]) -> dict[int, float]:
    lags: dict[int, float] = {}
    for vid in boats:
        f = out / f"vehicle_{vid}.stats.json"
        try:
            doc = json.loads(f.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(doc.get("max_lag_s"), (int, float)):
            lags[vid] = float(doc["max_lag_s"])
    return lags


def rig_summary(out: Path, boats: tuple[int, ...], nominal_rate_hz: float,
                ticks: Mapping[int, Mapping[str, Any]]) -> dict[str, Any]:
    """The summary's ``rig`` block: the figures above and ``verdict`` (None: the rig kept up;
    else one line naming what it could not keep up with, suggesting --lockstep). ``ticks``: per
    boat, its agent's own count (fleetctl/onboard/agent.py ``tick_gaps``)."""
    period = 1.0 / nominal_rate_hz
    # pooled over the agents that steered at least a second (a shorter chain's rate is its first
    # ticks' jitter): every tick is one setpoint
    judged = [t for t in ticks.values() if float(t.get("steered_s") or 0.0) >= 1.0]
    steered_s = sum(float(t["steered_s"]) for t in judged)
    rate_hz = sum(int(t.get("ticks", 0)) for t in judged) / steered_s if judged else 0.0
    gaps = {v: float(t.get("max_gap_s", 0.0)) for v, t in ticks.items()}
    late = {v: int(t.get("late", 0)) / max(int(t.get("ticks", 0)), 1) for v, t in ticks.items()}
    missed = {v: int(t.get("missed", 0)) / max(int(t.get("ticks", 0)), 1) for v, t in ticks.items()}
    # the fleet's share, pooled over every agent's ticks: an agent that steered 10 s (100 ticks,
    # a boat taken early) reads 3 % for 3 missed ticks, which says nothing; a starved agent among
    # four still shows (18 % of its own: 4.5 % of the fleet's), and one stalled shows by its gap
    all_ticks = sum(int(t.get("ticks", 0)) for t in ticks.values())
    missed_fleet = sum(int(t.get("missed", 0)) for t in ticks.values()) / all_ticks if all_ticks else 0.0
    lags = _emulator_lags(out, boats)
    share = rate_hz / nominal_rate_hz if nominal_rate_hz > 0 else 1.0
    why: list[str] = []
    if rate_hz > 0 and share < MIN_SETPOINT_SHARE:
        why.append(f"setpoints at {rate_hz:.1f} Hz of {nominal_rate_hz:g}")
    if gaps and max(gaps.values()) > MAX_TICK_GAP_PERIODS * period:
        v = max(gaps, key=lambda k: gaps[k])
        why.append(f"boat {v}'s agent went {gaps[v]:.2f} s without a tick ({gaps[v] / period:.0f} periods)")
    if missed_fleet > MAX_MISSED_SHARE:
        v = max(missed, key=lambda k: missed[k])
        why.append(f"the agents missed {missed_fleet:.1%} of their ticks (boat {v}'s {missed[v]:.1%})")
    if lags and max(lags.values()) > MAX_EMULATOR_LAG_PERIODS * period:
        v = max(lags, key=lambda k: lags[k])
        why.append(f"boat {v}'s emulator {lags[v]:.2f} s behind its physics")
    verdict = None
    if why:
        verdict = (f"{VERDICT}: " + "; ".join(why)
                   + ": the flight's figures are the rig's, not the fleet's; fly it with --lockstep")
    return {
        "verdict": verdict,
        "setpoint_share": round(share, 3) if judged else None,
        "max_tick_gap_s": round(max(gaps.values()), 4) if gaps else None,
        "late_tick_share": round(max(late.values()), 4) if late else None,
        "missed_tick_share": round(missed_fleet, 4) if all_ticks else None,
        "missed_tick_share_worst_agent": round(max(missed.values()), 4) if missed else None,
        "emulator_max_lag_s": round(max(lags.values()), 4) if lags else None,
        "thresholds": {"setpoint_share_min": MIN_SETPOINT_SHARE, "tick_gap_max_s": MAX_TICK_GAP_PERIODS * period,
                       "missed_tick_share_max": MAX_MISSED_SHARE, "emulator_lag_max_s": MAX_EMULATOR_LAG_PERIODS * period},
    }
