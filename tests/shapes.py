"""Canonical test shapes shared by every test: add here, do not fork.

Polygons in metres (a local frame) are shapely Polygons, counter-clockwise. Areas in degrees
are GeoJSON dictionaries ([lon, lat] order) or (lat, lon) vertex tuples. The hypothesis
strategies draw random convex polygons and proportions for the geometry property tests.

    from tests.shapes import SQUARE_10KM_M, TABLE2_GEOJSON, convex_polygons
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from hypothesis import strategies as st
from shapely.geometry import MultiPoint, Polygon, box
from shapely.geometry.polygon import orient

# --- in metres ---------------------------------------------------------------------------------

SQUARE_10KM_M = orient(box(-5000.0, -5000.0, 5000.0, 5000.0))  # seed Table 2
RECT_8X3KM_M = orient(box(-4000.0, -1500.0, 4000.0, 1500.0))
TRIANGLE_M = Polygon([(0.0, 0.0), (6000.0, 0.0), (1500.0, 4000.0)])
# Like the seed's Fig. 5 examples: a pentagon and a 12-gon.
PENTAGON_M = Polygon([(0.0, 0.0), (5000.0, -800.0), (7000.0, 3000.0), (3500.0, 6000.0),
                      (-500.0, 3500.0)])
DODECAGON_M = Polygon([(4000.0 * math.cos(2 * math.pi * k / 12 + 0.1),
                        2500.0 * math.sin(2 * math.pi * k / 12 + 0.1)) for k in range(12)])
# 6 km long, 400 m wide, lanes along 30 deg: narrower than 2 R_d for R_d = 500 m.
SLIVER_M = Polygon([(0.0, 0.0), (6000 * math.cos(math.pi / 6), 6000 * math.sin(math.pi / 6)),
                    (6000 * math.cos(math.pi / 6) - 400 * math.sin(math.pi / 6),
                     6000 * math.sin(math.pi / 6) + 400 * math.cos(math.pi / 6)),
                    (-400 * math.sin(math.pi / 6), 400 * math.cos(math.pi / 6))])
SHAPES_M = {"square": SQUARE_10KM_M, "rect": RECT_8X3KM_M, "triangle": TRIANGLE_M,
            "pentagon": PENTAGON_M, "dodecagon": DODECAGON_M, "sliver": SLIVER_M}

# --- in degrees --------------------------------------------------------------------------------

TABLE2_CENTRE_DEG = (-33.75, 150.70)  # (lat, lon), as in configs/table2-*.toml


def geojson_polygon(vertices_latlon: list[tuple[float, float]], *, holes: list[Any] | None = None,
                    closed: bool = True) -> dict[str, Any]:
    """A GeoJSON Polygon from (lat, lon) vertices (written as [lon, lat])."""
    ring = [[lon, lat] for lat, lon in vertices_latlon]
    if closed:
        ring.append(ring[0])
    return {"type": "Polygon", "coordinates": [ring, *(holes or [])]}


def feature_collection(*geometries: dict[str, Any]) -> dict[str, Any]:
    return {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {}, "geometry": g} for g in geometries]}


# Roughly a 10 km square west of Sydney (0.09 deg lat ~ 10 km; 0.108 deg lon ~ 10 km there).
TABLE2_LATLON = [(-33.795, 150.646), (-33.795, 150.754), (-33.705, 150.754), (-33.705, 150.646)]
TABLE2_GEOJSON = geojson_polygon(TABLE2_LATLON)
# Fiji, across the antimeridian: longitudes jump from 179.95 to -179.95.
ANTIMERIDIAN_LATLON = [(-17.05, 179.95), (-17.05, -179.95), (-16.95, -179.95), (-16.95, 179.95)]
ANTIMERIDIAN_GEOJSON = geojson_polygon(ANTIMERIDIAN_LATLON)
# An L shape: not convex.
L_SHAPE_LATLON = [(0.0, 0.0), (0.0, 0.02), (0.01, 0.02), (0.01, 0.01), (0.02, 0.01), (0.02, 0.0)]
BOWTIE_LATLON = [(0.0, 0.0), (0.01, 0.01), (0.0, 0.01), (0.01, 0.0)]

# --- hypothesis strategies ---------------------------------------------------------------------


@st.composite
def convex_polygons(draw: st.DrawFn, *, min_size_m: float = 1000.0,
                    max_size_m: float = 20000.0, max_points: int = 40) -> Polygon:
    """A random convex polygon: the hull of random points in a rotated, squashed disk."""
    n = draw(st.integers(min_value=3, max_value=max_points))
    seed = draw(st.integers(min_value=0, max_value=2**32 - 1))
    size = draw(st.floats(min_value=min_size_m, max_value=max_size_m))
    aspect = draw(st.floats(min_value=0.05, max_value=1.0))
    angle = draw(st.floats(min_value=0.0, max_value=math.pi))
    cx = draw(st.floats(min_value=-5000.0, max_value=5000.0))
    cy = draw(st.floats(min_value=-5000.0, max_value=5000.0))
    rng = np.random.default_rng(seed)
    r = np.sqrt(rng.uniform(0.0, 1.0, n))
    t = rng.uniform(0.0, 2 * math.pi, n)
    x = 0.5 * size * r * np.cos(t)
    y = 0.5 * size * aspect * r * np.sin(t)
    c, s = math.cos(angle), math.sin(angle)
    pts = np.column_stack([cx + x * c - y * s, cy + x * s + y * c])
    hull = MultiPoint([tuple(p) for p in pts]).convex_hull
    if not isinstance(hull, Polygon) or hull.area < 1e-3 * size * size * aspect:
        # Degenerate draw (points nearly collinear): fall back to a triangle of the same size.
        hull = Polygon([(cx, cy), (cx + size * c, cy + size * s),
                        (cx - 0.3 * size * aspect * s, cy + 0.3 * size * aspect * c)])
    return orient(hull)


@st.composite
def areas_with_holes(draw: st.DrawFn, *, max_points: int = 30, max_holes: int = 3
                     ) -> tuple[Polygon, list[Polygon]]:
    """A random simple star-shaped polygon (radius 1.5-5 km at random angles, so non-convex)
    and up to ``max_holes`` regular-polygon holes inside it, apart from each other."""
    n = draw(st.integers(min_value=5, max_value=max_points))
    seed = draw(st.integers(min_value=0, max_value=2**32 - 1))
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0.0, 2 * math.pi, n))
    r = rng.uniform(1500.0, 5000.0, n)
    outline = orient(Polygon(np.column_stack([r * np.cos(t), r * np.sin(t)])))
    if not outline.is_valid:  # repeated angles: a regular polygon instead
        outline = regular_polygon((0.0, 0.0), 4000.0, n)
    holes: list[Polygon] = []
    inner = outline.buffer(-100.0)
    for _ in range(draw(st.integers(min_value=0, max_value=max_holes))):
        hole = regular_polygon((float(rng.uniform(-3000, 3000)), float(rng.uniform(-3000, 3000))),
                               float(rng.uniform(100.0, 600.0)), int(rng.integers(3, 9)),
                               float(rng.uniform(0.0, 6.0)))
        if inner.contains(hole) and all(hole.distance(h) > 100.0 for h in holes):
            holes.append(hole)
    return outline, holes


@st.composite
def proportion_lists(draw: st.DrawFn, n: int) -> tuple[float, ...]:
    """n positive shares summing to 1 (largest / smallest at most 20)."""
    weights = draw(st.lists(st.floats(min_value=0.05, max_value=1.0), min_size=n, max_size=n))
    total = math.fsum(weights)
    return tuple(w / total for w in weights)


# --- coverage checks ---------------------------------------------------------------------------


def sample_points(polygon: Polygon, *, n_interior: int = 400, n_boundary: int = 400,
                  seed: int = 0) -> np.ndarray:
    """Vertices, evenly spaced boundary points and random interior points of a polygon."""
    import shapely

    rng = np.random.default_rng(seed)
    ring = polygon.exterior
    verts = np.asarray(ring.coords)[:-1]
    along = np.linspace(0.0, ring.length, n_boundary, endpoint=False)
    boundary = shapely.get_coordinates(shapely.line_interpolate_point(ring, along))
    minx, miny, maxx, maxy = polygon.bounds
    cand = np.column_stack([rng.uniform(minx, maxx, 4 * n_interior),
                            rng.uniform(miny, maxy, 4 * n_interior)])
    inside = cand[shapely.contains_xy(polygon, cand[:, 0], cand[:, 1])][:n_interior]
    return np.vstack([verts, boundary, inside])


def distance_to_paths(points: np.ndarray, paths: list[Any]) -> np.ndarray:
    """Each point's distance to the nearest of several polylines (a 1-point path is a point)."""
    import shapely
    from shapely.geometry import LineString, Point

    best = np.full(len(points), np.inf)
    pts = shapely.points(points)
    for path in paths:
        path = list(path)
        if not path:
            continue
        geom = Point(path[0]) if len(path) == 1 else LineString(path)
        best = np.minimum(best, shapely.distance(pts, geom))
    return best


