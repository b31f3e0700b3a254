"""docs/foxglove-layout.json: a Foxglove layout for fleet.mcap and ``--live``, built with the
Foxglove SDK's layout types (foxglove.layouts).

Tabs: *Fleet* (the map of the boats' fixes, the 3D scene from above in ``map``, the events),
*Figs 6/8* (speed and heading against their references, boats 1–4), *Network* (λ2, the share
heard, the link matrix as a table). Regenerate with ``python -m fleetctl.recording.layout``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path as FsPath
from typing import Any, Literal

import foxglove.layouts as fl

from . import schemas as sc

PLOT_BOATS = (1, 2, 3, 4)
MAP_BOATS = 16  # the map shows boats 1..16 in their colours (more boats: add their /boat/N/fix topics)


def _split(direction: Literal["row", "column"], *items: tuple[float, Any]) -> fl.SplitContainer:
    return fl.SplitContainer(direction=direction, items=[fl.SplitItem(proportion=p, content=c) for p, c in items])


def _series(topic: str, field: str, label: str, colour: str, dashed: bool = False) -> fl.PlotSeries:
    return fl.PlotSeries(value=f"{topic}.{field}", label=label, color=colour, line_style="dashed" if dashed else "solid",
                         timestamp_method="receiveTime")


def layout() -> fl.Layout:
    fixes = [sc.BOAT_FIX.format(id=v) for v in range(1, MAP_BOATS + 1)]
    map_panel = fl.MapPanel(title="Fleet on the chart (LocationFix)", config=fl.MapConfig(
        layer="map", follow_topic=fixes[0], zoom_level=18,
        topic_colors={t: sc.boat_colour_hex(v) for v, t in enumerate(fixes, 1)},
        topic_config={t: fl.MapTopicSettings(history_mode="last-n-seconds", time_window_seconds=30, show_heading=True) for t in fixes},
    ))
    scene = fl.ThreeDeePanel(title="Formation: boats, 2η circles, centroid, target, links", config=fl.ThreeDeeConfig(
        follow_tf=sc.MAP, follow_mode="follow-none",
        topics={sc.SCENE: fl.BaseRendererSceneUpdateTopicSettings(visible=True), sc.PATH: fl.BaseRendererSceneUpdateTopicSettings(visible=True)},
    ))
    events = fl.LogPanel(title="Events", config=fl.LogConfig(topic_to_render=sc.EVENTS, show_level=True))
    fleet_tab = _split("row", (0.38, map_panel), (0.42, scene), (0.20, events))
    plots = []
    for v in PLOT_BOATS:
        t = sc.BOAT_STATE.format(id=v)
        plots.append(_split(
            "row",
            (0.5, fl.PlotPanel(title=f"boat {v}: speed u and u_ref [m/s]", config=fl.PlotConfig(paths=[
                _series(t, "speed_mps", f"u{v}", "#1f77b4"), _series(t, "speed_ref_mps", f"u{v} ref", "#d62728", dashed=True)]))),
            (0.5, fl.PlotPanel(title=f"boat {v}: heading ψ and ψ_ref [deg]", config=fl.PlotConfig(paths=[
                _series(t, "heading_deg", f"ψ{v}", "#1f77b4"), _series(t, "heading_ref_deg", f"ψ{v} ref", "#d62728", dashed=True)]))),
        ))
    figs_tab = _split("column", *((1.0 / len(plots), p) for p in plots))
    network_tab = _split(
        "row",
        (0.5, _split(
            "column",
            (0.5, fl.PlotPanel(title="λ2 (algebraic connectivity, §III) and share heard", config=fl.PlotConfig(paths=[
                _series(sc.FLEET_STATE, "lambda2", "λ2", "#000000"), _series(sc.FLEET_STATE, "heard_share", "share heard", "#1f77b4")]))),
            (0.5, fl.PlotPanel(title="centroid vs target (eq. 23) and closest pair [m]", config=fl.PlotConfig(paths=[
                _series(sc.FLEET_STATE, "nu_m", "ν", "#1f77b4"), _series(sc.FLEET_STATE, "rho_m", "ρ", "#2ca02c"),
                _series(sc.FLEET_STATE, "min_distance_m", "min distance", "#d62728")]))),
        )),
        (0.5, _split(
            "column",
            (0.5, fl.TablePanel(title="links: silent_s[i][j], emulated s since i last used j fresh", config=fl.TableConfig(topic_path=f"{sc.LINKS}.silent_s"))),
            (0.5, fl.TablePanel(title="links: delivery_share[i][j] of j's states at i", config=fl.TableConfig(topic_path=f"{sc.LINKS}.delivery_share"))),
        )),
    )
    return fl.Layout(content=fl.TabContainer(selected_tab_index=0, tabs=[
        fl.TabItem(title="Fleet", content=fleet_tab), fl.TabItem(title="Figs 6/8", content=figs_tab),
        fl.TabItem(title="Network", content=network_tab),
    ]))


def write(dest: FsPath) -> FsPath:
    dest.write_text(json.dumps(json.loads(layout().to_json()), indent=1) + "\n", encoding="utf-8")
    return dest


if __name__ == "__main__":
    print(write(FsPath(sys.argv[1] if len(sys.argv) > 1 else "docs/foxglove-layout.json")))
