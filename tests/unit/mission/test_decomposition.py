"""Decomposition (seed eq. 8-10, Table 1): the minimum-width direction and slices by proportion."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely import affinity
from shapely.geometry import Polygon
from shapely.ops import unary_union

from mission.decomposition import (
    SweepDirection,
    decompose,
    optimal_sweep_direction,
    width_m,
)
from mission.errors import InvalidFleet
from tests.shapes import (
    DODECAGON_M,
    PENTAGON_M,
    RECT_8X3KM_M,
    SHAPES_M,
    SLIVER_M,
    SQUARE_10KM_M,
    TRIANGLE_M,
    convex_polygons,
    proportion_lists,
)


def _brute_force_min_width(polygon: Polygon) -> float:
    """Independent check: rotate with shapely so each edge lies flat, take the bbox height."""
    coords = list(polygon.exterior.coords)
    best = math.inf
    for (x0, y0), (x1, y1) in itertools.pairwise(coords):
        if (x0, y0) == (x1, y1):
            continue
        angle = math.degrees(math.atan2(y1 - y0, x1 - x0))
        rotated = affinity.rotate(polygon, -angle, origin=(x0, y0))
        _, miny, _, maxy = rotated.bounds
        best = min(best, maxy - miny)
    return best


def test_width_of_the_square() -> None:
    assert width_m(SQUARE_10KM_M, 0.0) == pytest.approx(10_000.0)
    assert width_m(SQUARE_10KM_M, math.pi / 4) == pytest.approx(10_000.0 * math.sqrt(2))


def test_rectangle_lanes_run_along_the_long_side() -> None:
    d = optimal_sweep_direction(RECT_8X3KM_M)  # 8 km east-west, 3 km north-south
    assert d.min_width_m == pytest.approx(3000.0)
    assert d.direction_rad == pytest.approx(0.0, abs=1e-12)
    assert d.bearing_deg == pytest.approx(90.0)  # lanes run east-west


def test_sliver_lanes_run_along_its_30_deg_axis() -> None:
    d = optimal_sweep_direction(SLIVER_M)
    assert d.min_width_m == pytest.approx(400.0)
    assert d.direction_rad == pytest.approx(math.pi / 6)
    assert d.bearing_deg == pytest.approx(60.0)


def test_bearing_of_north_south_lanes_is_zero() -> None:
    assert SweepDirection(direction_rad=math.pi / 2, min_width_m=1.0).bearing_deg == 0.0
    assert SweepDirection(direction_rad=3 * math.pi / 4, min_width_m=1.0).bearing_deg == 135.0


def _assert_minimum_width(polygon: Polygon) -> None:
    d = optimal_sweep_direction(polygon)
    assert 0.0 <= d.direction_rad < math.pi
    assert width_m(polygon, d.normal_rad) == pytest.approx(d.min_width_m, rel=1e-9)
    samples = [width_m(polygon, t) for t in np.linspace(0.0, math.pi, 360, endpoint=False)]
    assert min(samples) >= d.min_width_m * (1 - 1e-9)
    assert d.min_width_m == pytest.approx(_brute_force_min_width(polygon), rel=1e-9)


@pytest.mark.parametrize("name", SHAPES_M)
def test_canonical_shapes_attain_the_minimum_width(name: str) -> None:
    _assert_minimum_width(SHAPES_M[name])


@settings(max_examples=150, deadline=None)
@given(convex_polygons())
def test_sweep_direction_attains_the_minimum_width(polygon: Polygon) -> None:
    _assert_minimum_width(polygon)


def _assert_tiling(polygon: Polygon, proportions: tuple[float, ...]) -> None:
    subs = decompose(polygon, proportions)
    total = polygon.area
    assert len(subs) == len(proportions)
    union = unary_union([s.polygon_m for s in subs])
    assert union.symmetric_difference(polygon).area <= 1e-6 * total
    assert union.area == pytest.approx(total, rel=1e-6)
    for i, s in enumerate(subs):
        assert s.index == i
        assert s.proportion == pytest.approx(proportions[i], rel=1e-12)
        assert s.polygon_m.is_valid
        assert s.polygon_m.area == pytest.approx(proportions[i] * total, rel=1e-6)
        assert s.area_m2 == pytest.approx(s.polygon_m.area)
        assert s.polygon_m.convex_hull.area == pytest.approx(s.polygon_m.area, rel=1e-9)
    for a, b in itertools.combinations(subs, 2):
        assert a.polygon_m.intersection(b.polygon_m).area <= 1e-9 * total
    # ordered along the normal: each centroid is higher than the previous one
    n = subs[0].direction.normal_rad
    heights = [s.polygon_m.centroid.x * math.cos(n) + s.polygon_m.centroid.y * math.sin(n)
               for s in subs]
    assert heights == sorted(heights)


@settings(max_examples=120, deadline=None)
@given(st.data())
def test_sub_areas_tile_the_area_in_proportion(data: st.DataObject) -> None:
    polygon = data.draw(convex_polygons())
    drones = data.draw(st.integers(min_value=1, max_value=50))
    _assert_tiling(polygon, data.draw(proportion_lists(drones)))


@pytest.mark.parametrize("polygon", [SQUARE_10KM_M, TRIANGLE_M, PENTAGON_M, DODECAGON_M])
def test_canonical_shapes_tile(polygon: Polygon) -> None:
    _assert_tiling(polygon, (0.2, 0.2, 0.2, 0.2, 0.2))
    _assert_tiling(polygon, (0.5, 0.1, 0.4))


def test_table2_square_gives_five_2km_strips() -> None:
    subs = decompose(SQUARE_10KM_M, [0.2] * 5)
    for s in subs:
        minx, miny, maxx, maxy = s.polygon_m.bounds
        widths = sorted([maxx - minx, maxy - miny])
        assert widths == pytest.approx([2000.0, 10_000.0])
        assert optimal_sweep_direction(s.polygon_m).min_width_m == pytest.approx(2000.0)


def test_sub_areas_keep_the_parent_sweep_direction() -> None:
    """Seed 3.1: the slices' minimum-width direction is the parent's (cuts along it)."""
    parent = optimal_sweep_direction(PENTAGON_M)
    for s in decompose(PENTAGON_M, [0.25] * 4):
        assert s.direction == parent
        assert width_m(s.polygon_m, parent.normal_rad) <= parent.min_width_m


def test_a_given_direction_is_used() -> None:
    d = SweepDirection(direction_rad=math.pi / 2, min_width_m=width_m(RECT_8X3KM_M, 0.0))
    subs = decompose(RECT_8X3KM_M, [0.5, 0.5], direction=d)
    bounds = sorted(s.polygon_m.bounds for s in subs)  # cut along x = 0: west and east halves
    assert bounds[0] == pytest.approx((-4000.0, -1500.0, 0.0, 1500.0), abs=1e-6)
    assert bounds[1] == pytest.approx((0.0, -1500.0, 4000.0, 1500.0), abs=1e-6)


@pytest.mark.parametrize("bad", [[], [0.5, 0.0, 0.5], [0.5, -0.1, 0.6], [math.nan, 1.0]])
def test_bad_proportions_are_refused(bad: list[float]) -> None:
    with pytest.raises(InvalidFleet) as info:
        decompose(SQUARE_10KM_M, bad)
    assert info.value.field == "proportions"


def test_a_share_too_small_for_any_area_is_refused() -> None:
    with pytest.raises(InvalidFleet, match="empty sub-area"):
        decompose(SQUARE_10KM_M, [1e-300, 1.0])
