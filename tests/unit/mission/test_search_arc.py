"""The search arc of seed Fig. 7: shape, length, sampling and that it finds the cluster."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree
from shapely.geometry import box

from mission.search_arc import best_spot, open_side, search_arc, side_search_arc

pytestmark = pytest.mark.unit

R_M = 500.0


def _dist_to_polyline(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    a, b = poly[:-1], poly[1:]
    ab = b - a
    t = np.einsum("pkj,kj->pk", points[:, None, :] - a[None], ab) / np.einsum("kj,kj->k", ab, ab)
    t = np.clip(t, 0.0, 1.0)
    foot = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - foot, axis=-1).min(axis=1)


def test_table2_arc_length():
    arc = search_arc((0.0, 0.0), 0.0, R_M, 5.0)
    assert arc.length_m == pytest.approx(2 * R_M + math.pi * R_M)
    assert arc.length_m == pytest.approx(2571, abs=1)
    # The waypoint polyline is slightly shorter than the true path (chords), within 0.1 %.
    poly = np.linalg.norm(np.diff(arc.waypoints_m, axis=0), axis=1).sum()
    assert 0.999 * arc.length_m < poly <= arc.length_m


def test_shape_heading_east_goes_right_ahead_left_and_back():
    e = np.array([1000.0, -200.0])
    arc = search_arc(e, 0.0, R_M, 5.0)
    w = arc.waypoints_m
    np.testing.assert_allclose(w[0], e)
    np.testing.assert_allclose(w[1], e + [0.0, -R_M], atol=1e-9)  # right of east is south
    np.testing.assert_allclose(w[-2], e + [0.0, R_M], atol=1e-9)  # then the left side point
    np.testing.assert_allclose(w[-1], e)  # back to the breakpoint
    # The semicircle waypoints lie on the disk edge, all in front of E, through straight ahead.
    on_arc = w[1:-1]
    np.testing.assert_allclose(np.linalg.norm(on_arc - e, axis=1), R_M)
    assert (on_arc[:, 0] - e[0] >= -1e-9).all()
    ahead = arc.point_at(R_M + math.pi * R_M / 2)
    np.testing.assert_allclose(ahead, e + [R_M, 0.0], atol=1e-9)
    assert _dist_to_polyline(ahead[None], w)[0] < 1.0
    # Counter-clockwise about E: the polar angle rises from -90 to +90 degrees.
    ang = np.arctan2(on_arc[:, 1] - e[1], on_arc[:, 0] - e[0])
    assert (np.diff(ang) > 0).all()


def test_waypoints_are_sparse_and_within_a_metre_of_the_true_arc():
    arc = search_arc((0.0, 0.0), 0.3, R_M, 5.0)
    assert len(arc.waypoints_m) < 40
    dense = arc.point_at(np.linspace(0.0, arc.length_m, 5000))
    assert _dist_to_polyline(dense, arc.waypoints_m).max() < 1.0
    tighter = search_arc((0.0, 0.0), 0.3, R_M, 5.0, chord_error_m=0.1)
    assert _dist_to_polyline(dense, tighter.waypoints_m).max() < 0.1


@settings(max_examples=60, deadline=None)
@given(
    heading=st.floats(-math.pi, math.pi),
    radius=st.floats(50.0, 2000.0),
    step=st.floats(1.0, 60.0),
    ex=st.floats(-1e4, 1e4),
    ey=st.floats(-1e4, 1e4),
)
def test_samples_every_step_from_breakpoint_to_breakpoint(heading, radius, step, ex, ey):
    arc = search_arc((ex, ey), heading, radius, step)
    s = arc.samples_m
    e = np.array([ex, ey])
    np.testing.assert_allclose(s[0], e, atol=1e-6)
    np.testing.assert_allclose(s[-1], e, atol=1e-6)
    gaps = np.diff(arc.sample_distance_m)
    assert gaps.max() == pytest.approx(step)
    assert gaps.min() > 0
    assert arc.sample_distance_m[-1] == pytest.approx(arc.length_m)
    # Points are step apart along the path: straight-line gaps never exceed it.
    assert np.linalg.norm(np.diff(s, axis=0), axis=1).max() <= step + 1e-6
    # Every sample is inside the coverage disk at E and on its front half.
    rel = s - e
    assert (np.linalg.norm(rel, axis=1) <= radius + 1e-6).all()
    forward = rel @ np.array([math.cos(heading), math.sin(heading)])
    assert (forward >= -1e-6 * radius).all()


RC_M = 0.45 * R_M


def cluster_met_ahead(bearing_rad: float, *, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Centre and 400 users of a cluster of radius RC_M overlapping by 20 m the coverage disk
    at the origin, in direction ``bearing_rad`` (Fig. 6: the encounter)."""
    rng = np.random.default_rng(seed)
    centre = (R_M + RC_M - 20.0) * np.array([math.cos(bearing_rad), math.sin(bearing_rad)])
    r = RC_M * np.sqrt(rng.uniform(size=400))
    a = rng.uniform(0, 2 * math.pi, size=400)
    return centre, centre + np.c_[r * np.cos(a), r * np.sin(a)]


