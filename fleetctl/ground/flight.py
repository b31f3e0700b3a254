"""A mission's run folder (docs/conventions.md): summary.json, telemetry.csv and the plots,
written from a :class:`Flight` — the supervisor's record of what it heard, or the same rebuilt
from what is on disk (``fleetctl report RUN_DIR``: telemetry.jsonl, events.jsonl, fleet.json)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from comms.degradation import LinkStats, network_summary
from fleetctl.evaluation.metrics import fleet_metrics
from fleetctl.evaluation.truth import true_pair_figures
from fleetctl.ground.inbox import Inbox
from fleetctl.ground.readiness import clocks_summary
from fleetctl.ground.rig import rig_summary
from fleetctl.ground.security import security_summary
from fleetctl.guidance.paths import Path, path_for
from fleetctl.guidance.swarm import algebraic_connectivity
from fleetctl.recording.run_folder import write_summary, write_telemetry
from fleetctl.sim.run import failures_of
from missionfile import Mission

__all__ = ["Flight", "MissionOutcome", "SAMPLE_S", "os_error", "rebuild_run_folder", "resample", "write_run_folder"]

SAMPLE_S = 0.1  # emulated: the recording grid of telemetry.csv and the metrics


@dataclass(frozen=True)
class Flight:
    """One flight as its run folder needs it. Times: the fleet clock (emulated s); ``t0_s`` the
    mission's start (None: it never started), ``t_end_s`` the mission time it ended at."""

    mission: Mission
    out: FsPath
    inbox: Inbox  # every agent's telemetry
    path: Path
    t0_s: float | None
    t_end_s: float
    boats: tuple[int, ...]
    speedup: float = 1.0
    fleet: str | None = None
    zenoh_listen: str | None = None
    partial: bool = False  # interrupted: no verdict from the figures
    events: list[dict[str, Any]] = field(default_factory=list)
    lost: frozenset[int] = frozenset()  # boats not in the fleet at the end
    processes: tuple[tuple[str, int | None], ...] = ()  # (name, pid) of every process launched
    command_key_source: str | None = None
    operator_summary: dict[str, Any] = field(default_factory=dict)  # the operator's aborts and rejoins
    error: Exception | None = None  # why the flight stopped, if it stopped early


def resample(rec: Inbox, n: int, t0_s: float, t_end_s: float) -> dict[str, np.ndarray]:
    """Agents' telemetry on a common grid of SAMPLE_S (mission time), NaN where a boat had no
    sample in the last 2 grid steps."""
    grid = np.arange(0.0, max(t_end_s, SAMPLE_S) + 1e-9, SAMPLE_S)
    T = len(grid)
    fields = ("x_m", "y_m", "vn_mps", "ve_mps", "heading_rad", "speed_ref_mps", "heading_ref_rad", "s_m")
    out: dict[str, np.ndarray] = {f: np.full((T, n), np.nan) for f in fields}
    heard = np.zeros((T, n, n), bool)
    phase_flying = np.zeros((T, n), bool)
    with rec.lock:
        samples = {v: list(s) for v, s in rec.samples.items()}
    for vid, ss in samples.items():
        ts = np.array([s.t_s - t0_s for s in ss])
        if len(ts) == 0:
            continue
        idx = np.searchsorted(ts, grid, side="right") - 1
        ok = (idx >= 0) & (grid - ts[np.maximum(idx, 0)] <= 2 * SAMPLE_S + 1e-9)
        for k in np.flatnonzero(ok):
            s = ss[idx[k]]
            if not s.phase == "flying" or s.detail:  # out of the formation (fell behind): not the fleet's
                continue
            phase_flying[k, vid - 1] = True
            for f in fields:
                out[f][k, vid - 1] = getattr(s, f)
            for j in s.heard:
                if 1 <= j <= n:
                    heard[k, vid - 1, j - 1] = True
    out["t_s"] = grid
    out["heard"] = heard
    out["flying"] = phase_flying & np.isfinite(out["x_m"])
    return out


