"""``fleet.mcap``: the recording of a run, written as the run goes, and the live view of it.

:class:`FleetRecorder` logs on its own Foxglove SDK context; the MCAP writer and (with
``live=HOST:PORT``) the Foxglove WebSocket server are two sinks of that context, so the file and
the live view carry the same channels (fleetctl/record/schemas.py). The writer closes a chunk
and flushes at least every ``FLUSH_WALL_S`` of wall time, so a supervisor killed with SIGKILL
leaves a file readable up to its last chunk.

Two ways in: the supervisor calls :meth:`FleetRecorder.telemetry` with every agent's telemetry
item as it arrives (and :meth:`event`); the simulator and ``fleetctl export`` call
:meth:`FleetRecorder.boats` with a whole fleet sample at a time. Positions are converted to
geographic fixes with pymap3d, vectorised over the items that arrived since the last tick (one
call per guidance period instead of one per item: a scalar call costs ~0.14 ms).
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
import pymap3d
from foxglove.channels import FrameTransformsChannel, LocationFixChannel, LogChannel, OdometryChannel, SceneUpdateChannel
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

from fleetctl.guidance.paths import Path
from fleetctl.guidance.swarm import algebraic_connectivity, pair_distances
from missionfile import Mission

from . import schemas as sc

MCAP_NAME = "fleet.mcap"
FLUSH_WALL_S = 1.0  # the most a SIGKILL loses [wall s]
CHUNK_BYTES = 512 * 1024
SCENE_PERIOD_S = 0.2  # emulated: the 3D scene and the fleet state (5 Hz)
LINKS_PERIOD_S = 1.0  # emulated: the link matrix (its delivery shares change every few seconds)
PATH_PERIOD_S = 5.0  # emulated: the path again, for a live viewer that joined late
STALE_BOAT_S = 3.0  # emulated: a boat silent this long leaves the scene (mission.LOST_AFTER_S)
PATH_POINTS = 400
METADATA_NAME = "usvfleet"


def path_polyline(path: Path, points: int = PATH_POINTS) -> np.ndarray:
    """``(P, 2)`` points along the path, ned [m]."""
    return path.position(np.linspace(0.0, path.length_m, points))


@dataclass
class _Item:
    """One boat's sample, as the recorder keeps it."""

    vid: int
    t_s: float  # fleet clock [emulated s]
    phase: str
    x: float
    y: float
    vn: float
    ve: float
    speed: float
    heading: float
    speed_ref: float
    heading_ref: float
    s: float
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

            self.server = start_live(live, self.ctx, name=f"usvfleet {mission.name}")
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
        self._writer.write_metadata(METADATA_NAME, {
            "mission_name": mission.name, "mission_file": str(mission.source), "ids": json.dumps(self.ids),
            "eta_m": repr(mission.swarm.eta_m), "rate_hz": repr(mission.guidance.rate_hz),
            "stale_after_s": repr(mission.network.stale_after_s), "epoch_wall_s": repr(epoch_wall_s),
            "home": json.dumps({"lat": home.lat, "lon": home.lon, "alt_m": home.alt_m}),
            "path_ne": json.dumps(np.round(self._path_xy, 3).tolist()), "path_length_m": repr(path.length_m),
        })
        self._pending: list[_Item] = []
        self._latest: dict[int, _Item] = {}
        self._last_fresh = np.full((self.n, self.n), -np.inf)  # [receiver, sender] fleet clock of the last fresh use
        self._share = np.full((self.n, self.n), np.nan)  # [receiver, sender] delivered / sent
        self._next_boats = -math.inf
        self._next_scene = self._next_links = self._next_path = -math.inf
        self._last_flush_wall = time.monotonic()
        self.messages = 0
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
        """One agent's telemetry item (fleetctl.fleet_protocol.Telemetry), as it arrives."""
        c0 = time.thread_time()
        vn, ve = t.vn_mps, t.ve_mps
        item = _Item(t.vehicle_id, t.t_s, t.phase, t.x_m, t.y_m, vn, ve, math.hypot(vn, ve), t.heading_rad,
                     t.speed_ref_mps, t.heading_ref_rad, t.s_m, tuple(t.heard))
        with self._lock:
            if self.closed or not 1 <= item.vid <= self.n:
                return
            self._pending.append(item)
            if t.link:
                self._take_link_stats(t.link)
            # a tick per guidance period (fleet clock), or sooner when many items wait
            if item.t_s >= self._next_boats or len(self._pending) >= 4 * self.n:
                self._next_boats = item.t_s + 1.0 / self.mission.guidance.rate_hz
                self._drain(item.t_s)
            self._maybe_flush()
        self.cpu_s += time.thread_time() - c0

    def boats(
        self, t_s: float, x: np.ndarray, y: np.ndarray, speed: np.ndarray, heading: np.ndarray,
        speed_ref: np.ndarray, heading_ref: np.ndarray, s_m: float = math.nan, *, vn: np.ndarray | None = None,
        ve: np.ndarray | None = None, heard: Sequence[tuple[int, ...]] | None = None,
    ) -> None:
        """A whole fleet sample at fleet time ``t_s``: arrays ``(n,)`` in boat-id order, NaN for a
        boat not in the fleet. Velocity defaults to speed along the heading."""
        c0 = time.thread_time()
        vn = speed * np.cos(heading) if vn is None else vn
        ve = speed * np.sin(heading) if ve is None else ve
        if heard is None:
            heard = self._visible(x, y)
        with self._lock:
            for k, vid in enumerate(self.ids):
                if math.isfinite(x[k]):
                    self._pending.append(_Item(vid, t_s, "flying", float(x[k]), float(y[k]), float(vn[k]), float(ve[k]),
                                               float(speed[k]), float(heading[k]), float(speed_ref[k]), float(heading_ref[k]),
                                               float(s_m), tuple(heard[k])))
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
            self._events.log(sc.log(self._ns(t_fleet), kind, text), log_time=self._ns(t_fleet))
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
        if now_s >= self._next_path:
            self._next_path = now_s + PATH_PERIOD_S
            self._path_ch.log(sc.path_scene(self._ns(now_s), self._path_xy), log_time=self._ns(now_s))
            self.messages += 1
        if now_s >= self._next_scene:
            self._next_scene = now_s + SCENE_PERIOD_S
            self._log_fleet(now_s, links_due=now_s >= self._next_links)
            if now_s >= self._next_links:
                self._next_links = now_s + LINKS_PERIOD_S

    def _log_items(self, items: list[_Item]) -> None:
        xs = np.array([it.x for it in items])
        ys = np.array([it.y for it in items])
        ok = np.isfinite(xs) & np.isfinite(ys)
        lat = np.full(len(items), np.nan)
        lon = np.full(len(items), np.nan)
        if ok.any():
            la, lo, _ = pymap3d.ned2geodetic(xs[ok], ys[ok], np.zeros(int(ok.sum())), *self._home)
            lat[ok], lon[ok] = la, lo
        alt = self._home[2]
        for k, it in enumerate(items):
            ns = self._ns(it.t_s)
            vid = it.vid
            tm = self._mission_t(it.t_s)
            if ok[k]:
                self._fix[vid].log(sc.location_fix(ns, vid, float(lat[k]), float(lon[k]), alt, it.heading, it.vn, it.ve), log_time=ns)
                self._odo[vid].log(sc.odometry(ns, vid, it.x, it.y, it.heading, it.vn, it.ve), log_time=ns)
                self.messages += 2
            self._state[vid].log({
                "t_s": sc.num(tm) if tm is not None else None, "vehicle": vid, "phase": it.phase,
                "x_m": sc.num(it.x), "y_m": sc.num(it.y), "speed_mps": sc.num(it.speed, 4), "speed_ref_mps": sc.num(it.speed_ref, 4),
                "heading_deg": sc.num(math.degrees(it.heading), 2), "heading_ref_deg": sc.num(math.degrees(it.heading_ref), 2),
                "s_m": sc.num(it.s), "heard": list(it.heard),
            }, log_time=ns)
            self.messages += 1
            for j in it.heard:
                if 1 <= j <= self.n:
                    self._last_fresh[vid - 1, j - 1] = it.t_s
            prev = self._latest.get(vid)
            if prev is None or it.t_s >= prev.t_s:
                self._latest[vid] = it
        # one transforms message per tick: map → ned and the boats that reported
        last = {it.vid: it for k, it in enumerate(items) if ok[k]}
        if last:
            v = np.array(list(last))
            ns = self._ns(max(it.t_s for it in last.values()))
            self._tf.log(sc.transforms(ns, v, np.array([last[i].x for i in v]), np.array([last[i].y for i in v]),
                                       np.array([last[i].heading for i in v])), log_time=ns)
            self.messages += 1

    def _fleet_view(self, now_s: float) -> list[_Item]:
        return [it for it in self._latest.values() if now_s - it.t_s < STALE_BOAT_S and math.isfinite(it.x) and math.isfinite(it.y)]

    def _heard_mask(self, view: list[_Item]) -> np.ndarray:
        """``(n, n)`` bool [receiver, sender]: who used whom at its latest tick."""
        mask = np.zeros((self.n, self.n), bool)
        for it in view:
            for j in it.heard or ():
                if 1 <= j <= self.n:
                    mask[it.vid - 1, j - 1] = True
        return mask

    def _log_fleet(self, now_s: float, links_due: bool) -> None:
        view = self._fleet_view(now_s)
        ns = self._ns(now_s)
        tm = self._mission_t(now_s)
        ids = np.array([it.vid for it in view], int)
        x = np.array([it.x for it in view])
        y = np.array([it.y for it in view])
        psi = np.array([it.heading for it in view])
        flying = [it for it in view if it.phase == "flying"]
        centroid = (float(x.mean()), float(y.mean())) if len(view) else None
        s_all = [it.s for it in flying if math.isfinite(it.s)]
        s = max(s_all) if s_all else math.nan
        target = tuple(float(v) for v in self.path.position(min(s, self.path.length_m))) if math.isfinite(s) else None
        mask = self._heard_mask(view)
        idx = ids - 1
        sub = mask[np.ix_(idx, idx)] if len(idx) else np.zeros((0, 0), bool)
        lam2 = float(algebraic_connectivity(sub)) if len(idx) > 1 else math.nan
        dmin = float(pair_distances(x, y).min()) if len(view) > 1 else math.nan
        xt = float(self.path.cross_track(np.array(centroid))) if centroid is not None else math.nan
        heard_share = float(sub.sum(axis=1).mean() / (len(idx) - 1)) if len(idx) > 1 else math.nan
        links = []
        for a in idx.tolist():
            for b in np.flatnonzero(mask[a]).tolist():
                share = self._share[a, b]
                links.append((a + 1, b + 1, 1.0 if math.isnan(share) else float(share)))
        self._scene.log(sc.fleet_scene(ns, ids, x, y, psi, self.mission.swarm.eta_m, centroid, target, links, lifetime_s=1.0), log_time=ns)
        self._fleet.log({
            "t_s": sc.num(tm) if tm is not None else None, "boats": len(view),
            "centroid_x_m": sc.num(centroid[0]) if centroid else None, "centroid_y_m": sc.num(centroid[1]) if centroid else None,
            "target_s_m": sc.num(s), "target_x_m": sc.num(target[0]) if target else None, "target_y_m": sc.num(target[1]) if target else None,
            "cross_track_m": sc.num(xt), "min_distance_m": sc.num(dmin), "lambda2": sc.num(lam2, 4), "heard_share": sc.num(heard_share),
        }, log_time=ns)
        self.messages += 2
        if links_due:
            silent = np.where(np.isfinite(self._last_fresh), np.maximum(now_s - self._last_fresh, 0.0), np.nan)
            self._links.log({
                "t_s": sc.num(tm) if tm is not None else None, "ids": self.ids,
                "silent_s": [[sc.num(v, 2) for v in row] for row in silent.tolist()],
                "delivery_share": [[sc.num(v, 3) for v in row] for row in self._share.tolist()],
            }, log_time=ns)
            self.messages += 1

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
            self._writer.write_metadata("recording", {"messages": str(self.messages), "cpu_s": f"{self.cpu_s:.4f}"})
            self._writer.close()
            if self.server is not None:
                self.server.stop()
                self.server = None

    def __enter__(self) -> "FleetRecorder":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