@settings(max_examples=40, deadline=None)
@given(bearing_deg=st.floats(-89.0, 89.0), heading=st.floats(-math.pi, math.pi))
def test_best_sample_covers_a_cluster_seen_at_the_encounter(bearing_deg, heading):
    # Fig. 6: at the encounter the cluster (diameter 0.9 R < R, eq. 7) just overlaps the front
    # half of the disk, in any direction ahead. The best sample on the arc must cover all of it.
    _, users = cluster_met_ahead(heading + math.radians(bearing_deg), seed=7)
    arc = search_arc((0.0, 0.0), heading, R_M, 5.0)
    counts = (
        np.linalg.norm(arc.samples_m[:, None, :] - users[None], axis=-1) <= R_M
    ).sum(axis=1)
    assert counts[0] < len(users)  # only part of it is covered at the encounter
    best = best_spot(arc.samples_m, counts)
    assert best.users == len(users)
    np.testing.assert_allclose(best.position_m, arc.samples_m[best.index])


def test_best_spot_takes_the_earliest_of_equal_counts():
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    best = best_spot(pts, [3, 7, 7, 1])
    assert (best.index, best.position_m, best.users) == (1, (1.0, 0.0), 7)


def test_best_spot_rejects_mismatched_or_empty_input():
    with pytest.raises(ValueError):
        best_spot(np.zeros((3, 2)), [1, 2])
    with pytest.raises(ValueError):
        best_spot(np.zeros((0, 2)), [])


@pytest.mark.parametrize("bad", [{"radius_m": 0.0}, {"step_m": -1.0}, {"radius_m": math.nan}])
def test_rejects_non_positive_radius_or_step(bad):
    kwargs = {"encounter_m": (0.0, 0.0), "heading_rad": 0.0, "radius_m": R_M, "step_m": 5.0}
    with pytest.raises(ValueError):
        search_arc(**(kwargs | bad))


@settings(max_examples=30, deadline=None)
@given(bearing_deg=st.floats(-89.0, 89.0), overlap_m=st.floats(1.0, 40.0))
def test_table2_cluster_is_served_at_least_99_percent_from_the_best_sample(bearing_deg, overlap_m):
    # Table 2: R_c = 250 m, R_d = 500 m (2 R_c = R_d, zero slack), 3927 users, arc samples every
    # 5 m (10 m/s x 0.5 s). DESIGN.md erratum 6: expect >= 99 % of the cluster, not 100 %.
    rng = np.random.default_rng(int(bearing_deg * 1000) % 2**32)
    rc = 250.0
    heading = 0.7
    bearing = heading + math.radians(bearing_deg)
    centre = (R_M + rc - overlap_m) * np.array([math.cos(bearing), math.sin(bearing)])
    r = rc * np.sqrt(rng.uniform(size=3927))
    a = rng.uniform(0, 2 * math.pi, size=3927)
    users = centre + np.c_[r * np.cos(a), r * np.sin(a)]
    arc = search_arc((0.0, 0.0), heading, R_M, 5.0)
    counts = cKDTree(users).query_ball_point(arc.samples_m, R_M, return_length=True)
    best = best_spot(arc.samples_m, counts)
    assert best.users >= 0.99 * len(users)


# --- the side search (search.arc = "side") ------------------------------------------------------


@pytest.mark.parametrize("side", [1, -1])
def test_side_search_flies_the_lane_then_the_quarter_circle_on_its_side(side):
    e = np.array([1000.0, -200.0])
    arc = side_search_arc(e, 0.0, R_M, 5.0, side)  # heading east
    assert arc.side == side
    assert arc.length_m == pytest.approx((1.0 + math.pi / 2) * R_M)
    w = arc.waypoints_m
    np.testing.assert_allclose(w[0], e)
    np.testing.assert_allclose(w[1], e + [R_M, 0.0], atol=1e-9)  # A: R_d on along the lane
    np.testing.assert_allclose(w[-1], e + [0.0, side * R_M], atol=1e-9)  # left of east is north
    np.testing.assert_allclose(np.linalg.norm(w[1:] - e, axis=1), R_M)
    # Samples every step along the true path, which the sparse waypoints follow within 1 m.
    gaps = np.diff(arc.sample_distance_m)
    assert gaps.max() == pytest.approx(5.0) and gaps.min() > 0
    np.testing.assert_allclose(arc.point_at(arc.sample_distance_m), arc.samples_m, atol=1e-9)
    dense = arc.point_at(np.linspace(0.0, arc.length_m, 3000))
    assert _dist_to_polyline(dense, w).max() < 1.0
    # Never on the other side of the lane, never behind E.
    rel = arc.samples_m - e
    assert (side * rel[:, 1] >= -1e-9).all() and (rel[:, 0] >= -1e-9).all()


