"""The operating area: a simple polygon in WGS84, possibly with holes and no-fly zones, held in
its own local metric frame.

Seed section 3.1 starts from "a convex polygon P with an area of A_P"; a disaster area rarely is
(issue 11). This module turns what a user gives (GeoJSON, a list of (lat, lon) vertices, or a
rectangle) into an :class:`OperatingArea`, checking one rule per function. Each rule raises
:class:`InvalidArea` naming the field and saying how to fix it; nothing is signalled with
``None``. A polygon that is convex within :data:`CONVEX_DEPTH_FRACTION` is held as its convex
hull exactly as before; any other simple polygon is held as it is. Holes (GeoJSON interior
rings) and no-fly zones (:class:`NoFlyZone`, each grown by its buffer) are subtracted from the
swept region and kept in ``no_fly_m``, where no path may go (:mod:`mission.nofly`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
import shapely
from shapely.geometry import LinearRing, MultiPoint, MultiPolygon, Polygon, box
from shapely.geometry.base import BaseGeometry
from shapely.geometry.polygon import orient

from mission.config import AreaConfig
from mission.errors import InvalidArea
from mission.frame import LocalFrame
from mission.nofly import NoFly
from mission.nofly_zone import NoFlyZone

MIN_VERTICES = 3
_BUFFER_QUAD_SEGS = 4  # corners of a zone's buffer: 4 chords a quarter circle
MIN_AREA_M2 = 1.0  # a polygon whose convex hull is smaller than this has zero area
# A vertex may lie this far inside the convex hull, as a fraction of the hull's bounding-box
# diagonal, and still count as convex: straight edges in degrees are slightly curved in metres
# (a vertex on a 10 km edge along a parallel at 60 deg lies ~3 m inside the hull).
CONVEX_DEPTH_FRACTION = 1e-3
MAX_RADIUS_M = 75_000.0
"""Every corner within this of the area's centre (at most 150 km across): the azimuthal-
equidistant frame's scale error at distance r is about r^2 / (6 R^2), 2e-5 (1.7 m) at 75 km,
inside the 5 m waypoint acceptance radius; a 150 km square already takes a fleet days."""
# Where the seed's Table 2 square goes when a config gives no area at all (the configs/ scenarios).
DEFAULT_CENTRE_DEG = (-33.75, 150.70)

_SWAP_HINT = "GeoJSON order is [lon, lat]"
EARTH_RADIUS_M = 6_371_008.8  # mean radius: only to compare distances, not to navigate


@dataclass(frozen=True, kw_only=True)
class OperatingArea:
    """An operating area: its frame, its polygon in that frame and its vertices in degrees.

    ``polygon_m`` is the region to sweep (the *allowed* area), counter-clockwise, in metres
    east/north of the frame's origin: the outline minus every hole and no-fly zone, so it may
    be non-convex and have interior rings. ``vertices_deg`` are the outline's vertices as
    (lat, lon), not closed. ``no_fly_m`` are the holes and no-fly zones (grown by their
    buffers, whole, also where they reach outside the outline) and ``no_fly_deg`` the same as
    given, for the exports.
    """

    frame: LocalFrame
    polygon_m: Polygon | MultiPolygon  # several parts where the zones cut the outline through
    vertices_deg: tuple[tuple[float, float], ...]
    no_fly_m: tuple[Polygon, ...] = ()
    no_fly_deg: tuple[NoFlyZone, ...] = ()

    @property
    def area_m2(self) -> float:
        """A_P of seed eq. 8-9: the allowed area."""
        return float(self.polygon_m.area)

    @cached_property
    def is_convex(self) -> bool:
        """A convex area without zones: the seed's case, planned exactly as before issue 11."""
        return (not self.no_fly_m and isinstance(self.polygon_m, Polygon)
            and is_convex_polygon(self.polygon_m))

    @cached_property
    def outline_m(self) -> BaseGeometry:
        """The outline with its holes and zones filled: where users may be."""
        return shapely.union_all([self.polygon_m, *self.no_fly_m])

    @cached_property
    def nofly(self) -> NoFly:
        """Shortest paths around the zones (built once per area)."""
        return NoFly(self.no_fly_m)


def is_convex_polygon(polygon_m: Polygon) -> bool:
    """No holes and no area between the polygon and its convex hull (to rounding)."""
    return (not polygon_m.interiors
            and polygon_m.convex_hull.area - polygon_m.area <= 1e-9 * max(polygon_m.area, 1.0))