def ellipse_latlon(n: int, *, centre_deg: tuple[float, float] = TABLE2_CENTRE_DEG,
                   a_m: float = 5000.0, b_m: float = 3500.0, seed: int = 1
                   ) -> list[tuple[float, float]]:
    """n (lat, lon) vertices of an ellipse (semi-axes a_m east, b_m north), random angles."""
    from mission.frame import LocalFrame

    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0.0, 2 * math.pi, n))
    frame = LocalFrame(lat0_deg=centre_deg[0], lon0_deg=centre_deg[1])
    lat, lon = frame.to_geodetic(a_m * np.cos(t), b_m * np.sin(t))
    return list(zip(lat.tolist(), lon.tolist(), strict=True))



# --- non-convex areas, holes and no-fly zones (issue 11), in metres ------------------------------


def _comb(teeth: int, *, tooth_m: float, gap_m: float, base_m: float, length_m: float) -> Polygon:
    """A base ``base_m`` tall with ``teeth`` teeth ``tooth_m`` wide and ``length_m`` long."""
    top = base_m + length_m
    pts = [(0.0, 0.0), (teeth * tooth_m + (teeth - 1) * gap_m, 0.0)]
    for k in range(teeth - 1, -1, -1):
        x0 = k * (tooth_m + gap_m)
        pts += [(x0 + tooth_m, top), (x0, top)]
        if k > 0:
            pts += [(x0, base_m), (x0 - gap_m, base_m)]
    return orient(Polygon(pts))