def summarise_network(rec: Inbox, agent_stats: dict[int, dict]) -> dict[str, Any]:
    links: list[LinkStats] = []
    invalid = 0
    with rec.lock:
        merged = {**rec.link_stats, **agent_stats}
    for doc in merged.values():
        links.extend(LinkStats.from_dict(d) for d in doc.get("links", []))
        invalid += sum(doc.get("invalid", {}).values())
    s = network_summary(links)
    s["invalid_payloads"] = invalid
    return s


def os_error(exc: OSError) -> str:
    """One line for a failed write: the file, the reason, and 'disk full' when it is that."""
    import errno

    where = f"{FsPath(exc.filename).name}: " if getattr(exc, "filename", None) else ""
    full = " (disk full)" if exc.errno in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT) else ""
    return f"{where}{exc.strerror or exc}{full}"


@dataclass(frozen=True)
class MissionOutcome:
    summary: dict[str, Any]
    failures: list[str]
    out: FsPath


def write_run_folder(sup: Flight, wall_s: float, command: str, extra_fields: dict[str, Any] | None = None,
                     plots: bool = True) -> MissionOutcome:
    """summary.json, telemetry.csv and the plots of one flight (as flown, or replayed from disk).
    ``plots=False`` (`fleetctl mission --no-plots`) leaves the three PNGs out: drawing them is most
    of the seconds between landing and the exit, and `fleetctl report RUN_DIR` draws them later."""
    m, out = sup.mission, sup.out
    t_end = sup.t_end_s
    r = resample(sup.inbox, m.count, sup.t0_s if sup.t0_s is not None else 0.0, t_end)
    flying = r["flying"]
    speed = np.hypot(r["vn_mps"], r["ve_mps"])  # ground speed, what GLOBAL_POSITION_INT reports
    pos = np.stack([r["x_m"], r["y_m"]], axis=-1)
    pos = np.where(flying[..., None], pos, np.nan)
    ok_rows = flying.any(axis=1)
    agent_stats = {}
    for vid in sup.boats:
        f = out / f"agent_{vid}.stats.json"
        if f.exists():
            try:
                agent_stats[vid] = json.loads(f.read_text())
            except ValueError:
                pass
    network = summarise_network(sup.inbox, agent_stats)
    sent = {}
    with sup.inbox.lock:
        for vid, t in sup.inbox.latest.items():
            sent[vid] = t.setpoints_sent
    for vid, doc in agent_stats.items():
        sent[vid] = max(sent.get(vid, 0), int(doc.get("setpoints_sent", 0)))
    fly_time = max(t_end, 1e-9)
    setpoints = {
        "sent": int(sum(sent.values())),
        "rate_hz": round(float(np.mean([v / fly_time for v in sent.values()])) if sent else 0.0, 3),
        "nominal_rate_hz": m.guidance.rate_hz,
        "per_boat": {str(k): v for k, v in sorted(sent.items())},
    }
    # the fleet's target: the furthest any flying agent has it (they agree within a few cm)
    s_fly = np.where(flying & np.isfinite(r["s_m"]), r["s_m"], -np.inf).max(axis=1)
    s_fleet = np.maximum.accumulate(np.where(np.isfinite(s_fly), s_fly, 0.0)) if len(s_fly) else np.zeros(0)
    if ok_rows.any():
        figures = fleet_metrics(r["t_s"][ok_rows], np.nan_to_num(pos[ok_rows]), s_fleet[ok_rows], sup.path, m.swarm.eta_m,
                                alive=flying[ok_rows], course=m.path.kind == "course",
                                velocities_mps=np.stack([r["vn_mps"], r["ve_mps"]], axis=-1)[ok_rows])
    else:
        figures = {k: None for k in ("centroid_cross_track_rms_m", "centroid_cross_track_max_m", "convergence_time_s",
                                     "min_pair_distance_m", "final_mean_neighbour_distance_m")}
        figures.update(collisions=0, path_progress=0.0, duration_s=0.0)
    # collisions from the emulators' own position records (every fix, no telemetry gaps:
    # fleetctl/evaluation/truth.py) where every boat's emulator is ours; the telemetry's figures kept beside
    truth = true_pair_figures(out, m, sup.t0_s, t_end) if sup.t0_s is not None and ok_rows.any() else None
    if truth is not None:
        truth.update(telemetry_collisions=figures["collisions"], telemetry_min_pair_distance_m=figures["min_pair_distance_m"])
        figures.update(collisions=truth["collisions"], min_pair_distance_m=truth["min_pair_distance_m"])
    lambda2 = algebraic_connectivity(r["heard"]) if m.count > 1 else np.zeros(len(r["t_s"]))
    title = f"{m.name} (mission, ×{sup.speedup:g})"
    ids = list(range(1, m.count + 1))
    write_errors: list[str] = []
    try:
        write_telemetry(out, r["t_s"], pos, speed, r["heading_rad"], r["speed_ref_mps"], r["heading_ref_rad"], ids)
        if plots and ok_rows.any():
            # matplotlib loads here, not at start-up: a flight without plots never pays its import
            from fleetctl.recording.plots import plot_network, plot_profiles, plot_trajectory

            plot_trajectory(out, pos[ok_rows], sup.path, title, ids, area=m.area)
            plot_profiles(out, r["t_s"][ok_rows], speed[ok_rows], r["heading_rad"][ok_rows], r["speed_ref_mps"][ok_rows],
                          r["heading_ref_rad"][ok_rows], title, ids)
            heard_frac = r["heard"].sum(axis=2) / max(m.count - 1, 1)
            plot_network(out, r["t_s"][ok_rows], np.where(flying, heard_frac, np.nan)[ok_rows], lambda2[ok_rows], title, ids)
    except OSError as exc:
        # disk full or folder gone: no half-written figure is left behind (telemetry.csv is atomic)
        if getattr(exc, "filename", None) and str(exc.filename).endswith(".png"):
            FsPath(exc.filename).unlink(missing_ok=True)
        for png in ("trajectory.png", "profiles.png", "network.png"):
            p = out / png
            if p.exists() and p.stat().st_size == 0:
                p.unlink()
        write_errors.append(f"cannot write the run folder: {os_error(exc)}")
    lost_at_end = sorted(sup.lost)
    # the reason the flight stopped first (a boat never ready, the recording failed...), then the figures'
    error = sup.error
    fails = ([str(error)] if error is not None else []) + ([] if sup.partial else failures_of(figures, m.path.kind))
    for vid in lost_at_end:
        fails.append(f"boat {vid} lost: not in the fleet at the end")
    if m.count > 1 and error is None and not sup.partial and sup.t0_s is not None and m.network.dropout < 1.0 and not network.get("delivered"):
        # a fleet that flew on without hearing itself did not fly as a swarm (fleetctl/ground/readiness.py)
        fails.append(f"network: no state delivered between boats (sent {network.get('sent', 0)}, "
                     f"invalid payloads {network.get('invalid_payloads', 0)})")
    # in real time: could the machine keep up (fleetctl/ground/rig.py)? If not, its figures are the rig's
    rig = None
    real_time = (extra_fields or {}).get("clock") == "real time"
    if real_time and sup.t0_s is not None:
        with sup.inbox.lock:
            ticks = {v: ls["ticks"] for v, ls in sup.inbox.link_stats.items() if isinstance(ls.get("ticks"), dict)}
        ticks.update({v: d["ticks"] for v, d in agent_stats.items() if isinstance(d.get("ticks"), dict)})
        # each agent counts its ticks only while it steers its boat in the formation (a boat held,
        # taken, aborted or without a fix is not steered on purpose): fleetctl/ground/rig.py
        rig = rig_summary(out, sup.boats, m.guidance.rate_hz, ticks)
        if rig["verdict"] is not None:
            # first, unless the flight was stopped: then the reason it stopped comes first
            fails.insert(0 if error is None else 1, rig["verdict"])
    tlogs = sorted(p.name for p in out.glob("*.tlog"))
    # each boat's clock: as the supervisor measured it, and what its agent's exchange corrected (comms/clocksync.py)
    snap = sup.inbox.snapshot()
    clock_reports = {v: d["clock"] for v, d in {**snap.link_stats, **agent_stats}.items() if isinstance(d.get("clock"), dict)}
    extra = {
        "mode": "mission",
        "partial": sup.partial,
        "speedup": sup.speedup,
        "failures": fails,
        "events": sup.events,
        "network": network,
        **({"rig": rig} if rig is not None else {}),
        # in lockstep every process has the step's clock: nothing to report
        **({"clocks": clocks_summary(snap.offsets, clock_reports)} if real_time else {}),
        "setpoints": setpoints,
        "lost_boats": lost_at_end,
        "algebraic_connectivity_min": round(float(np.min(lambda2[ok_rows])), 4) if ok_rows.any() else None,
        "tlogs": tlogs,
        "collisions_from": f"emulators' {truth['source']}" if truth is not None else "agent telemetry",
        "truth": truth,
        "path_length_m": None if m.path.kind == "course" else round(sup.path.length_m, 3),
        "fleet": sup.fleet,
        "zenoh_endpoint": sup.zenoh_listen,
        "processes": [{"name": name, "pid": pid} for name, pid in sup.processes],
        **sup.operator_summary,
        "security": security_summary(
            out, m, sup.boats, command_source=sup.command_key_source,
            acks_rejected=sup.inbox.protocol.rejected if sup.inbox.protocol is not None else None,
            telemetry_rejected=sup.inbox.rejected_summary() if sup.inbox.protocol is not None else None,
        ),
        **(extra_fields or {}),
    }
    fails.extend(write_errors)
    write_summary(out, figures, m, command=command, wall_time_s=wall_s, extra=extra)
    return MissionOutcome(summary={**figures, **extra}, failures=fails, out=out)