# --- the rules: one function each -------------------------------------------------------------


def check_vertex_count(vertices_deg: Sequence[tuple[float, float]], *, field: str) -> None:
    """At least three distinct vertices."""
    distinct = {(float(a), float(b)) for a, b in vertices_deg}
    if len(distinct) < MIN_VERTICES:
        raise InvalidArea(
            field,
            f"has {len(distinct)} distinct vertices, a polygon needs at least {MIN_VERTICES}",
            "give at least three different corners",
        )


def check_finite(vertices_deg: Sequence[tuple[float, float]], *, field: str) -> None:
    """Every coordinate is a finite number."""
    for i, (lat, lon) in enumerate(vertices_deg):
        if not (math.isfinite(lat) and math.isfinite(lon)):
            raise InvalidArea(
                field, f"vertex {i} ({lat}, {lon}) is not a finite number",
                "give numbers in degrees",
            )


def check_not_swapped(vertices_deg: Sequence[tuple[float, float]], *, field: str) -> None:
    """Latitudes beyond +-90 while every longitude would be a valid latitude: swapped order."""
    lats = [abs(lat) for lat, _ in vertices_deg]
    lons = [abs(lon) for _, lon in vertices_deg]
    if max(lats) > 90.0 and max(lons) <= 90.0:
        raise InvalidArea(
            field,
            f"latitude {max(lats):g} is beyond 90 degrees; latitude and longitude look swapped",
            f"{_SWAP_HINT}; vertices_deg and --launch are (lat, lon)",
        )


def check_range(vertices_deg: Sequence[tuple[float, float]], *, field: str) -> None:
    """Latitude in [-90, 90], longitude in [-180, 180]."""
    for i, (lat, lon) in enumerate(vertices_deg):
        if not -90.0 <= lat <= 90.0 or not -180.0 <= lon <= 180.0:
            raise InvalidArea(
                field,
                f"vertex {i} (lat {lat:g}, lon {lon:g}) is out of range",
                f"latitude in [-90, 90], longitude in [-180, 180] ({_SWAP_HINT})",
            )


def check_nonzero_area(xy_m: np.ndarray, *, field: str) -> None:
    """The vertices span more than :data:`MIN_AREA_M2` (not all on one line or point)."""
    hull_area = MultiPoint([tuple(p) for p in xy_m]).convex_hull.area
    if hull_area <= MIN_AREA_M2:
        raise InvalidArea(
            field,
            f"encloses {hull_area:.3g} m^2, effectively zero area (vertices on one line?)",
            "give corners that enclose the area",
        )


def check_extent(xy_m: np.ndarray, *, field: str) -> None:
    """Every vertex within :data:`MAX_RADIUS_M` of the frame's centre."""
    radius_m = float(np.max(np.hypot(xy_m[:, 0], xy_m[:, 1])))
    if not math.isfinite(radius_m) or radius_m > MAX_RADIUS_M:
        across = f"{2 * radius_m / 1e3:,.0f} km" if math.isfinite(radius_m) else "half the globe"
        raise InvalidArea(
            field,
            f"spans {across}; the local frame allows at most {2 * MAX_RADIUS_M / 1e3:.0f} km "
            "across (longitudes are taken the short way round, across the antimeridian if so)",
            "split the area into parts at most 150 km across and fly one run each",
        )


def check_simple(xy_m: np.ndarray, *, field: str) -> None:
    """The boundary does not cross or touch itself."""
    if not LinearRing([tuple(p) for p in xy_m]).is_simple:
        raise InvalidArea(
            field,
            "the boundary crosses itself (self-intersecting polygon)",
            "list the corners in order around the area, clockwise or counter-clockwise",
        )


def convex_depth_m(xy_m: np.ndarray) -> float:
    """How far the deepest vertex lies inside the convex hull of all vertices, in metres."""
    hull = MultiPoint([tuple(p) for p in xy_m]).convex_hull
    depths = shapely.distance(shapely.points(xy_m), hull.exterior)
    return float(np.max(depths))


# --- constructors -----------------------------------------------------------------------------