def _star(points: int, r_out_m: float, r_in_m: float) -> Polygon:
    return Polygon([((r_out_m if k % 2 == 0 else r_in_m) * math.cos(math.pi * k / points + 0.3),
                     (r_out_m if k % 2 == 0 else r_in_m) * math.sin(math.pi * k / points + 0.3))
                    for k in range(2 * points)])


def regular_polygon(centre_m: tuple[float, float], radius_m: float, n: int,
                    phase_rad: float = 0.0) -> Polygon:
    cx, cy = centre_m
    return Polygon([(cx + radius_m * math.cos(2 * math.pi * k / n + phase_rad),
                     cy + radius_m * math.sin(2 * math.pi * k / n + phase_rad)) for k in range(n)])


L_SHAPE_M = Polygon([(0, 0), (6000, 0), (6000, 3000), (3000, 3000), (3000, 6000), (0, 6000)])
U_SHAPE_M = Polygon([(0, 0), (6000, 0), (6000, 5000), (4000, 5000), (4000, 1500), (2000, 1500),
                     (2000, 5000), (0, 5000)])
COMB_M = _comb(4, tooth_m=1000.0, gap_m=4000.0 / 3, base_m=1500.0, length_m=4000.0)
STAR_M = _star(5, 5000.0, 2000.0)
SQUARE_8KM_M = orient(box(-4000.0, -4000.0, 4000.0, 4000.0))
HOLES_M = [regular_polygon((-1500.0, 1200.0), 700.0, 6, 0.2),
           Polygon([(1000, -2500), (2600, -2200), (1800, -1000)]),
           orient(box(500.0, 1500.0, 2500.0, 2200.0))]
# Non-convex shapes and their holes, by name: (outline, holes).
NON_CONVEX_M: dict[str, tuple[Polygon, list[Polygon]]] = {
    "L": (L_SHAPE_M, []), "U": (U_SHAPE_M, []), "comb": (COMB_M, []), "star": (STAR_M, []),
    "1 hole": (SQUARE_8KM_M, HOLES_M[:1]), "2 holes": (SQUARE_8KM_M, HOLES_M[:2]),
    "3 holes": (SQUARE_8KM_M, HOLES_M), "L with a hole": (L_SHAPE_M, [
        regular_polygon((1500.0, 1500.0), 600.0, 8)]),
}


def latlon_ring(polygon_m: Polygon, centre_deg: tuple[float, float] = TABLE2_CENTRE_DEG
                ) -> list[tuple[float, float]]:
    """A metre polygon's exterior as (lat, lon), laid out around ``centre_deg`` (not closed)."""
    from mission.frame import LocalFrame

    frame = LocalFrame(lat0_deg=centre_deg[0], lon0_deg=centre_deg[1])
    xy = np.asarray(polygon_m.exterior.coords)[:-1]
    lat, lon = frame.to_geodetic(xy[:, 0], xy[:, 1])
    return list(zip(lat.tolist(), lon.tolist(), strict=True))


def metric_area(polygon_m: Polygon, lat0_deg: float = -33.75, lon0_deg: float = 150.70):
    """An OperatingArea of a polygon in the local metres of a frame at (lat0, lon0)."""
    from mission.area import OperatingArea
    from mission.frame import LocalFrame

    frame = LocalFrame(lat0_deg=lat0_deg, lon0_deg=lon0_deg)
    lat, lon = frame.to_geodetic(*np.asarray(polygon_m.exterior.coords)[:-1].T)
    return OperatingArea(frame=frame, polygon_m=polygon_m,
                         vertices_deg=tuple(zip(lat.tolist(), lon.tolist(), strict=True)))
