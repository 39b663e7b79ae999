"""Area decomposition of seed section 3.1 (Table 1): minimum-width sweep direction, then slices.

The seed's case is a convex shapely polygon in a local metric frame; a non-convex one or one
with holes (issue 11) takes the general branch of each function (:func:`sweep_cost_m`,
:func:`_cut_levels_general`), a convex one keeps the exact code it always had. A direction
``theta`` (radians, math angle from +x/east, counter-clockwise) defines the rotated frame
``u = x cos(theta) + y sin(theta)`` (along the lanes) and ``v = -x sin(theta) + y cos(theta)``
(along the normal). A convex polygon is monotone in ``v``: its boundary splits into a left and
a right chain, which gives the chord length at every height in O(log n).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import shapely
import shapely.affinity
from shapely.geometry import MultiPolygon, Polygon, box
from shapely.geometry.polygon import orient

from mission.errors import InvalidArea, InvalidFleet

FloatArray = npt.NDArray[np.float64]
_DEDUPE_M = 1e-9
_BISECTION_STEPS = 100
_DISTINCT_RAD = math.radians(1.0)  # candidate lane directions at least this far apart


@dataclass(frozen=True, kw_only=True)
class SweepDirection:
    """Lane direction (radians in [0, pi), math angle from east) and the width across it."""

    direction_rad: float
    min_width_m: float

    @property
    def normal_rad(self) -> float:
        """The direction across the lanes, in which the decomposition orders its cuts."""
        return self.direction_rad + math.pi / 2

    @property
    def bearing_deg(self) -> float:
        """Compass bearing of the lanes (clockwise from north), in [0, 180)."""
        return (90.0 - math.degrees(self.direction_rad)) % 180.0


@dataclass(frozen=True, kw_only=True)
class SubArea:
    """Sub-area S_i of seed eq. 8: ``area_m2`` = p_i * A_P."""

    index: int
    polygon_m: Polygon | MultiPolygon  # several parts where a cut crosses a non-convex area
    proportion: float
    direction: SweepDirection
    area_m2: float


# --- the rotated frame and the monotone chains ------------------------------------------------


def exterior_xy(polygon_m: Polygon) -> FloatArray:
    """Counter-clockwise exterior vertices, not closed."""
    ring = orient(polygon_m, sign=1.0).exterior
    return np.asarray(ring.coords, dtype=float)[:-1]


def to_uv(xy: FloatArray, direction_rad: float) -> tuple[FloatArray, FloatArray]:
    c, s = math.cos(direction_rad), math.sin(direction_rad)
    return xy[:, 0] * c + xy[:, 1] * s, -xy[:, 0] * s + xy[:, 1] * c


def from_uv(u: FloatArray, v: FloatArray, direction_rad: float) -> FloatArray:
    c, s = math.cos(direction_rad), math.sin(direction_rad)
    return np.column_stack([u * c - v * s, u * s + v * c])


@dataclass(frozen=True, kw_only=True)
class Chains:
    """A convex polygon seen across ``direction_rad``: left and right chains, v increasing."""

    direction_rad: float
    left_u: FloatArray
    left_v: FloatArray
    right_u: FloatArray
    right_v: FloatArray

    @property
    def v_min(self) -> float:
        return float(self.right_v[0])

    @property
    def v_max(self) -> float:
        return float(self.right_v[-1])

    def right_at(self, v: npt.ArrayLike) -> FloatArray:
        return np.interp(np.asarray(v, dtype=float), self.right_v, self.right_u)

    def left_at(self, v: npt.ArrayLike) -> FloatArray:
        return np.interp(np.asarray(v, dtype=float), self.left_v, self.left_u)

    def chord_m(self, v: npt.ArrayLike) -> FloatArray:
        """Length of the polygon's chord along the lanes at height v (0 outside)."""
        return np.maximum(self.right_at(v) - self.left_at(v), 0.0)


