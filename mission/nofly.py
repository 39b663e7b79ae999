"""No-fly zones in the area's local frame: shortest paths around them, the nearest allowed point.

A no-fly zone is a polygon (already grown by its buffer) that no drone may enter: an area's
holes and the zones given with ``--no-fly``. Outside the zones the plane is free (a transit may
leave the operating area, as the launch transit always could). This module answers three
questions, all in local metres:

1. :meth:`NoFly.clear`: does a straight leg keep out of every zone (with a margin)?
2. :meth:`NoFly.path`: the shortest path between two points outside the zones, the classic
   visibility-graph construction (Lozano-Perez & Wesley 1979): the shortest path around polygonal
   obstacles bends only at the obstacles' convex corners, so the graph's nodes are those corners
   (taken on the zones grown by :data:`NAV_MARGIN_M`) and its edges the unobstructed legs
   between them that are tangent at both ends (the reduced visibility graph: a taut path
   leaves a corner's two neighbours on one side); all pairs are solved once (scipy's
   Dijkstra), a query only links its two ends.
3. :meth:`NoFly.nearest_allowed`: a point inside a zone moved to the nearest point
   :data:`NAV_MARGIN_M` outside it (a search spot or a deployment spot).

Why our own graph and not a package: pyvisgraph is unmaintained since 2018, extremitypathfinder
would be a new compiled dependency; the graph is forty lines on shapely's vectorised predicates.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import shapely
from shapely.geometry import LineString, MultiPolygon, Point, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.ops import nearest_points

Vec = tuple[float, float]

NAV_MARGIN_M = 10.0
"""How far outside a zone the planned paths keep: twice the default 5 m waypoint acceptance
radius, so a drone cutting a corner inside its acceptance radius still stays out."""
_BLOCK_FRACTION = 0.5  # a leg is blocked if it comes nearer than this share of the margin
_SINE_TOL = 1e-6
_LINK_CACHE_SIZE = 20_000
_SIMPLIFY_FRACTION = 0.25  # node polygons simplified by this share of the margin (stay outside)


def _polygons(geom: BaseGeometry) -> list[Polygon]:
    if isinstance(geom, Polygon):
        return [] if geom.is_empty else [geom]
    if isinstance(geom, MultiPolygon):
        return [g for g in geom.geoms if not g.is_empty]
    return [g for g in getattr(geom, "geoms", []) if isinstance(g, Polygon) and not g.is_empty]


def _convex_corners(ring: Sequence[Vec], *, outer: bool) -> list[tuple[Vec, Vec, Vec]]:
    """Corners of a ring where a shortest path can bend, each with its ring neighbours
    (before, after): the convex ones of an obstacle's outline (all of a pocket's,
    ``outer=False``, where the free space is inside the ring)."""
    pts = [(float(x), float(y)) for x, y in list(ring)[:-1]]
    area2 = sum(a[0] * b[1] - b[0] * a[1] for a, b in zip(pts, pts[1:] + pts[:1], strict=True))
    sign = 1.0 if area2 > 0 else -1.0
    out: list[tuple[Vec, Vec, Vec]] = []
    n = len(pts)
    for i in range(n):
        a, b, c = pts[i - 1], pts[i], pts[(i + 1) % n]
        cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
        if not outer or cross * sign > 0:
            out.append((b, a, c))
    return out


class NoFly:
    """The no-fly zones of one area and the shortest paths around them.

    ``zones_m``: polygons in local metres, each already grown by its own buffer. Immutable once
    built; building solves the visibility graph (O(n^2) leg tests for n convex corners).
    """

    def __init__(self, zones_m: Sequence[Polygon], *, margin_m: float = NAV_MARGIN_M) -> None:
        self.zones_m: tuple[Polygon, ...] = tuple(z for z in zones_m if not z.is_empty)
        self.margin_m = float(margin_m)
        union = shapely.union_all(self.zones_m) if self.zones_m else Polygon()
        self.union_m: BaseGeometry = union
        # Legs are tested against the zones grown by half the margin; nodes and clipped lanes
        # lie a whole margin out, so a leg along the grown outline is never blocked by rounding.
        self._blocked = union.buffer(_BLOCK_FRACTION * margin_m, quad_segs=8)
        shapely.prepare(self._blocked)
        self.keep_out_m: BaseGeometry = union.buffer(margin_m, quad_segs=4)
        shapely.prepare(self.keep_out_m)
        nav = self.keep_out_m.simplify(_SIMPLIFY_FRACTION * margin_m)
        nodes: list[tuple[Vec, Vec, Vec]] = []
        for poly in _polygons(nav):
            nodes += _convex_corners(list(poly.exterior.coords), outer=True)
            for hole in poly.interiors:
                nodes += _convex_corners(list(hole.coords), outer=False)
        table = np.array(nodes, dtype=float).reshape(-1, 3, 2)
        self.nodes_m = table[:, 0]
        self._before, self._after = table[:, 1], table[:, 2]
        self._dist, self._pred = self._solve()
        self._link_cache: dict[Vec, np.ndarray] = {}

    # Immutable: copies (a strategy's deepcopy) share it, equal zones make equal objects.
    def __deepcopy__(self, memo: dict[int, object]) -> NoFly:
        return self

    def __copy__(self) -> NoFly:
        return self

    def __eq__(self, other: object) -> bool:
        return (isinstance(other, NoFly) and self.margin_m == other.margin_m
                and self.zones_m == other.zones_m)

    def __hash__(self) -> int:
        return hash((self.margin_m, len(self.zones_m)))

    # --- the graph ----------------------------------------------------------------------------

    def _visible(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Which legs a[k] -> b[k] keep out of the blocked region (vectorised)."""
        if len(a) == 0:
            return np.zeros(0, dtype=bool)
        lines = shapely.linestrings(np.stack([a, b], axis=1))
        return ~shapely.intersects(lines, self._blocked)

    def _tangent(self, i: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Whether the line from node i[k] to the point q[k] leaves both of the node's ring
        neighbours on one side: only then can a shortest path bend at the node (the reduced
        visibility graph keeps only such legs, a quarter of all pairs or fewer)."""
        p = self.nodes_m[i]
        d = q - p
        b, a = self._before[i] - p, self._after[i] - p
        norm = np.hypot(d[:, 0], d[:, 1]) + 1e-12
        sb = (d[:, 0] * b[:, 1] - d[:, 1] * b[:, 0]) / (norm * (np.hypot(*b.T) + 1e-12))
        sa = (d[:, 0] * a[:, 1] - d[:, 1] * a[:, 0]) / (norm * (np.hypot(*a.T) + 1e-12))
        # along an edge (sine ~ 0, to rounding) counts as tangent
        return np.asarray(~(((sb > _SINE_TOL) & (sa < -_SINE_TOL))
                            | ((sb < -_SINE_TOL) & (sa > _SINE_TOL))))

    def _solve(self) -> tuple[np.ndarray, np.ndarray]:
        n = len(self.nodes_m)
        if n == 0:
            return np.zeros((0, 0)), np.zeros((0, 0), dtype=int)
        # scipy costs ~0.4 s to import: only where there are zones
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import dijkstra

        i, j = np.triu_indices(n, k=1)
        tangent = self._tangent(i, self.nodes_m[j]) & self._tangent(j, self.nodes_m[i])
        i, j = i[tangent], j[tangent]
        ok = self._visible(self.nodes_m[i], self.nodes_m[j])
        i, j = i[ok], j[ok]
        w = np.hypot(*(self.nodes_m[i] - self.nodes_m[j]).T)
        graph = csr_matrix((np.concatenate([w, w]), (np.concatenate([i, j]),
                                                     np.concatenate([j, i]))), shape=(n, n))
        dist, pred = dijkstra(graph, directed=False, return_predecessors=True)
        return dist, pred

    def _node_chain(self, i: int, j: int) -> list[Vec]:
        chain = [j]
        while chain[-1] != i:
            chain.append(int(self._pred[i, chain[-1]]))
        return [(float(self.nodes_m[k][0]), float(self.nodes_m[k][1])) for k in chain[::-1]]

    # --- the questions --------------------------------------------------------------------------

    def inside(self, p: Vec) -> bool:
        """Whether ``p`` lies within the margin of a zone (where no path may start or end)."""
        return bool(self.zones_m) and bool(self._blocked.contains(Point(p)))

    def clear(self, a: Vec, b: Vec) -> bool:
        """Whether the straight leg a -> b keeps out of every zone (by half the margin)."""
        if not self.zones_m:
            return True
        line = LineString([a, b]) if a != b else Point(a)
        return not bool(self._blocked.intersects(line))

    def nearest_allowed(self, p: Vec) -> Vec:
        """``p`` itself outside the zones' margin, else the nearest point a margin outside."""
        if not self.zones_m or not self.keep_out_m.contains(Point(p)):
            return (float(p[0]), float(p[1]))
        outline = self.union_m.buffer(1.05 * self.margin_m, quad_segs=8).boundary
        q = nearest_points(outline, Point(p))[0]
        return (float(q.x), float(q.y))

    def path(self, a: Vec, b: Vec) -> tuple[Vec, ...]:
        """The waypoints strictly between a and b of the shortest path outside the zones.

        Empty when the straight leg is clear. The ends must lie outside the zones (move them
        with :meth:`nearest_allowed` first); when no path exists (an end walled in), the
        straight leg is returned as the best there is, and :meth:`clear` tells the caller.
        """
        if self.clear(a, b) or len(self.nodes_m) == 0:
            return ()
        pa, pb = np.array(a, dtype=float), np.array(b, dtype=float)
        va, vb = self._links(a), self._links(b)
        if len(va) == 0 or len(vb) == 0:
            return ()
        da = np.hypot(*(self.nodes_m[va] - pa).T)
        db = np.hypot(*(self.nodes_m[vb] - pb).T)
        total = da[:, None] + self._dist[np.ix_(va, vb)] + db[None, :]
        k = int(np.argmin(total))
        if not math.isfinite(float(total.flat[k])):
            return ()
        i, j = int(va[k // len(vb)]), int(vb[k % len(vb)])
        return tuple(self._node_chain(i, j))

    def _links(self, p: Vec) -> np.ndarray:
        """The nodes a path from ``p`` may start with (cached: the planner asks again and
        again for the same lane ends). An end on a zone's margin outline (a lane's clipped
        end) may see no node tangentially: then every node it sees is a candidate."""
        key = (float(p[0]), float(p[1]))
        found = self._link_cache.get(key)
        if found is None:
            q = np.array(key, dtype=float)
            found = self._visible_nodes(q, tangent_only=True)
            if len(found) == 0:
                found = self._visible_nodes(q, tangent_only=False)
            if len(self._link_cache) >= _LINK_CACHE_SIZE:
                self._link_cache.clear()
            self._link_cache[key] = found
        return found

    def _visible_nodes(self, p: np.ndarray, *, tangent_only: bool) -> np.ndarray:
        """Indices of the nodes a leg from ``p`` reaches unobstructed (and tangentially)."""
        n = len(self.nodes_m)
        cand = (np.flatnonzero(self._tangent(np.arange(n), np.repeat(p[None], n, 0)))
                if tangent_only else np.arange(n))
        ok = self._visible(np.repeat(p[None], len(cand), 0), self.nodes_m[cand])
        return cand[ok]

    def route(self, points: Sequence[Vec]) -> tuple[Vec, ...]:
        """A polyline with every blocked leg replaced by its shortest detour (ends kept)."""
        out: list[Vec] = []
        for p in points:
            if out:
                out.extend(self.path(out[-1], p))
            out.append((float(p[0]), float(p[1])))
        return tuple(out)

    def detour_samples(self, samples: Sequence[Vec], step_m: float) -> list[Vec]:
        """Dense samples (a search arc's) with each run inside a zone's margin replaced by the
        shortest detour between the samples on either side, resampled every ``step_m``.

        A run at the start or the end (no sample outside on that side) is moved to the nearest
        allowed points instead, so the first and last sample stay where the caller needs them.
        """
        if not self.zones_m:
            return [(float(x), float(y)) for x, y in samples]
        pts = [(float(x), float(y)) for x, y in samples]
        bad = shapely.contains(self.keep_out_m, shapely.points(np.array(pts).reshape(-1, 2)))
        out: list[Vec] = []
        k = 0
        while k < len(pts):
            if not bad[k]:
                out.append(pts[k])
                k += 1
                continue
            end = k
            while end < len(pts) and bad[end]:
                end += 1
            if not out or end == len(pts):
                out.extend(self.nearest_allowed(p) for p in pts[k:end])
            else:
                a, b = out[-1], pts[end]
                legs = [a, *self.path(a, b), b]
                for p, q in zip(legs, legs[1:], strict=False):
                    d = math.dist(p, q)
                    m = max(1, math.ceil(d / step_m))
                    out.extend((p[0] + (q[0] - p[0]) * t / m, p[1] + (q[1] - p[1]) * t / m)
                               for t in range(1, m))
                    if q != b:
                        out.append(q)
            k = end
        return out


EMPTY = NoFly(())
