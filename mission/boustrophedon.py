"""The sweep of a non-convex sub-area, with holes and no-fly zones (issue 11).

The seed's zigzag (Fig. 4, :mod:`mission.zigzag`) needs a convex sub-area. Here the area may be
any polygon with holes, in several parts, and no path may enter a no-fly zone. The path is built
in four steps, each keeping every point of the sub-area within R_d of the path:

1. :func:`band_lanes`: lanes at the heights :func:`mission.zigzag.lane_offsets` gives (first
   and last R_d inside, at most 2 R_d apart). Each lane owns the band of heights halfway to its
   neighbours; the band cuts the area into connected pieces (the cells of a boustrophedon
   decomposition, Choset 2000, one per piece of chord), and each piece gets one lane segment
   reaching far enough that the R_d disk swept along it covers the whole piece: the end is
   max over the piece's vertices q of u_q - sqrt(R_d^2 - (v_q - v_lane)^2) (a convex function
   of the position, so its maximum over any polygon is at a vertex; the start likewise).
2. The segments are clipped to the free space (outside every zone by the margin of
   :mod:`mission.nofly`). What the clipped parts covered lies within R_d of a zone's margin
   outline (a point within R_d of a point inside the outline is within R_d of the outline).
3. :func:`_contours`: so the outline is flown where coverage was lost, pieces of each zone's
   margin outline near the uncovered remainder join the segments; a last remainder (rounding) is
   visited point by point.
4. :func:`_order`: the pieces are chained greedily, nearest entry first from the start, each
   connection the shortest path around the zones (:meth:`mission.nofly.NoFly.path`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import shapely
from shapely.geometry import LineString, MultiPolygon, Point, Polygon, box
from shapely.geometry.base import BaseGeometry
from shapely.ops import linemerge

from mission.decomposition import from_uv, rotate_to_uv
from mission.nofly import NoFly

Vec = tuple[float, float]
COVERAGE_TOLERANCE_M = 0.5
"""Uncovered slivers thinner than twice this are rounding of the disks' polygons, not gaps."""
_DISK_QUAD_SEGS = 32
_MAX_PATCH_ROUNDS = 3
_SAME_POINT_M = 0.1  # consecutive waypoints nearer than this are one


def _lane_heights(v0: float, v1: float, spacing_m: float, inset_m: float) -> list[float]:
    width = v1 - v0
    if width <= 2.0 * inset_m + 1e-9:
        return [0.5 * (v0 + v1)]
    n = math.ceil((width - 2.0 * inset_m) / spacing_m - 1e-9) + 1
    return [float(v) for v in np.linspace(v0 + inset_m, v1 - inset_m, n)]


def _piece_vertices(piece: Polygon) -> np.ndarray:
    rings = [np.asarray(piece.exterior.coords)] + [np.asarray(r.coords) for r in piece.interiors]
    return np.concatenate(rings)


def _band_segments(uv: BaseGeometry, heights: Sequence[float], radius_m: float
                   ) -> list[tuple[float, float, float]]:
    """(u_start, u_end, v) of one segment per connected piece of each lane's band."""
    u0, v0, u1, v1 = uv.bounds
    bounds = [v0 - 1.0, *[0.5 * (a + b) for a, b in zip(heights, heights[1:], strict=False)],
              v1 + 1.0]
    out: list[tuple[float, float, float]] = []
    for k, v_lane in enumerate(heights):
        band = uv.intersection(box(u0 - 1.0, bounds[k], u1 + 1.0, bounds[k + 1]))
        pieces = [g for g in getattr(band, "geoms", [band])
                  if isinstance(g, Polygon) and g.area > 0]
        row = []
        for piece in pieces:
            q = _piece_vertices(piece)
            reach = np.sqrt(np.maximum(radius_m**2 - (q[:, 1] - v_lane) ** 2, 0.0))
            u_end = float(np.max(q[:, 0] - reach))
            u_start = float(np.min(q[:, 0] + reach))
            if u_start > u_end:  # a short piece: one point covers it
                u_start = u_end = 0.5 * (u_start + u_end)
            row.append((u_start, u_end, v_lane))
        out.extend(sorted(row))
    return out


def band_lanes(region_m: Polygon | MultiPolygon, direction_rad: float, spacing_m: float,
               inset_m: float, radius_m: float) -> list[tuple[Vec, Vec]]:
    """Step 1: one lane segment per connected piece of each lane's band, in the x/y frame,
    lowest band first, each along +u."""
    if not spacing_m > 0 or not inset_m >= 0:
        raise ValueError(f"spacing_m must be > 0 and inset_m >= 0, got {spacing_m}, {inset_m}")
    uv = rotate_to_uv(region_m, direction_rad)
    shapely.prepare(uv)
    _, v0, _, v1 = uv.bounds
    out: list[tuple[Vec, Vec]] = []
    for u_start, u_end, v_lane in _band_segments(uv, _lane_heights(v0, v1, spacing_m, inset_m),
                                                 radius_m):
        xy = from_uv(np.array([u_start, u_end]), np.array([v_lane, v_lane]), direction_rad)
        out.append(((float(xy[0, 0]), float(xy[0, 1])), (float(xy[1, 0]), float(xy[1, 1]))))
    return out


