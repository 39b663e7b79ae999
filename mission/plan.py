"""A fleet's plan: every drone's sub-area, zigzag and route, in the local frame and in degrees.

:func:`plan_fleet` is the pipeline of seed section 3.1: decompose the area by the given
proportions along the minimum-width direction (eq. 10, Table 1), lay a zigzag in each sub-area
(Fig. 4), and route each drone from its launch point to the start of its zigzag. With
``split="lanes"`` (or ``"auto"``) one zigzag of the whole area is cut between the drones
instead (:mod:`mission.lane_split`).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

from shapely.geometry import Point as ShapelyPoint
from shapely.geometry import Polygon

from mission.area import OperatingArea, swapped_distance_m
from mission.boustrophedon import sweep_path
from mission.config import SPLITS, check_proportions
from mission.decomposition import (
    SubArea,
    SweepDirection,
    candidate_directions,
    decompose,
    optimal_sweep_direction,
    parts_of,
)
from mission.errors import InvalidArea, InvalidConfig, InvalidFleet
from mission.lane_split import cut_by_length, piece_regions, zigzags
from mission.zigzag import lane_groups, path_length_m, zigzag

# Time a multirotor loses at a waypoint where it stops and turns: it brakes and accelerates
# again, losing v / a against cruising (10 m/s at 2.5 m/s^2 in Table 2 / FleetConfig).
DEFAULT_TURN_TIME_S = 4.0
# A launch point farther than this from the area is taken for a typo (a lost minus sign puts
# Sydney in Japan) rather than a transit to fly.
MAX_LAUNCH_DISTANCE_M = 100_000.0
_TURN_EPS_RAD = 1e-6
DIRECTION_CANDIDATES = 3  # lane directions planned for a non-convex area (plus the hull's)

Point = tuple[float, float]


@dataclass(frozen=True, kw_only=True)
class DronePlan:
    drone: int  # 0-based drone index
    sub_area: SubArea
    launch_m: tuple[float, float]  # launch point in the area's local frame
    # Waypoints between the launch and the zigzag's first point, excluding both: empty for a
    # straight transit, the corners of the shortest path around the no-fly zones otherwise.
    route_m: tuple[tuple[float, float], ...]
    zigzag_m: tuple[tuple[float, float], ...]  # the sweep path, lane ends in order
    lanes: int
    path_length_m: float  # launch -> end of zigzag
    turns: int  # waypoints where the heading changes (launch and last point excluded)
    estimated_time_s: float  # path_length / speed plus turn_time_s per turn
    # "zigzag" (seed Fig. 4, a convex area) or "boustrophedon" (mission.boustrophedon: a
    # non-convex area or one with no-fly zones, issue 11), which the takeover needs to know.
    sweep: str = "zigzag"

    @property
    def path_m(self) -> tuple[tuple[float, float], ...]:
        """Every waypoint the drone flies after take-off: route then zigzag."""
        return self.route_m + self.zigzag_m


@dataclass(frozen=True, kw_only=True)
class FleetPlan:
    area: OperatingArea
    drones: tuple[DronePlan, ...]
    sweep_direction_deg: float  # compass bearing of the lanes, [0, 180)
    min_width_m: float
    lane_spacing_m: float
    coverage_radius_m: float
    altitude_m: float
    speed_m_s: float

    @property
    def sweep_direction_rad(self) -> float:
        """Lane direction in the local frame (math angle from east, [0, pi))."""
        return self.drones[0].sub_area.direction.direction_rad

    def path_deg(self, drone: int) -> list[tuple[float, float]]:
        """(lat, lon) of every waypoint of one drone's path."""
        frame = self.area.frame
        return [frame.point_to_geodetic(x, y) for x, y in self.drones[drone].path_m]


def count_turns(path: Sequence[Point]) -> int:
    """Interior vertices of a polyline where the heading changes."""
    turns = 0
    for a, b, c in zip(path, path[1:], path[2:], strict=False):
        h1 = math.atan2(b[1] - a[1], b[0] - a[0])
        h2 = math.atan2(c[1] - b[1], c[0] - b[0])
        if abs(math.remainder(h2 - h1, 2 * math.pi)) > _TURN_EPS_RAD:
            turns += 1
    return turns


def default_launch_m(area: OperatingArea) -> Point:
    """The area's vertex nearest to the south-west corner of its bounding box."""
    minx, miny, _, _ = area.polygon_m.bounds
    coords = [c for part in parts_of(area.polygon_m) for c in list(part.exterior.coords)[:-1]]
    x, y = min(coords, key=lambda p: math.hypot(p[0] - minx, p[1] - miny))
    return float(x), float(y)


