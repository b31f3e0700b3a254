"""``fleet.mcap``: the recording of a run, written as the run goes, and the live view of it.

:class:`FleetRecorder` logs on its own Foxglove SDK context; the MCAP writer and (with
``live=HOST:PORT``) the Foxglove WebSocket server are two sinks of that context, so the file and
the live view carry the same channels (fleetctl/record/schemas.py). The writer closes a chunk
and flushes at least every ``FLUSH_WALL_S`` of wall time, so a supervisor killed with SIGKILL
leaves a file readable up to its last chunk.

Two ways in: the supervisor calls :meth:`FleetRecorder.telemetry` with every agent's telemetry
item as it arrives (and :meth:`event`); the simulator and ``fleetctl export`` call
:meth:`FleetRecorder.boats` with a whole fleet sample at a time. Items are logged once per
guidance period of fleet time (a tick), the fleet's own channels at ``SCENE_PERIOD_S``.
What it costs the supervisor is measured (``cpu_s``, bench/bench_record.py).
"""

from __future__ import annotations

import json
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Any, Callable, Sequence

import foxglove
import numpy as np
from foxglove.channels import FrameTransformsChannel, LocationFixChannel, LogChannel, OdometryChannel, SceneUpdateChannel
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

from fleetctl.fleet_protocol import PHASES
from fleetctl.guidance.paths import Path
from fleetctl.guidance.swarm import algebraic_connectivity, pair_distances
from missionfile import Mission

from . import schemas as sc

MCAP_NAME = "fleet.mcap"
FLUSH_WALL_S = 1.0  # the most a SIGKILL loses [wall s]
CHUNK_BYTES = 512 * 1024
SCENE_PERIOD_S = 1.0  # emulated: the fleet state, the links (3D and matrix), odometry (1 Hz; the marks move with /tf)
TF_PERIOD_S = 0.2  # emulated: the fixes (map) and /tf, which moves the marks in the 3D panel (5 Hz)
PATH_PERIOD_S = 5.0  # emulated: the path and the boats' marks again, for a live viewer that joined late
STALE_BOAT_S = 3.0  # emulated: a boat silent this long leaves the scene (mission.LOST_AFTER_S)
PATH_POINTS = 400
METADATA_NAME = "usvfleet"
_STATE_KEYS = ("t_s", "vehicle", "phase", "x_m", "y_m", "speed_mps", "speed_ref_mps", "heading_deg", "heading_ref_deg", "s_m", "heard")
_STATE_JSON = ('{{"t_s":{:.3f},"vehicle":{},"phase":"{}","x_m":{:.3f},"y_m":{:.3f},"speed_mps":{:.4f},"speed_ref_mps":{:.4f},'
               '"heading_deg":{:.2f},"heading_ref_deg":{:.2f},"s_m":{:.3f},"heard":{}}}')
_DEG = 180.0 / math.pi
EVENT_METADATA = "event "  # + a sequence number: one metadata record per event


def path_polyline(path: Path, points: int = PATH_POINTS) -> np.ndarray:
    """``(P, 2)`` points along the path, ned [m]."""
    return path.position(np.linspace(0.0, path.length_m, points))


@dataclass
class _Item:
    """One boat's sample from the simulator or export, with the fields of the agents' telemetry
    (fleetctl.fleet_protocol.Telemetry), which the supervisor's items are."""

    vehicle_id: int
    t_s: float  # fleet clock [emulated s]
    phase: str
    x_m: float
    y_m: float
    vn_mps: float
    ve_mps: float
    heading_rad: float
    speed_ref_mps: float
    heading_ref_rad: float
    s_m: float
    heard: tuple[int, ...]  # the neighbours it used this tick