def _drop_closing(vertices: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out: list[tuple[float, float]] = []
    for v in vertices:
        if not out or v != out[-1]:
            out.append(v)
    while len(out) > 1 and out[-1] == out[0]:
        out.pop()
    return out


def is_nearly_convex(xy_m: np.ndarray) -> bool:
    """Convex within :data:`CONVEX_DEPTH_FRACTION` of the bounding-box diagonal."""
    minx, miny = xy_m.min(axis=0)
    maxx, maxy = xy_m.max(axis=0)
    return convex_depth_m(xy_m) <= CONVEX_DEPTH_FRACTION * math.hypot(maxx - minx, maxy - miny)


def area_from_latlon(
    vertices_deg: Sequence[tuple[float, float]],
    *,
    allow_convex_hull: bool = False,
    holes_deg: Sequence[Sequence[tuple[float, float]]] = (),
    no_fly: Sequence[NoFlyZone] = (),
    field: str = "area",
) -> OperatingArea:
    """An operating area from (lat, lon) vertices in order around the polygon (closed or not).

    Longitudes may jump across the antimeridian (179.9 -> -179.9). A polygon convex within
    :data:`CONVEX_DEPTH_FRACTION` (or any, with ``allow_convex_hull``) is replaced by its convex
    hull, as before issue 11; any other simple polygon is kept as it is. ``holes_deg`` (rings of
    (lat, lon)) and ``no_fly`` are subtracted (:func:`with_no_fly`).
    """
    outline = _outline_from_latlon(vertices_deg, allow_convex_hull=allow_convex_hull,
                                   field=field)
    zones = [NoFlyZone(vertices_deg=tuple((float(a), float(b)) for a, b in ring))
             for ring in holes_deg]
    if not zones and not no_fly:
        return outline
    return with_no_fly(outline, [*zones, *no_fly], field=field)


def _outline_from_latlon(
    vertices_deg: Sequence[tuple[float, float]], *, allow_convex_hull: bool, field: str
) -> OperatingArea:
    try:
        verts = _drop_closing([(float(lat), float(lon)) for lat, lon in vertices_deg])
    except (TypeError, ValueError) as exc:
        raise InvalidArea(field, f"cannot read vertices ({exc})", "give (lat, lon) pairs") from exc
    check_vertex_count(verts, field=field)
    check_finite(verts, field=field)
    check_not_swapped(verts, field=field)
    check_range(verts, field=field)
    lats = [v[0] for v in verts]
    lons = [v[1] for v in verts]
    frame = LocalFrame.centred_on(lats, lons)
    x, y = frame.to_local(lats, lons)
    xy = np.column_stack([x, y])
    check_extent(xy, field=field)
    check_nonzero_area(xy, field=field)
    check_simple(xy, field=field)
    if not allow_convex_hull and not is_nearly_convex(xy):
        ordered = list(verts)
        if LinearRing([tuple(p) for p in xy]).is_ccw is False:
            xy, ordered = xy[::-1], ordered[::-1]
        poly = Polygon([tuple(p) for p in xy])
        return OperatingArea(frame=frame, polygon_m=poly, vertices_deg=tuple(ordered))
    hull = orient(MultiPoint([tuple(p) for p in xy]).convex_hull, sign=1.0)
    index = {(float(px), float(py)): i for i, (px, py) in enumerate(xy)}
    hull_xy = list(hull.exterior.coords)[:-1]
    chosen: list[tuple[float, float]] = []
    for px, py in hull_xy:
        i = index.get((float(px), float(py)))
        chosen.append(verts[i] if i is not None else frame.point_to_geodetic(px, py))
    return OperatingArea(frame=frame, polygon_m=hull, vertices_deg=tuple(chosen))


def check_zone(zone: NoFlyZone, *, field: str) -> None:
    """A no-fly zone: at least three finite vertices in range and a buffer >= 0."""
    check_vertex_count(zone.vertices_deg, field=field)
    check_finite(zone.vertices_deg, field=field)
    check_range(zone.vertices_deg, field=field)
    if not math.isfinite(zone.buffer_m) or zone.buffer_m < 0:
        raise InvalidArea(field, f"buffer_m {zone.buffer_m!r} is not a distance >= 0",
                          "give the buffer in metres, 0 or more")


def with_no_fly(area: OperatingArea, zones: Sequence[NoFlyZone], *,
                field: str = "--no-fly") -> OperatingArea:
    """The area with ``zones`` (each grown by its buffer) added to its no-fly zones and
    subtracted from the region to sweep.

    Refused when nothing is left to sweep. Zones that cut the area through leave it in
    several parts (a MultiPolygon), split and swept as one; transits between the parts go
    round the zones.
    """
    if not zones:
        return area
    frame = area.frame
    grown: list[Polygon] = []
    for k, zone in enumerate(zones):
        zfield = f"{field}[{k}]"
        check_zone(zone, field=zfield)
        lats = [v[0] for v in zone.vertices_deg]
        lons = [v[1] for v in zone.vertices_deg]
        x, y = frame.to_local(lats, lons)
        poly = shapely.make_valid(Polygon(list(zip(x, y, strict=True))))
        if poly.area <= MIN_AREA_M2:
            raise InvalidArea(zfield, "encloses no area", "give corners that enclose the zone")
        # The round corners' chords lie inside the circle: grow a little more so they do not.
        grown.append(poly.buffer(zone.buffer_m / math.cos(math.pi / (4 * _BUFFER_QUAD_SEGS)),
                                 quad_segs=_BUFFER_QUAD_SEGS) if zone.buffer_m > 0 else poly)
    zones_m = (*area.no_fly_m, *(orient(g, sign=1.0) for g in _flatten(grown)))
    allowed = area.polygon_m.difference(shapely.union_all(zones_m))
    if allowed.is_empty or allowed.area <= MIN_AREA_M2:
        raise InvalidArea(field, "the no-fly zones cover the whole area", "leave room to sweep")
    parts = [orient(g, sign=1.0) for g in getattr(allowed, "geoms", [allowed])
             if isinstance(g, Polygon) and g.area > MIN_AREA_M2]
    kept: Polygon | MultiPolygon = parts[0] if len(parts) == 1 else MultiPolygon(
        sorted(parts, key=lambda g: -g.area))
    return OperatingArea(frame=frame, polygon_m=kept,
                         vertices_deg=area.vertices_deg, no_fly_m=zones_m,
                         no_fly_deg=(*area.no_fly_deg, *zones))


def _flatten(polys: Sequence[Any]) -> list[Polygon]:
    out: list[Polygon] = []
    for g in polys:
        out.extend([g] if isinstance(g, Polygon) else
                   [p for p in getattr(g, "geoms", []) if isinstance(p, Polygon)])
    return [p for p in out if not p.is_empty]


def no_fly_from_geojson(obj: Mapping[str, Any], *, field: str = "--no-fly") -> list[NoFlyZone]:
    """No-fly zones from GeoJSON: Polygons and MultiPolygons, bare or in Features (optional
    ``buffer_m`` property) or a FeatureCollection. A polygon's own holes are ignored (the zone
    is its outline)."""
    out: list[NoFlyZone] = []

    def ring_deg(ring: Any, where: str) -> tuple[tuple[float, float], ...]:
        if not isinstance(ring, list):
            raise InvalidArea(where, "a ring is not a list of [lon, lat]", _SWAP_HINT)
        pts = []
        for i, pos in enumerate(ring):
            if (not isinstance(pos, list | tuple) or len(pos) < 2
                    or not all(isinstance(c, int | float) and not isinstance(c, bool)
                               for c in pos[:2])):
                raise InvalidArea(where, f"position {i} ({pos!r}) is not [lon, lat]", _SWAP_HINT)
            pts.append((float(pos[1]), float(pos[0])))
        return tuple(_drop_closing(pts))

    def take(geom: Any, buffer_m: float, where: str) -> None:
        if not isinstance(geom, Mapping):
            raise InvalidArea(where, "is not a GeoJSON geometry", "give Polygons")
        kind = geom.get("type")
        coords = geom.get("coordinates")
        if kind == "Polygon" and isinstance(coords, list) and coords:
            out.append(NoFlyZone(vertices_deg=ring_deg(coords[0], where), buffer_m=buffer_m))
        elif kind == "MultiPolygon" and isinstance(coords, list):
            for k, part in enumerate(coords):
                if isinstance(part, list) and part:
                    out.append(NoFlyZone(vertices_deg=ring_deg(part[0], f"{where}[{k}]"),
                                         buffer_m=buffer_m))
        elif kind == "GeometryCollection":
            for k, g in enumerate(geom.get("geometries") or []):
                take(g, buffer_m, f"{where}[{k}]")
        else:
            raise InvalidArea(where, f"GeoJSON type {kind!r} is not a polygon",
                              "give Polygon or MultiPolygon zones")

    def feature(f: Any, where: str) -> None:
        if not isinstance(f, Mapping):
            raise InvalidArea(where, "is not a GeoJSON Feature", "give Features with polygons")
        props = f.get("properties") or {}
        buffer_m = props.get("buffer_m", 0.0) if isinstance(props, Mapping) else 0.0
        if isinstance(buffer_m, bool) or not isinstance(buffer_m, int | float):
            raise InvalidArea(f"{where}.properties.buffer_m", f"{buffer_m!r} is not a number",
                              "give the buffer in metres")
        take(f.get("geometry"), float(buffer_m), where)

    if not isinstance(obj, Mapping):
        raise InvalidArea(field, "is not a GeoJSON object", "give a GeoJSON FeatureCollection")
    if obj.get("type") == "FeatureCollection":
        for k, f in enumerate(obj.get("features") or []):
            feature(f, f"{field} feature {k}")
    elif obj.get("type") == "Feature":
        feature(obj, field)
    else:
        take(obj, 0.0, field)
    if not out:
        raise InvalidArea(field, "holds no polygon", "give at least one no-fly polygon")
    return out


def _join_at_antimeridian(parts: list[Any]) -> list[list[float]] | None:
    """One [lon, lat] ring from a MultiPolygon cut at +-180 deg (RFC 7946 3.1.9), else None.

    The parts must be hole-free rings that all touch the antimeridian, on both sides of it,
    and make one polygon once the western ones are shifted by 360 deg.
    """
    try:
        rings = [[(float(p[0]), float(p[1])) for p in part[0]] for part in parts
                 if isinstance(part, list) and len(part) == 1]
    except (TypeError, ValueError, IndexError):
        return None
    if len(rings) != len(parts) or len(rings) < 2:
        return None
    east = [r for r in rings if any(lon >= 180.0 - 1e-9 for lon, _ in r)]
    west = [r for r in rings if any(lon <= -180.0 + 1e-9 for lon, _ in r)]
    if not east or not west or len(east) + len(west) != len(rings):
        return None
    try:
        polygons = [Polygon(r) for r in east] + [Polygon([(lon + 360.0, lat) for lon, lat in r])
                                                 for r in west]
        joined = shapely.union_all(polygons)
    except (ValueError, shapely.errors.GEOSException):
        return None
    if not isinstance(joined, Polygon):
        return None
    joined = shapely.simplify(joined, 0.0)  # drop the vertices left on the cut
    return [[lon - 360.0 if lon > 180.0 else lon, lat] for lon, lat in joined.exterior.coords]


def _polygon_geometry(obj: Any, field: str) -> Mapping[str, Any]:
    """The one Polygon geometry inside a GeoJSON Polygon, Feature or FeatureCollection."""
    if not isinstance(obj, Mapping):
        raise InvalidArea(field, "is not a GeoJSON object", "give a GeoJSON Polygon or Feature")
    kind = obj.get("type")
    if kind == "FeatureCollection":
        features = obj.get("features")
        if not isinstance(features, list):
            raise InvalidArea(field, "FeatureCollection has no features list", "add the polygon")
        polys = [
            f for f in features
            if isinstance(f, Mapping) and isinstance(f.get("geometry"), Mapping)
            and f["geometry"].get("type") in ("Polygon", "MultiPolygon")
        ]
        if len(polys) != 1:
            raise InvalidArea(
                field,
                f"FeatureCollection holds {len(polys)} polygons, expected exactly one",
                "keep only the operating area's polygon in the file",
            )
        return _polygon_geometry(polys[0]["geometry"], field)
    if kind == "Feature":
        return _polygon_geometry(obj.get("geometry"), field)
    if kind == "MultiPolygon":
        coords = obj.get("coordinates")
        if isinstance(coords, list) and len(coords) == 1:
            return {"type": "Polygon", "coordinates": coords[0]}
        joined = _join_at_antimeridian(coords) if isinstance(coords, list) else None
        if joined is not None:
            return {"type": "Polygon", "coordinates": [joined]}
        n = len(coords) if isinstance(coords, list) else 0
        raise InvalidArea(field, f"MultiPolygon with {n} parts", "give one polygon")
    if kind == "Polygon":
        return obj
    raise InvalidArea(field, f"GeoJSON type {kind!r} is not a polygon", "give a Polygon")


def area_from_geojson(
    obj: Mapping[str, Any], *, allow_convex_hull: bool = False, field: str = "area"
) -> OperatingArea:
    """An operating area from a GeoJSON Polygon, a Feature, or a FeatureCollection with one.

    Positions are [lon, lat] (RFC 7946), an optional altitude is ignored.
    """
    geom = _polygon_geometry(obj, field)
    rings = geom.get("coordinates")
    if not isinstance(rings, list) or not rings or not isinstance(rings[0], list):
        raise InvalidArea(field, "polygon has no coordinates", "give [[[lon, lat], ...]]")
    rings_deg: list[list[tuple[float, float]]] = []
    for k, ring in enumerate(rings):
        if not isinstance(ring, list):
            raise InvalidArea(field, f"ring {k} is not a list of positions", _SWAP_HINT)
        vertices: list[tuple[float, float]] = []
        for i, pos in enumerate(ring):
            if (
                not isinstance(pos, list | tuple) or len(pos) < 2
                or not all(isinstance(c, int | float) and not isinstance(c, bool)
                           for c in pos[:2])
            ):
                raise InvalidArea(field, f"position {i} ({pos!r}) is not [lon, lat]", _SWAP_HINT)
            vertices.append((float(pos[1]), float(pos[0])))
        rings_deg.append(vertices)
    # Interior rings are places the drones must never enter (DESIGN: no-fly zones).
    return area_from_latlon(rings_deg[0], allow_convex_hull=allow_convex_hull,
                            holes_deg=rings_deg[1:], field=field)


def haversine_m(a_deg: tuple[float, float], b_deg: tuple[float, float]) -> float:
    """Great-circle distance between two (lat, lon) points, metres."""
    lat1, lon1, lat2, lon2 = map(math.radians, (*a_deg, *b_deg))
    h = (math.sin((lat2 - lat1) / 2) ** 2
         + math.cos(lat1) * math.cos(lat2) * math.sin((lon2 - lon1) / 2) ** 2)
    return 2 * EARTH_RADIUS_M * math.asin(min(1.0, math.sqrt(h)))


def swapped_distance_m(area: OperatingArea, point_deg: tuple[float, float]) -> float | None:
    """How far ``point_deg`` lies from the area's nearest vertex with lat and lon swapped.

    None when the swap gives no valid area (a longitude beyond +-90 cannot be a latitude).
    """
    if any(abs(lon) > 90.0 for _, lon in area.vertices_deg):
        return None
    return min(haversine_m(point_deg, (lon, lat)) for lat, lon in area.vertices_deg)


def rectangle_area(
    centre_deg: tuple[float, float], width_m: float, height_m: float, *, field: str = "area"
) -> OperatingArea:
    """A width_m (east-west) by height_m (north-south) rectangle centred on (lat, lon)."""
    lat, lon = centre_deg
    check_finite([(lat, lon)], field=f"{field}.centre_deg")
    check_range([(lat, lon)], field=f"{field}.centre_deg")
    for key, value in (("width_m", width_m), ("height_m", height_m)):
        if not math.isfinite(value) or value <= 0:
            raise InvalidArea(f"{field}.{key}", f"must be > 0, got {value!r}", "give metres > 0")
    frame = LocalFrame(lat0_deg=float(lat), lon0_deg=float(lon))
    poly = orient(box(-width_m / 2, -height_m / 2, width_m / 2, height_m / 2), sign=1.0)
    xy = np.asarray(poly.exterior.coords)[:-1]
    check_extent(xy, field=field)
    lats, lons = frame.to_geodetic(xy[:, 0], xy[:, 1])
    vertices = tuple((float(a), float(b)) for a, b in zip(lats, lons, strict=True))
    return OperatingArea(frame=frame, polygon_m=poly, vertices_deg=vertices)


def area_from_config(cfg: AreaConfig, geojson: Mapping[str, Any] | None = None) -> OperatingArea:
    """The area a config describes: parsed GeoJSON of ``area.file``, vertices, or a rectangle.

    With nothing given, the seed's Table 2 square (``width_m`` x ``height_m``, 10 km by default)
    centred on :data:`DEFAULT_CENTRE_DEG`.
    """
    if geojson is not None:
        return area_from_geojson(
            geojson, allow_convex_hull=cfg.allow_convex_hull, field="area.file"
        )
    if cfg.file is not None:
        raise InvalidArea(
            "area.file", f"{cfg.file} was not loaded", "read the file and pass its GeoJSON"
        )
    if cfg.vertices_deg is not None:
        return area_from_latlon(
            cfg.vertices_deg, allow_convex_hull=cfg.allow_convex_hull, field="area.vertices_deg"
        )
    centre = cfg.centre_deg if cfg.centre_deg is not None else DEFAULT_CENTRE_DEG
    return rectangle_area(centre, cfg.width_m, cfg.height_m, field="area")