def chains(polygon_m: Polygon, direction_rad: float) -> Chains:
    """Split a convex polygon into its left and right chains across ``direction_rad``."""
    u, v = to_uv(exterior_xy(polygon_m), direction_rad)
    n = len(u)
    scale = max(float(np.ptp(u)), float(np.ptp(v)), 1.0)
    tol = 1e-12 * scale
    v_lo, v_hi = float(v.min()), float(v.max())
    bottom = np.flatnonzero(v <= v_lo + tol)
    top = np.flatnonzero(v >= v_hi - tol)
    b_right = int(bottom[np.argmax(u[bottom])])
    b_left = int(bottom[np.argmin(u[bottom])])
    t_right = int(top[np.argmax(u[top])])
    t_left = int(top[np.argmin(u[top])])
    # Counter-clockwise: bottom-right -> up the right side -> top-right.
    right = [(b_right + k) % n for k in range((t_right - b_right) % n + 1)]
    # Counter-clockwise: top-left -> down the left side -> bottom-left; reverse to go up.
    left = [(t_left + k) % n for k in range((b_left - t_left) % n + 1)][::-1]
    rv = np.maximum.accumulate(v[right])
    lv = np.maximum.accumulate(v[left])
    rv[0] = lv[0] = v_lo
    rv[-1] = lv[-1] = v_hi
    return Chains(direction_rad=direction_rad, left_u=u[left], left_v=lv, right_u=u[right],
                  right_v=rv)


# --- seed eq. 10: the diameter function and its minimum -----------------------------------------


def width_m(polygon_m: Polygon, normal_rad: float) -> float:
    """The seed's diameter function d(theta) (Fig. 2): the polygon's extent along ``normal_rad``.

    The extent of the projection of the vertices on the unit vector at ``normal_rad``; sweeping
    lanes perpendicular to that normal need about d / (2 R_d) lanes.
    """
    xy = exterior_xy(polygon_m)
    proj = xy[:, 0] * math.cos(normal_rad) + xy[:, 1] * math.sin(normal_rad)
    return float(proj.max() - proj.min())


def is_convex(polygon_m: Polygon | MultiPolygon) -> bool:
    """One part, no holes, no area between it and its convex hull (to rounding)."""
    return _is_convex(polygon_m)


def _is_convex(polygon_m: Polygon | MultiPolygon) -> bool:
    return (isinstance(polygon_m, Polygon) and not polygon_m.interiors
            and polygon_m.convex_hull.area - polygon_m.area <= 1e-9 * max(polygon_m.area, 1.0))


def _all_edges(polygon_m: Polygon | MultiPolygon) -> FloatArray:
    """Every edge vector of every ring (exteriors and holes), (m, 2)."""
    parts = polygon_m.geoms if isinstance(polygon_m, MultiPolygon) else [polygon_m]
    out = []
    for part in parts:
        for ring in (part.exterior, *part.interiors):
            xy = np.asarray(ring.coords, dtype=float)
            out.append(np.diff(xy, axis=0))
    return np.concatenate(out) if out else np.zeros((0, 2))


def sweep_cost_m(polygon_m: Polygon | MultiPolygon,
                 direction_rad: float | FloatArray) -> FloatArray:
    """Half the boundary's total extent across the lanes: sum over all edges of |edge . n| / 2.

    A lane at height v crosses the boundary 2 k(v) times when the area's chord there has k
    pieces, so this is the integral of k(v) dv: the lanes' count of ends times the spacing, the
    turns a sweep in that direction costs. For a convex polygon it is the width d(theta).
    """
    e = _all_edges(polygon_m)
    a = np.atleast_1d(np.asarray(direction_rad, dtype=float))
    n = np.vstack([-np.sin(a), np.cos(a)])  # (2, k)
    return np.asarray(0.5 * np.abs(e @ n).sum(axis=0), dtype=float)


def candidate_directions(polygon_m: Polygon | MultiPolygon, count: int = 3
                         ) -> list[SweepDirection]:
    """Lane directions worth planning for a non-convex area: the ``count`` edge directions
    with the least :func:`sweep_cost_m` (at least :data:`_DISTINCT_RAD` apart), best first,
    then the convex hull's minimum-width direction (seed eq. 10) if it is not among them.

    The cost is piecewise sinusoidal between edge directions and concave on each piece, so its
    minimum is at an edge direction, as for the width of a convex polygon. It counts lane ends,
    not what the split by proportions and the lanes' rounding up cost: the plan is made for
    each candidate and the cheapest kept (:func:`mission.plan.plan_fleet`).
    """
    e = _all_edges(polygon_m)
    lengths = np.hypot(e[:, 0], e[:, 1])
    keep = lengths > 1e-9 * max(float(lengths.max()), 1.0)
    angles = np.unique(np.round(np.arctan2(e[keep, 1], e[keep, 0]) % math.pi, 12))
    costs = np.concatenate([sweep_cost_m(polygon_m, angles[k:k + 256])
                            for k in range(0, len(angles), 256)])
    hull = polygon_m.convex_hull
    chosen: list[float] = []
    for k in np.argsort(costs, kind="stable"):
        a = float(angles[k]) % math.pi
        if all(abs(math.remainder(a - b, math.pi)) >= _DISTINCT_RAD for b in chosen):
            chosen.append(a)
        if len(chosen) == count:
            break
    widest = optimal_sweep_direction(hull).direction_rad
    if all(abs(math.remainder(widest - b, math.pi)) >= _DISTINCT_RAD for b in chosen):
        chosen.append(widest)
    return [SweepDirection(direction_rad=a, min_width_m=width_m(hull, a + math.pi / 2))
            for a in chosen]


