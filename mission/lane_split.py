"""Split one zigzag of the whole area between the drones, by length (issue 10, items 3-4).

The seed's decomposition (section 3.1) cuts the area into strips of area p_i A and lays whole
lanes in each: a strip 1.3 lanes wide takes 2 lanes, so its sweep is ~1.5 times the area's
share (the 300 generated fields of ``benchmarks/bench_search_fields.py``: the longest drone's
transit and sweep 1.86 T_lb at the median). Here the lanes of the whole area are laid once
(:func:`mission.zigzag.lanes`, ceil(W / 2 R_d) of them) and their zigzag is cut into pieces of
length p_i L, so a cut may fall inside a lane. Every drone flies its piece the zigzag's way:
it starts where the piece before ends and ends where the next one starts, so no two drones
start or finish at one point (flown from its end nearer the launch, two pieces would start
at their common cut at once, from the one launch point).

Every point of the area is within R_d of the whole zigzag, so of one piece; a drone's sub-area
is what its piece covers: the points of the area within R_d of it (:func:`piece_regions`).
Proportions are then shares of the sweep's length, not of the area, and a sub-area is not
convex; the takeover and the balance treat it as a boustrophedon plan does (its remainder is
what the flown part left uncovered).

Pure: no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import shapely
from shapely.geometry import LineString, MultiPolygon, Polygon
from shapely.geometry import Point as ShapelyPoint
from shapely.geometry.base import BaseGeometry

from mission.zigzag import Point, lanes, zigzag_options

# Two cut points closer than this along the path are one (a share too small to fly).
_MIN_PIECE_M = 1e-6
_QUAD_SEGS = 32
_GRID_M = 1e-3


def zigzags(polygon_m: Polygon, direction_rad: float, spacing_m: float,
            coverage_radius_m: float) -> list[tuple[Point, ...]]:
    """The area's zigzag from each of its four corners (lowest or highest lane, either end)."""
    lane_list = lanes(polygon_m, direction_rad, spacing_m, coverage_radius_m,
                      coverage_radius_m=coverage_radius_m)
    return [tuple(p) for p in zigzag_options(lane_list)]


def cut_by_length(path_m: Sequence[Point], shares: Sequence[float]) -> list[tuple[Point, ...]]:
    """``path_m`` cut into consecutive pieces of length share_k L (shares sum to 1), each with
    the path's vertices between its cut points; a piece of no length is its one point."""
    pts = np.asarray(path_m, dtype=float).reshape(-1, 2)
    along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    total = float(along[-1])
    bounds = np.concatenate([[0.0], np.cumsum(shares)]) * total
    bounds[-1] = total

    def at(s: float) -> Point:
        i = min(int(np.searchsorted(along, s, side="right")) - 1, len(pts) - 2)
        if i < 0:
            return float(pts[0, 0]), float(pts[0, 1])
        seg = along[i + 1] - along[i]
        t = 0.0 if seg <= 0.0 else min(max((s - along[i]) / seg, 0.0), 1.0)
        q = pts[i] + t * (pts[i + 1] - pts[i])
        return float(q[0]), float(q[1])

    out: list[tuple[Point, ...]] = []
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        if len(pts) < 2 or b - a <= _MIN_PIECE_M:
            out.append((at(a),))
            continue
        inner = [(float(x), float(y)) for x, y in pts[(along > a + _MIN_PIECE_M)
                                                       & (along < b - _MIN_PIECE_M)]]
        out.append((at(a), *inner, at(b)))
    return out


def piece_regions(pieces_m: Sequence[Sequence[Point]], area_m: BaseGeometry,
                  coverage_radius_m: float) -> list[BaseGeometry]:
    """Each piece's sub-area: the points of ``area_m`` within R_d of it, the buffer ending
    square across its ends, so two pieces cut inside a lane meet on the line across it.

    What square ends leave to no piece (the disk beyond the zigzag's own ends, the quarter
    disk beyond a cut at a lane's end) goes to the pieces whose R_d reaches it, first to the
    one whose end is nearest. The buffers' arcs are polygons drawn round the circle of
    radius R_d, not inside it, so no sliver is left out (at most ~0.03 % of R_d beyond it).
    Every overlay snaps to a 1 mm grid: unsnapped, GEOS's union of a region and a part along
    its edge returned the region alone (0.1 km^2 of an area in no sub-area).
    """
    radius = coverage_radius_m / math.cos(math.pi / (4 * _QUAD_SEGS))
    shapes = [LineString(p) if len(p) > 1 else ShapelyPoint(p[0]) for p in pieces_m]
    rounds = [g.buffer(radius, quad_segs=_QUAD_SEGS) for g in shapes]
    regions = [_areal(shapely.intersection(
        g.buffer(radius, quad_segs=_QUAD_SEGS, cap_style="flat") if isinstance(g, LineString)
        else r, area_m, grid_size=_GRID_M)) for g, r in zip(shapes, rounds, strict=True)]
    left = shapely.difference(area_m, shapely.union_all(regions, grid_size=_GRID_M),
                              grid_size=_GRID_M)
    if left.area <= 0.0:
        return regions
    ends = [(ShapelyPoint(p[0]), ShapelyPoint(p[-1])) for p in pieces_m]
    added: list[list[BaseGeometry]] = [[] for _ in pieces_m]
    for part in shapely.get_parts(_areal(left)):
        c = part.representative_point()
        for k in sorted(range(len(shapes)), key=lambda i: min(c.distance(e) for e in ends[i])):
            if part.is_empty or part.area <= 0.0:
                break
            mine = _areal(shapely.intersection(part, rounds[k], grid_size=_GRID_M))
            if mine.area > 0.0:
                added[k].append(mine)
                part = _areal(shapely.difference(part, mine, grid_size=_GRID_M))
    return [shapely.union_all([r, *a], grid_size=_GRID_M) if a else r
            for r, a in zip(regions, added, strict=True)]


def _areal(geom: BaseGeometry) -> BaseGeometry:
    """The polygons of an overlay's result (it may hold the lines where two shapes touch)."""
    if isinstance(geom, Polygon | MultiPolygon):
        return geom
    polys = [g for g in shapely.get_parts(geom) if isinstance(g, Polygon) and not g.is_empty]
    return MultiPolygon(polys) if len(polys) > 1 else (polys[0] if polys else Polygon())