# ------------------------------------------------------------------------------------------
# `fleetctl report RUN_DIR`: the run folder again, from what is on disk
# ------------------------------------------------------------------------------------------
def rebuild_run_folder(out: FsPath, command: str = "report") -> MissionOutcome:
    """summary.json, telemetry.csv and the plots of a mission rebuilt from its run log
    (telemetry.jsonl, events.jsonl: fleetctl/recording/run_log.py), fleet.json and its mission.yaml: what a
    supervisor killed mid-flight never wrote. Without an ``end`` event the summary is partial."""
    from fleetctl.ground.processes import read_fleet_file
    from fleetctl.recording.run_log import read_events, read_telemetry
    from missionfile import parse_mission
    from missionfile.reader import load_yaml

    fleet = read_fleet_file(out)
    source = str(fleet.get("mission_file", out / "mission.yaml"))
    mission = parse_mission(load_yaml((out / "mission.yaml").read_text(encoding="utf-8"), source), source)
    events, samples = read_events(out), read_telemetry(out)
    t0 = next((e["t0_s"] for e in events if isinstance(e.get("t0_s"), (int, float))), None)
    if t0 is None:
        t0 = min((t.t_s for t in samples), default=0.0)
    rec = Inbox(mission.count)
    for t in samples:
        if 1 <= t.vehicle_id <= mission.count:
            rec._record(t, 0.0)
    ends = [e for e in events if e.get("kind") in ("end", "interrupted") and isinstance(e.get("t_s"), (int, float))]
    t_end = ends[-1]["t_s"] if ends else max((t.t_s - t0 for t in samples), default=0.0)
    lost: set[int] = set()
    for e in events:  # the supervisor's own verdicts, replayed
        if e.get("kind") == "lost":
            lost.add(int(e["boat"]))
        elif e.get("kind") == "rejoined":
            lost.discard(int(e["boat"]))
    processes = tuple((f"{p.get('role')} {'-'.join(map(str, p.get('boats', [])))}".strip(), p.get("pid")) for p in fleet.get("processes", []))
    replay = Flight(
        mission=mission, out=out, inbox=rec, path=path_for(mission), t0_s=t0, t_end_s=t_end, boats=tuple(range(1, mission.count + 1)),
        speedup=fleet.get("speedup", 1.0), fleet=fleet.get("fleet"), zenoh_listen=(fleet.get("zenoh_endpoints") or [None])[0],
        partial=not any(e.get("kind") == "end" for e in events), events=[{k: v for k, v in e.items() if k != "t0_s"} for e in events],
        lost=frozenset(v for v in lost if isinstance(v, int)), processes=processes, command_key_source=fleet.get("command_key"),
    )
    return write_run_folder(replay, 0.0, command, {"rebuilt_from_disk": True, "samples_on_disk": len(samples)})
