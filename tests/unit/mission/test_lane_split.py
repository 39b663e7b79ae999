"""The fleet sharing one zigzag of the whole area (fleet.split = "lanes", mission.lane_split)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Point
from shapely.ops import unary_union

from mission.area import area_from_latlon, rectangle_area
from mission.config import config_from_toml
from mission.errors import InvalidConfig
from mission.lane_split import cut_by_length
from mission.plan import plan_fleet
from mission.zigzag import path_length_m
from tests.shapes import (
    L_SHAPE_M,
    TABLE2_CENTRE_DEG,
    convex_polygons,
    distance_to_paths,
    latlon_ring,
    metric_area,
    proportion_lists,
    sample_points,
)

FLEET = {"coverage_radius_m": 500.0, "altitude_m": 100.0, "speed_m_s": 10.0}


def test_cuts_fall_at_the_shares_of_the_length_and_keep_the_corners_between() -> None:
    path = [(0.0, 0.0), (10.0, 0.0), (10.0, 2.0), (0.0, 2.0)]  # 22 m
    pieces = cut_by_length(path, [0.5, 0.25, 0.25])
    assert pieces == [((0.0, 0.0), (10.0, 0.0), (10.0, 1.0)),
                      ((10.0, 1.0), (10.0, 2.0), (5.5, 2.0)),
                      ((5.5, 2.0), (0.0, 2.0))]


def test_strips_a_third_of_a_lane_too_wide_fly_their_lanes_shared_instead() -> None:
    # 4 strips 1625 m wide take 2 lanes each (8); the whole 6.5 km takes 7.
    area = rectangle_area(TABLE2_CENTRE_DEG, 10_000.0, 6_500.0)
    strips = plan_fleet(area, drones=4, launch_deg=TABLE2_CENTRE_DEG, **FLEET)
    lanes = plan_fleet(area, drones=4, launch_deg=TABLE2_CENTRE_DEG, split="lanes", **FLEET)
    sweep_m = [path_length_m(d.zigzag_m) for d in lanes.drones]
    assert sweep_m == pytest.approx([sweep_m[0]] * 4)
    strips_m = sum(path_length_m(d.zigzag_m) for d in strips.drones)
    assert sum(sweep_m) < 0.9 * strips_m
    assert max(d.estimated_time_s for d in lanes.drones) < max(
        d.estimated_time_s for d in strips.drones)


def test_unequal_shares_are_shares_of_the_sweep() -> None:
    area = rectangle_area(TABLE2_CENTRE_DEG, 9_000.0, 7_000.0)
    props = (0.4, 0.3, 0.2, 0.1)
    plan = plan_fleet(area, drones=4, proportions=props, split="lanes", **FLEET)
    sweep_m = np.array([path_length_m(d.zigzag_m) for d in plan.drones])
    assert sweep_m / sweep_m.sum() == pytest.approx(props, abs=1e-9)
    for d in plan.drones:
        assert d.sub_area.proportion == props[d.drone]


@settings(max_examples=40, deadline=None)
@given(st.data())
def test_every_point_is_in_a_drones_sub_area_within_r_of_its_own_sweep(
        data: st.DataObject) -> None:
    polygon = data.draw(convex_polygons(min_size_m=3000.0))
    drones = data.draw(st.integers(min_value=1, max_value=8))
    props = data.draw(proportion_lists(drones))
    radius = data.draw(st.floats(min_value=150.0, max_value=800.0))
    area = metric_area(polygon)
    if area.area_m2 < math.pi * radius**2:
        return
    plan = plan_fleet(area, drones=drones, proportions=props, coverage_radius_m=radius,
                      altitude_m=100.0, speed_m_s=10.0, split="lanes")
    pts = sample_points(polygon, n_interior=600, n_boundary=300)
    assert np.max(distance_to_paths(pts, [d.zigzag_m for d in plan.drones])) <= radius + 1e-6
    covered = unary_union([d.sub_area.polygon_m for d in plan.drones])
    # slivers along the outline of at most the 1 mm grid the regions are snapped to
    assert polygon.difference(covered).area <= 1e-6 * polygon.area + 1e-3 * polygon.length
    for d in plan.drones:
        own = np.array([p for p in pts if d.sub_area.polygon_m.covers(Point(p))])
        if len(own):
            assert np.max(distance_to_paths(own, [d.zigzag_m])) <= radius * 1.001
        assert d.path_m[0] == d.zigzag_m[0]
    starts = {d.zigzag_m[0] for d in plan.drones if len(d.zigzag_m) > 1}
    ends = {d.zigzag_m[-1] for d in plan.drones if len(d.zigzag_m) > 1}
    assert len(starts) == len(ends) == sum(1 for d in plan.drones if len(d.zigzag_m) > 1)


def test_a_non_convex_area_or_an_unknown_split_is_refused_by_name() -> None:
    area = area_from_latlon(latlon_ring(L_SHAPE_M))
    plan_fleet(area, drones=3, **FLEET)  # strips: the general decomposition
    with pytest.raises(InvalidConfig) as info:
        plan_fleet(area, drones=3, split="lanes", **FLEET)
    assert info.value.field == "fleet.split" and "strips" in info.value.fix
    with pytest.raises(InvalidConfig) as info:
        plan_fleet(area, drones=3, split="rows", **FLEET)
    assert info.value.field == "fleet.split"


def test_the_config_names_a_bad_split() -> None:
    assert config_from_toml('[fleet]\nsplit = "lanes"\n').fleet.split == "lanes"
    with pytest.raises(InvalidConfig) as info:
        config_from_toml('[fleet]\nsplit = "rows"\n')
    assert info.value.field == "fleet.split" and "lanes" in info.value.fix


@pytest.mark.parametrize("height_m", [4_000.0, 6_500.0])
def test_auto_keeps_the_split_whose_sweep_ends_first(height_m) -> None:
    # 4 km: strips end first (one lane each across, no transit along a shared zigzag);
    # 6.5 km: the cut zigzag (7 lanes against 8)
    area = rectangle_area(TABLE2_CENTRE_DEG, 10_000.0, height_m)
    ends = {split: max(d.estimated_time_s for d in plan_fleet(
        area, drones=4, launch_deg=TABLE2_CENTRE_DEG, split=split, **FLEET).drones)
        for split in ("strips", "lanes", "auto")}
    assert ends["auto"] == min(ends["strips"], ends["lanes"])
