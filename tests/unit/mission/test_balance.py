"""Balanced sweeps: a drone whose path is flown takes over the end of a slower drone's path."""

from __future__ import annotations

import pytest
import shapely
from shapely.geometry import LineString, box

from mission.balance import MIN_GAIN_S, SweepProgress, path_time_s, plan_handover
from mission.nofly import NoFly

pytestmark = pytest.mark.unit

SPEED = 10.0


def _zigzag(x0: float, lanes: int, length_m: float = 4000.0, spacing_m: float = 1000.0):
    pts = []
    for k in range(lanes):
        y0, y1 = (0.0, length_m) if k % 2 == 0 else (length_m, 0.0)
        pts += [(x0 + k * spacing_m, y0), (x0 + k * spacing_m, y1)]
    return tuple(pts)


def _covered_by(original, pieces, tol_m=1e-6) -> bool:
    """Every point of ``original`` lies on one of ``pieces`` (sampled every 10 m)."""
    line = LineString(original)
    flown = shapely.union_all([LineString(p) for p in pieces if len(p) > 1])
    pts = [line.interpolate(s) for s in range(0, int(line.length) + 1, 10)]
    return all(flown.distance(p) <= tol_m for p in pts)


def test_the_slow_drones_rest_is_split_so_both_finish_together_and_nothing_is_lost():
    slow = SweepProgress(drone=0, path_m=_zigzag(0.0, 4), next_index=1, position_m=(0.0, 500.0))
    helper = SweepProgress(drone=1, path_m=_zigzag(4000.0, 1), next_index=2,
                           position_m=(4000.0, 4000.0))
    h = plan_handover(helper, [slow], speed_m_s=SPEED)
    assert h is not None and h.donor == 0 and h.helper == 1
    before = path_time_s((slow.position_m, *slow.path_m[1:]), SPEED)
    assert h.donor_finish_s == pytest.approx(before)
    assert h.balanced_finish_s <= before - MIN_GAIN_S
    donor_s = path_time_s((slow.position_m, *h.donor_path_m[1:]), SPEED)
    helper_s = path_time_s((helper.position_m, *h.helper_path_m), SPEED)
    assert max(donor_s, helper_s) == pytest.approx(h.balanced_finish_s)
    assert abs(donor_s - helper_s) < 60.0  # balanced to within a cut step and a turn
    # The donor keeps its waypoints up to the cut; the helper starts at the cut and flies on in
    # the donor's direction to its old end: together they fly every metre of the old rest.
    assert h.donor_path_m[:-1] == slow.path_m[:len(h.donor_path_m) - 1]
    assert h.helper_path_m[h.lanes_from] == h.donor_path_m[-1]
    assert h.helper_path_m[-1] == slow.path_m[-1]
    assert _covered_by((slow.position_m, *slow.path_m[1:]),
                       [(slow.position_m, *h.donor_path_m[1:]), h.helper_path_m[h.lanes_from:]])


def test_no_handover_when_it_gains_less_than_a_minute():
    nearly = SweepProgress(drone=0, path_m=_zigzag(0.0, 1), next_index=1,
                           position_m=(0.0, 3300.0))  # 70 s left
    helper = SweepProgress(drone=1, path_m=_zigzag(1000.0, 1), next_index=2,
                           position_m=(1000.0, 4000.0))
    assert plan_handover(helper, [nearly], speed_m_s=SPEED) is None


def test_the_slowest_drone_is_helped_first():
    slow = SweepProgress(drone=0, path_m=_zigzag(0.0, 4), next_index=1, position_m=(0.0, 0.0))
    slower = SweepProgress(drone=2, path_m=_zigzag(6000.0, 5), next_index=1,
                           position_m=(6000.0, 0.0))
    helper = SweepProgress(drone=1, path_m=_zigzag(4000.0, 1), next_index=2,
                           position_m=(4000.0, 4000.0))
    h = plan_handover(helper, [slow, slower], speed_m_s=SPEED)
    assert h is not None and h.donor == 2


def test_the_way_from_the_launch_is_never_handed_over():
    # Drone 0 is still on its 8 km transit to its first lane (waypoint 1 of its path).
    path = ((-8000.0, 0.0), *_zigzag(0.0, 2))
    far = SweepProgress(drone=0, path_m=path, next_index=1, position_m=(-8000.0, 0.0),
                        first_lane_index=1)
    helper = SweepProgress(drone=1, path_m=_zigzag(3000.0, 1), next_index=2,
                           position_m=(3000.0, 4000.0))
    h = plan_handover(helper, [far], speed_m_s=SPEED)
    assert h is not None
    cut = h.donor_path_m[-1]
    assert cut[0] >= 0.0  # on the lanes, not on the transit west of them


def test_the_way_to_the_cut_goes_round_a_no_fly_zone():
    zone = box(3500.0, -500.0, 4500.0, 6000.0)  # a wall between the helper and the lanes
    nofly = NoFly([zone])
    slow = SweepProgress(drone=0, path_m=_zigzag(0.0, 4), next_index=1, position_m=(0.0, 0.0))
    helper = SweepProgress(drone=1, path_m=((5000.0, 3000.0),), next_index=1,
                           position_m=(5000.0, 3000.0))
    h = plan_handover(helper, [slow], speed_m_s=SPEED, no_fly=nofly)
    assert h is not None and h.lanes_from > 0
    way = LineString((helper.position_m, *h.helper_path_m[:h.lanes_from + 1]))
    assert way.intersection(zone).length == pytest.approx(0.0, abs=1e-6)
    assert path_time_s((helper.position_m, *h.helper_path_m), SPEED) <= h.balanced_finish_s
