"""The sweep of a non-convex sub-area, with holes and no-fly zones (issue 11).

The seed's zigzag (Fig. 4, :mod:`mission.zigzag`) needs a convex sub-area. Here the area may be
any polygon with holes, in several parts, and no path may enter a no-fly zone. The path is built
in four steps, each keeping every point of the sub-area within R_d of the path:

1. :func:`band_lanes`: the area is cut into cells across the lanes at edges that run along
   them (the sides of a comb's teeth: the trapezoidal cells of a boustrophedon decomposition,
   Choset 2000), merged where one lane grid flies less (:func:`_segments`, a dynamic
   programme over the cuts). Each cell gets lanes as the zigzag does (first and last R_d
   inside, at most 2 R_d apart); each lane owns the band of heights halfway to its
   neighbours, the band cuts the cell into connected pieces, and each piece gets one lane
   segment reaching far enough that the R_d disk swept along it covers the whole piece: the end
   is max over the piece's vertices q of u_q - sqrt(R_d^2 - (v_q - v_lane)^2) (a convex
   function of the position, so its maximum over any polygon is at a vertex; the start
   likewise).
2. The segments are clipped to the free space (outside every zone by the margin of
   :mod:`mission.nofly`). What the clipped parts covered lies within R_d of a zone's margin
   outline (a point within R_d of a point inside the outline is within R_d of the outline).
3. :func:`_contours`: so the outline is flown where coverage was lost, pieces of each zone's
   margin outline near the uncovered remainder join the segments; a last remainder (rounding) is
   visited point by point.
4. :func:`_order`: the pieces are chained greedily, nearest entry first from the start, the
   order then shortened by 2-opt, each connection the shortest path around the zones
   (:meth:`mission.nofly.NoFly.path`).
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
from mission.zigzag import path_length_m

Vec = tuple[float, float]
COVERAGE_TOLERANCE_M = 0.5
"""Uncovered slivers thinner than twice this are rounding of the disks' polygons, not gaps."""
_DISK_QUAD_SEGS = 32
_MAX_PATCH_ROUNDS = 3
_ALONG_LANES_RAD = math.radians(5.0)  # an edge this near the lane direction bounds a cell
_SAME_POINT_M = 0.1
_TWO_OPT_PASSES = 20
_TWO_OPT_WINDOW = 8  # neighbouring lanes are what it reorders; longer runs cost, rarely pay
_SLIVER_M = 0.01
_MAX_CELL_LEVELS = 24  # the DP over cell levels is quadratic in their number
_ROUNDING_M = 1e-3  # consecutive waypoints nearer than this are one


def _lane_heights(v0: float, v1: float, spacing_m: float, inset_m: float) -> list[float]:
    # a millimetre of rounding (degrees and back) is not worth a lane
    width = v1 - v0 - _ROUNDING_M
    if width <= 2.0 * inset_m + 1e-9:
        return [0.5 * (v0 + v1)]
    n = math.ceil((width - 2.0 * inset_m) / spacing_m - 1e-9) + 1
    return [float(v) for v in np.linspace(v0 + inset_m, v1 - inset_m, n)]


def _solid(geom: BaseGeometry) -> list[Polygon]:
    """The polygons of an intersection, without slivers thinner than :data:`_SLIVER_M` (a cut
    along an edge that is level only to rounding leaves one, as long as the edge)."""
    return [g for g in getattr(geom, "geoms", [geom])
            if isinstance(g, Polygon) and g.area > _SLIVER_M * g.length]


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
        pieces = _solid(band)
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


def _cell_levels(uv: BaseGeometry, spacing_m: float) -> list[float]:
    """Heights where the area's chord jumps: edges along the lanes (within
    :data:`_ALONG_LANES_RAD`) at least a lane spacing long, such as the sides of a comb's
    teeth (at most :data:`_MAX_CELL_LEVELS`, the longest)."""
    _, v0, _, v1 = uv.bounds
    found: list[tuple[float, float]] = []
    for part in getattr(uv, "geoms", [uv]):
        for ring in (part.exterior, *part.interiors):
            q = np.asarray(ring.coords)
            d = np.diff(q, axis=0)
            along = (np.abs(d[:, 1]) <= math.tan(_ALONG_LANES_RAD) * np.abs(d[:, 0])) & (
                np.abs(d[:, 0]) >= spacing_m)
            mid = 0.5 * (q[:-1, 1] + q[1:, 1])
            found.extend(zip(np.abs(d[along, 0]).tolist(), mid[along].tolist(), strict=True))
    levels = sorted(v for _, v in sorted(found, reverse=True)[:_MAX_CELL_LEVELS])
    out: list[float] = []
    for v in levels:
        if v - v0 > _ROUNDING_M and v1 - v > _ROUNDING_M and (not out or v - out[-1] > 1.0):
            out.append(float(v))
    return out