def _general_sweep_direction(polygon_m: Polygon | MultiPolygon) -> SweepDirection:
    """The edge direction with the least :func:`sweep_cost_m` (ends of lane pieces)."""
    return candidate_directions(polygon_m, 1)[0]


def optimal_sweep_direction(polygon_m: Polygon | MultiPolygon) -> SweepDirection:
    """theta_opt of seed eq. 10: the lane direction across which the width is smallest.

    A non-convex area or one with holes takes the direction with the fewest lane ends instead
    (:func:`sweep_cost_m`, which is the width for a convex polygon).

    For a convex polygon the minimum width is attained with an edge flush against one of the
    two supporting lines, so only the edge normals are tested (Fig. 2; the paper's [27]). Lanes
    run along that edge.
    """
    if not _is_convex(polygon_m):
        return _general_sweep_direction(polygon_m)
    assert isinstance(polygon_m, Polygon)
    xy = exterior_xy(polygon_m)
    edges = np.roll(xy, -1, axis=0) - xy
    lengths = np.hypot(edges[:, 0], edges[:, 1])
    keep = lengths > 1e-12 * max(float(lengths.max()), 1.0)
    if not keep.any():
        raise InvalidArea("area", "the polygon has no edges", "give a polygon with area")
    angles = np.arctan2(edges[keep, 1], edges[keep, 0])
    best_w = math.inf
    best_angle = 0.0
    chunk = max(1, 2_000_000 // max(len(xy), 1))
    for start in range(0, len(angles), chunk):
        a = angles[start:start + chunk]
        normals = np.vstack([-np.sin(a), np.cos(a)])  # left normals, (2, m)
        proj = xy @ normals  # (n, m)
        widths = proj.max(axis=0) - proj.min(axis=0)
        k = int(np.argmin(widths))
        if widths[k] < best_w - 1e-12 * max(best_w, 1.0) or not math.isfinite(best_w):
            best_w = float(widths[k])
            best_angle = float(a[k])
    direction = best_angle % math.pi
    if direction >= math.pi:  # float rounding of the modulo
        direction = 0.0
    return SweepDirection(direction_rad=direction, min_width_m=best_w)


# --- Table 1 step 3: slices parallel to the sweep direction -----------------------------------


def _cut_levels(ch: Chains, targets_m2: FloatArray) -> FloatArray:
    """Heights v at which the area below equals each target (the 1-D root find of Table 1).

    The chord length is piecewise linear in v between vertex heights, so the area below a line
    is piecewise quadratic and monotone; each root is found exactly by locating its interval
    and solving the quadratic there.
    """
    levels = np.unique(np.concatenate([ch.left_v, ch.right_v]))
    w = ch.chord_m(levels)
    dh = np.diff(levels)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (w[:-1] + w[1:]) * dh)])
    k = np.clip(np.searchsorted(cum, targets_m2, side="right") - 1, 0, len(levels) - 2)
    d = targets_m2 - cum[k]
    slope = (w[k + 1] - w[k]) / np.where(dh[k] > 0, dh[k], 1.0)
    disc = np.sqrt(np.maximum(w[k] ** 2 + 2.0 * slope * d, 0.0))
    denom = w[k] + disc
    t = np.where(denom > 0, 2.0 * d / np.where(denom > 0, denom, 1.0), 0.0)
    return np.clip(levels[k] + np.clip(t, 0.0, dh[k]), ch.v_min, ch.v_max)


