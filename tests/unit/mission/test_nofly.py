"""mission.nofly: shortest paths round the zones, the nearest allowed point, detoured arcs."""

from __future__ import annotations

import math

import pytest
from shapely.geometry import LineString, Point, box

from mission.nofly import NAV_MARGIN_M, NoFly
from mission.search_arc import search_arc

SQUARE = box(-100.0, -100.0, 100.0, 100.0)
WALL = box(-10.0, -1000.0, 10.0, 1000.0)


def test_a_clear_leg_stays_straight_and_a_blocked_one_goes_round_the_corner() -> None:
    nf = NoFly([SQUARE])
    assert nf.path((-300.0, 200.0), (300.0, 200.0)) == ()
    via = nf.path((-300.0, 0.0), (300.0, 0.0))
    assert 2 <= len(via) <= 6  # over the (rounded) corners of one side
    assert all(y < -100.0 for _, y in via) or all(y > 100.0 for _, y in via)
    line = LineString([(-300.0, 0.0), *via, (300.0, 0.0)])
    assert line.distance(SQUARE) >= 0.5 * NAV_MARGIN_M
    # Shortest: round the square, a margin out, not much longer than the corners' path.
    corner = 2 * math.hypot(200.0, 100.0) + 200.0
    assert line.length == pytest.approx(corner, rel=0.02)


def test_the_path_goes_round_the_shorter_end_of_a_long_wall() -> None:
    nf = NoFly([WALL])
    line = LineString([(-50.0, 900.0), *nf.path((-50.0, 900.0), (50.0, 900.0)), (50.0, 900.0)])
    assert line.distance(WALL) > 0.0
    assert line.length < 500.0  # over the top (2 x ~110 m), not round the bottom (~3.8 km)


def test_between_two_zones() -> None:
    a, b = box(-100, -300, 100, -5), box(-100, 5, 100, 300)  # a 10 m gap: narrower than 2 margins
    nf = NoFly([a, b])
    line = LineString([(-200, 0), *nf.path((-200.0, 0.0), (200.0, 0.0)), (200, 0)])
    assert line.distance(a) > 0 and line.distance(b) > 0
    assert line.length > 800.0  # round, not through the gap


def test_nearest_allowed_moves_a_point_out_by_the_margin_and_leaves_others() -> None:
    nf = NoFly([SQUARE])
    assert nf.nearest_allowed((300.0, 0.0)) == (300.0, 0.0)
    x, y = nf.nearest_allowed((90.0, 0.0))
    assert y == pytest.approx(0.0, abs=1e-6) and 100.0 + NAV_MARGIN_M <= x <= 100.0 + 1.1 * (
        NAV_MARGIN_M)
    assert not nf.inside((x, y)) and nf.inside((90.0, 0.0))


def test_a_search_arc_into_a_zone_is_detoured_round_it() -> None:
    nf = NoFly([box(200.0, -100.0, 400.0, 100.0)])
    arc = search_arc((0.0, 0.0), 0.0, 250.0, 5.0)
    pts = nf.detour_samples([(float(x), float(y)) for x, y in arc.samples_m], arc.step_m)
    assert pts[0] == (0.0, 0.0) and pts[-1] == pytest.approx((0.0, 0.0), abs=1e-6)
    line = LineString(pts)
    assert line.distance(nf.zones_m[0]) >= 0.5 * NAV_MARGIN_M - 0.1
    steps = [math.dist(a, b) for a, b in zip(pts, pts[1:], strict=False)]
    assert max(steps) <= arc.step_m + 1e-6  # still a sample every step_m


def test_no_zones_is_free_and_cheap() -> None:
    nf = NoFly(())
    assert nf.clear((0, 0), (1e6, 0)) and nf.path((0, 0), (1, 1)) == ()
    assert nf.nearest_allowed((3.0, 4.0)) == (3.0, 4.0) and not nf.inside((0.0, 0.0))
    assert NoFly([SQUARE]) == NoFly([SQUARE]) and NoFly([SQUARE]) != nf
    assert Point(0, 0).within(NoFly([SQUARE]).keep_out_m)
