"""Is the fleet fit to fly? What the supervisor checks between "every agent ready" and ``go``.

A fleet across many computers can look ready (every agent hears its autopilot) and still fly
blind: its states refused by every receiver, stale on arrival because one computer's clock is
off, or its boats starting on top of each other. Each check here names the boats it concerns
and why; the supervisor refuses ``go`` on the first that fails (docs/deployment.md, "Before go").

- **Clocks.** Every state and telemetry message is stamped with its sender's fleet clock; a
  receiver ages it by its own (comms.link). So a computer whose clock is δ ahead makes its
  states look δ younger to the others, and theirs δ older to it: past ``network.stale_after_s``
  nobody uses them. The supervisor measures each agent's offset from its telemetry (stamp minus
  the supervisor's clock at receipt: the true offset minus the one-way delay; the largest of the
  recent samples has the least delay) and refuses a computer more than
  :data:`CLOCK_SHARE` × ``stale_after_s`` from the fleet's median clock. In real time each agent
  steps its own clock onto the fleet's from the state exchange (comms/clocksync.py), so only the
  newest samples are judged, after the agents have had the wait to correct: what is left off is
  what the exchange could not estimate (a boat hearing no peer) or would not correct (beyond
  half the fleet's time window).
- **Start.** Boats closer than 2η at the start count as a collision before anything happened.
- **Neighbours.** Each agent must have heard every boat the mission's network model lets it
  hear at the start (:func:`expected_neighbours`: range, partitions, links that lose everything,
  latency beyond staleness).

Pure functions of what the supervisor recorded; times are the fleet clock (emulated s).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence

import numpy as np

from comms.degradation import partition_cut
from fleetctl.fleet_protocol import Telemetry
from fleetctl.ground.inbox import Inbox
from missionfile import Mission

# one computer may be this share of network.stale_after_s off the fleet's median clock: two
# computers on opposite sides then differ by half of it, leaving the other half for latency
CLOCK_SHARE = 0.25
CLOCK_SAMPLES = 5  # telemetry messages per agent before its offset is judged
CLOCK_RECENT = 10  # ... and the newest this many are judged (the agents' own correction before them)


def recent_offsets(offsets: Mapping[int, Sequence[float]], vids: Iterable[int]) -> dict[int, float]:
    """Per boat with samples, its clock offset from its newest :data:`CLOCK_RECENT` samples."""
    return {v: clock_offset_s(list(offsets[v])[-CLOCK_RECENT:]) for v in vids if offsets.get(v)}


def clocks_summary(offsets: Mapping[int, Sequence[float]], reports: Mapping[int, Mapping]) -> dict[str, dict]:
    """The summary's ``clocks``: per boat, its clock minus the supervisor's as the supervisor last
    measured it (emulated s), and what its agent's exchange said (comms.clocksync.ClockSync.report:
    the correction it stepped its clock by, its peers' offsets)."""
    out: dict[str, dict] = {}
    measured = recent_offsets(offsets, sorted(set(offsets) | set(reports)))
    for v in sorted(set(measured) | set(reports)):
        r = reports.get(v) or {}
        out[str(v)] = {
            "offset_s": round(measured[v], 4) if v in measured else None,
            "correction_s": r.get("correction_s"), "steps": r.get("steps"),
            "peers_offset_s": r.get("peers_offset_s"), "round_trip_ms": r.get("round_trip_ms"),
            "beyond_limit_s": r.get("beyond_limit_s"),
        }
    return out


def clock_offset_s(offsets: Iterable[float]) -> float:
    """One agent's clock offset from its samples (agent stamp − supervisor clock at receipt,
    emulated s): the largest, the sample that waited least on the way."""
    return max(offsets)


def clock_limit_s(mission: Mission) -> float:
    """How far one computer's clock may be off the fleet's median (emulated s)."""
    return CLOCK_SHARE * mission.network.stale_after_s