def _dedupe(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out: list[tuple[float, float]] = []
    for p in points:
        if not out or math.hypot(p[0] - out[-1][0], p[1] - out[-1][1]) > _DEDUPE_M:
            out.append(p)
    while len(out) > 1 and math.hypot(out[-1][0] - out[0][0], out[-1][1] - out[0][1]) <= _DEDUPE_M:
        out.pop()
    return out


def slab(ch: Chains, v_lo: float, v_hi: float) -> Polygon:
    """The part of the polygon between heights v_lo and v_hi, in the x/y frame (convex)."""
    r_mid = (ch.right_v > v_lo) & (ch.right_v < v_hi)
    l_mid = (ch.left_v > v_lo) & (ch.left_v < v_hi)
    u = np.concatenate([
        [ch.right_at(v_lo)], ch.right_u[r_mid], [ch.right_at(v_hi)],
        [ch.left_at(v_hi)], ch.left_u[l_mid][::-1], [ch.left_at(v_lo)],
    ])
    v = np.concatenate([
        [v_lo], ch.right_v[r_mid], [v_hi], [v_hi], ch.left_v[l_mid][::-1], [v_lo],
    ])
    xy = from_uv(u.astype(float), v.astype(float), ch.direction_rad)
    points = _dedupe([(float(a), float(b)) for a, b in xy])
    return Polygon(points) if len(points) >= 3 else Polygon()


def rotate_to_uv(geom: Polygon | MultiPolygon, direction_rad: float) -> Polygon | MultiPolygon:
    """The geometry in the rotated frame (u along the lanes, v across)."""
    c, s = math.cos(direction_rad), math.sin(direction_rad)
    out = shapely.affinity.affine_transform(geom, [c, s, -s, c, 0.0, 0.0])
    assert isinstance(out, Polygon | MultiPolygon)
    return out


def rotate_from_uv(geom: shapely.Geometry, direction_rad: float) -> shapely.Geometry:
    c, s = math.cos(direction_rad), math.sin(direction_rad)
    return shapely.affinity.affine_transform(geom, [c, -s, s, c, 0.0, 0.0])


def _oriented_edges(poly_uv: Polygon | MultiPolygon) -> FloatArray:
    """Every edge (u1, v1, u2, v2) of every ring, exteriors counter-clockwise and holes
    clockwise, so that the sum of u dv over them is the area (Green's theorem)."""
    rows = []
    for part in (poly_uv.geoms if isinstance(poly_uv, MultiPolygon) else [poly_uv]):
        part = orient(part, sign=1.0)
        for ring in (part.exterior, *part.interiors):
            q = np.asarray(ring.coords, dtype=float)
            rows.append(np.column_stack([q[:-1], q[1:]]))
    return np.concatenate(rows) if rows else np.zeros((0, 4))


def area_below_m2(edges: FloatArray, c: float) -> float:
    """The polygon's area below the line v = c: the sum of u dv over the boundary of its part
    below (Green's theorem), whose cut along v = c adds nothing (dv = 0) and whose edges are
    the polygon's own clipped at c. O(edges), no polygon clipping."""
    u1, v1, u2, v2 = edges.T
    dv = v2 - v1
    t = np.where(dv != 0.0, (c - v1) / np.where(dv != 0.0, dv, 1.0), 0.0)
    uc = u1 + (u2 - u1) * t
    a_u = np.where(v1 <= c, u1, uc)
    b_u = np.where(v2 <= c, u2, uc)
    a_v = np.minimum(v1, c)
    b_v = np.minimum(v2, c)
    return float(np.sum(0.5 * (a_u + b_u) * (b_v - a_v)))


def _cut_levels_general(poly_uv: Polygon | MultiPolygon, targets_m2: FloatArray) -> FloatArray:
    """Heights v below which the area equals each target, for any polygon (with holes).

    The area below a line is continuous and non-decreasing in its height, so each cut is a
    bisection on the height, every step one :func:`area_below_m2` (a sum over the edges).
    """
    _, v0, _, v1 = poly_uv.bounds
    edges = _oriented_edges(poly_uv)
    out = []
    for target in targets_m2:
        lo, hi = v0, v1
        for _ in range(_BISECTION_STEPS):
            if hi - lo <= 1e-9 * max(v1 - v0, 1.0):
                break
            mid = 0.5 * (lo + hi)
            if area_below_m2(edges, mid) < target:
                lo = mid
            else:
                hi = mid
        out.append(0.5 * (lo + hi))
    return np.array(out, dtype=float)


def _parts(geom: shapely.Geometry) -> Polygon | MultiPolygon:
    """The polygonal parts of an intersection (points and lines on a cut dropped)."""
    if isinstance(geom, Polygon | MultiPolygon):
        return geom
    polys = [g for g in getattr(geom, "geoms", []) if isinstance(g, Polygon) and g.area > 0]
    return MultiPolygon(polys) if len(polys) > 1 else (polys[0] if polys else Polygon())


def _decompose_general(polygon_m: Polygon | MultiPolygon, props: list[float],
                       direction: SweepDirection) -> tuple[SubArea, ...]:
    """Seed Table 1 on a non-convex area: the same cuts across the normal, sub-areas that may
    have holes or several parts (a cut across the arms of a U)."""
    theta = direction.direction_rad
    poly_uv = rotate_to_uv(polygon_m, theta)
    total = float(polygon_m.area)
    fractions = np.cumsum(props) / math.fsum(props)
    cuts: Sequence[float] = (_cut_levels_general(poly_uv, fractions[:-1] * total).tolist()
                             if len(props) > 1 else [])
    u0, v0, u1, v1 = poly_uv.bounds
    bounds = [v0 - 1.0, *[float(c) for c in cuts], v1 + 1.0]
    out: list[SubArea] = []
    for i, p in enumerate(props):
        piece = _parts(rotate_from_uv(
            poly_uv.intersection(box(u0 - 1.0, bounds[i], u1 + 1.0, bounds[i + 1])), theta))
        if piece.is_empty or piece.area <= 0.0:
            raise InvalidFleet(
                "proportions", f"share {p:g} of {total:.0f} m^2 gives an empty sub-area",
                "give every drone a larger share",
            )
        out.append(SubArea(index=i, polygon_m=orient_parts(piece), proportion=p / math.fsum(props),
                           direction=direction, area_m2=float(piece.area)))
    return tuple(out)


def parts_of(geom: shapely.Geometry) -> list[Polygon]:
    """The polygons of a Polygon or MultiPolygon, largest first."""
    polys = [g for g in getattr(geom, "geoms", [geom]) if isinstance(g, Polygon) and not g.is_empty]
    return sorted(polys, key=lambda g: -g.area)


def orient_parts(geom: Polygon | MultiPolygon) -> Polygon | MultiPolygon:
    """Counter-clockwise exteriors (clockwise holes), part by part."""
    if isinstance(geom, MultiPolygon):
        return MultiPolygon([orient(g, sign=1.0) for g in geom.geoms])
    return orient(geom, sign=1.0)


def decompose(
    polygon_m: Polygon | MultiPolygon,
    proportions: Sequence[float],
    *,
    direction: SweepDirection | None = None,
) -> tuple[SubArea, ...]:
    """Seed Table 1: slice the polygon into sub-areas with A_i = p_i * A_P (eq. 8-9).

    Cuts run parallel to the sweep direction (``direction``, by default
    :func:`optimal_sweep_direction`), so every slice keeps the same minimum-width direction.
    Sub-area 0 lies lowest along the normal (``direction.normal_rad``), the others follow in
    order. Proportions must be positive; they are normalised by their sum.
    """
    props = [float(p) for p in proportions]
    if not props or any(not math.isfinite(p) or p <= 0 for p in props):
        raise InvalidFleet("proportions", f"{props} is empty or has a value <= 0",
                           "give one share > 0 per drone")
    if direction is None:
        direction = optimal_sweep_direction(polygon_m)
    if not _is_convex(polygon_m):
        return _decompose_general(polygon_m, props, direction)
    assert isinstance(polygon_m, Polygon)
    ch = chains(polygon_m, direction.direction_rad)
    total = float(polygon_m.area)
    fractions = np.cumsum(props) / math.fsum(props)
    cuts = _cut_levels(ch, fractions[:-1] * total) if len(props) > 1 else np.empty(0)
    bounds = [ch.v_min, *[float(c) for c in cuts], ch.v_max]
    out: list[SubArea] = []
    for i, p in enumerate(props):
        piece = slab(ch, bounds[i], bounds[i + 1])
        if piece.is_empty or piece.area <= 0.0:
            raise InvalidFleet(
                "proportions", f"share {p:g} of {total:.0f} m^2 gives an empty sub-area",
                "give every drone a larger share",
            )
        out.append(SubArea(index=i, polygon_m=piece, proportion=p / math.fsum(props),
                           direction=direction, area_m2=float(piece.area)))
    return tuple(out)
