"""``areas.geojson``: one Feature per drone with its sub-area polygon (RFC 7946).

Positions are [lon, lat]; each ring is closed and counter-clockwise. Properties: ``drone``
(1-based, as in the ``drone-K`` file names), ``proportion``, ``sweep_direction_deg`` (compass
bearing of the lanes) and ``area_m2``. The file reads back through ``--area``-style loaders
(each Feature alone is a valid operating area).
"""

from __future__ import annotations

import json
from typing import Any

from mission.decomposition import SubArea
from mission.frame import LocalFrame
from mission.plan import FleetPlan


def ring_deg(frame: LocalFrame, sub_area: SubArea) -> list[list[float]]:
    """The sub-area's closed exterior ring as [lon, lat] pairs, counter-clockwise."""
    xs, ys = sub_area.polygon_m.exterior.xy
    if not sub_area.polygon_m.exterior.is_ccw:
        xs, ys = xs[::-1], ys[::-1]
    lats, lons = frame.to_geodetic(list(xs), list(ys))
    ring = [[float(lon), float(lat)] for lat, lon in zip(lats, lons, strict=True)]
    ring[-1] = list(ring[0])  # closed exactly, not to within rounding
    return ring


def areas_document(plan: FleetPlan) -> dict[str, Any]:
    features = []
    for d in plan.drones:
        features.append({
            "type": "Feature",
            "geometry": {"type": "Polygon", "coordinates": [ring_deg(plan.area.frame, d.sub_area)]},
            "properties": {
                "drone": d.drone + 1,
                "proportion": float(d.sub_area.proportion),
                "sweep_direction_deg": float(d.sub_area.direction.bearing_deg),
                "area_m2": float(d.sub_area.area_m2),
            },
        })
    return {"type": "FeatureCollection", "features": features}


def areas_text(plan: FleetPlan) -> str:
    return json.dumps(areas_document(plan), indent=2, allow_nan=False) + "\n"
