"""The operating area as GeoJSON (RFC 7946: [lon, lat], closed rings) for fleet.mcap's ``/area``
channel, which Foxglove's Map panel draws beside the boats' LocationFix tracks
(docs/operating-area.md, docs/visualisation.md). Each Feature's ``area`` property says
keep_in / keep_out, as missionfile/planfiles.py reads such a file back; ``style`` is the Map
panel's per-feature style."""

from __future__ import annotations

import json

from missionfile import Area

AREA_TOPIC = "/area"
STYLE = {"keep_in": {"color": "#1f77b4", "fillColor": "#1f77b4", "fillOpacity": 0.08, "weight": 2},
         "keep_out": {"color": "#d62728", "fillColor": "#d62728", "fillOpacity": 0.35, "weight": 2}}


def area_geojson(area: Area) -> str:
    """A FeatureCollection of the keep-in and keep-out polygons (degrees as the mission gave them)."""
    def feature(kind: str, ring: tuple[tuple[float, float], ...], k: int) -> dict:
        coords = [[lon, lat] for lat, lon in ring] + [[ring[0][1], ring[0][0]]]
        return {"type": "Feature", "properties": {"area": kind, "name": f"{kind}[{k}]" if kind == "keep_out" else kind, "style": STYLE[kind]},
                "geometry": {"type": "Polygon", "coordinates": [coords]}}

    feats = [feature("keep_in", area.keep_in_deg, 0)] if area.keep_in_deg else []
    feats += [feature("keep_out", r, k) for k, r in enumerate(area.keep_out_deg)]
    return json.dumps({"type": "FeatureCollection", "features": feats})
