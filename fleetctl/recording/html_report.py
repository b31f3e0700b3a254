"""``report.html``: one self-contained page per run folder, and an index page for a folder of
tables (Table I, sweeps).

The page carries its data as JSON inside the file and draws it with a small vanilla-JS canvas
animation (report.js beside this module): no CDN, no server, no network; it opens from disk.
The data come from ``fleet.mcap``'s JSON channels (every boat's state, the fleet state, the link
statistics) and the run's summary.json, so ``simulate``, ``mission`` and ``export`` share one
page, and a recording cut short by a crash still gives a page up to its last chunk.
"""

from __future__ import annotations

import base64
import html
import json
import math
import warnings
from collections.abc import Sequence
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from missionfile.files import write_atomic

from . import schemas as sc
from .mcap_read import read_json_topics
from .mcap_writer import MCAP_NAME, METADATA_NAME

REPORT_NAME = "report.html"
LINK_FRAMES_HZ = 1.0  # the page's links are the fleet state's (1 Hz; 64 boats: 4032 directed pairs a frame)
_HERE = FsPath(__file__).resolve().parent
SUMMARY_KEYS = (
    ("collisions", "collisions", ""), ("centroid_cross_track_rms_m", "centroid cross-track RMS", "m"),
    ("centroid_cross_track_max_m", "centroid cross-track max", "m"), ("convergence_time_s", "convergence time", "s"),
    ("min_pair_distance_m", "min pair distance", "m"), ("path_progress", "path progress", ""),
    ("course_error_rms_deg", "course error RMS (course)", "deg"), ("heading_spread_deg", "heading spread (course)", "deg"),
    ("centroid_speed_mps", "centroid speed (course)", "m/s"), ("speed_spread_mps", "speed spread (course)", "m/s"),
    ("final_mean_neighbour_distance_m", "final nearest-neighbour distance", "m"),
    ("duration_s", "duration", "s"), ("algebraic_connectivity_min", "λ2 min", ""),
)


