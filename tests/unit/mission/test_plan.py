"""plan_fleet: the Table 2 numbers, launch handling, errors, and whole-area coverage."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Point

from mission.area import OperatingArea, area_from_geojson, area_from_latlon, rectangle_area
from mission.errors import InvalidArea, InvalidConfig, InvalidFleet
from mission.plan import (
    DEFAULT_TURN_TIME_S,
    MAX_EXTRA_TIME,
    MAX_LAUNCH_DISTANCE_M,
    count_turns,
    plan_fleet,
    sweep_end_s,
    total_time_s,
)
from mission.zigzag import path_length_m
from tests.shapes import (
    ANTIMERIDIAN_GEOJSON,
    TABLE2_CENTRE_DEG,
    convex_polygons,
    distance_to_paths,
    ellipse_latlon,
    metric_area,
    proportion_lists,
    sample_points,
)

TABLE2 = {"coverage_radius_m": 500.0, "altitude_m": 100.0, "speed_m_s": 10.0}


def _table2_area() -> OperatingArea:
    return rectangle_area(TABLE2_CENTRE_DEG, 10_000.0, 10_000.0)


def test_table2_five_strips_take_about_2100_s() -> None:
    plan = plan_fleet(_table2_area(), drones=5, **TABLE2)
    assert plan.min_width_m == pytest.approx(10_000.0)
    assert plan.lane_spacing_m == 1000.0
    lower_bound_s = 1.0e8 / (5 * 2 * 500.0 * 10.0)  # A / (n 2 R_d v) = 2000 s (DESIGN.md)
    for d in plan.drones:
        assert d.lanes == 2
        assert d.sub_area.area_m2 == pytest.approx(2.0e7)
        sweep_s = path_length_m(d.zigzag_m) / 10.0
        assert sweep_s == pytest.approx(2100.0)
        assert sweep_s >= lower_bound_s
        assert d.estimated_time_s == pytest.approx(
            d.path_length_m / 10.0 + d.turns * DEFAULT_TURN_TIME_S)


def test_default_launch_is_the_south_west_corner() -> None:
    plan = plan_fleet(_table2_area(), drones=5, **TABLE2)
    for d in plan.drones:
        assert d.launch_m == pytest.approx((-5000.0, -5000.0), abs=1e-6)
    nearest = min(plan.drones, key=lambda d: math.dist(d.zigzag_m[0], d.launch_m))
    assert math.dist(nearest.zigzag_m[0], nearest.launch_m) == pytest.approx(500.0)


def test_given_launch_point_and_zigzag_start_near_it() -> None:
    area = _table2_area()
    launch_deg = area.frame.point_to_geodetic(5200.0, 5100.0)  # outside, north-east
    plan = plan_fleet(area, drones=3, launch_deg=launch_deg, **TABLE2)
    for d in plan.drones:
        assert d.launch_m == pytest.approx((5200.0, 5100.0), abs=1e-6)
        corners = [p for p in d.zigzag_m if d.sub_area.polygon_m.exterior.distance(Point(p))
                   <= 500.0 + 1e-6]
        assert min(math.dist(p, d.launch_m) for p in corners) == pytest.approx(
            math.dist(d.zigzag_m[0], d.launch_m))
        assert d.path_length_m == pytest.approx(
            math.dist(d.launch_m, d.zigzag_m[0]) + path_length_m(d.zigzag_m))


def test_path_deg_round_trips_through_the_frame() -> None:
    plan = plan_fleet(area_from_geojson(ANTIMERIDIAN_GEOJSON), drones=2, **TABLE2)
    for k, d in enumerate(plan.drones):
        path_deg = plan.path_deg(k)
        assert len(path_deg) == len(d.path_m)
        for (lat, lon), xy in zip(path_deg, d.path_m, strict=True):
            assert -180.0 <= lon < 180.0
            assert plan.area.frame.point_to_local(lat, lon) == pytest.approx(xy, abs=1e-4)


def test_turns_count_heading_changes() -> None:
    assert count_turns([(0, 0), (1, 0), (2, 0)]) == 0
    assert count_turns([(0, 0), (1, 0), (1, 1), (0, 1)]) == 2
    plan = plan_fleet(_table2_area(), drones=5, **TABLE2)
    for d in plan.drones:
        # launch -> lane 1 -> connector -> lane 2: turns at the lane-1 start (unless the
        # launch is in line with lane 1), at both connector ends
        in_line = math.isclose(d.launch_m[0], d.zigzag_m[0][0], abs_tol=1e-6)
        assert d.turns == (2 if in_line else 3)


def test_proportions_shape_the_sub_areas() -> None:
    plan = plan_fleet(_table2_area(), drones=3, proportions=(0.5, 0.3, 0.2), **TABLE2)
    areas = [d.sub_area.area_m2 / 1e8 for d in plan.drones]
    assert areas == pytest.approx([0.5, 0.3, 0.2], rel=1e-6)


@pytest.mark.parametrize("launch_xy_m", [(-5200.0, 0.0), (5200.0, 0.0), (0.0, -5200.0),
                                         (0.0, 0.0)])
def test_unequal_shares_are_laid_out_so_the_sweep_ends_earliest(
        launch_xy_m: tuple[float, float]) -> None:
    area = _table2_area()
    launch_deg = area.frame.point_to_geodetic(*launch_xy_m)
    props = (0.5, 0.3, 0.2)
    plan = plan_fleet(area, drones=3, proportions=props, launch_deg=launch_deg, **TABLE2)
    assert [d.sub_area.area_m2 / 1e8 for d in plan.drones] == pytest.approx(list(props))
    assert [d.sub_area.index for d in plan.drones] == [0, 1, 2]
    # Every order of the shares across the area on theta_opt's lanes (the first plan tried)
    # ends no earlier, or flies more than MAX_EXTRA_TIME more than the shortest.
    end = sweep_end_s(plan.drones)
    others = [plan_fleet(area, drones=3, proportions=tuple(props[d] for d in order),
                         launch_deg=launch_deg, objective=lambda ps: 0.0, **TABLE2).drones
              for order in itertools.permutations(range(3))]
    shortest = min(total_time_s(o) for o in [*others, plan.drones])
    for other in others:
        if total_time_s(other) <= (1 + MAX_EXTRA_TIME) * shortest:
            assert end <= sweep_end_s(other) + 1e-6
    # The largest share is flown by the drone whose strip is nearest the launch point or
    # its neighbour: never from the far side.
    here = Point(*launch_xy_m)
    gaps = [d.sub_area.polygon_m.distance(here) for d in plan.drones]
    assert gaps[0] <= sorted(gaps)[1]


def test_one_drone_sweeps_everything() -> None:
    plan = plan_fleet(_table2_area(), drones=1, **TABLE2)
    (d,) = plan.drones
    assert d.lanes == 10
    assert d.sub_area.area_m2 == pytest.approx(1e8)


@pytest.mark.parametrize("drones", [0, -1])
def test_no_drones_is_an_error_naming_the_field(drones: int) -> None:
    with pytest.raises(InvalidFleet) as info:
        plan_fleet(_table2_area(), drones=drones, drones_field="--drones", **TABLE2)
    assert info.value.field == "--drones"


@pytest.mark.parametrize("props", [(0.5, 0.5), (0.5, 0.6, -0.1), (0.4, 0.4, 0.4)])
def test_bad_proportions_are_an_error_naming_the_field(props: tuple[float, ...]) -> None:
    with pytest.raises(InvalidFleet) as info:
        plan_fleet(_table2_area(), drones=3, proportions=props,
                   proportions_field="--proportions", **TABLE2)
    assert info.value.field == "--proportions"


def test_area_smaller_than_one_coverage_disk() -> None:
    radius = 500.0
    side = math.sqrt(math.pi) * radius  # square of exactly one disk's area
    fine = rectangle_area(TABLE2_CENTRE_DEG, side * 1.001, side * 1.001)
    plan_fleet(fine, drones=1, **TABLE2)
    small = rectangle_area(TABLE2_CENTRE_DEG, side * 0.999, side * 0.999)
    with pytest.raises(InvalidArea, match="smaller than one coverage disk") as info:
        plan_fleet(small, drones=1, **TABLE2)
    assert info.value.field == "area"


def test_lane_spacing_beyond_two_radii_is_refused() -> None:
    plan_fleet(_table2_area(), drones=2, lane_spacing_m=1000.0, **TABLE2)
    with pytest.raises(InvalidConfig) as info:
        plan_fleet(_table2_area(), drones=2, lane_spacing_m=1001.0, **TABLE2)
    assert info.value.field == "search.lane_spacing_m"


def test_narrower_lane_spacing_means_more_lanes() -> None:
    plan = plan_fleet(_table2_area(), drones=5, lane_spacing_m=600.0, **TABLE2)
    assert all(d.lanes == 3 for d in plan.drones)  # ceil((2000 - 1000) / 600) + 1


@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_the_fleet_covers_the_whole_area(data: st.DataObject) -> None:
    polygon = data.draw(convex_polygons(min_size_m=3000.0))
    drones = data.draw(st.integers(min_value=1, max_value=50))
    props = data.draw(proportion_lists(drones))
    radius = data.draw(st.floats(min_value=100.0, max_value=800.0))
    area = metric_area(polygon)
    if area.area_m2 < math.pi * radius**2:
        return
    plan = plan_fleet(area, drones=drones, proportions=props, coverage_radius_m=radius,
                      altitude_m=100.0, speed_m_s=10.0)
    assert len(plan.drones) == drones
    pts = sample_points(polygon, n_interior=800, n_boundary=400)
    dist = distance_to_paths(pts, [d.zigzag_m for d in plan.drones])
    assert np.max(dist) <= radius + 1e-6
    for d in plan.drones:
        assert d.path_m[0] == d.zigzag_m[0]
        assert d.estimated_time_s >= d.path_length_m / 10.0


def test_launch_farther_than_the_limit_is_taken_for_a_typo() -> None:
    area = _table2_area()
    near = area.frame.point_to_geodetic(5000.0 + 0.99 * MAX_LAUNCH_DISTANCE_M, 0.0)
    plan_fleet(area, drones=2, launch_deg=near, **TABLE2)
    far = area.frame.point_to_geodetic(5000.0 + 1.01 * MAX_LAUNCH_DISTANCE_M, 0.0)
    with pytest.raises(InvalidFleet, match="km from the area") as info:
        plan_fleet(area, drones=2, launch_deg=far, launch_field="--launch", **TABLE2)
    assert info.value.field == "--launch"
    with pytest.raises(InvalidFleet, match="km from the area"):  # lost minus sign
        plan_fleet(area, drones=2, launch_deg=(33.75, 150.70), **TABLE2)
    with pytest.raises(InvalidFleet, match="not a position"):
        plan_fleet(area, drones=2, launch_deg=(150.70, -33.75), **TABLE2)


def test_a_1000_vertex_area_for_50_drones() -> None:
    area = area_from_latlon(ellipse_latlon(1000))
    assert len(area.vertices_deg) == 1000
    plan = plan_fleet(area, drones=50, **TABLE2)
    assert plan.min_width_m == pytest.approx(7000.0, rel=1e-3)
    assert sum(d.sub_area.area_m2 for d in plan.drones) == pytest.approx(area.area_m2, rel=1e-9)
    pts = sample_points(area.polygon_m, n_interior=2000, n_boundary=2000)
    assert np.max(distance_to_paths(pts, [d.zigzag_m for d in plan.drones])) <= 500.0 + 1e-6
