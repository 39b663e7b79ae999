"""Zigzag (seed Fig. 4): lanes, lane count, start corner, and full coverage within R_d."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Polygon

from mission.decomposition import decompose, optimal_sweep_direction, width_m
from mission.zigzag import lane_groups, lanes, path_length_m, zigzag
from tests.shapes import (
    DODECAGON_M,
    PENTAGON_M,
    SHAPES_M,
    SLIVER_M,
    SQUARE_10KM_M,
    TRIANGLE_M,
    convex_polygons,
    distance_to_paths,
    proportion_lists,
    sample_points,
)

R_M = 500.0


def _worst_gap_m(polygon: Polygon, path: tuple[tuple[float, float], ...], radius_m: float,
                 seed: int = 0) -> float:
    """How far beyond R_d the worst sampled point of the polygon lies (<= 0: covered)."""
    pts = sample_points(polygon, seed=seed)
    return float(np.max(distance_to_paths(pts, [path])) - radius_m)


def test_table2_strip_has_two_lanes_500m_inside() -> None:
    strip = decompose(SQUARE_10KM_M, [0.2] * 5)[2].polygon_m  # x in [-1000, 1000]
    d = optimal_sweep_direction(strip)
    lane_list = lanes(strip, d.direction_rad, 2 * R_M, R_M)
    xs = sorted(round(start[0], 6) for start, _ in lane_list)
    assert xs == [-500.0, 500.0]
    for start, end in lane_list:  # each lane runs the full 10 km: the corners need it
        assert abs(end[1] - start[1]) == pytest.approx(10_000.0)
    path = zigzag(strip, d.direction_rad, 2 * R_M, R_M)
    assert path_length_m(path) == pytest.approx(21_000.0)  # 2 lanes + 1 km connector


def test_square_lanes_are_evenly_spaced_and_alternate() -> None:
    d = optimal_sweep_direction(SQUARE_10KM_M)
    path = zigzag(SQUARE_10KM_M, d.direction_rad, 2 * R_M, R_M)
    groups = lane_groups(path, d.direction_rad)
    assert len(groups) == 10  # ceil(10 km / 1 km)
    u = np.array([math.cos(d.direction_rad), math.sin(d.direction_rad)])
    along = [float(np.dot(np.subtract(path[g[1]], path[g[0]]), u)) for g in groups]
    assert all(a * b < 0 for a, b in zip(along, along[1:], strict=False))  # alternating
    n = np.array([-u[1], u[0]])
    heights = sorted(float(np.dot(path[g[0]], n)) for g in groups)
    assert np.diff(heights) == pytest.approx([1000.0] * 9)
    assert heights[0] == pytest.approx(-4500.0) and heights[-1] == pytest.approx(4500.0)


def test_narrow_area_gets_one_centre_lane() -> None:
    d = optimal_sweep_direction(SLIVER_M)  # 400 m wide < 2 R_d
    lane_list = lanes(SLIVER_M, d.direction_rad, 2 * R_M, R_M)
    assert len(lane_list) == 1
    (start, end), = lane_list
    centre_line = LineString([start, end])
    assert centre_line.distance(SLIVER_M.exterior) == pytest.approx(200.0, abs=1e-6)
    assert _worst_gap_m(SLIVER_M, zigzag(SLIVER_M, d.direction_rad, 2 * R_M, R_M), R_M) <= 1e-6


@pytest.mark.parametrize("corner", [(-5000.0, -5000.0), (5000.0, -5000.0), (5000.0, 5000.0),
                                    (-5000.0, 5000.0)])
def test_start_is_the_corner_nearest_the_launch(corner: tuple[float, float]) -> None:
    d = optimal_sweep_direction(SQUARE_10KM_M)
    launch = (corner[0] * 1.2, corner[1] * 1.2)
    path = zigzag(SQUARE_10KM_M, d.direction_rad, 2 * R_M, R_M, start_near_m=launch)
    assert path[0] == pytest.approx((corner[0] * 0.9, corner[1]), abs=1e-6) or \
        path[0] == pytest.approx((corner[0], corner[1] * 0.9), abs=1e-6)


@pytest.mark.parametrize("name", SHAPES_M)
def test_canonical_shapes_are_covered(name: str) -> None:
    polygon = SHAPES_M[name]
    d = optimal_sweep_direction(polygon)
    path = zigzag(polygon, d.direction_rad, 2 * R_M, R_M)
    assert _worst_gap_m(polygon, path, R_M) <= 1e-6


def test_lanes_clipped_to_the_polygon_would_leave_corners_uncovered() -> None:
    """Why lane ends are extended: clipping each lane to its chord misses slanted corners."""
    for polygon in (TRIANGLE_M, PENTAGON_M, DODECAGON_M):
        d = optimal_sweep_direction(polygon)
        clipped: list[tuple[float, float]] = []
        for start, end in lanes(polygon, d.direction_rad, 2 * R_M, R_M):
            long = LineString([np.subtract(start, np.multiply(1e5, np.subtract(end, start))),
                               np.add(end, np.multiply(1e5, np.subtract(end, start)))])
            chord = long.intersection(polygon)
            if not chord.is_empty and chord.length > 0:
                clipped.extend(chord.coords)
        assert _worst_gap_m(polygon, tuple(clipped), R_M) > 10.0
        assert _worst_gap_m(polygon, zigzag(polygon, d.direction_rad, 2 * R_M, R_M), R_M) <= 1e-6


def test_spacing_wider_than_two_radii_leaves_gaps() -> None:
    """The coverage check is not vacuous: 2.5 R_d spacing fails it."""
    d = optimal_sweep_direction(SQUARE_10KM_M)
    path = zigzag(SQUARE_10KM_M, d.direction_rad, 2.5 * R_M, R_M)
    # 9 lanes respaced to 1125 m: points midway are 562.5 m from a lane, 62.5 m beyond R_d.
    assert _worst_gap_m(SQUARE_10KM_M, path, R_M) > 50.0


@settings(max_examples=150, deadline=None)
@given(polygon=convex_polygons(), radius=st.floats(min_value=50.0, max_value=3000.0),
       spacing_factor=st.sampled_from([2.0, 1.5, 1.0]),
       start=st.tuples(st.floats(-2e4, 2e4), st.floats(-2e4, 2e4)),
       seed=st.integers(0, 1000))
def test_every_point_is_within_r_of_the_zigzag(
    polygon: Polygon, radius: float, spacing_factor: float, start: tuple[float, float], seed: int
) -> None:
    d = optimal_sweep_direction(polygon)
    spacing = spacing_factor * radius
    path = zigzag(polygon, d.direction_rad, spacing, radius, start_near_m=start)
    assert _worst_gap_m(polygon, path, radius, seed=seed) <= 1e-6
    n_lanes = len(lanes(polygon, d.direction_rad, spacing, radius))
    assert len(lane_groups(path, d.direction_rad)) == n_lanes
    width = width_m(polygon, d.normal_rad)
    if spacing_factor == 2.0:
        assert n_lanes <= max(1, math.ceil(width / spacing - 1e-9))
    else:
        assert n_lanes <= max(1, math.ceil((width - 2 * radius) / spacing - 1e-9) + 1)


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_every_sub_area_is_covered_by_its_own_zigzag(data: st.DataObject) -> None:
    polygon = data.draw(convex_polygons())
    drones = data.draw(st.integers(min_value=1, max_value=50))
    props = data.draw(proportion_lists(drones))
    radius = data.draw(st.floats(min_value=100.0, max_value=1000.0))
    for sub in decompose(polygon, props):
        path = zigzag(sub.polygon_m, sub.direction.direction_rad, 2 * radius, radius)
        pts = sample_points(sub.polygon_m, n_interior=60, n_boundary=60)
        assert np.max(distance_to_paths(pts, [path])) <= radius + 1e-6
        width = width_m(sub.polygon_m, sub.direction.normal_rad)
        assert len(lane_groups(path, sub.direction.direction_rad)) <= max(
            1, math.ceil(width / (2 * radius) - 1e-9))
