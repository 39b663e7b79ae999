"""Issue 11: non-convex areas, holes and no-fly zones, planned end to end by plan_fleet.

For each canonical shape (tests/shapes.py: L, U, comb, star, a square with 1-3 holes, an L with
a hole, zones across a strip border and across the outline) the fleet's paths must cover 100 %
of the allowed area within R_d, keep every leg out of every zone, keep the proportions within
1 %, and fly lanes within 15 % of A / (2 R_d) (turns and transits come on top and are bounded
separately).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, MultiPolygon, Polygon

from mission.area import NoFlyZone, OperatingArea, area_from_latlon, with_no_fly
from mission.nofly import NoFly
from mission.plan import FleetPlan, plan_fleet
from tests.shapes import (
    NON_CONVEX_M,
    SQUARE_8KM_M,
    U_SHAPE_M,
    areas_with_holes,
    distance_to_paths,
    latlon_ring,
    proportion_lists,
    regular_polygon,
    sample_points,
)

R_M = 250.0
PROPS = (0.2, 0.3, 0.5)
GRID_M = 40.0


def _area(name: str) -> OperatingArea:
    if name in NON_CONVEX_M:
        outline, holes = NON_CONVEX_M[name]
        return area_from_latlon(latlon_ring(outline), holes_deg=[latlon_ring(h) for h in holes])
    if name == "no-fly across a strip border":
        # The 0.2 / 0.3 cut of the 8 km square lies near y = -2400 m.
        square = area_from_latlon(latlon_ring(SQUARE_8KM_M))
        return with_no_fly(square, [
            NoFlyZone(vertices_deg=tuple(latlon_ring(regular_polygon((500, -2400), 600, 6))),
                      buffer_m=150.0),
            NoFlyZone(vertices_deg=tuple(latlon_ring(regular_polygon((4000, 2000), 500, 5))))])
    if name == "U with a zone and holes":
        outline, _ = NON_CONVEX_M["U"]
        area = area_from_latlon(latlon_ring(outline),
                                holes_deg=[latlon_ring(regular_polygon((5000, 3000), 300, 4))])
        return with_no_fly(area, [NoFlyZone(
            vertices_deg=tuple(latlon_ring(regular_polygon((3000, 1000), 400, 7))),
            buffer_m=100.0)])
    if name == "a river cutting the area in two":
        square = area_from_latlon(latlon_ring(SQUARE_8KM_M))
        river = Polygon([(-4500, 300), (-1000, -400), (1500, 600), (4500, -200), (4500, 100),
                         (1500, 900), (-1000, -100), (-4500, 600)])
        return with_no_fly(square, [NoFlyZone(vertices_deg=tuple(latlon_ring(river)),
                                              buffer_m=50.0)])
    raise KeyError(name)


CASES = [*NON_CONVEX_M, "no-fly across a strip border", "U with a zone and holes",
         "a river cutting the area in two"]


def _plan(area: OperatingArea) -> FleetPlan:
    return plan_fleet(area, drones=len(PROPS), proportions=PROPS, coverage_radius_m=R_M,
                      altitude_m=100.0, speed_m_s=10.0)


def _flown(plan: FleetPlan) -> list[tuple[tuple[float, float], ...]]:
    return [(d.launch_m, *d.path_m) for d in plan.drones]


@pytest.fixture(scope="module", params=CASES)
def case(request: pytest.FixtureRequest) -> tuple[str, OperatingArea, FleetPlan]:
    area = _area(request.param)
    return request.param, area, _plan(area)


def test_the_whole_allowed_area_is_within_r_d_of_the_paths(case) -> None:
    name, area, plan = case
    poly = area.polygon_m
    assert isinstance(poly, MultiPolygon) == (name == "a river cutting the area in two")
    minx, miny, maxx, maxy = poly.bounds
    grid = np.mgrid[minx:maxx:GRID_M, miny:maxy:GRID_M].reshape(2, -1).T
    grid = grid[shapely.contains_xy(poly, grid[:, 0], grid[:, 1])]
    rings = [r for part in getattr(poly, "geoms", [poly]) for r in (part.exterior,
                                                                     *part.interiors)]
    edge = np.vstack([shapely.get_coordinates(shapely.line_interpolate_point(
        r, np.linspace(0.0, r.length, 1500))) for r in rings])
    points = np.vstack([grid, edge])
    paths = shapely.union_all([LineString(p) for p in _flown(plan)])
    distance = shapely.distance(shapely.points(points), paths)
    assert float(np.max(distance)) <= R_M + 0.5  # 100 %: not one sample farther than R_d


def test_no_leg_enters_a_no_fly_zone(case) -> None:
    _, area, plan = case
    for path in _flown(plan):
        line = LineString(path)
        for zone in area.no_fly_m:
            assert line.distance(zone) >= 0.45 * NoFly(()).margin_m


def test_proportions_are_kept_within_one_percent(case) -> None:
    _, area, plan = case
    for d, p in zip(plan.drones, PROPS, strict=True):
        assert d.sub_area.area_m2 / area.area_m2 == pytest.approx(p, abs=0.01 * p)
    assert math.fsum(d.sub_area.area_m2 for d in plan.drones) == pytest.approx(area.area_m2,
                                                                               rel=1e-6)


def _lane_and_other_m(plan: FleetPlan) -> tuple[float, float]:
    theta = plan.sweep_direction_rad
    lane = other = 0.0
    for path in _flown(plan):
        for a, b in zip(path, path[1:], strict=False):
            length = math.dist(a, b)
            along = abs(math.sin(math.atan2(b[1] - a[1], b[0] - a[0]) - theta)) < 1e-6
            lane, other = (lane + length, other) if along else (lane, other + length)
    return lane, other


def test_path_length_is_near_a_over_2_r_d_plus_turns_and_transits(case) -> None:
    """Total length within 15 % of A / (2 R_d) plus the legs that are not lanes (connections
    between lane pieces, contours round the zones, transits)."""
    _, area, plan = case
    lane_m, other_m = _lane_and_other_m(plan)
    ideal_m = area.area_m2 / (2.0 * R_M)
    assert lane_m + other_m <= 1.15 * (ideal_m + other_m)
    # ... and the legs that are not lanes stay a small multiple of the lane spacing per piece.
    pieces = sum(d.lanes for d in plan.drones)
    assert other_m <= pieces * 4.0 * 2.0 * R_M + sum(
        z.exterior.length for z in area.no_fly_m) + 3 * 12_000.0


def test_non_convex_plans_fly_less_than_the_convex_hull() -> None:
    """The issue's complaint: the hull of an L or a U flies much more than the area needs."""
    for outline in (NON_CONVEX_M["L"][0], U_SHAPE_M):
        own = _plan(area_from_latlon(latlon_ring(outline)))
        hull = _plan(area_from_latlon(latlon_ring(outline), allow_convex_hull=True))
        own_m = sum(d.path_length_m for d in own.drones)
        hull_m = sum(d.path_length_m for d in hull.drones)
        assert own_m < 0.95 * hull_m


