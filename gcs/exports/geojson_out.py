"""``areas.geojson``: one Feature per drone with its sub-area polygon (RFC 7946).

Positions are [lon, lat]; each ring is closed and counter-clockwise. Properties: ``drone``
(1-based, as in the ``drone-K`` file names), ``proportion``, ``sweep_direction_deg`` (compass
bearing of the lanes) and ``area_m2``. The file reads back through ``--area``-style loaders
(each Feature alone is a valid operating area).

A sub-area across the antimeridian is cut there into a MultiPolygon of two parts, as RFC 7946
section 3.1.9 asks, so that no ring spans 360 degrees of longitude; ``--area`` joins the parts
again (:func:`mission.area.area_from_geojson`).
"""

from __future__ import annotations

import json
from typing import Any

from shapely.geometry import Polygon, box
from shapely.geometry.polygon import orient

from mission.decomposition import SubArea, parts_of
from mission.frame import LocalFrame
from mission.plan import FleetPlan


def _ring(frame: LocalFrame, ring_m: Any, *, ccw: bool) -> list[list[float]]:
    xs, ys = ring_m.xy
    if ring_m.is_ccw != ccw:
        xs, ys = xs[::-1], ys[::-1]
    lats, lons = frame.to_geodetic(list(xs), list(ys))
    ring = [[float(lon), float(lat)] for lat, lon in zip(lats, lons, strict=True)]
    ring[-1] = list(ring[0])  # closed exactly, not to within rounding
    return ring


def ring_deg(frame: LocalFrame, sub_area: SubArea) -> list[list[float]]:
    """The sub-area's closed exterior ring as [lon, lat] pairs, counter-clockwise (of a
    sub-area in several parts, the largest part's)."""
    return _ring(frame, parts_of(sub_area.polygon_m)[0].exterior, ccw=True)


def parts_deg(frame: LocalFrame, geom: Any) -> list[list[list[list[float]]]]:
    """Each part of a polygon or multipolygon as GeoJSON rings ([lon, lat], closed): the
    exterior counter-clockwise, then the holes clockwise (RFC 7946 3.1.6), largest part first."""
    return [[_ring(frame, p.exterior, ccw=True),
             *(_ring(frame, r, ccw=False) for r in p.interiors)] for p in parts_of(geom)]


def _geometry(frame: LocalFrame, sub_area: SubArea) -> dict[str, Any]:
    """A convex sub-area as before (cut at the antimeridian if it crosses it); one with holes
    or several parts (issue 11) as a Polygon with holes or a MultiPolygon."""
    geom = sub_area.polygon_m
    if isinstance(geom, Polygon) and not geom.interiors:
        return split_at_antimeridian(ring_deg(frame, sub_area))
    parts = parts_deg(frame, geom)
    if len(parts) == 1:
        return {"type": "Polygon", "coordinates": parts[0]}
    return {"type": "MultiPolygon", "coordinates": parts}


def _closed_ccw(polygon: Polygon, shift_deg: float) -> list[list[float]]:
    exterior = orient(polygon.simplify(0.0)).exterior  # no near-duplicates from the cut
    ring = [[float(lon) + shift_deg, float(lat)] for lon, lat in exterior.coords]
    ring[-1] = list(ring[0])
    return ring


def _polygons(geometry: Any) -> list[Polygon]:
    """The polygons of a cut, without the points and lines where it only touches the cut."""
    parts = getattr(geometry, "geoms", [geometry])
    return [p for p in parts if isinstance(p, Polygon) and p.area > 0]


def split_at_antimeridian(ring: list[list[float]]) -> dict[str, Any]:
    """A GeoJSON Polygon of a closed [lon, lat] ring, or a MultiPolygon cut at +-180 deg.

    The ring is unwrapped (no step over 180 deg of longitude), cut by the meridian it crosses
    with straight edges in lon/lat as GeoJSON draws them, and the part beyond shifted back.
    """
    lons = [ring[0][0]]
    for (lon0, _), (lon1, _) in zip(ring, ring[1:], strict=False):
        step = (lon1 - lon0 + 180.0) % 360.0 - 180.0
        lons.append(lons[-1] + step)
    if all(-180.0 <= lon <= 180.0 for lon in lons):
        return {"type": "Polygon", "coordinates": [[[lon, lat] for lon, lat in ring]]}
    cut = 180.0 if max(lons) > 180.0 else -180.0
    whole = Polygon([(lon, lat) for lon, (_, lat) in zip(lons, ring, strict=True)])
    west, east = box(cut - 360.0, -90.0, cut, 90.0), box(cut, -90.0, cut + 360.0, 90.0)
    inside, beyond = (whole.intersection(west), whole.intersection(east)) if cut > 0 else \
        (whole.intersection(east), whole.intersection(west))
    parts = [_closed_ccw(p, 0.0) for p in _polygons(inside)]
    parts += [_closed_ccw(p, -360.0 if cut > 0 else 360.0) for p in _polygons(beyond)]
    return {"type": "MultiPolygon", "coordinates": [[part] for part in parts]}


def areas_document(plan: FleetPlan) -> dict[str, Any]:
    features = []
    for d in plan.drones:
        features.append({
            "type": "Feature",
            "geometry": _geometry(plan.area.frame, d.sub_area),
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