def _on_grid(grid: np.ndarray, ts: np.ndarray, hold_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Index of the latest sample at or before each grid time, and whether it is recent
    enough (within ``hold_s``): ``(G,)`` int and bool."""
    if len(ts) == 0:
        return np.zeros(len(grid), int), np.zeros(len(grid), bool)
    idx = np.searchsorted(ts, grid + 1e-9, side="right") - 1
    ok = (idx >= 0) & (grid - ts[np.maximum(idx, 0)] <= hold_s + 1e-9)
    return np.maximum(idx, 0), ok


def _series(values: np.ndarray, nd: int) -> list[float | None]:
    r = np.round(values.astype(float), nd)
    return [None if not math.isfinite(v) else v for v in r.tolist()]


def report_data(run_dir: FsPath) -> dict[str, Any]:
    """Everything the page shows, from ``fleet.mcap`` and summary.json, on a grid of the
    guidance period (mission time)."""
    rec, msgs = read_json_topics(run_dir / MCAP_NAME, ("/boat/", sc.FLEET_STATE, sc.LINKS))
    meta = rec.metadata.get(METADATA_NAME)
    if meta is None:
        raise ValueError(f"{run_dir / MCAP_NAME}: not a fleet recording (no {METADATA_NAME} metadata)")
    ids = json.loads(meta["ids"])
    n = len(ids)
    rate = float(meta["rate_hz"])
    dt = 1.0 / rate
    boats = {}
    t_end = 0.0
    for vid in ids:
        docs = [d for _, d in msgs.get(sc.BOAT_STATE.format(id=vid), []) if d.get("t_s") is not None and d.get("x_m") is not None]
        docs = [d for d in docs if d["t_s"] >= -1e-9 and d.get("phase") == "flying"]
        docs.sort(key=lambda d: d["t_s"])
        boats[vid] = docs
        if docs:
            t_end = max(t_end, docs[-1]["t_s"])
    grid = np.round(np.arange(0.0, t_end + 0.5 * dt, dt), 6)
    G = len(grid)
    fields = (("x", "x_m", 2), ("y", "y_m", 2), ("hd", "heading_deg", 1), ("u", "speed_mps", 3),
              ("uref", "speed_ref_mps", 3), ("hdref", "heading_ref_deg", 1))
    out_boats = []
    col = {v: k for k, v in enumerate(ids)}
    xy = np.full((2, G, n), np.nan)
    s_each = np.full((G, n), np.nan)
    for k, vid in enumerate(ids):
        docs = boats[vid]
        ts = np.array([d["t_s"] for d in docs])
        idx, ok = _on_grid(grid, ts, 2 * dt)
        b: dict[str, Any] = {"id": vid, "colour": sc.boat_colour_hex(vid)}
        for key, name, nd in (*fields, ("s", "s_m", 3)):
            v = np.array([np.nan if d.get(name) is None else d[name] for d in docs]) if docs else np.zeros(0)
            on = np.where(ok, v[idx] if len(v) else np.nan, np.nan)
            if key == "s":
                s_each[:, k] = on
            else:
                b[key] = _series(on, nd)
                if key in ("x", "y"):
                    xy["xy".index(key), :, k] = on
        out_boats.append(b)
    # centroid and virtual target at every frame, from the boats (the fleet state is at 1 Hz):
    # the target is the furthest s any boat holds, placed on the path's polyline by arc length
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # frames where no boat flew
        cx, cy = np.nanmean(xy[0], axis=1), np.nanmean(xy[1], axis=1)
        s_fleet = np.nanmax(s_each, axis=1)
    poly = np.array(json.loads(meta["path_ne"]))
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(poly, axis=0).T))])
    ok_s = np.isfinite(s_fleet)
    tx, ty = np.full(G, np.nan), np.full(G, np.nan)
    tx[ok_s] = np.interp(s_fleet[ok_s], arc, poly[:, 0])
    ty[ok_s] = np.interp(s_fleet[ok_s], arc, poly[:, 1])
    fleet_docs = sorted((d for _, d in msgs.get(sc.FLEET_STATE, []) if d.get("t_s") is not None), key=lambda d: d["t_s"])
    fts = np.array([d["t_s"] for d in fleet_docs])
    fi, fok = _on_grid(grid, fts, 1.5)
    fleet = {"cx": _series(cx, 2), "cy": _series(cy, 2), "tx": _series(tx, 2), "ty": _series(ty, 2)}
    for key, name, nd in (("lam2", "lambda2", 3), ("nu", "nu_m", 3), ("dmin", "min_distance_m", 2)):
        v = np.array([np.nan if d.get(name) is None else d[name] for d in fleet_docs]) if fleet_docs else np.zeros(0)
        fleet[key] = _series(np.where(fok, v[fi] if len(v) else np.nan, np.nan), nd)
    # links: a character per directed pair (i heard j), sampled at LINK_FRAMES_HZ from the fleet
    # state's heard lists: '.' not heard, '0'..'9' the delivery share of j's states at i in
    # tenths (9 also when unknown)
    link_docs = sorted((d for _, d in msgs.get(sc.LINKS, []) if d.get("t_s") is not None), key=lambda d: d["t_s"])
    lts = np.array([d["t_s"] for d in link_docs])
    every = max(1, int(round(rate / LINK_FRAMES_HZ)))
    frames = []
    off = ~np.eye(n, dtype=bool)
    li, lok = _on_grid(grid, lts, 10.0)
    for g in range(0, G, every):
        heard = np.zeros((n, n), bool)
        if fok[g]:
            for vid, js in (fleet_docs[fi[g]].get("heard") or {}).items():
                if int(vid) in col:
                    heard[col[int(vid)], [col[j] for j in js if j in col]] = True
        share = np.full((n, n), np.nan)
        if lok[g]:
            share = np.array([[np.nan if v is None else v for v in row] for row in link_docs[li[g]]["delivery_share"]], float)
        q = np.where(np.isfinite(share), np.clip(np.floor(share * 10), 0, 9), 9).astype(int)
        chars = np.where(heard, q.astype(str), ".")
        frames.append("".join(chars[off].tolist()))
    summary: dict[str, Any] = {}
    sfile = run_dir / "summary.json"
    if sfile.exists():
        try:
            summary = json.loads(sfile.read_text())
        except ValueError:
            summary = {}
    events = rec.events or [e for e in summary.get("events", []) if isinstance(e, dict)]
    figures = [[label, summary.get(key), unit] for key, label, unit in SUMMARY_KEYS if summary.get(key) is not None]
    return {
        "meta": {
            "name": meta.get("mission_name", ""), "mode": summary.get("mode", ""), "ids": ids, "eta_m": float(meta["eta_m"]),
            "rate_hz": rate, "stale_after_s": float(meta.get("stale_after_s", "1.0")), "complete": rec.complete,
            "partial": bool(summary.get("partial", False)), "seed": summary.get("seed"), "speedup": summary.get("speedup"),
        },
        "path": json.loads(meta["path_ne"]), "area": json.loads(meta.get("area_ne", "null")), "t": _series(grid, 3), "boats": out_boats, "fleet": fleet,
        "links": {"every": every, "frames": frames}, "events": events, "figures": figures,
        "failures": [str(f) for f in summary.get("failures", [])],
    }


def _page(title: str, body: str, data_json: str = "", script: str = "") -> str:
    css = (_HERE / "report.css").read_text()
    data = f'<script type="application/json" id="data">{data_json}</script>' if data_json else ""
    js = f"<script>{script}</script>" if script else ""
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>'
            f'<meta name="viewport" content="width=device-width, initial-scale=1"><style>{css}</style></head>'
            f"<body>{body}{data}{js}</body></html>\n")


def _json_for_script(doc: Any) -> str:
    # inside <script>: "</" would end the element; NaN is not JSON
    return json.dumps(doc, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")


def write_report_html(run_dir: FsPath) -> FsPath:
    """``run_dir/report.html`` from ``run_dir/fleet.mcap`` (+ summary.json)."""
    run_dir = FsPath(run_dir)
    data = report_data(run_dir)
    m = data["meta"]
    title = f"{m['name']} — usvfleet {m['mode'] or 'run'}"
    body = (_HERE / "report_body.html").read_text().replace("{{TITLE}}", html.escape(title))
    page = _page(title, body, _json_for_script(data), (_HERE / "report.js").read_text())
    dest = run_dir / REPORT_NAME
    return write_atomic(dest, page)


def write_index_html(out: FsPath, title: str, columns: list[str], rows: list[list[Any]], figures: list[FsPath],
                     notes: Sequence[str] = ()) -> FsPath:
    """``out/index.html``: a table and its figures (inlined PNGs) in one page, for a folder of
    many runs (Table I, sweeps)."""
    head = "".join(f"<th>{html.escape(c)}</th>" for c in columns)
    trs = "".join("<tr>" + "".join(f"<td>{html.escape(_cell(v))}</td>" for v in r) + "</tr>" for r in rows)
    imgs = "".join(
        f'<figure><img alt="{html.escape(f.name)}" src="data:image/png;base64,{base64.b64encode(f.read_bytes()).decode()}">'
        f"<figcaption>{html.escape(f.name)}</figcaption></figure>" for f in figures if f.exists()
    )
    ps = "".join(f"<p>{html.escape(t)}</p>" for t in notes)
    table = f'<table class="figs"><thead><tr>{head}</tr></thead><tbody>{trs}</tbody></table>'
    body = f'<header><h1>{html.escape(title)}</h1></header><main class="index">{ps}{table}{imgs}</main>'
    dest = out / "index.html"
    dest.write_text(_page(title, body), encoding="utf-8")
    return dest


def _cell(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        return f"{v:.3f}" if math.isfinite(v) else "—"
    return str(v)