def test_a_convex_area_is_planned_exactly_as_before() -> None:
    """The convex branch is untouched: the square's zigzag is the seed's."""
    plan = _plan(area_from_latlon(latlon_ring(SQUARE_8KM_M)))
    assert plan.area.is_convex
    for d in plan.drones:
        assert d.route_m == ()
        assert d.lanes == len(d.zigzag_m) // 2


def test_a_launch_inside_a_zone_is_refused() -> None:
    from mission.errors import InvalidFleet

    area = _area("1 hole")
    inside = area.frame.point_to_geodetic(*area.no_fly_m[0].centroid.coords[0])
    with pytest.raises(InvalidFleet, match="no-fly"):
        plan_fleet(area, drones=2, launch_deg=inside, coverage_radius_m=R_M, altitude_m=100.0,
                   speed_m_s=10.0)


@pytest.mark.parametrize("name", ["U", "3 holes", "no-fly across a strip border"])
def test_a_takeover_covers_what_the_failed_drone_left_and_keeps_out_of_the_zones(name) -> None:
    from mission.takeover import plan_takeover

    area = _area(name)
    plan = _plan(area)
    failed = 1
    own = plan.drones[failed]
    reached = len(own.path_m) // 2
    here = own.path_m[reached]
    t = plan_takeover(plan, failed=failed, alive=[0, 2], reached_index=reached, position_m=here,
                      successor_reached_index=-1)
    assert t.remainder_m is not None and t.extension_m
    flown = LineString([own.launch_m, *own.path_m[:reached + 1]])
    successor = LineString([plan.drones[t.successor].launch_m, *t.path_m])
    for zone in area.no_fly_m:
        assert successor.distance(zone) >= 0.45 * NoFly(()).margin_m
    sub = own.sub_area.polygon_m
    minx, miny, maxx, maxy = sub.bounds
    grid = np.mgrid[minx:maxx:GRID_M, miny:maxy:GRID_M].reshape(2, -1).T
    grid = grid[shapely.contains_xy(sub, grid[:, 0], grid[:, 1])]
    far = shapely.distance(shapely.points(grid), shapely.union_all([flown, successor]))
    assert float(np.max(far)) <= R_M + 0.5


@settings(max_examples=12, deadline=None)
@given(shape=areas_with_holes(), r_m=st.sampled_from([150.0, 300.0]), data=st.data())
def test_any_polygon_with_holes_is_covered_kept_out_of_and_split_by_its_shares(
        shape, r_m: float, data: st.DataObject) -> None:
    outline, holes = shape
    drones = data.draw(st.integers(min_value=1, max_value=4))
    props = data.draw(proportion_lists(drones))
    area = area_from_latlon(latlon_ring(outline), holes_deg=[latlon_ring(h) for h in holes])
    plan = plan_fleet(area, drones=drones, proportions=props, coverage_radius_m=r_m,
                      altitude_m=100.0, speed_m_s=10.0)
    points = sample_points(area.polygon_m, n_interior=1500, n_boundary=1500)
    far = distance_to_paths(points, _flown(plan))
    assert float(np.max(far)) <= r_m + 0.5
    for path in _flown(plan):
        for zone in area.no_fly_m:
            assert LineString(path).distance(zone) >= 0.45 * NoFly(()).margin_m
    for d, p in zip(plan.drones, props, strict=True):
        assert d.sub_area.area_m2 / area.area_m2 == pytest.approx(p, rel=0.01)