def _launch_m(area: OperatingArea, launch_deg: tuple[float, float], field: str) -> Point:
    lat, lon = float(launch_deg[0]), float(launch_deg[1])
    if not (math.isfinite(lat) and math.isfinite(lon)) or abs(lat) > 90 or abs(lon) > 180:
        raise InvalidFleet(field, f"({lat:g}, {lon:g}) is not a position",
                           "give LAT,LON in degrees, latitude first")
    x, y = area.frame.point_to_local(lat, lon)
    away_m = area.polygon_m.distance(ShapelyPoint(x, y))
    if not away_m <= MAX_LAUNCH_DISTANCE_M:
        swapped_m = swapped_distance_m(area, (lat, lon))
        if swapped_m is not None and swapped_m <= MAX_LAUNCH_DISTANCE_M:
            raise InvalidArea(
                "area", f"lies {away_m / 1000:.0f} km from the launch point ({lat:g}, {lon:g}), "
                f"but within {swapped_m / 1000:.1f} km of it with latitude and longitude swapped",
                "give the area's vertices in the file's order (GeoJSON and KML: lon,lat; "
                ".plan and .poly: lat,lon)",
            )
        raise InvalidFleet(
            field, f"({lat:g}, {lon:g}) is {away_m / 1000:.0f} km from the area",
            "check the signs (south and west are negative) and the order (LAT,LON)",
        )
    return x, y


def _subareas_from_launch(area: OperatingArea, props: tuple[float, ...],
                          direction: SweepDirection, launch: Point) -> tuple[SubArea, ...]:
    """Sub-areas ordered so drone 1's is the one nearest the launch point.

    The cuts run along the normal either way; when the far end is nearer the launch, slice the
    reversed shares and reverse the pieces, so drone K still gets share p_K.
    """
    subs = decompose(area.polygon_m, props, direction=direction)
    here = ShapelyPoint(*launch)
    if len(subs) < 2 or subs[0].polygon_m.distance(here) <= subs[-1].polygon_m.distance(here):
        return subs
    flipped = decompose(area.polygon_m, props[::-1], direction=direction)[::-1]
    return tuple(replace(sub, index=k) for k, sub in enumerate(flipped))


def _positive(field: str, value: float) -> None:
    if not math.isfinite(value) or value <= 0:
        raise InvalidConfig(field, f"must be a positive number, got {value!r}", "give a value > 0")


def total_time_s(plans: Sequence[DronePlan]) -> float:
    """The fleet's summed estimated sweep time (length and turns)."""
    return math.fsum(p.estimated_time_s for p in plans)


def sweep_end_s(plans: Sequence[DronePlan]) -> float:
    """The default objective: when the fleet's sweep ends, the transit from the launch point
    included (the latest estimated finish; the summed time breaks ties)."""
    return max(p.estimated_time_s for p in plans) + 1e-6 * total_time_s(plans)


MAX_EXTRA_TIME = 0.02
"""A plan is chosen by its objective among those whose summed flight time is within this share
of the least (the sweep may end earlier by handing a long transit to more drones, not at any
price in flight)."""
MAX_PERMUTED_DRONES = 5
"""Unequal shares are tried in every order across the area up to this many drones (120
orders); more drones try the given order, its reverse and the shares sorted both ways."""


def share_orders(props: Sequence[float]) -> list[tuple[int, ...]]:
    """Orders of the drones across the area (drone ``order[q]`` sweeps the q-th sub-area from
    the launch side) worth planning: one for equal shares, where every order is the same."""
    n = len(props)
    given = tuple(range(n))
    if len(set(props)) <= 1:
        return [given]
    if n <= MAX_PERMUTED_DRONES:
        orders = list(itertools.permutations(given))
    else:
        by_share = tuple(sorted(given, key=lambda d: -props[d]))
        orders = [given, given[::-1], by_share, by_share[::-1]]
    seen: set[tuple[float, ...]] = set()
    out = []
    for order in orders:  # orders that lay out the same shares plan alike
        key = tuple(props[d] for d in order)
        if key not in seen:
            seen.add(key)
            out.append(order)
    return out


def _ordered_plans(area: OperatingArea, props: tuple[float, ...], order: tuple[int, ...],
                   direction: SweepDirection, launch: Point, **kw: float) -> list[DronePlan]:
    """:func:`_drone_plans` with drone ``order[q]`` on the q-th sub-area, by drone."""
    laid = _drone_plans(area, tuple(props[d] for d in order), direction, launch, **kw)
    plans = [replace(p, drone=order[q], sub_area=replace(p.sub_area, index=order[q]))
             for q, p in enumerate(laid)]
    return sorted(plans, key=lambda p: p.drone)


