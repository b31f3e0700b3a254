"""``fleet.mcap``: the recording of a run, written as the run goes, and the live view of it.

:class:`FleetRecorder` logs on its own Foxglove SDK context; the MCAP writer and (with
``live=HOST:PORT``) the Foxglove WebSocket server are two sinks of that context, so the file and
the live view carry the same channels (fleetctl/recording/schemas.py). The writer closes a chunk
and flushes at least every ``FLUSH_WALL_S`` of wall time, so a supervisor killed with SIGKILL
leaves a file readable up to its last chunk.

Two ways in: the supervisor calls :meth:`FleetRecorder.telemetry` with every agent's
telemetry item as it arrives (an append to the inbox; the inbox is logged in one burst when the
first item past the burst arrives: every guidance period while a live viewer watches, every
``FILE_BURST_S`` otherwise) and :meth:`event`; the simulator and ``fleetctl export`` call
:meth:`FleetRecorder.boats` with a whole fleet sample at a time. Each boat's state is logged at
the guidance rate; /tf at ``TF_PERIOD_S``, the fixes at ``FIX_PERIOD_S``, the fleet's own
channels at ``SCENE_PERIOD_S`` of fleet time, each on its own grid. What it costs the
supervisor is measured (``cpu_s``, its parts in ``cpu_parts``; bench/bench_record.py,
docs/benchmarks.md).

Why this module is long: :class:`FleetRecorder` is one object, its channels sharing one clock,
one writer and the caches that keep its cost measured above; the schemas and the live server
live beside it (schemas.py, live.py).
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Any

import foxglove
import numpy as np
from foxglove.channels import FrameTransformsChannel, LocationFixChannel, LogChannel, OdometryChannel, SceneUpdateChannel
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

from fleetctl.fleet_protocol import PHASES
from fleetctl.guidance.paths import Path
from fleetctl.guidance.swarm import algebraic_connectivity, pair_distances, upper_pairs
from missionfile import Mission

from . import schemas as sc

MCAP_NAME = "fleet.mcap"
FLUSH_WALL_S = 1.0  # the most a SIGKILL loses [wall s]
CHUNK_BYTES = 512 * 1024
# emulated: without a live viewer the inbox is logged every 2 s (with one, every guidance period): each
# burst starts with cold caches, 2 s against 1 s took the 16-boat mission 5.0 → 4.3 % (docs/benchmarks.md);
# a supervisor killed with SIGKILL loses up to this much of the file (telemetry.jsonl: 1 s of wall time)
FILE_BURST_S = 2.0
SCENE_PERIOD_S = 1.0  # emulated: the fleet state, the links (3D and matrix), odometry (1 Hz; the marks move with /tf)
TF_PERIOD_S = 0.2  # emulated: /tf, which moves the marks in the 3D panel (5 Hz)
FIX_PERIOD_S = 0.5  # emulated: the fixes on the map (2 Hz: a boat at ≈ 1 m/s moves 0.5 m, a ground station draws 1-4 Hz)
PATH_PERIOD_S = 5.0  # emulated: the path and the boats' marks again, for a live viewer that joined late
STALE_BOAT_S = 3.0  # emulated: a boat silent this long leaves the scene (mission.LOST_AFTER_S)
PATH_POINTS = 400
PATH_TABLE_STEP_M, PATH_TABLE_MAX = 0.05, 50_000  # the table of the path the target is placed on (_path_at; coarser beyond 2.5 km)
METADATA_NAME = "usvfleet"
_DEG = 180.0 / math.pi
# a boat's state (usvfleet.BoatState, its fields declared once in schemas.BOAT_STATE_FIELDS): one
# %-format of bytes of a flat object of numbers, ~5x cheaper than json.dumps (bytes: ≈ 25 %
# cheaper than str.format then encode)
_STATE_JSON_B = ("{" + ",".join(
    f'"{f.name}":' + ('"%s"' if f.kind == "string" else "%d" if f.kind == "integer" else f"%.{f.decimals}f")
    for f in sc.BOAT_STATE_FIELDS) + "}").encode()
_PHASE_BYTES = {p: p.encode() for p in PHASES}
# the same object with every value already a string ("null" where NaN or inf)
_STATE_JSON_STR = "{{" + ",".join(f'"{f.name}":{{}}' for f in sc.BOAT_STATE_FIELDS) + "}}"
_STATE_FORMATS = tuple(f"{{:.{f.decimals}f}}" for f in sc.BOAT_STATE_FIELDS if f.kind == "number")  # t, x, y, u, u_ref, ψ, ψ_ref, s
_LINKS_JSON = '{{"t_s":{},"ids":{},"silent_s":{},"delivery_share":{}}}'
# the fleet's state (usvfleet.FleetState) as json.dumps wrote it, by one %-format (json's encoder
# starts cold in each burst and costs several times more: docs/benchmarks.md, "Recording and views")
_FLEET_JSON = ('{"t_s": %s, "boats": %d, "centroid_x_m": %s, "centroid_y_m": %s, "target_s_m": %s, "target_x_m": %s, '
               '"target_y_m": %s, "rho_m": %s, "nu_m": %s, "min_distance_m": %s, "lambda2": %s, "heard_share": %s, "heard": {%s}}')
EVENT_METADATA = "event "  # + a sequence number: one metadata record per event


def _json_num(v: float | None, nd: int | None = None) -> str:
    """A number as json.dumps writes it (the float's repr; rounded to ``nd`` decimals when
    given), null where None, NaN or inf."""
    if v is None or not math.isfinite(v):
        return "null"
    return repr(v if nd is None else round(v, nd))


def _state_with_nulls(tm: float, vid: int, phase: str, vals: tuple[float, ...], heard: int) -> str:
    """A boat's state with null where a value is missing (NaN is not JSON) and a phase of
    its own (not one of PHASES); ``vals`` x, y, u, u_ref, ψ, ψ_ref [deg], s."""
    nums = [fm.format(v) if math.isfinite(v) else "null" for v, fm in zip((tm, *vals), _STATE_FORMATS)]
    return _STATE_JSON_STR.format(nums[0], vid, json.dumps(str(phase)), *nums[1:], heard)


_MATRIX_FORMATS: dict[tuple[int, int], str] = {}


def _matrix_json(a: np.ndarray, nd: int) -> str:
    """``a (n, n)`` as JSON rows rounded to ``nd`` decimals, null where NaN or inf: one
    %-format of n² numbers (a third of json.dumps' cost on floats)."""
    n = a.shape[0]
    fmt = _MATRIX_FORMATS.get((n, nd))
    if fmt is None:
        row = "[" + ",".join([f"%.{nd}f"] * n) + "]"
        fmt = _MATRIX_FORMATS[(n, nd)] = "[" + ",".join([row] * n) + "]"
    out = fmt % tuple(a.ravel().tolist())
    return out.replace("-inf", "null").replace("inf", "null").replace("nan", "null") if not np.isfinite(a).all() else out


class _Centis(dict):
    """k → ``"%.2f" % (k / 100)``, made on first use (the silences repeat: a few hundred distinct)."""

    def __missing__(self, k: int) -> str:
        v = self[k] = "%.2f" % (k / 100)
        return v


_CENTIS = _Centis()


def _centis_json(a: np.ndarray) -> str:
    """``a (n, n)`` ≥ 0 as JSON rows to 0.01, null where NaN or inf: the strings of whole
    hundredths looked up (half the cost of formatting n² floats)."""
    n = a.shape[0]
    c = np.rint(a * 100.0)
    ok = c < 1e6  # (False where NaN or inf)
    strs = list(map(_CENTIS.__getitem__, np.where(ok, c, 0.0).astype(np.int64).ravel().tolist()))
    if not ok.all():
        for k in np.flatnonzero(~ok).tolist():
            v = float(a.flat[k])
            strs[k] = f"{v:.2f}" if math.isfinite(v) else "null"
    return "[[" + "],[".join([",".join(strs[i * n:(i + 1) * n]) for i in range(n)]) + "]]"


def _next_on_grid(due_s: float, period_s: float, now_s: float) -> float:
    """The next time a channel on a grid of ``period_s`` is due, after it ran at ``now_s`` [s]:
    one period past the last due time (a tick late by jitter does not lower the rate), one past
    now after a gap or at the first."""
    nxt = due_s + period_s
    return nxt if nxt > now_s else now_s + period_s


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
    link: dict | None = None  # (the agents' link statistics: none in a simulation)


class FleetRecorder:
    """Records a fleet to ``out_dir/fleet.mcap`` (and serves it live when ``live`` is given).

    ``epoch_wall_s``: wall time (Unix s) of the fleet clock's zero: message times are
    ``epoch + t`` with ``t`` on the fleet clock (emulated s), so Foxglove shows dates. ``t0_s``
    gives the mission start on the fleet clock once known (the JSON fields' ``t_s`` is mission
    time); ``None`` means the fleet clock is mission time already (simulate, export).
    ``burst_s``: how often the supervisor's items are logged [emulated s] (default: every
    guidance period while a live viewer has a subscription open, FILE_BURST_S otherwise);
    ``wall_clock``: the flushes' clock.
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
        wall_clock: Callable[[], float] = time.monotonic,
        burst_s: float | None = None,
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
        # lz4 in the logging thread: a flush a second compresses its chunk in the tick that flushes
        # (its cost in self.cpu_s); 0.55x zstd's CPU for a 1.3x larger file (bench/bench_record.py)
        opts = MCAPWriteOptions(compression=MCAPCompression.Lz4, chunk_size=CHUNK_BYTES)
        self._writer = foxglove.open_mcap(self.file, allow_overwrite=True, context=self.ctx, writer_options=opts)
        self.server = self._viewers = None
        if live is not None:
            from .live import Viewers, start_live

            self._viewers = Viewers(on_first=self._viewer_joined)
            try:
                self.server = start_live(live, self.ctx, name=f"usvfleet {mission.name}", viewers=self._viewers)
            except (RuntimeError, ValueError) as exc:
                self._writer.close()
                raise ValueError(f"--live {live}: {exc}") from None
        ctx = self.ctx
        self._fix = {v: LocationFixChannel(sc.BOAT_FIX.format(id=v), context=ctx) for v in self.ids}
        self._odo = {v: OdometryChannel(sc.BOAT_ODOMETRY.format(id=v), context=ctx) for v in self.ids}
        # the boats' states share one schema, encoded once (the SDK's dict form dumps it per channel)
        state_schema = foxglove.Schema(name=sc.BOAT_STATE_SCHEMA["title"], encoding="jsonschema", data=json.dumps(sc.BOAT_STATE_SCHEMA).encode())
        self._state = {v: foxglove.Channel(sc.BOAT_STATE.format(id=v), schema=state_schema, message_encoding="json", context=ctx) for v in self.ids}
        self._state_base = {v: ch.base for v, ch in self._state.items()}  # log(bytes, log_time): the SDK's call without its wrapper
        self._tf = FrameTransformsChannel(sc.TF, context=ctx)
        self._scene = SceneUpdateChannel(sc.SCENE, context=ctx)
        self._path_ch = SceneUpdateChannel(sc.PATH, context=ctx)
        self._fleet = foxglove.Channel(sc.FLEET_STATE, schema=sc.FLEET_STATE_SCHEMA, context=ctx)
        self._links = foxglove.Channel(sc.LINKS, schema=sc.LINKS_SCHEMA, context=ctx)
        self._events = LogChannel(sc.EVENTS, context=ctx)
        self._area = None  # the operating area on /area (GeoJSON, Foxglove's Map panel), logged with the path
        if mission.area is not None:
            from foxglove.channels import GeoJsonChannel
            from foxglove.messages import GeoJson

            from .area_geojson import AREA_TOPIC, area_geojson

            self._area = (GeoJsonChannel(AREA_TOPIC, context=ctx), GeoJson(geojson=area_geojson(mission.area)))
        self._path_xy = path_polyline(path)
        self._path_scene = sc.PathScene(self._path_xy, self.ids, mission.swarm.eta_m)
        self._tab_k = max(PATH_POINTS, min(PATH_TABLE_MAX, int(math.ceil(path.length_m / PATH_TABLE_STEP_M)) + 1))
        self._tab_ds = path.length_m / (self._tab_k - 1)
        tab = path.position(np.linspace(0.0, path.length_m, self._tab_k))
        self._tab_x, self._tab_y = tab[:, 0].tolist(), tab[:, 1].tolist()
        self._tab_psi = np.unwrap(path.tangent_angle(np.linspace(0.0, path.length_m, self._tab_k))).tolist()
        home = mission.home
        self._home = (home.lat, home.lon, home.alt_m)
        self._geo = sc.LocalGeodetic(*self._home)
        self._writer.write_metadata(METADATA_NAME, {
            "mission_name": mission.name, "mission_file": str(mission.source), "ids": json.dumps(self.ids),
            "eta_m": repr(mission.swarm.eta_m), "rate_hz": repr(mission.guidance.rate_hz),
            "stale_after_s": repr(mission.network.stale_after_s), "epoch_wall_s": repr(epoch_wall_s),
            "home": json.dumps({"lat": home.lat, "lon": home.lon, "alt_m": home.alt_m}),
            "path_ne": json.dumps(np.round(self._path_xy, 3).tolist()), "path_length_m": repr(path.length_m),
            **({"area_ne": json.dumps({"keep_in": mission.area.keep_in_m, "keep_out": mission.area.keep_out_m})} if mission.area else {}),
        })
        self._inbox: list[Any] = []  # the supervisor's items as they arrive, for the next tick
        self._feed_sample = 0.0  # [s] CPU of the latest timed feed (the first item of a tick)
        self._period_s = 1.0 / mission.guidance.rate_hz
        # a live viewer wants each state within a guidance period; a file only wants it before
        # the next flush: a burst every FILE_BURST_S is the same messages, warmer (docs/benchmarks.md).
        # With --live: every guidance period while a viewer has a subscription open, else as a file.
        self._burst_s = None if burst_s is None else max(self._period_s, burst_s)
        self._max_pending = 4 * self.n * max(1, round(max(self._burst_s or 0.0, FILE_BURST_S) / self._period_s))
        self._heard_rows: dict[tuple[int, ...], tuple[bytes, str]] = {}  # a heard tuple → its row of the (n, n) matrix, its JSON
        self._ids_json = json.dumps(self.ids)
        self._share_json: str | None = None  # the delivery shares as JSON, until they change
        self._share_known = np.ones((self.n, self.n))  # the shares, 1 where none known yet
        self._graph_key: tuple[bytes, bytes] | None = None  # who was in view and what each heard, at the latest fleet channels
        self._graph: tuple = ()  # _graph_of's results for that graph
        # of cpu_s [s]: the per-item feed (sampled); the states (the ticks less what they timed of the rest); /tf,
        # fixes, the fleet's channels (with the path), the flushes, each timed where it runs (a few times a second)
        self.cpu_parts = {"feed": 0.0, "states": 0.0, "tf": 0.0, "fixes": 0.0, "fleet": 0.0, "flush": 0.0}
        self._ticks_cpu = 0.0
        self.items = 0  # telemetry items (or simulator samples) logged
        self.bursts = 0  # the supervisor's feed logged in this many bursts
        self._latest: dict[int, Any] = {}
        self._last_fresh = np.full((self.n, self.n), -np.inf)  # [receiver, sender] fleet clock of the last fresh use
        self._share = np.full((self.n, self.n), np.nan)  # [receiver, sender] delivered / sent
        self._next_boats = self._next_burst = -math.inf
        self._next_scene = self._next_path = self._next_tf = self._next_fix = -math.inf
        self._fixed: dict[int, float] = {}  # each boat's latest fix time
        self._wall = wall_clock  # [s] the flushes' clock (a bench replays a flight faster than it flew)
        self._last_flush_wall = wall_clock()
        self.messages = 0
        self.errors: int = 0
        self.error: str | None = None
        self.closed = False
        self.cpu_s = time.thread_time() - c0  # CPU the recording cost its callers' threads and its own [s]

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
        """One agent's telemetry item (fleetctl.fleet_protocol.Telemetry), as it arrives (the
        supervisor's Zenoh callback). Never raises: a recording fault must not stop a mission
        (the first is kept in ``self.error``).

        Per item this only appends to the inbox; the inbox is logged in one burst when an
        item past the burst's end arrives (or sooner when many items wait): every guidance
        period while a live viewer watches, every FILE_BURST_S of fleet time otherwise (on a loaded
        machine each burst of Python starts with cold caches: docs/benchmarks.md). Inside a
        burst the items are cut at each guidance period, as one tick a period would have
        seen them: the same messages, in the same order. The per-item part is timed on the
        first item of each burst, less an empty timing pair read beside it, and counted × the
        burst's items; each burst times itself, once."""
        inbox = self._inbox
        if inbox:
            inbox.append(t)
            if t.t_s >= self._next_burst or len(inbox) >= self._max_pending:
                self.tick()
        else:
            c0 = time.thread_time()
            inbox.append(t)
            due = t.t_s >= self._next_burst or len(inbox) >= self._max_pending
            c1 = time.thread_time()
            # less an empty pair read at the same point (a cold clock read on a loaded machine costs
            # several times the warm one, and × the burst's items that was most of the estimate)
            self._feed_sample = max(0.0, 2 * c1 - c0 - time.thread_time())
            if due:
                self.tick()

    def tick(self) -> None:
        """Log what the inbox holds: per guidance period its states, then the fleet's channels
        that are due."""
        c0 = time.thread_time()
        with self._lock:
            inbox = self._inbox
            k = len(inbox)
            items = inbox[:k]
            del inbox[:k]  # (other threads may append meanwhile, at the end: both atomic under the GIL)
            self.cpu_parts["feed"] += k * self._feed_sample
            self.bursts += 1
            try:
                if not self.closed:
                    newest = self._replay(items)
                    if newest > -math.inf:
                        self._next_burst = newest + self._burst_now()
            except Exception as exc:  # noqa: BLE001 - counted, reported at close
                self._fault(exc)
            dt = time.thread_time() - c0
            self.cpu_s += dt
            self._ticks_cpu += dt

    def _burst_now(self) -> float:
        """The fleet time to the next burst [s]: as asked, else a guidance period while a live
        viewer watches, FILE_BURST_S while none does."""
        if self._burst_s is not None:
            return self._burst_s
        return self._period_s if self._viewers is not None and self._viewers.open else FILE_BURST_S

    def _viewer_joined(self) -> None:
        """(The live server's thread) the first viewer subscribed: the next item starts a burst."""
        self._next_burst = -math.inf

    def _replay(self, items: list[Any]) -> float:
        """The items in arrival order, cut after each item past the period (what a tick a
        period logged): each cut's states, then the channels due. Returns the newest fleet time."""
        newest, start, nxt = -math.inf, 0, self._next_boats
        for k, it in enumerate(items):
            if it.t_s >= nxt:
                now = self._log_items(items[start:k + 1])
                start = k + 1
                if now > -math.inf:
                    newest = max(newest, now)
                    nxt = self._next_boats = now + self._period_s
                    self._drain(now)
        if start < len(items):  # the rest of the current period: its states now, its channels at its end
            newest = max(newest, self._log_items(items[start:]))
        return newest

    def _fault(self, exc: Exception) -> None:
        self.errors += 1
        if self.error is None:
            self.error = f"{type(exc).__name__}: {exc}"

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
            items = [_Item(vid, t_s, "flying", float(x[k]), float(y[k]), float(vn[k]), float(ve[k]), float(heading[k]),
                           float(speed_ref[k]), float(heading_ref[k]), float(s_each[k]), tuple(heard[k]))
                     for k, vid in enumerate(self.ids) if math.isfinite(x[k])]
            self._log_items(items)
            self._drain(t_s)
            dt = time.thread_time() - c0
            self.cpu_s += dt
            self._ticks_cpu += dt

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
        if self._inbox:  # the states before it first (the file stays in time order)
            self.tick()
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
            self._last_flush_wall = self._wall()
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
                self._share_json = None

    # ------------------------------------------------------------------ output
    def _drain(self, now_s: float) -> None:
        """After a tick's states: the fleet's channels that are due, each on its own grid of fleet
        time (a late tick does not shift the next one), each timed; the file flushed every
        FLUSH_WALL_S of wall time."""
        if now_s >= self._next_tf - 1e-6:  # (a tolerance: fleet times are sums of periods)
            self._next_tf = _next_on_grid(self._next_tf, TF_PERIOD_S, now_s)
            c0 = time.thread_time()
            self._log_frames(now_s)
            self.cpu_parts["tf"] += time.thread_time() - c0
        if now_s >= self._next_fix - 1e-6:
            self._next_fix = _next_on_grid(self._next_fix, FIX_PERIOD_S, now_s)
            c0 = time.thread_time()
            self._log_fixes(now_s)
            self.cpu_parts["fixes"] += time.thread_time() - c0
        if now_s >= self._next_scene - 1e-6:
            self._next_scene = _next_on_grid(self._next_scene, SCENE_PERIOD_S, now_s)
            c0 = time.thread_time()
            self._log_fleet(now_s)
            if now_s >= self._next_path - 1e-6:
                self._next_path = _next_on_grid(self._next_path, PATH_PERIOD_S, now_s)
                ns = self._ns(now_s)
                self._path_ch.log(self._path_scene(sc.stamp(ns)), log_time=ns)
                self.messages += 1
                if self._area is not None:
                    self._area[0].log(self._area[1], log_time=ns)
                    self.messages += 1
            self.cpu_parts["fleet"] += time.thread_time() - c0
        if self._wall() - self._last_flush_wall >= FLUSH_WALL_S:
            c0 = time.thread_time()
            self._writer.flush()
            self._last_flush_wall = self._wall()
            self.cpu_parts["flush"] += time.thread_time() - c0

    def _log_items(self, items: list[Any]) -> float:
        """Each item's state (JSON, the guidance rate); the latest of each boat kept for the
        fixes, frames and fleet channels; items of no boat of the mission skipped. The one part
        of the recording per item: one %-format of bytes (a flat object of numbers) and one log,
        the SDK's call itself. Returns the newest item's fleet time (-inf: none newer)."""
        t0 = self._t0() if self._t0 is not None else 0.0
        latest, state, epoch = self._latest, self._state_base, self.epoch_ns
        phases = _PHASE_BYTES
        hypot, isfinite, nan = math.hypot, math.isfinite, math.nan
        newest = -math.inf
        logged = 0
        for it in items:
            vid = it.vehicle_id
            ch = state.get(vid)
            if ch is None:
                continue
            if it.link:  # the agents' link statistics, every few seconds
                self._take_link_stats(it.link)
            t = it.t_s
            x, y, sp, sr = it.x_m, it.y_m, hypot(it.vn_mps, it.ve_mps), it.speed_ref_mps
            hd, hr, s = it.heading_rad * _DEG, it.heading_ref_rad * _DEG, it.s_m
            ph = phases.get(it.phase)
            tm = nan if t0 is None else t - t0
            if ph is not None:
                doc = _STATE_JSON_B % (tm, vid, ph, x, y, sp, sr, hd, hr, s, len(it.heard))
                if not isfinite(x + y + sp + sr + hd + hr + s + tm):  # (a sum: any NaN or inf makes it NaN)
                    # before the start, before the autopilot answers: null where a value is missing
                    # (no key and no phase contains "nan" or "inf")
                    doc = doc.replace(b"-inf", b"null").replace(b"inf", b"null").replace(b"nan", b"null")
            else:
                doc = _state_with_nulls(tm, vid, it.phase, (x, y, sp, sr, hd, hr, s), len(it.heard)).encode()
            ch.log(doc, epoch + round(t * 1e9))
            logged += 1
            prev = latest.get(vid)
            if prev is None or t >= prev.t_s:
                latest[vid] = it
                if t > newest:
                    newest = t
        self.messages += logged
        self.items += logged
        return newest

    def _view(self, now_s: float) -> list[Any]:
        """The boats in the fleet now: each one's latest item, heard within STALE_BOAT_S, placed."""
        isfinite = math.isfinite
        return [it for it in self._latest.values() if now_s - it.t_s < STALE_BOAT_S and isfinite(it.x_m + it.y_m)]

    def _log_fixes(self, now_s: float) -> None:
        """At FIX_PERIOD_S: each boat's latest fix (the map), for the boats with an item since their last."""
        fixed = self._fixed
        fresh = [it for it in self._view(now_s) if it.t_s > fixed.get(it.vehicle_id, -math.inf)]
        if not fresh:
            return
        lat, lon = self._geo(np.array([it.x_m for it in fresh]), np.array([it.y_m for it in fresh]))
        alt, epoch, fix, location_fix, stamp = self._home[2], self.epoch_ns, self._fix, sc.location_fix, sc.stamp
        for it, la, lo in zip(fresh, lat.tolist(), lon.tolist()):
            vid, t = it.vehicle_id, it.t_s
            ns = epoch + round(t * 1e9)
            fix[vid].log(location_fix(stamp(ns), vid, la, lo, alt, it.heading_rad), log_time=ns)
            fixed[vid] = t
        self.messages += len(fresh)

    def _log_frames(self, now_s: float) -> None:
        """At TF_PERIOD_S: /tf, one FrameTransforms with map → ned → boat_{id}, centroid and
        target (the 3D panel moves the marks locked to those frames)."""
        view = self._view(now_s)
        if not view:
            return
        m = len(view)
        centroid = (sum(it.x_m for it in view) / m, sum(it.y_m for it in view) / m)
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
        x, y, _ = self._path_at(s)
        return s, (x, y)

    def _path_at(self, s: float) -> tuple[float, float, float]:
        """p(s) [m] and ψf(s) [rad] from a table of the path every ≤ PATH_TABLE_STEP_M (linear
        between: within step²·κ/8 of the path, 3e-4 m at κ = 1/m), a few multiplications
        instead of numpy's calls on one point."""
        u = min(max(s, 0.0), self.path.length_m) / self._tab_ds
        k = min(int(u), self._tab_k - 2)
        f = u - k
        px, py, pa = self._tab_x, self._tab_y, self._tab_psi
        return px[k] + f * (px[k + 1] - px[k]), py[k] + f * (py[k + 1] - py[k]), pa[k] + f * (pa[k + 1] - pa[k])

    def _log_fleet(self, now_s: float) -> None:
        """At SCENE_PERIOD_S: the fleet state (centroid, target, ρ/ν of eq. 23, min distance, λ2,
        who heard whom), the links in 3D, the link matrix, the boats' odometry."""
        view = self._view(now_s)
        ns = self._ns(now_s)
        tm = self._mission_t(now_s)
        n = self.n
        idx = np.array([it.vehicle_id - 1 for it in view], int)
        xs, ys = [it.x_m for it in view], [it.y_m for it in view]
        pos = np.array([xs, ys]).T.reshape(-1, 2)
        m = len(view)
        centroid = (sum(xs) / m, sum(ys) / m) if m else None
        tg = self._target(view)
        s, target = (tg if tg is not None else (math.nan, None))
        rho = nu = None
        if target is not None and centroid is not None:
            # the centroid in the Serret–Frenet frame of the target (eq. 23): ρ along, ν across
            px, py, psi = self._path_at(s)
            ex, ey = centroid[0] - px, centroid[1] - py
            c, sn = math.cos(psi), math.sin(psi)
            rho, nu = ex * c + ey * sn, -ex * sn + ey * c
        # who heard whom at each boat's latest tick: [receiver, sender], each boat's row of the
        # matrix (and its JSON) made once per distinct heard tuple (they change rarely)
        rows_of = self._heard_rows
        rows, heard_json = [], []
        for it in view:
            r = rows_of.get(it.heard)
            if r is None:
                if len(rows_of) > 64 * n:  # (a bound on the cache for a fleet whose graph keeps changing)
                    rows_of.clear()
                row = bytearray(n)
                for j in it.heard:
                    if 0 < j <= n:
                        row[j - 1] = 1
                r = rows_of[it.heard] = (bytes(row), json.dumps(list(it.heard)))
            rows.append(r[0])
            heard_json.append(f'"{it.vehicle_id}":{r[1]}')
        heard_rows = b"".join(rows)
        hv = np.frombuffer(heard_rows, np.bool_).reshape(m, n)  # [view's receiver, sender id - 1]
        if m:
            lf = self._last_fresh  # sampled at this rate: silent_s is good to SCENE_PERIOD_S
            lf[idx] = np.where(hv, np.array([it.t_s for it in view])[:, None], lf[idx])
        if self._share_json is None:  # the share changes with the agents' link statistics, every few seconds
            self._share_json = _matrix_json(self._share, 3)
            self._share_known = np.where(np.isnan(self._share), 1.0, self._share)  # (heard before its first statistics: as delivered)
            self._graph_key = None
        # what depends on the graph alone (λ2, the links and their quality) is made again only when
        # the graph changes: who is in view and what each heard (on a steady fleet, once)
        key = heard_rows, idx.tobytes()
        if key != self._graph_key:
            self._graph_key, self._graph = key, self._graph_of(hv, idx)
        lam2, heard_share, buckets = self._graph
        dmin = float(pair_distances(pos[:, 0], pos[:, 1]).min()) if m > 1 else None
        ts = sc.stamp(ns)
        self._scene.log(sc.links_scene(ts, pos, buckets, lifetime_s=2 * SCENE_PERIOD_S), log_time=ns)
        cx, cy = (None, None) if centroid is None else centroid
        gx, gy = (None, None) if target is None else target
        tm_json = _json_num(tm)
        self._fleet.base.log((_FLEET_JSON % (
            tm_json, m, *(_json_num(v, 3) for v in (cx, cy, s, gx, gy, rho, nu, dmin)), _json_num(lam2, 4),
            _json_num(heard_share, 3), ", ".join(heard_json))).encode(), ns)
        silent = np.maximum(now_s - self._last_fresh, 0.0)  # (never heard: -inf, so inf, null in the JSON)
        self._links.base.log(_LINKS_JSON.format(tm_json, self._ids_json, _centis_json(silent), self._share_json).encode(), ns)
        epoch = self.epoch_ns
        for it in view:
            ins = epoch + int(round(it.t_s * 1e9))
            self._odo[it.vehicle_id].log(sc.odometry(sc.stamp(ins), it.vehicle_id, it.x_m, it.y_m, it.heading_rad, it.vn_mps, it.ve_mps), log_time=ins)
        self.messages += 3 + m

    def _graph_of(self, hv: np.ndarray, idx: np.ndarray) -> tuple[float | None, float | None, list]:
        """From who heard whom, ``hv (m, n)`` [view's receiver, sender id − 1], and the view's
        ``idx (m,)`` (id − 1): λ2 of the symmetrised graph, the share of directed links heard, and
        the links (pairs of the view heard in either direction) by the delivery share of their
        worse direction (schemas.link_buckets)."""
        m = len(idx)
        sub = hv[:, idx]
        lam2 = heard_share = None
        if m > 1:
            lam2 = float(algebraic_connectivity(sub))  # λ2 of the symmetrised graph (§III)
            heard_share = float(sub.sum()) / (m * (m - 1))
        share = np.where(sub, self._share_known[idx][:, idx], 0.0)  # [receiver, sender], 0 where not heard
        i, j = upper_pairs(m)
        on = (sub | sub.T)[i, j]  # heard in either direction
        a, b = i[on], j[on]
        return lam2, heard_share, sc.link_buckets(np.stack([a, b], axis=1), np.minimum(share[a, b], share[b, a]))

    def close(self) -> None:
        """Log what is pending, stop the live server, finish the file (idempotent)."""
        if not self.closed:
            self.tick()
        c0 = time.thread_time()
        with self._lock:
            if self.closed:
                return
            newest = max([it.t_s for it in self._latest.values()], default=0.0)
            self._drain(newest)
            self.closed = True
            parts = self.cpu_parts
            parts["states"] = self._ticks_cpu - sum(v for k, v in parts.items() if k not in ("feed", "states"))
            self.cpu_s += time.thread_time() - c0 + parts["feed"]
            self._writer.write_metadata("recording", {"messages": str(self.messages), "cpu_s": f"{self.cpu_s:.4f}",
                                                      "process_cpu_s": f"{time.process_time() - self._process_cpu0:.4f}",
                                                      "errors": str(self.errors), "first_error": self.error or "",
                                                      "items": str(self.items), "bursts": str(self.bursts),
                                                      "cpu_parts": json.dumps({k: round(v, 4) for k, v in self.cpu_parts.items()})})
            self._writer.close()
            if self.server is not None:
                self.server.stop()
                self.server = None

    def __enter__(self) -> FleetRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
