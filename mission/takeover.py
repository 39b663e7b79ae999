"""Takeover after a drone fails (seed section 3.2, after [27]): move the dividing line.

"Once a drone-BS stopped working ..., the drone-BS that next to it should take over the
operating area of the failing drone-BS, by simply moving the dividing line to cover the
remaining undetected area." The failed drone's sub-area is cut parallel to the lanes just past
its last completed lane: the strip it had already swept stays behind, the unswept remainder is
convex and gets its own zigzag, which the successor flies after finishing its own path.

A sub-area swept by :mod:`mission.boustrophedon` (non-convex, no-fly zones: issue 11) has no
lane order to cut at: its remainder is what the flown part of the path left farther than R_d,
swept by its own boustrophedon path round the zones.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from shapely.geometry import LineString, MultiPolygon, Polygon
from shapely.geometry import Point as ShapelyPoint
from shapely.geometry.base import BaseGeometry

from mission.boustrophedon import COVERAGE_TOLERANCE_M, sweep_path
from mission.decomposition import chains, is_convex, parts_of, slab, to_uv
from mission.errors import InvalidFleet
from mission.nofly import NoFly
from mission.plan import DronePlan, FleetPlan
from mission.zigzag import lane_groups, zigzag

Point = tuple[float, float]
# Default distance at which the drone counts as at its next waypoint although the autopilot
# has not advanced the mission yet. With a tolerance t the takeover covers within R_d + t.
REACHED_TOLERANCE_M = 1e-6
_MIN_REMAINDER_M2 = 1e-6
_BORDER_TOLERANCE_M = 1e-3
_MIN_BORDER_M = 1.0  # sub-areas meeting at a corner only are not neighbours


def completed_lanes(plan: DronePlan, reached_index: int, position_m: Point, *,
                    reached_tolerance_m: float = REACHED_TOLERANCE_M) -> int:
    """How many of the plan's lanes were flown to their end.

    ``reached_index`` is the index in ``plan.path_m`` of the last waypoint the drone reached
    (-1 before the first). A lane whose end waypoint is the next one counts as completed when
    ``position_m`` is within ``reached_tolerance_m`` of it (the autopilot's acceptance radius,
    say; coverage of the swept part then holds within R_d + that tolerance).
    """
    direction = plan.sub_area.direction.direction_rad
    groups = lane_groups(plan.zigzag_m, direction)
    reached = reached_index - len(plan.route_m)
    nxt = reached + 1
    if 0 <= nxt < len(plan.zigzag_m):
        px, py = plan.zigzag_m[nxt]
        if math.hypot(px - position_m[0], py - position_m[1]) <= reached_tolerance_m:
            reached = nxt
    return sum(1 for g in groups if g[-1] <= reached)


def _unswept_by_path(plan: DronePlan, reached_index: int, position_m: Point,
                     coverage_radius_m: float) -> Polygon | MultiPolygon | None:
    """What the flown part of a boustrophedon path (to ``position_m``) left farther than R_d."""
    flown = [plan.launch_m, *plan.path_m[:max(reached_index + 1, 0)], position_m]
    covered = (LineString(flown) if len(set(flown)) > 1 else ShapelyPoint(flown[0])).buffer(
        coverage_radius_m, quad_segs=32)
    rest = plan.sub_area.polygon_m.difference(covered)
    rest = rest.buffer(-COVERAGE_TOLERANCE_M).buffer(COVERAGE_TOLERANCE_M)
    parts = [p for p in parts_of(rest) if p.area > _MIN_REMAINDER_M2]
    if not parts:
        return None
    return parts[0] if len(parts) == 1 else MultiPolygon(parts)


def unswept_remainder(
    plan: DronePlan, reached_index: int, position_m: Point, coverage_radius_m: float, *,
    reached_tolerance_m: float = REACHED_TOLERANCE_M,
) -> Polygon | MultiPolygon | None:
    """The part of a failed drone's sub-area its flown path has not yet covered, or None.

    Cut at the last completed lane (see :func:`completed_lanes`): each lane covers the band of
    heights halfway to its neighbours (:func:`mission.zigzag.lanes`), so everything on the swept
    side of the line halfway past the last completed lane is within R_d of the flown path. The
    remainder beyond it is convex. A partly flown lane is swept again. ``coverage_radius_m`` is
    the R_d the plan was made with; it is checked against the lane spacing. A boustrophedon
    plan's remainder is what its flown part left uncovered (:func:`_unswept_by_path`).
    """
    if plan.sweep == "boustrophedon":
        return _unswept_by_path(plan, reached_index, position_m, coverage_radius_m)
    direction = plan.sub_area.direction.direction_rad
    groups = lane_groups(plan.zigzag_m, direction)
    done = completed_lanes(plan, reached_index, position_m,
                           reached_tolerance_m=reached_tolerance_m)
    if done == 0:
        return plan.sub_area.polygon_m
    if done >= len(groups):
        return None
    heights = [float(to_uv_point(plan.zigzag_m[g[0]], direction)[1]) for g in groups]
    v_last, v_next = heights[done - 1], heights[done]
    if abs(v_next - v_last) > 2.0 * coverage_radius_m * (1 + 1e-9):
        raise InvalidFleet(
            "coverage_radius_m",
            f"lanes are {abs(v_next - v_last):.1f} m apart, more than 2 * {coverage_radius_m:g} m",
            "give the coverage radius the plan was made with",
        )
    cut = 0.5 * (v_last + v_next)
    assert isinstance(plan.sub_area.polygon_m, Polygon)
    ch = chains(plan.sub_area.polygon_m, direction)
    piece = slab(ch, cut, ch.v_max) if v_next > v_last else slab(ch, ch.v_min, cut)
    if piece.is_empty or piece.area <= _MIN_REMAINDER_M2:
        return None
    return piece


def to_uv_point(p: Point, direction_rad: float) -> tuple[float, float]:
    """(u along the lanes, v across them) of one point."""
    u, v = to_uv(np.array([p], dtype=float), direction_rad)
    return float(u[0]), float(v[0])


def choose_successor(
    failed: int, alive: Sequence[int], fleet: FleetPlan, *,
    remainder_m: Polygon | MultiPolygon | None = None
) -> int:
    """The drone that takes over ``failed``'s sub-area.

    An adjacent neighbour (its sub-area shares a dividing line with the failed one's) when one
    is alive; of two, the one whose sub-area lies nearer the ``remainder_m`` (when given: it
    moves its dividing line onto the unswept part without crossing the swept one), then the
    less loaded (smaller estimated time), then the lower index. Without an adjacent neighbour,
    the alive drone whose sub-area is nearest to the failed one's (then the closer index).
    Adjacency is the sub-areas' own: with unequal shares the plan may lay the drones across
    the area in any order (:func:`mission.plan.share_orders`), so drone i + 1 need not sweep
    beside drone i.
    """
    candidates = sorted({a for a in alive if a != failed})
    if not candidates:
        raise InvalidFleet("alive", f"no drone is left to take over drone {failed}",
                           "the remaining area cannot be swept; land and relaunch")
    target = fleet.drones[failed].sub_area.polygon_m
    adjacent = [a for a in candidates
                if shared_border_m(fleet.drones[a].sub_area.polygon_m, target) > _MIN_BORDER_M]
    if adjacent:
        def gap_m(a: int) -> float:
            if remainder_m is None or remainder_m.is_empty:
                return 0.0
            return round(fleet.drones[a].sub_area.polygon_m.distance(remainder_m), 6)

        return min(adjacent, key=lambda a: (gap_m(a), fleet.drones[a].estimated_time_s, a))
    return min(candidates, key=lambda a: (
        round(fleet.drones[a].sub_area.polygon_m.distance(target), 6), abs(a - failed), a))


def shared_border_m(a: BaseGeometry, b: BaseGeometry) -> float:
    """Length of ``a``'s outline that lies on ``b``'s (to a millimetre: both sides of a
    dividing line are cut from the same line, up to rounding)."""
    return float(a.boundary.intersection(b.buffer(_BORDER_TOLERANCE_M)).length)


def takeover_path(
    remainder_m: Polygon | MultiPolygon, direction_rad: float, spacing_m: float, inset_m: float,
    start_m: Point, *, no_fly: NoFly | None = None,
) -> tuple[Point, ...]:
    """The zigzag of the remainder, starting at the corner nearest ``start_m``.

    ``start_m`` is where the successor will be when it starts the extension: the end of its own
    remaining path. The result is appended after that path. A remainder that is not convex, or
    an area with no-fly zones, gets a boustrophedon path instead, reached round the zones.
    """
    if isinstance(remainder_m, Polygon) and is_convex(remainder_m) and (
            no_fly is None or not no_fly.zones_m):
        return zigzag(remainder_m, direction_rad, spacing_m, inset_m, start_near_m=start_m)
    nofly = NoFly(()) if no_fly is None else no_fly
    path, _ = sweep_path(remainder_m, direction_rad, spacing_m, inset_m, nofly=nofly,
                         start_near_m=start_m)
    return (*nofly.path(start_m, path[0]), *path)


@dataclass(frozen=True, kw_only=True)
class Takeover:
    failed: int
    successor: int
    remainder_m: Polygon | MultiPolygon | None
    extension_m: tuple[Point, ...]  # the remainder's zigzag
    path_m: tuple[Point, ...]  # successor's remaining own waypoints, then the extension


def plan_takeover(
    fleet: FleetPlan,
    *,
    failed: int,
    alive: Sequence[int],
    reached_index: int,
    position_m: Point,
    successor_reached_index: int,
    reached_tolerance_m: float = REACHED_TOLERANCE_M,
) -> Takeover:
    """Everything a control center needs after drone ``failed`` stops: who, where, which path.

    ``reached_index`` / ``successor_reached_index`` index the drones' ``path_m`` (last waypoint
    reached, -1 before the first).
    """
    remainder = unswept_remainder(fleet.drones[failed], reached_index, position_m,
                                  fleet.coverage_radius_m,
                                  reached_tolerance_m=reached_tolerance_m)
    successor = choose_successor(failed, alive, fleet, remainder_m=remainder)
    own = fleet.drones[successor].path_m[successor_reached_index + 1:]
    if remainder is None:
        return Takeover(failed=failed, successor=successor, remainder_m=None, extension_m=(),
                        path_m=own)
    start = own[-1] if own else fleet.drones[successor].path_m[-1]
    ext = takeover_path(remainder, fleet.sweep_direction_rad, fleet.lane_spacing_m,
                        fleet.coverage_radius_m, start, no_fly=fleet.area.nofly)
    return Takeover(failed=failed, successor=successor, remainder_m=remainder, extension_m=ext,
                    path_m=own + ext)


def path_left_m(path_m: Sequence[Point], index: int, position_m: Point | None) -> float:
    """Metres still to fly along ``path_m`` heading for waypoint ``index`` from ``position_m``
    (from waypoint ``index - 1`` when the position is unknown); 0 once the path is flown."""
    if index >= len(path_m):
        return 0.0
    start = position_m if position_m is not None else path_m[max(index - 1, 0)]
    legs = zip(path_m[index:], path_m[index + 1:], strict=False)
    return math.dist(start, path_m[index]) + sum(math.dist(a, b) for a, b in legs)


def undo_on_return(*, returned_path_m: Sequence[Point], resume_index: int,
                   resume_m: Point, returned_position_m: Point, successor_path_m: Sequence[Point],
                   successor_index: int, extension_start: int) -> bool:
    """Whether a takeover is undone when the failed drone comes back (else it goes on).

    The rule is whichever flies less. Undone, the drone that came back flies from where it is
    to ``resume_m``, where its sweep was last seen (what it flew unseen was flown without
    user counts reaching anyone: it is swept again), then its path on from ``resume_index``;
    the successor skips the extension (its path from ``extension_start`` on). Kept, the
    successor flies the extension and the drone that came back hovers until the deployment.
    An extension the successor has begun is kept: cutting it would leave a lane half flown by
    one drone and flown again by the other.
    """
    if successor_index >= extension_start or not 0 < extension_start < len(successor_path_m):
        return False
    own_left_m = math.dist(returned_position_m, resume_m) + path_left_m(
        returned_path_m, resume_index, resume_m)
    ext = successor_path_m[extension_start - 1:]
    ext_m = sum(math.dist(a, b) for a, b in zip(ext, ext[1:], strict=False))
    return own_left_m <= ext_m