def _drone_plans(area: OperatingArea, props: tuple[float, ...], direction: SweepDirection,
                 launch: Point, *, spacing: float, coverage_radius_m: float, speed_m_s: float,
                 turn_time_s: float) -> list[DronePlan]:
    """Split, sweep and route for one lane direction."""
    nofly = area.nofly
    subs = _subareas_from_launch(area, props, direction, launch)
    plans: list[DronePlan] = []
    for k, sub in enumerate(subs):
        if area.is_convex:  # the seed's case, exactly as before issue 11
            assert isinstance(sub.polygon_m, Polygon)
            zz = zigzag(sub.polygon_m, direction.direction_rad, spacing, coverage_radius_m,
                        start_near_m=launch)
            n_lanes = len(lane_groups(zz, direction.direction_rad))
        else:
            zz, n_lanes = sweep_path(sub.polygon_m, direction.direction_rad, spacing,
                                     coverage_radius_m, nofly=nofly, start_near_m=launch)
        route: tuple[Point, ...] = nofly.path(launch, zz[0])
        full = (launch, *route, *zz)
        length = path_length_m(full)
        turns = count_turns(full)
        plans.append(DronePlan(
            drone=k, sub_area=sub, launch_m=launch, route_m=route, zigzag_m=zz, lanes=n_lanes,
            path_length_m=length, turns=turns,
            estimated_time_s=length / speed_m_s + turns * turn_time_s,
            sweep="zigzag" if area.is_convex else "boustrophedon",
        ))
    return plans


def _lane_split_plans(area: OperatingArea, props: tuple[float, ...], direction: SweepDirection,
                      launch: Point, *, spacing: float, coverage_radius_m: float,
                      speed_m_s: float, turn_time_s: float) -> list[list[DronePlan]]:
    """Every way to cut the area's zigzag (:mod:`mission.lane_split`) for one lane direction:
    from each corner, with the drones in each order of :func:`share_orders`. The sub-areas are
    the pieces themselves until :func:`_with_regions` (the choice needs only the times)."""
    out = []
    for zz in zigzags(area.polygon_m, direction.direction_rad, spacing, coverage_radius_m):
        for order in share_orders(props):
            pieces = cut_by_length(zz, [props[d] for d in order])
            plans = []
            for q, path in enumerate(pieces):
                full = (launch, *path)
                length, turns = path_length_m(full), count_turns(full)
                d = order[q]
                sub = SubArea(index=d, polygon_m=Polygon(), proportion=props[d],
                              direction=direction, area_m2=0.0)
                plans.append(DronePlan(
                    drone=d, sub_area=sub, launch_m=launch, route_m=(), zigzag_m=path,
                    lanes=len(lane_groups(path, direction.direction_rad)),
                    path_length_m=length, turns=turns,
                    estimated_time_s=length / speed_m_s + turns * turn_time_s,
                    sweep="boustrophedon"))
            out.append(sorted(plans, key=lambda p: p.drone))
    return out


def _with_regions(plans: Sequence[DronePlan], area: OperatingArea,
                  coverage_radius_m: float) -> list[DronePlan]:
    """Each lane-split plan with its sub-area: what its piece covers."""
    regions = piece_regions([p.zigzag_m for p in plans], area.polygon_m, coverage_radius_m)
    return [replace(p, sub_area=replace(p.sub_area, polygon_m=region,
                                        area_m2=float(region.area)))
            for p, region in zip(plans, regions, strict=True)]