def _lines(geom: BaseGeometry) -> list[list[Vec]]:
    """The polylines (and single points) of a clipped geometry, as point lists."""
    if geom.is_empty:
        return []
    if isinstance(geom, LineString):
        return [[(float(x), float(y)) for x, y in geom.coords]]
    if isinstance(geom, Point):
        return [[(float(geom.x), float(geom.y))]]
    out: list[list[Vec]] = []
    for g in getattr(geom, "geoms", []):
        out.extend(_lines(g))
    return out


def _clip(segments: Sequence[Sequence[Vec]], nofly: NoFly) -> list[list[Vec]]:
    """Step 2: the parts of each polyline outside every zone's margin."""
    if not nofly.zones_m:
        return [list(s) for s in segments]
    out: list[list[Vec]] = []
    for seg in segments:
        line = len(seg) > 1 and seg[0] != seg[-1]
        geom: BaseGeometry = LineString(seg) if line else Point(seg[0])
        if not nofly.keep_out_m.intersects(geom):
            out.append(list(seg))
            continue
        out.extend(_lines(geom.difference(nofly.keep_out_m)))
    return out


def uncovered(region_m: BaseGeometry, pieces: Sequence[Sequence[Vec]],
              radius_m: float) -> BaseGeometry:
    """The part of the region farther than R_d from every piece (slivers under
    :data:`COVERAGE_TOLERANCE_M` dropped)."""
    geoms = [LineString(p) if len(p) > 1 else Point(p[0]) for p in pieces if p]
    if not geoms:
        return region_m
    disks = shapely.union_all(shapely.buffer(geoms, radius_m, quad_segs=_DISK_QUAD_SEGS))
    rest = region_m.difference(disks)
    if rest.is_empty:
        return rest
    return rest.buffer(-COVERAGE_TOLERANCE_M).buffer(COVERAGE_TOLERANCE_M)


def _contours(rest: BaseGeometry, nofly: NoFly, radius_m: float) -> list[list[Vec]]:
    """Step 3: the pieces of the zones' margin outline within R_d of what is left uncovered."""
    outline = nofly.keep_out_m.boundary
    near = outline.intersection(rest.buffer(radius_m, quad_segs=8))
    merged = linemerge(near) if not isinstance(near, LineString) and not near.is_empty else near
    return [p for p in _lines(merged) if len(p) > 1]


def _order(pieces: list[list[Vec]], start_m: Vec, nofly: NoFly) -> list[Vec]:
    """Step 4: chain the pieces, nearest entry first, each connection around the zones."""
    path: list[Vec] = []
    here = start_m
    left = list(range(len(pieces)))
    while left:
        best = None
        for k in left:
            p = pieces[k]
            closed = len(p) > 2 and math.dist(p[0], p[-1]) < 1e-6
            if closed:  # a ring: enter at its nearest vertex, fly round back to it
                d = [math.dist(here, q) for q in p[:-1]]
                i = int(np.argmin(d))
                cand = (d[i], k, p[i:-1] + p[:i + 1])
            else:
                d0, d1 = math.dist(here, p[0]), math.dist(here, p[-1])
                cand = (d0, k, p) if d0 <= d1 else (d1, k, p[::-1])
            if best is None or cand[0] < best[0]:
                best = cand
        assert best is not None
        _, k, piece = best
        left.remove(k)
        if path:
            path.extend(nofly.path(path[-1], piece[0]))
        for q in piece:
            if not path or math.dist(q, path[-1]) > _SAME_POINT_M:
                path.append(q)
        here = path[-1]
    return path


def sweep_path(region_m: Polygon | MultiPolygon, direction_rad: float, spacing_m: float,
               inset_m: float, *, nofly: NoFly, start_near_m: Vec | None = None,
               coverage_radius_m: float | None = None) -> tuple[tuple[Vec, ...], int]:
    """The sweep of any sub-area: waypoints from the entry nearest ``start_near_m``, and the
    number of lane pieces (the zigzag's lanes)."""
    radius = inset_m if coverage_radius_m is None else coverage_radius_m
    lanes = band_lanes(region_m, direction_rad, spacing_m, inset_m, radius)
    pieces = _clip([list(seg) for seg in lanes], nofly)
    n_lanes = len(pieces)
    rest = uncovered(region_m, pieces, radius)
    if not rest.is_empty and nofly.zones_m:
        pieces += _contours(rest, nofly, radius)
        rest = uncovered(region_m, pieces, radius)
    for _ in range(_MAX_PATCH_ROUNDS):
        if rest.is_empty:
            break
        parts = getattr(rest, "geoms", [rest])
        for part in parts:
            c = part.representative_point()
            pieces.append([nofly.nearest_allowed((float(c.x), float(c.y)))])
        rest = uncovered(region_m, pieces, radius)
    start = start_near_m if start_near_m is not None else pieces[0][0]
    return tuple(_order(pieces, start, nofly)), n_lanes
