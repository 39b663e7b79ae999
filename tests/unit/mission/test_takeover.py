"""Takeover (seed section 3.2): a neighbour sweeps what a failed drone left, by moving the
dividing line; flown paths plus the successor's extension cover the whole area."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, Polygon

from mission.area import rectangle_area
from mission.errors import InvalidFleet
from mission.plan import FleetPlan, plan_fleet
from mission.takeover import (
    choose_successor,
    completed_lanes,
    path_left_m,
    plan_takeover,
    shared_border_m,
    takeover_path,
    undo_on_return,
    unswept_remainder,
)
from tests.shapes import (
    TABLE2_CENTRE_DEG,
    convex_polygons,
    distance_to_paths,
    metric_area,
    proportion_lists,
    sample_points,
)

R_M = 500.0


def _table2_plan(drones: int = 5) -> FleetPlan:
    area = rectangle_area(TABLE2_CENTRE_DEG, 10_000.0, 10_000.0)
    return plan_fleet(area, drones=drones, coverage_radius_m=R_M, altitude_m=100.0,
                      speed_m_s=10.0)


def test_nothing_flown_leaves_the_whole_sub_area() -> None:
    plan = _table2_plan()
    d = plan.drones[2]
    remainder = unswept_remainder(d, -1, d.launch_m, R_M)
    assert remainder is not None
    assert remainder.equals(d.sub_area.polygon_m)


def test_everything_flown_leaves_nothing() -> None:
    plan = _table2_plan()
    d = plan.drones[2]
    assert unswept_remainder(d, len(d.path_m) - 1, d.path_m[-1], R_M) is None


def test_after_the_first_lane_the_far_half_of_a_strip_remains() -> None:
    plan = _table2_plan()
    d = plan.drones[2]  # 2 km strip, lanes 500 m in from each side
    assert completed_lanes(d, 0, d.path_m[0]) == 0
    remainder = unswept_remainder(d, 1, d.path_m[1], R_M)
    assert remainder is not None
    assert remainder.area == pytest.approx(1.0e7)
    assert remainder.convex_hull.area == pytest.approx(remainder.area)
    # the second lane lies inside the remainder, the first 500 m outside it
    assert remainder.distance(Point(d.path_m[2])) == pytest.approx(0.0)
    assert remainder.exterior.distance(Point(d.path_m[0])) == pytest.approx(500.0)


def test_lane_end_reached_but_not_yet_reported() -> None:
    plan = _table2_plan()
    d = plan.drones[2]
    near_end = (d.path_m[1][0] + 0.5, d.path_m[1][1])
    assert completed_lanes(d, 0, d.path_m[1]) == 1  # at the end, not yet reported
    assert completed_lanes(d, 0, near_end) == 0
    assert completed_lanes(d, 0, near_end, reached_tolerance_m=1.0) == 1
    assert completed_lanes(d, 0, (d.path_m[1][0], d.path_m[1][1] - 50.0),
                           reached_tolerance_m=1.0) == 0


def test_remainder_shrinks_as_the_drone_progresses() -> None:
    plan = _table2_plan(drones=1)
    d = plan.drones[0]
    areas = []
    for i in range(-1, len(d.path_m)):
        r = unswept_remainder(d, i, d.path_m[max(i, 0)], R_M)
        areas.append(0.0 if r is None else r.area)
    assert areas == sorted(areas, reverse=True)
    assert areas[0] == pytest.approx(1.0e8) and areas[-1] == 0.0


def test_successor_is_an_adjacent_neighbour_first() -> None:
    plan = _table2_plan()
    assert choose_successor(2, [0, 1, 3, 4], plan) in (1, 3)
    assert choose_successor(0, [1, 2, 3, 4], plan) == 1
    assert choose_successor(2, [0, 3, 4], plan) == 3
    # both neighbours gone: the nearest sub-area (drone 0 or 4 are 2 strips away; 4 is the
    # only one left on that side)
    assert choose_successor(2, [0, 4], plan) in (0, 4)
    assert choose_successor(1, [3, 4], plan) == 3


def test_successor_sweeps_beside_the_failed_drone_whatever_the_indices() -> None:
    """Unequal shares: the plan lays the drones across the area in the order that ends the
    sweep first, so drone i + 1 need not sweep beside drone i."""
    area = metric_area(Polygon([(0, 0), (6000, 0), (6000, 4000), (0, 4000)]), 10.0, 20.0)
    plan = plan_fleet(area, drones=3, proportions=(0.4, 0.2, 0.4), coverage_radius_m=250.0,
                      altitude_m=100.0, speed_m_s=10.0)
    centres = [d.sub_area.polygon_m.centroid for d in plan.drones]
    across = plan.drones[0].sub_area.direction.direction_rad + math.pi / 2
    order = sorted(range(3), key=lambda k: centres[k].x * math.cos(across)
                   + centres[k].y * math.sin(across))
    assert order[1] != 1  # the 0.2 share in the middle: this plan permutes the drones
    middle, ends = order[1], (order[0], order[2])
    for failed in ends:
        other = ends[1] if failed == ends[0] else ends[0]
        # drone failed +- 1 may be the far end; the one beside it is the middle one
        assert choose_successor(failed, [middle, other], plan) == middle
        assert choose_successor(failed, [other], plan) == other  # the nearest left


def test_successor_prefers_the_less_loaded_neighbour() -> None:
    plan = _table2_plan()
    t1, t3 = plan.drones[1].estimated_time_s, plan.drones[3].estimated_time_s
    assert choose_successor(2, [1, 3], plan) == (1 if t1 <= t3 else 3)


def test_successor_is_the_neighbour_on_the_unswept_side() -> None:
    plan = _table2_plan()
    d = plan.drones[2]
    remainder = unswept_remainder(d, 1, d.path_m[1], R_M)  # first lane flown
    assert remainder is not None
    touching = [k for k in (1, 3)
                if plan.drones[k].sub_area.polygon_m.distance(remainder) < 1e-6]
    assert len(touching) == 1
    assert choose_successor(2, [0, 1, 3, 4], plan, remainder_m=remainder) == touching[0]
    t = plan_takeover(plan, failed=2, alive=[0, 1, 3, 4], reached_index=1,
                      position_m=d.path_m[1], successor_reached_index=-1)
    assert t.successor == touching[0]


def test_no_one_left_is_an_error() -> None:
    with pytest.raises(InvalidFleet):
        choose_successor(2, [2], _table2_plan())


def test_takeover_path_starts_near_the_successor() -> None:
    plan = _table2_plan()
    d = plan.drones[2]
    remainder = unswept_remainder(d, 1, d.path_m[1], R_M)
    assert remainder is not None
    start = plan.drones[3].path_m[-1]
    path = takeover_path(remainder, plan.sweep_direction_rad, plan.lane_spacing_m, R_M, start)
    assert math.dist(path[0], start) == min(math.dist(p, start) for p in path)


def test_without_the_extension_the_failed_strip_has_a_gap() -> None:
    """The coverage check of the property test below can fail: drop the extension."""
    plan = _table2_plan()
    d = plan.drones[2]
    flown = [d.launch_m, *d.path_m[:2]]  # first lane done, then the drone stops
    t = plan_takeover(plan, failed=2, alive=[0, 1, 3, 4], reached_index=1,
                      position_m=d.path_m[1], successor_reached_index=-1)
    pts = sample_points(d.sub_area.polygon_m)
    assert np.max(distance_to_paths(pts, [flown])) > 400.0
    assert np.max(distance_to_paths(pts, [flown, t.extension_m])) <= R_M + 1e-6


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_flown_paths_and_the_extension_cover_the_whole_area(data: st.DataObject) -> None:
    polygon = data.draw(convex_polygons(min_size_m=3000.0))
    drones = data.draw(st.integers(min_value=2, max_value=12))
    props = data.draw(proportion_lists(drones))
    radius = data.draw(st.floats(min_value=100.0, max_value=800.0))
    area = metric_area(polygon, 10.0, 20.0)
    if area.area_m2 < math.pi * radius**2:
        return
    plan = plan_fleet(area, drones=drones, proportions=props, coverage_radius_m=radius,
                      altitude_m=100.0, speed_m_s=10.0)
    failed = data.draw(st.integers(min_value=0, max_value=drones - 1))
    d = plan.drones[failed]
    reached = data.draw(st.integers(min_value=-1, max_value=len(d.path_m) - 1))
    frac = data.draw(st.floats(min_value=0.0, max_value=1.0))
    a = d.launch_m if reached < 0 else d.path_m[reached]
    b = d.path_m[min(reached + 1, len(d.path_m) - 1)]
    position = (a[0] + frac * (b[0] - a[0]), a[1] + frac * (b[1] - a[1]))
    flown = [d.launch_m, *d.path_m[:reached + 1], position]

    alive = [k for k in range(drones) if k != failed]
    t = plan_takeover(plan, failed=failed, alive=alive, reached_index=reached,
                      position_m=position, successor_reached_index=-1)
    assert t.successor in alive
    def beside(k: int) -> bool:
        return shared_border_m(plan.drones[k].sub_area.polygon_m, d.sub_area.polygon_m) > 1.0

    if not beside(t.successor):
        assert not any(beside(k) for k in alive)
    if t.remainder_m is not None:
        assert t.remainder_m.convex_hull.area == pytest.approx(t.remainder_m.area, rel=1e-9)
        # snapped to 1 mm: GEOS's exact difference of these two polygons, which share two
        # edges, returned 78 % of the remainder (an example hypothesis found)
        outside = shapely.difference(t.remainder_m, d.sub_area.polygon_m, grid_size=1e-3)
        assert outside.area <= 1e-6 * d.sub_area.area_m2
    assert t.path_m[:len(plan.drones[t.successor].path_m)] == plan.drones[t.successor].path_m

    paths = [plan.drones[k].path_m for k in alive] + [flown, t.extension_m]
    pts = sample_points(polygon, n_interior=500, n_boundary=300)
    assert np.max(distance_to_paths(pts, paths)) <= radius + 1e-6
    # and the failed sub-area alone is covered by what it flew plus the extension
    sub_pts = sample_points(d.sub_area.polygon_m, n_interior=300, n_boundary=200)
    assert np.max(distance_to_paths(sub_pts, [flown, t.extension_m])) <= radius + 1e-6


# A returned drone's own lane along y = 0 (0..1000 m), its successor's path: its own lane
# (two waypoints) then an extension of 1000 m starting 100 m from its end.
OWN = ((0.0, 0.0), (1000.0, 0.0))
SUCCESSOR = ((0.0, 500.0), (1000.0, 500.0), (1000.0, 400.0), (0.0, 400.0))


def test_path_left_counts_the_leg_under_way_and_the_rest() -> None:
    assert path_left_m(SUCCESSOR, 1, (400.0, 500.0)) == pytest.approx(600 + 100 + 1000)
    assert path_left_m(SUCCESSOR, 4, (0.0, 400.0)) == 0.0


def _undo(position_m: tuple[float, float], resume_m: tuple[float, float], *,
          successor_index: int = 1) -> bool:
    return undo_on_return(returned_path_m=OWN, resume_index=1, resume_m=resume_m,
                          returned_position_m=position_m, successor_path_m=SUCCESSOR,
                          successor_index=successor_index, extension_start=2)


def test_a_takeover_is_undone_when_the_returned_drone_flies_less() -> None:
    # The extension flies 100 + 1000 m. The returned drone flies back to where it was last
    # seen (its unseen stretch is swept again), then the rest of its lane from there.
    assert _undo((99.0, 0.0), (0.0, 0.0)) is True  # 99 + 1000 m
    assert _undo((500.0, 0.0), (400.0, 0.0)) is True  # 100 + 600 m


def test_a_takeover_is_kept_when_the_successor_flies_less() -> None:
    assert _undo((101.0, 0.0), (0.0, 0.0)) is False  # 101 + 1000 m
    assert _undo((1000.0, 0.0), (0.0, 0.0)) is False  # flew its lane unseen: 2000 m


def test_an_extension_begun_is_kept() -> None:
    assert _undo((500.0, 0.0), (500.0, 0.0), successor_index=2) is False