def clock_problem(offsets_s: Mapping[int, float], mission: Mission) -> str | None:
    """Why the clocks forbid ``go``, naming the computers off, or None.

    ``offsets_s``: per boat, its agent's clock minus the supervisor's (emulated s). The fleet's
    clock is the median of the agents' and the supervisor's (0); boats whose offsets agree
    within 10 ms are named together (one computer running several boats' agents)."""
    if not offsets_s:
        return None
    ref = float(np.median([0.0, *offsets_s.values()]))
    limit = clock_limit_s(mission)
    off = {v: o - ref for v, o in sorted(offsets_s.items()) if abs(o - ref) > limit}
    if not off:
        return None
    groups: list[tuple[list[int], float]] = []
    for v, o in off.items():
        for ids, o0 in groups:
            if abs(o - o0) < 0.01:
                ids.append(v)
                break
        else:
            groups.append(([v], o))
    parts = [
        f"the computer of boat{'s' * (len(ids) > 1)} {', '.join(map(str, ids))} is {abs(o):.2f} s "
        f"{'ahead of' if o > 0 else 'behind'} the fleet's clock"
        for ids, o in groups
    ]
    return (
        "clocks disagree: " + "; ".join(parts) + f" (limit ±{limit:.2f} s = network.stale_after_s × {CLOCK_SHARE:g}): "
        "its states would be stale or refused on arrival; synchronise it (NTP or GPS time: `chronyc tracking`, "
        "docs/deployment.md, \"The fleet clock\")"
    )


def start_problem(positions_m: Mapping[int, tuple[float, float]], eta_m: float) -> str | None:
    """Boats closer than 2η at the start (reported positions, m), the closest pair named, or None."""
    ids = sorted(v for v, p in positions_m.items() if all(math.isfinite(c) for c in p))
    close: list[tuple[float, int, int]] = []
    for a in range(len(ids)):
        for b in range(a + 1, len(ids)):
            pa, pb = positions_m[ids[a]], positions_m[ids[b]]
            d = math.hypot(pa[0] - pb[0], pa[1] - pb[1])
            if d <= 2 * eta_m:
                close.append((d, ids[a], ids[b]))
    if not close:
        return None
    d, i, j = min(close)
    more = f" ({len(close)} pairs in all)" if len(close) > 1 else ""
    return (
        f"boats {i} and {j} start {d:.2f} m apart, inside 2η = {2 * eta_m:.2f} m{more}: a collision before anything "
        "happened; start each emulator from the mission (`vehicle-sim --mission M --sysid N`, no --start) or place the boats apart"
    )


def expected_neighbours(mission: Mission, positions_m: Mapping[int, tuple[float, float]], t_s: float = 0.0) -> dict[int, set[int]]:
    """Per boat, the boats the mission's network model lets it hear at mission time ``t_s``
    from these positions: not beyond ``range_m``, not cut by a partition, not on a link that
    loses every message, and not when the latency alone makes every state stale."""
    net = mission.network
    ids = sorted(positions_m)
    out: dict[int, set[int]] = {v: set() for v in ids}
    if net.latency_ms / 1000.0 > net.stale_after_s or net.dropout >= 1.0:
        return out
    cut = partition_cut(net, t_s, ids)
    for a, i in enumerate(ids):
        for b, j in enumerate(ids):
            if i == j or cut[a, b]:
                continue
            if net.range_m is not None:
                pi, pj = positions_m[i], positions_m[j]
                if not math.hypot(pi[0] - pj[0], pi[1] - pj[1]) < net.range_m:
                    continue
            if _link_dead(net.links, src=j, dst=i):
                continue
            out[i].add(j)
    return out


def _link_dead(links: Sequence, src: int, dst: int) -> bool:
    """The last per-link override that applies to src → dst loses every message."""
    dead = False
    for ov in links:
        if (ov.src is None or ov.src == src) and (ov.dst is None or ov.dst == dst) and ov.dropout is not None:
            dead = ov.dropout >= 1.0
    return dead


def neighbour_problem(heard: Mapping[int, set[int]], expected: Mapping[int, set[int]], invalid: Mapping[int, Mapping[str, int]]) -> str | None:
    """Boats that have not heard every neighbour the network model lets them hear, or None.

    ``heard``: per boat, every neighbour its agent reported hearing since it was ready;
    ``invalid``: per boat, its link's refused states by reason (the telemetry's link stats)."""
    deaf = {v: sorted(expected[v] - heard.get(v, set())) for v in sorted(expected) if expected[v] - heard.get(v, set())}
    if not deaf:
        return None
    nobody = [v for v in deaf if not heard.get(v)]
    parts = []
    if len(nobody) == len(expected):
        parts.append("no agent hears any other")
    else:
        parts += [f"boat {v} does not hear {', '.join(map(str, missing))}" for v, missing in deaf.items()]
    refused: dict[str, int] = {}
    for v in deaf:
        for why, k in invalid.get(v, {}).items():
            refused[why] = refused.get(why, 0) + int(k)
    why = ("; their states were refused: " + ", ".join(f"{k} {n}" for k, n in sorted(refused.items()) if n)) if any(refused.values()) else (
        "; no state arrived (Zenoh: do they reach the same router, with the same --fleet?)")
    return "flying blind: " + "; ".join(parts) + why + " (docs/deployment.md, \"Before go\")"