def plan_fleet(
    area: OperatingArea,
    *,
    drones: int,
    proportions: Sequence[float] | None = None,
    launch_deg: tuple[float, float] | None = None,
    coverage_radius_m: float,
    lane_spacing_m: float | None = None,
    altitude_m: float,
    speed_m_s: float,
    turn_time_s: float = DEFAULT_TURN_TIME_S,
    drones_field: str = "fleet.drones",
    proportions_field: str = "fleet.proportions",
    launch_field: str = "fleet.launch_deg",
    objective: Callable[[Sequence[DronePlan]], float] = sweep_end_s,
    split: str = "strips",
    split_field: str = "fleet.split",
) -> FleetPlan:
    """Decompose, zigzag and route: the whole of seed section 3.1 for ``drones`` drones.

    ``proportions`` default to equal shares; ``launch_deg`` (lat, lon) defaults to
    :func:`default_launch_m`. Lanes are ``lane_spacing_m`` (default 2 R_d) apart, the outer ones
    R_d inside each sub-area. Drone K sweeps sub-area K, starting at the zigzag corner nearest
    its launch point, which must lie within :data:`MAX_LAUNCH_DISTANCE_M` of the area.
    ``drones_field`` / ``proportions_field`` / ``launch_field`` name the inputs in errors.

    The plan is made for theta_opt (seed eq. 10; a non-convex area: the direction with the
    fewest lane ends) and each of :func:`mission.decomposition.candidate_directions`, and for
    unequal shares for each order of the drones across the area (:func:`share_orders`); the
    plan with the least ``objective`` among those that fly at most :data:`MAX_EXTRA_TIME` more
    than the shortest is kept. The default, :func:`sweep_end_s`, is when the
    sweep ends with every drone's transit from the launch point (issue 10): from a launch
    point inside a long strip, lanes along it would send each drone to a far end first.

    ``split`` is how the area is shared: ``"strips"`` (the seed's decomposition above),
    ``"lanes"``: one zigzag of the whole area cut by length (:mod:`mission.lane_split`; a
    convex area without no-fly zones only), or ``"auto"``: both planned, the one with the
    least ``objective`` kept (strips for an area ``"lanes"`` cannot split).
    """
    if split not in SPLITS:
        raise InvalidConfig(split_field, f"must be one of {', '.join(SPLITS)}, got {split!r}",
                            "give strips (the paper's decomposition), lanes or auto")
    if split == "lanes" and not area.is_convex:
        raise InvalidConfig(split_field, "lanes needs a convex area without no-fly zones",
                            "give strips or auto for this area")
    if isinstance(drones, bool) or not isinstance(drones, int) or drones < 1:
        raise InvalidFleet(drones_field, f"must be at least 1, got {drones!r}", "give >= 1 drone")
    if proportions is None:
        props = tuple(1.0 / drones for _ in range(drones))
    else:
        props = tuple(proportions)
        try:
            check_proportions(props, drones, key=proportions_field)
        except InvalidConfig as exc:
            raise InvalidFleet(exc.field, exc.problem, exc.fix) from exc
    _positive("radio.coverage_radius_m", coverage_radius_m)
    _positive("fleet.altitude_m", altitude_m)
    _positive("fleet.speed_m_s", speed_m_s)
    if not math.isfinite(turn_time_s) or turn_time_s < 0:
        raise InvalidConfig("turn_time_s", f"must be >= 0, got {turn_time_s!r}", "give >= 0")
    spacing = 2.0 * coverage_radius_m if lane_spacing_m is None else lane_spacing_m
    _positive("search.lane_spacing_m", spacing)
    if spacing > 2.0 * coverage_radius_m * (1 + 1e-9):
        raise InvalidConfig(
            "search.lane_spacing_m",
            f"{spacing:g} m leaves gaps between coverage disks of radius {coverage_radius_m:g} m",
            "give at most 2 * coverage radius, or leave it unset",
        )
    disk_m2 = math.pi * coverage_radius_m**2
    if area.area_m2 < disk_m2:
        raise InvalidArea(
            "area",
            f"{area.area_m2:.0f} m^2 is smaller than one coverage disk "
            f"(pi * {coverage_radius_m:g}^2 = {disk_m2:.0f} m^2)",
            "hover one drone over it, or give a larger area or a smaller coverage radius",
        )
    if launch_deg is None:
        launch = area.nofly.nearest_allowed(default_launch_m(area))
    else:
        launch = _launch_m(area, launch_deg, launch_field)
    nofly = area.nofly
    if nofly.inside(launch):
        raise InvalidFleet(launch_field, "lies inside a no-fly zone",
                           "launch from outside every zone (and its buffer)")
    directions = candidate_directions(area.polygon_m, DIRECTION_CANDIDATES)
    if area.is_convex:  # theta_opt first: it wins a tie
        best = optimal_sweep_direction(area.polygon_m)
        directions = [best, *(d for d in directions if abs(math.remainder(
            d.direction_rad - best.direction_rad, math.pi)) > 1e-6)]
    kw = {"spacing": spacing, "coverage_radius_m": coverage_radius_m, "speed_m_s": speed_m_s,
          "turn_time_s": turn_time_s}
    options = []  # (lane direction, plans, split)
    if split != "lanes":
        options += [(d, _ordered_plans(area, props, order, d, launch, **kw), "strips")
                    for d in directions for order in share_orders(props)]
    if split == "lanes" or (split == "auto" and area.is_convex):
        options += [(d, plans, "lanes") for d in directions
                    for plans in _lane_split_plans(area, props, d, launch, **kw)]
    # Never a sweep that ends earlier by flying much more than the shortest plan.
    shortest = min(total_time_s(o[1]) for o in options)
    options = [o for o in options if total_time_s(o[1]) <= (1 + MAX_EXTRA_TIME) * shortest]
    direction, plans, chosen = min(options, key=lambda o: objective(o[1]))
    if chosen == "lanes":
        plans = _with_regions(plans, area, coverage_radius_m)
    return FleetPlan(
        area=area, drones=tuple(plans), sweep_direction_deg=direction.bearing_deg,
        min_width_m=direction.min_width_m, lane_spacing_m=spacing,
        coverage_radius_m=coverage_radius_m, altitude_m=altitude_m, speed_m_s=speed_m_s,
    )