def _segments(uv: BaseGeometry, spacing_m: float, inset_m: float,
              radius_m: float) -> list[tuple[float, float, float]]:
    """The lane segments of the cheapest split of the region into cells between
    :func:`_cell_levels` (the trapezoidal cells of a boustrophedon decomposition, Choset
    2000, merged where one lane grid flies less), each cell with its own lane grid; cheapest
    by lane length plus a spacing per lane piece (its turn), by dynamic programming over the
    levels. On a comb one grid puts lanes on the teeth's edges, each flying a tooth's length;
    a cell per tooth and per gap does not."""
    u0, v0, u1, v1 = uv.bounds
    edges = [v0, *_cell_levels(uv, spacing_m), v1]

    def slab(i: int, j: int) -> list[tuple[float, float, float]]:
        if i == 0 and j == len(edges) - 1:
            cell: BaseGeometry = uv
        else:
            parts = _solid(uv.intersection(box(u0 - 1.0, edges[i], u1 + 1.0, edges[j])))
            if not parts:
                return []
            cell = parts[0] if len(parts) == 1 else MultiPolygon(parts)
        _, c0, _, c1 = cell.bounds
        return _band_segments(cell, _lane_heights(c0, c1, spacing_m, inset_m), radius_m)

    def cost(segs: list[tuple[float, float, float]]) -> float:
        return sum(b - a for a, b, _ in segs) + spacing_m * len(segs)

    best: list[tuple[float, list[tuple[float, float, float]]]] = [(0.0, [])]
    for j in range(1, len(edges)):
        options = []
        for i in range(j):
            segs = slab(i, j)
            options.append((best[i][0] + cost(segs), best[i][1] + segs))
        best.append(min(options, key=lambda o: o[0]))
    return best[-1][1]


def band_lanes(region_m: Polygon | MultiPolygon, direction_rad: float, spacing_m: float,
               inset_m: float, radius_m: float) -> list[tuple[Vec, Vec]]:
    """Step 1: one lane segment per connected piece of each lane's band, in the x/y frame,
    lowest band first, each along +u (per cell, when cells fly less: :func:`_segments`)."""
    if not spacing_m > 0 or not inset_m >= 0:
        raise ValueError(f"spacing_m must be > 0 and inset_m >= 0, got {spacing_m}, {inset_m}")
    uv = rotate_to_uv(region_m, direction_rad)
    shapely.prepare(uv)
    out: list[tuple[Vec, Vec]] = []
    for u_start, u_end, v_lane in sorted(_segments(uv, spacing_m, inset_m, radius_m),
                                         key=lambda s: (s[2], s[0])):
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


def _greedy(items: list[list[list[Vec]]], start_m: Vec) -> list[list[Vec]]:
    """The items (each one or more alternative polylines) in nearest-entry-first order, each
    oriented (a ring entered at its nearest vertex, flown round back to it)."""
    out: list[list[Vec]] = []
    here = start_m
    left = list(range(len(items)))
    while left:
        best: tuple[float, int, list[Vec]] | None = None
        for k in left:
            for p in items[k]:
                closed = len(p) > 2 and math.dist(p[0], p[-1]) < 1e-6
                if closed:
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
        out.append(piece)
        here = piece[-1]
    return out


def _two_opt(seq: list[list[Vec]], start_m: Vec, nofly: NoFly) -> list[list[Vec]]:
    """2-opt on the order (Croes 1958): reverse a run of items (each flown backwards) while
    that shortens the connections (round the zones where a straight one is blocked), runs of
    up to :data:`_TWO_OPT_WINDOW` items; the start is fixed, the end free."""
    seq = list(seq)
    n = len(seq)
    memo: dict[tuple[Vec, Vec], float] = {}

    def leg(a: Vec, b: Vec) -> float:
        key = (a, b) if a <= b else (b, a)
        if key not in memo:
            memo[key] = (math.dist(a, b) if nofly.clear(a, b)
                         else path_length_m([a, *nofly.path(a, b), b]))
        return memo[key]

    for _ in range(_TWO_OPT_PASSES):
        better = False
        for i in range(n):
            before = start_m if i == 0 else seq[i - 1][-1]
            for j in range(i, min(n, i + _TWO_OPT_WINDOW)):
                old = leg(before, seq[i][0])
                new = leg(before, seq[j][-1])
                if j + 1 < n:
                    old += leg(seq[j][-1], seq[j + 1][0])
                    new += leg(seq[i][0], seq[j + 1][0])
                if new < old - 1e-6:
                    seq[i:j + 1] = [p[::-1] for p in reversed(seq[i:j + 1])]
                    better = True
        if not better:
            break
    return seq


def _order(items: list[list[list[Vec]]], start_m: Vec, nofly: NoFly) -> list[Vec]:
    """Step 4: chain the items, nearest entry first then improved by :func:`_two_opt`, each
    connection the shortest path round the zones."""
    path: list[Vec] = []
    for piece in _two_opt(_greedy(items, start_m), start_m, nofly):
        for q in piece:
            if path and math.dist(q, path[-1]) <= _SAME_POINT_M:
                continue
            if path:  # between items (and along a contour, which never needs it)
                path.extend(nofly.path(path[-1], q))
            path.append(q)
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
    # Tried: lane pieces chained into columns flown as zigzags; with holes each column ends at
    # the hole and the fleet came back for the other side (+4 to 8 % on the holes cases).
    return tuple(_order([[p] for p in pieces], start, nofly)), n_lanes