# ------------------------------------------------------------------------------------------
# The supervisor's side: wait for the evidence, then judge (fleetctl.ground.supervisor calls these)
# ------------------------------------------------------------------------------------------
NEIGHBOURS_WAIT_WALL_S = 10.0  # after every agent is ready: how long its neighbours may take to be heard
BLIND_AFTER_S = 5.0  # emulated, in flight: nobody hearing anybody this long (or 3 × stale_after_s) is a failure


def fit_to_fly(inbox: Inbox, mission: Mission, vids: Sequence[int], stopped: Callable[[], bool],
               wait_wall_s: float = NEIGHBOURS_WAIT_WALL_S) -> str | None:
    """Once every agent is ready: why ``go`` must be refused (clocks, start, neighbours), or
    None. Waits (bounded, ``wait_wall_s``; sooner if ``stopped()``) for each agent's telemetry
    and for its neighbours."""
    vids = sorted(vids)
    since = inbox.snapshot().counts
    end = time.time() + wait_wall_s
    while time.time() < end and not stopped():
        snap = inbox.snapshot()
        # enough samples, and agreeing clocks (or the wait over: the agents' exchange had its time)
        if all(len(snap.offsets.get(v, ())) >= CLOCK_SAMPLES for v in vids) and clock_problem(
                recent_offsets(snap.offsets, vids), mission) is None:
            break
        time.sleep(0.05)
    snap = inbox.snapshot()
    offsets = recent_offsets(snap.offsets, vids)
    latest = {v: snap.latest[v] for v in vids if v in snap.latest}
    why = clock_problem(offsets, mission)
    if why is not None:
        return why
    positions = {v: (t.x_m, t.y_m) for v, t in latest.items()}
    why = start_problem(positions, mission.swarm.eta_m)
    if why is not None:
        return why
    expected = expected_neighbours(mission, positions, 0.0)
    while True:
        heard = inbox.heard_since(since, vids)
        snap = inbox.snapshot()
        invalid = {v: dict(snap.link_stats.get(v, {}).get("invalid", {})) for v in vids}
        why = neighbour_problem(heard, expected, invalid)
        if why is None or time.time() >= end or stopped():
            return why
        time.sleep(0.05)


def blind_in_flight(inbox: Inbox, mission: Mission, t_s: float, t0_s: float, latest: Sequence[Telemetry], *,
                    since_t_s: float = -math.inf) -> str | None:
    """In flight at mission time ``t_s`` (the mission started at fleet time ``t0_s``; ``latest``:
    the telemetry of the boats still in the fleet): the fleet flying blind (no boat that the
    network model lets hear another has heard one for :data:`BLIND_AFTER_S` or 3 ×
    stale_after_s), or None. ``since_t_s``: the mission time the supervisor last resumed from a
    pause of its own (its telemetry of the pause may still be queued): judged over the window
    only once it has run that long since."""
    window = max(BLIND_AFTER_S, 3 * mission.network.stale_after_s)
    if mission.count < 2 or t_s < window or t_s - since_t_s < window:
        return None
    positions = {t.vehicle_id: (t.x_m, t.y_m) for t in latest if math.isfinite(t.x_m)}
    expected = expected_neighbours(mission, positions, t_s)
    listeners = [v for v, e in expected.items() if e]
    if not listeners:
        return None  # the network model says nobody can hear anybody now
    snap = inbox.snapshot(offsets=False)  # every loop of the flight: no clock offsets
    last = {v: snap.last_heard_t_s.get(v, t0_s) - t0_s for v in listeners}
    delivered = sum(lk.get("delivered", 0) for s in snap.link_stats.values() for lk in s.get("links", []))
    invalid: dict[str, int] = {}
    for s in snap.link_stats.values():
        for k, n in s.get("invalid", {}).items():
            invalid[k] = invalid.get(k, 0) + int(n)
    if max(last.values()) > t_s - window:
        return None
    refused = ", ".join(f"{k} {n}" for k, n in sorted(invalid.items()) if n)
    return (
        f"flying blind: no boat has heard another for {window:g} s (states delivered {delivered}"
        + (f"; refused: {refused}" if refused else "") + "), every boat put in HOLD"
    )