class FleetRecorder:
    """Records a fleet to ``out_dir/fleet.mcap`` (and serves it live when ``live`` is given).

    ``epoch_wall_s``: wall time (Unix s) of the fleet clock's zero: message times are
    ``epoch + t`` with ``t`` on the fleet clock (emulated s), so Foxglove shows dates. ``t0_s``
    gives the mission start on the fleet clock once known (the JSON fields' ``t_s`` is mission
    time); ``None`` means the fleet clock is mission time already (simulate, export).
    """

    def __init__(
        self,
        out_dir: FsPath,
        mission: Mission,
        path: Path,
        *,
        epoch_wall_s: float,
        t0_s: Callable[[], float | None] | None = None,
        live: str | None = None,
        file_name: str = MCAP_NAME,
    ) -> None:
        c0 = time.thread_time()
        self._process_cpu0 = time.process_time()  # the whole process (every thread), for the share the recording takes
        self.mission, self.path = mission, path
        self.ids = list(range(1, mission.count + 1))
        self.n = mission.count
        self.epoch_ns = int(round(epoch_wall_s * 1e9))
        self._t0 = t0_s
        self.file = FsPath(out_dir) / file_name
        self._lock = threading.Lock()
        self.ctx = foxglove.Context()
        # zstd in the logging thread (compression_threads=0): no pool of threads per recording,
        # and its cost shows in that thread's CPU time (self.cpu_s)
        opts = MCAPWriteOptions(compression=MCAPCompression.Zstd, chunk_size=CHUNK_BYTES, compression_threads=0)
        self._writer = foxglove.open_mcap(self.file, allow_overwrite=True, context=self.ctx, writer_options=opts)
        self.server = None
        if live is not None:
            from .live import start_live

            try:
                self.server = start_live(live, self.ctx, name=f"usvfleet {mission.name}")
            except (RuntimeError, ValueError) as exc:
                self._writer.close()
                raise ValueError(f"--live {live}: {exc}") from None
        ctx = self.ctx
        self._fix = {v: LocationFixChannel(sc.BOAT_FIX.format(id=v), context=ctx) for v in self.ids}
        self._odo = {v: OdometryChannel(sc.BOAT_ODOMETRY.format(id=v), context=ctx) for v in self.ids}
        self._state = {v: foxglove.Channel(sc.BOAT_STATE.format(id=v), schema=sc.BOAT_STATE_SCHEMA, context=ctx) for v in self.ids}
        self._tf = FrameTransformsChannel(sc.TF, context=ctx)
        self._scene = SceneUpdateChannel(sc.SCENE, context=ctx)
        self._path_ch = SceneUpdateChannel(sc.PATH, context=ctx)
        self._fleet = foxglove.Channel(sc.FLEET_STATE, schema=sc.FLEET_STATE_SCHEMA, context=ctx)
        self._links = foxglove.Channel(sc.LINKS, schema=sc.LINKS_SCHEMA, context=ctx)
        self._events = LogChannel(sc.EVENTS, context=ctx)
        self._path_xy = path_polyline(path)
        home = mission.home
        self._home = (home.lat, home.lon, home.alt_m)
        self._geo = sc.LocalGeodetic(*self._home)
        self._writer.write_metadata(METADATA_NAME, {
            "mission_name": mission.name, "mission_file": str(mission.source), "ids": json.dumps(self.ids),
            "eta_m": repr(mission.swarm.eta_m), "rate_hz": repr(mission.guidance.rate_hz),
            "stale_after_s": repr(mission.network.stale_after_s), "epoch_wall_s": repr(epoch_wall_s),
            "home": json.dumps({"lat": home.lat, "lon": home.lon, "alt_m": home.alt_m}),
            "path_ne": json.dumps(np.round(self._path_xy, 3).tolist()), "path_length_m": repr(path.length_m),
        })
        self._pending: list[Any] = []  # Telemetry or _Item
        self._latest: dict[int, Any] = {}
        self._period_s = 1.0 / mission.guidance.rate_hz
        self._last_fresh = np.full((self.n, self.n), -np.inf)  # [receiver, sender] fleet clock of the last fresh use
        self._share = np.full((self.n, self.n), np.nan)  # [receiver, sender] delivered / sent
        self._next_boats = -math.inf
        self._next_scene = self._next_path = self._next_tf = -math.inf
        self._fixed: dict[int, float] = {}  # each boat's latest fix time
        self._last_flush_wall = time.monotonic()
        self.messages = 0
        self.errors, self.error = 0, None
        self.closed = False
        self.cpu_s = time.thread_time() - c0  # CPU the recording cost its callers' threads [s]

    # ------------------------------------------------------------------ time
    def _ns(self, t_fleet_s: float) -> int:
        return self.epoch_ns + int(round(t_fleet_s * 1e9))

    def _mission_t(self, t_fleet_s: float) -> float | None:
        if self._t0 is None:
            return t_fleet_s
        t0 = self._t0()
        return None if t0 is None else t_fleet_s - t0

    # ------------------------------------------------------------------ input
    def telemetry(self, t: Any) -> None:
        """One agent's telemetry item (fleetctl.fleet_protocol.Telemetry), as it arrives. Never
        raises: a recording fault must not stop a mission (the first is kept in ``self.error``)."""
        try:
            self._telemetry(t)
        except Exception as exc:  # noqa: BLE001 - counted, reported at close
            self.errors += 1
            if self.error is None:
                self.error = f"{type(exc).__name__}: {exc}"

    def _telemetry(self, t: Any) -> None:
        c0 = time.thread_time()
        with self._lock:
            if self.closed or not 0 < t.vehicle_id <= self.n:
                return
            self._pending.append(t)
            if t.link:
                self._take_link_stats(t.link)
            # a tick per guidance period (fleet clock), or sooner when many items wait
            if t.t_s >= self._next_boats or len(self._pending) >= 4 * self.n:
                self._next_boats = t.t_s + self._period_s
                self._drain(t.t_s)
            self._maybe_flush()
        self.cpu_s += time.thread_time() - c0

    def boats(
        self, t_s: float, x: np.ndarray, y: np.ndarray, speed: np.ndarray, heading: np.ndarray,
        speed_ref: np.ndarray, heading_ref: np.ndarray, s_m: float | np.ndarray = math.nan, *, vn: np.ndarray | None = None,
        ve: np.ndarray | None = None, heard: Sequence[tuple[int, ...]] | None = None,
    ) -> None:
        """A whole fleet sample at fleet time ``t_s``: arrays ``(n,)`` in boat-id order, NaN for a
        boat not in the fleet; ``s_m`` the target, one for all or ``(n,)`` each boat's own.
        Velocity defaults to speed along the heading; ``heard`` to the visibility graph."""
        s_each = np.broadcast_to(np.asarray(s_m, float), (self.n,))
        c0 = time.thread_time()
        vn = speed * np.cos(heading) if vn is None else vn
        ve = speed * np.sin(heading) if ve is None else ve
        if heard is None:
            heard = self._visible(x, y)
        with self._lock:
            for k, vid in enumerate(self.ids):
                if math.isfinite(x[k]):
                    self._pending.append(_Item(vid, t_s, "flying", float(x[k]), float(y[k]), float(vn[k]), float(ve[k]),
                                               float(heading[k]), float(speed_ref[k]), float(heading_ref[k]),
                                               float(s_each[k]), tuple(heard[k])))
            self._drain(t_s)
            self._maybe_flush()
        self.cpu_s += time.thread_time() - c0

    def _visible(self, x: np.ndarray, y: np.ndarray) -> list[tuple[int, ...]]:
        """The simulator's full information: each boat hears every boat within the swarm's
        visibility range R (§III), all of them when R is not set."""
        ok = np.isfinite(x) & np.isfinite(y)
        d = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :])
        r = self.mission.swarm.range_m
        vis = ok[:, None] & ok[None, :] & ~np.eye(len(x), dtype=bool)
        if r is not None:
            vis &= d <= r
        return [tuple(int(self.ids[j]) for j in np.flatnonzero(row)) for row in vis]

    def event(self, t_s: float | None, kind: str, boat: int | None = None, detail: str = "") -> None:
        """A mission event (go, faults, lost/rejoined, end, failures) as a foxglove.Log at
        mission time ``t_s`` (None: before the start)."""
        c0 = time.thread_time()
        with self._lock:
            if self.closed:
                return
            t_fleet = self._fleet_t(t_s)
            text = f"{kind}{'' if boat is None else f' boat {boat}'}{': ' + detail if detail else ''}"
            ns = self._ns(t_fleet)
            self._events.log(sc.log(sc.stamp(ns), kind, text), log_time=ns)
            # and as a metadata record, which report.html reads without a protobuf decoder
            self._writer.write_metadata(f"{EVENT_METADATA}{self.messages}", {
                "t_s": "" if t_s is None else repr(float(t_s)), "kind": kind, "boat": "" if boat is None else str(boat), "detail": detail,
            })
            self.messages += 1
            self._writer.flush()  # events are rare and what one looks for after a crash
            self._last_flush_wall = time.monotonic()
        self.cpu_s += time.thread_time() - c0

    def _fleet_t(self, t_mission_s: float | None) -> float:
        """Fleet-clock time of a mission time (the newest sample's time when unknown)."""
        newest = max((it.t_s for it in self._latest.values()), default=0.0)
        if t_mission_s is None:
            return newest
        t0 = 0.0 if self._t0 is None else self._t0()
        return newest if t0 is None else t0 + t_mission_s

    def _take_link_stats(self, doc: dict) -> None:
        for d in doc.get("links", ()):
            try:
                src, dst, sent, delivered = int(d["src"]), int(d["dst"]), int(d["sent"]), int(d["delivered"])
            except (KeyError, TypeError, ValueError):
                continue
            if 1 <= src <= self.n and 1 <= dst <= self.n and sent > 0:
                self._share[dst - 1, src - 1] = min(1.0, delivered / sent)

    # ------------------------------------------------------------------ output
    def _drain(self, now_s: float) -> None:
        """Log the pending items (per boat), then the fleet's channels when they are due."""
        items, self._pending = self._pending, []
        if items:
            self._log_items(items)
        if now_s >= self._next_tf - 1e-6:  # (a tolerance: fleet times are sums of periods)
            self._next_tf = now_s + TF_PERIOD_S
            self._log_frames(now_s)
        if now_s >= self._next_path - 1e-6:
            self._next_path = now_s + PATH_PERIOD_S
            ns = self._ns(now_s)
            self._path_ch.log(sc.path_scene(sc.stamp(ns), self._path_xy, self.ids, self.mission.swarm.eta_m), log_time=ns)
            self.messages += 1
        if now_s >= self._next_scene - 1e-6:
            self._next_scene = now_s + SCENE_PERIOD_S
            self._log_fleet(now_s)

    def _log_items(self, items: list[Any]) -> None:
        """Each item's state (JSON, the guidance rate); the latest of each boat kept for the
        fixes, frames and fleet channels."""
        t0 = self._t0() if self._t0 is not None else 0.0
        latest = self._latest
        for it in items:
            vid = it.vehicle_id
            ns = self._ns(it.t_s)
            vals = (it.x_m, it.y_m, math.hypot(it.vn_mps, it.ve_mps), it.speed_ref_mps, it.heading_rad * _DEG, it.heading_ref_rad * _DEG, it.s_m)
            tm = math.nan if t0 is None else it.t_s - t0
            if math.isfinite(math.fsum(vals) + tm) and it.phase in PHASES:
                # the common case as one format: a flat object of numbers, ~5x faster than json.dumps
                doc = _STATE_JSON.format(tm, vid, it.phase, *vals, len(it.heard)).encode()
            else:  # NaN is not JSON: null where a value is missing
                v = [round(v, 3) if math.isfinite(v) else None for v in (tm, *vals)]
                doc = json.dumps(dict(zip(_STATE_KEYS, (v[0], vid, str(it.phase), *v[1:], len(it.heard))))).encode()
            self._state[vid].log(doc, log_time=ns)
            prev = latest.get(vid)
            if prev is None or it.t_s >= prev.t_s:
                latest[vid] = it
        self.messages += len(items)

    def _log_frames(self, now_s: float) -> None:
        """At TF_PERIOD_S: each boat's latest fix (the map), /tf with map → ned → boat_{id},
        centroid and target (the 3D panel moves the marks locked to those frames)."""
        view = [it for it in self._latest.values() if now_s - it.t_s < STALE_BOAT_S and math.isfinite(it.x_m) and math.isfinite(it.y_m)]
        fresh = [it for it in view if it.t_s > self._fixed.get(it.vehicle_id, -math.inf)]
        if fresh:
            lat, lon = self._geo(np.array([it.x_m for it in fresh]), np.array([it.y_m for it in fresh]))
            alt = self._home[2]
            for it, la, lo in zip(fresh, lat.tolist(), lon.tolist()):
                ns = self._ns(it.t_s)
                self._fix[it.vehicle_id].log(sc.location_fix(sc.stamp(ns), it.vehicle_id, la, lo, alt, it.heading_rad), log_time=ns)
                self._fixed[it.vehicle_id] = it.t_s
            self.messages += len(fresh)
        if not view:
            return
        centroid = (sum(it.x_m for it in view) / len(view), sum(it.y_m for it in view) / len(view))
        target = self._target(view)
        ns = self._ns(now_s)
        self._tf.log(sc.transforms(sc.stamp(ns), view, centroid, None if target is None else target[1]), log_time=ns)
        self.messages += 1

    def _target(self, view: list[Any]) -> tuple[float, tuple[float, float]] | None:
        """The fleet's virtual target (the furthest any flying boat holds) and its position."""
        s_all = [it.s_m for it in view if it.phase == "flying" and math.isfinite(it.s_m)]
        if not s_all:
            return None
        s = min(max(s_all), self.path.length_m)
        p = self.path.position(s)
        return s, (float(p[0]), float(p[1]))

    def _log_fleet(self, now_s: float) -> None:
        """At SCENE_PERIOD_S: the fleet state (centroid, target, ρ/ν of eq. 23, min distance, λ2,
        who heard whom), the links in 3D, the link matrix, the boats' odometry."""
        view = [it for it in self._latest.values() if now_s - it.t_s < STALE_BOAT_S and math.isfinite(it.x_m) and math.isfinite(it.y_m)]
        ns = self._ns(now_s)
        tm = self._mission_t(now_s)
        idx = np.array([it.vehicle_id - 1 for it in view], int)
        pos = np.array([(it.x_m, it.y_m) for it in view]).reshape(-1, 2)
        m = len(view)
        centroid = (float(pos[:, 0].mean()), float(pos[:, 1].mean())) if m else None
        tg = self._target(view)
        s, target = (tg if tg is not None else (math.nan, None))
        rho = nu = None
        if target is not None and centroid is not None:
            f = self.path.frenet(np.array(centroid), s)
            rho, nu = float(f.rho_m), float(f.nu_m)
        heard = np.zeros((self.n, self.n), bool)  # [receiver, sender], at each boat's latest tick
        for it in view:
            js = [j - 1 for j in it.heard if 0 < j <= self.n]
            heard[it.vehicle_id - 1, js] = True
            self._last_fresh[it.vehicle_id - 1, js] = it.t_s  # sampled at this rate: silent_s is good to SCENE_PERIOD_S
        sub = heard[np.ix_(idx, idx)]
        lam2 = float(algebraic_connectivity(sub)) if m > 1 else None
        dmin = float(pair_distances(pos[:, 0], pos[:, 1]).min()) if m > 1 else None
        heard_share = float(sub.sum() / (m * (m - 1))) if m > 1 else None
        # links as pairs of the view: a line per pair heard in either direction, as good as its worse direction
        share = np.where(sub, self._share[np.ix_(idx, idx)], np.nan)
        share = np.where(sub & np.isnan(share), 1.0, np.where(sub, share, 0.0))
        a, b = np.nonzero(np.triu(sub | sub.T, 1))
        ts = sc.stamp(ns)
        self._scene.log(sc.links_scene(ts, np.stack([pos[a], pos[b]], axis=1), np.minimum(share[a, b], share[b, a]),
                                       lifetime_s=2 * SCENE_PERIOD_S), log_time=ns)
        r = lambda v, nd=3: None if v is None else round(v, nd)  # noqa: E731
        self._fleet.log({
            "t_s": tm, "boats": m, "centroid_x_m": r(centroid and centroid[0]), "centroid_y_m": r(centroid and centroid[1]),
            "target_s_m": r(s) if math.isfinite(s) else None, "target_x_m": r(target and target[0]), "target_y_m": r(target and target[1]),
            "rho_m": r(rho), "nu_m": r(nu), "min_distance_m": r(dmin), "lambda2": r(lam2, 4), "heard_share": r(heard_share),
            "heard": {str(it.vehicle_id): it.heard for it in view},
        }, log_time=ns)
        silent = np.where(np.isfinite(self._last_fresh), np.maximum(now_s - self._last_fresh, 0.0), np.nan)
        self._links.log({
            "t_s": tm, "ids": self.ids,
            "silent_s": [[None if v != v else round(v, 2) for v in row] for row in silent.tolist()],
            "delivery_share": [[None if v != v else round(v, 3) for v in row] for row in self._share.tolist()],
        }, log_time=ns)
        for it in view:
            ins = self._ns(it.t_s)
            self._odo[it.vehicle_id].log(sc.odometry(sc.stamp(ins), it.vehicle_id, it.x_m, it.y_m, it.heading_rad, it.vn_mps, it.ve_mps), log_time=ins)
        self.messages += 3 + m

    def _maybe_flush(self) -> None:
        now = time.monotonic()
        if now - self._last_flush_wall >= FLUSH_WALL_S:
            self._writer.flush()
            self._last_flush_wall = now

    def close(self) -> None:
        """Log what is pending, stop the live server, finish the file (idempotent)."""
        c0 = time.thread_time()
        with self._lock:
            if self.closed:
                return
            newest = max([it.t_s for it in self._pending] + [it.t_s for it in self._latest.values()], default=0.0)
            self._drain(newest)
            self.closed = True
            self.cpu_s += time.thread_time() - c0
            self._writer.write_metadata("recording", {"messages": str(self.messages), "cpu_s": f"{self.cpu_s:.4f}",
                                                      "process_cpu_s": f"{time.process_time() - self._process_cpu0:.4f}",
                                                      "errors": str(self.errors), "first_error": self.error or ""})
            self._writer.close()
            if self.server is not None:
                self.server.stop()
                self.server = None

    def __enter__(self) -> "FleetRecorder":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