def test_side_search_rejects_a_side_that_is_not_one():
    with pytest.raises(ValueError):
        side_search_arc((0.0, 0.0), 0.0, R_M, 5.0, 0)


@settings(max_examples=60, deadline=None)
@given(bearing_deg=st.floats(-89.0, 89.0), heading=st.floats(-math.pi, math.pi))
def test_side_search_finds_every_cluster_the_known_side_cannot_hold(bearing_deg, heading):
    # As the half circle's test above, with the right side known (side +1 searched): a cluster
    # met ahead on the left is covered whole by the best sample; one on the right near the lane
    # mostly; one farther right had users within R_d of the earlier lane 2 R_d to the right,
    # which therefore met it first (open_side's premise).
    centre, users = cluster_met_ahead(heading + math.radians(bearing_deg), seed=11)
    arc = side_search_arc((0.0, 0.0), heading, R_M, 5.0, 1)
    counts = cKDTree(users).query_ball_point(arc.samples_m, R_M, return_length=True)
    best = best_spot(arc.samples_m, counts)
    left = np.array([-math.sin(heading), math.cos(heading)])
    lateral = float(centre @ left)  # > 0: on the searched side
    if lateral >= 0:
        assert best.users == len(users)
    elif -lateral <= R_M - RC_M:
        assert best.users >= 0.9 * len(users)
    else:
        to_earlier_lane = (users @ left) + 2 * R_M  # lateral from the lane 2 R_d to the right
        assert (np.abs(to_earlier_lane) <= R_M).any()  # some users within R_d of that lane


EAST = 0.0


def test_open_side_is_the_one_away_from_the_earlier_lane():
    # Lanes 2 R_d apart: the first east along y = 0, the second back west along y = 1000.
    first = ((0.0, 0.0), (5000.0, 0.0), (5000.0, 1000.0), (3000.0, 1000.0))
    west = math.pi
    # Flying west on y = 1000, the first lane is on the left (south): search the right (north).
    assert open_side((3000.0, 1000.0), west, R_M, [first], None) == -1
    # Flying east on y = 1000 with the earlier lane (west-bound on y = 0) on the right: the left.
    second = ((5000.0, 0.0), (0.0, 0.0), (0.0, 1000.0), (2000.0, 1000.0))
    assert open_side((2000.0, 1000.0), EAST, R_M, [second], None) == 1


def test_open_side_none_on_a_first_lane_inside_the_area_or_beside_a_short_earlier_lane():
    lane = ((0.0, 0.0), (2000.0, 0.0))
    assert open_side((2000.0, 0.0), EAST, R_M, [lane], None) is None
    # The earlier lane ends before the probes 1.5 R_d ahead: that stretch is unknown.
    short = ((0.0, 1000.0), (2200.0, 1000.0))
    assert open_side((2000.0, 0.0), EAST, R_M, [short, lane], None) is None
    # An earlier lane 3 R_d away leaves a gap beyond R_d of both: unknown.
    far = ((0.0, 1500.0), (9000.0, 1500.0))
    assert open_side((2000.0, 0.0), EAST, R_M, [far, lane], None) is None


def test_open_side_counts_outside_the_outline_as_known():
    lane = ((0.0, 0.0), (2000.0, 0.0))
    # The area's edge R_d to the right (south) of a first lane: search the left.
    area = box(-500.0, -500.0, 9000.0, 6000.0)
    assert open_side((2000.0, 0.0), EAST, R_M, [lane], area) == 1
    # Both sides known (a lane down a strip 2 R_d wide): the left side.
    strip = box(-500.0, -500.0, 9000.0, 500.0)
    assert open_side((2000.0, 0.0), EAST, R_M, [lane], strip) == 1
    # Edges 1.3 R_d away on both sides: the probes at 1.2 R_d are inside, so the half circle.
    wide = box(-500.0, -650.0, 9000.0, 650.0)
    assert open_side((2000.0, 0.0), EAST, R_M, [lane], wide) is None
