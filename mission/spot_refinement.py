"""The last metres of the deployment: each drone tunes its spot on the users it counts there.

The spots chosen at the sweep's end come from an estimate (:mod:`mission.coverage`) or from an
arc's best sample; on elongated or close clusters either can sit 100-400 m off the best disk
(issue 10's worst fields). A drone at its spot measures the count itself, so it climbs it: a
compass search (probe the four axis points one step away, move to the best if it counts more,
halve the step when none does), flown in GUIDED from probe to probe, steps R_d / 5, R_d / 10
and R_d / 20.

Two drones climbing at once must not come to serve the same users twice: each one stays in its
*cell* (:func:`refinement_cells`), on its own side of the bisector with every other spot, as
far from it as its disk reaches (R_d) or as it started, whichever is less. Spots that start at
least 2 R_d apart so keep disjoint disks, and the fleet's served count is the sum of the counts
each drone climbs; no two drones come closer than they started.

Pure: no I/O; the strategies (:class:`mission.strategies.base.StrategyBase`) fly it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from shapely.geometry import Point, Polygon
from shapely.geometry.base import BaseGeometry

from mission.area import OperatingArea
from mission.deployment_flight import DeploymentOrder

Vec = tuple[float, float]

STEP_SHARES_OF_RADIUS = (0.2, 0.1, 0.05)
"""Compass-search steps over R_d. On the 74 generated fields whose deployment ended below 0.99
of the bound (benchmarks/bench_search_fields.py), climbing the true count from the deployed
spots with 0.2 / 0.1 / 0.05 R_d brought 52 to >= 0.99 for ~2 km of flight per drone; 0.5 /
0.25 / 0.125 R_d brought 51 for ~4.6 km, 0.2 / 0.1 R_d 51 for ~1.7 km."""
LEASH_SHARES_OF_RADIUS = 1.0
"""No farther than this from the spot the control center chose (its estimate errs by less)."""
_DIRECTIONS = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))


def refinement_cells(spots_m: Sequence[Vec], radius_m: float,
                     allowed: BaseGeometry | None = None) -> tuple[BaseGeometry, ...]:
    """Where each spot's drone may climb: within the leash of its spot, inside ``allowed``
    (the operating area less its no-fly zones; anywhere when None), and for every other spot
    on its own side of their bisector, at least min(R_d, half their distance) from it."""
    pts = [(float(x), float(y)) for x, y in spots_m]
    leash = LEASH_SHARES_OF_RADIUS * radius_m
    cells = []
    for k, (xk, yk) in enumerate(pts):
        cell: BaseGeometry = Point(xk, yk).buffer(leash, quad_segs=16)
        if allowed is not None:
            cell = cell.intersection(allowed)
        for j, (xj, yj) in enumerate(pts):
            d = math.hypot(xk - xj, yk - yj)
            if j == k or d >= 2.0 * leash + 2.0 * radius_m:
                continue  # too far for the two cells' disks to meet
            if d == 0.0:  # two drones on one spot: neither climbs
                cell = Point(xk, yk)
                break
            keep = min(radius_m, d / 2.0)
            cell = cell.intersection(_half_plane((xk, yk), (xj, yj), keep, 4.0 * leash))
        cells.append(cell)
    return tuple(cells)


def _half_plane(own: Vec, other: Vec, keep_m: float, size_m: float) -> Polygon:
    """The points on ``own``'s side of the bisector of ``own`` and ``other``, at least
    ``keep_m`` from it, within ``size_m`` of ``own``."""
    d = math.dist(own, other)
    ux, uy = (own[0] - other[0]) / d, (own[1] - other[1]) / d  # across the bisector
    vx, vy = -uy, ux  # along it
    mx, my = (own[0] + other[0]) / 2.0, (own[1] + other[1]) / 2.0
    corners = [(a, b) for a, b in ((keep_m, -size_m), (keep_m + 2.0 * size_m, -size_m),
                                   (keep_m + 2.0 * size_m, size_m), (keep_m, size_m))]
    return Polygon([(mx + a * ux + b * vx, my + a * uy + b * vy) for a, b in corners])


class SpotRefinement:
    """A compass search of the user count around ``start_m`` within ``cell``.

    Fly to :attr:`target_m`, count the users there, call :meth:`measured`; repeat until
    :attr:`done`, then hover at :attr:`best_m` (which :attr:`target_m` then is). A point
    measured once is not flown to again (the way back from a move is known to count less).
    """

    def __init__(self, start_m: Vec, cell: BaseGeometry, radius_m: float, *,
                 step_shares: Sequence[float] = STEP_SHARES_OF_RADIUS) -> None:
        self.best_m: Vec = (float(start_m[0]), float(start_m[1]))
        self.best_users: int | None = None
        self.cell = cell
        self.steps_m = tuple(s * radius_m for s in step_shares)
        self.probes = 0  # points measured
        self._step = 0
        self._known: dict[tuple[float, float], int] = {}
        self._pending: list[Vec] = []
        self._round_best: tuple[Vec, int] | None = None
        self.target_m: Vec = self.best_m
        self.done = not self.steps_m

    def measured(self, users: int) -> None:
        """The users counted at :attr:`target_m`."""
        if self.done:
            return
        here = self.target_m
        self._known[_key(here)] = users
        self.probes += 1
        if self.best_users is None:  # the start
            self.best_users = users
            self._start_round()
        elif self._round_best is None or users > self._round_best[1]:
            self._round_best = (here, users)
        self._next(here)

    def _next(self, here: Vec) -> None:
        assert self.best_users is not None
        while True:
            while self._pending:  # this round's probes, nearest first
                self._pending.sort(key=lambda p: math.dist(p, here))
                p = self._pending.pop(0)
                known = self._known.get(_key(p))
                if known is None:
                    self.target_m = p
                    return
                if self._round_best is None or known > self._round_best[1]:
                    self._round_best = (p, known)
            if self._round_best is not None and self._round_best[1] > self.best_users:
                self.best_m, self.best_users = self._round_best  # moved: the same step again
            else:
                self._step += 1
            if self._step >= len(self.steps_m):
                self.done = True
                self.target_m = self.best_m
                return
            self._start_round()

    def _start_round(self) -> None:
        s = self.steps_m[self._step]
        bx, by = self.best_m
        probes = [(bx + s * dx, by + s * dy) for dx, dy in _DIRECTIONS]
        self._pending = [p for p in probes if self.cell.covers(Point(p))]
        self._round_best = None


def _key(p: Vec) -> tuple[float, float]:
    return (round(p[0], 2), round(p[1], 2))


def deployment_refinements(orders: Sequence[DeploymentOrder | None], radius_m: float,
                           area: OperatingArea) -> tuple[SpotRefinement | None, ...]:
    """One refinement per drone of the spot its order sends it to (no order, none)."""
    return spot_refinements([None if o is None else o.spot_m for o in orders], radius_m, area)


def spot_refinements(spots_m: Sequence[Vec | None], radius_m: float,
                     area: OperatingArea) -> tuple[SpotRefinement | None, ...]:
    """One refinement per drone of its deployment spot (None: none), in cells built over all
    the spots, inside the area and clear of its no-fly zones' margins. A remote agent, given
    every drone's spot, builds its own the same way."""
    allowed = area.polygon_m
    if area.no_fly_m:
        allowed = allowed.difference(area.nofly.keep_out_m)
    # from where the drone will hover: StrategyBase.deploy moves a spot out of a zone
    given = [(k, area.nofly.nearest_allowed(p)) for k, p in enumerate(spots_m) if p is not None]
    cells = refinement_cells([p for _, p in given], radius_m, allowed)
    out: list[SpotRefinement | None] = [None] * len(spots_m)
    for (k, p), cell in zip(given, cells, strict=True):
        out[k] = SpotRefinement(p, cell, radius_m)
    return tuple(out)
