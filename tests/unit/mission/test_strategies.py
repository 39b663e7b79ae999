"""Strategies as state machines: one test per transition, plus the quiet-stretch contract."""

from __future__ import annotations

import copy
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import box

from mission.avoidance import Track
from mission.config import AvoidanceConfig
from mission.deployment import Spot
from mission.search_arc import search_arc
from mission.strategies import (
    AttractiveSearch,
    FollowMission,
    GoTo,
    Hold,
    Observation,
    RandomSearch,
    SweepSearch,
)
from mission.strategies.observation import SearchInFlight
from mission.strategies.sweep_search import (
    CLUSTER_TOLERANCE_M,
    ClusterSpot,
    explained_by,
    may_share_cluster,
    path_progress_m,
)

R_D = 500.0
EPS = 10.0
T_S = 0.5
V = 10.0
AVOID = AvoidanceConfig()
# One lane north along x = 0, then one back south along x = 1000.
PATH = ((0.0, 0.0), (0.0, 5000.0), (1000.0, 5000.0), (1000.0, 0.0))


def sweeper(**kw) -> SweepSearch:
    args = {"drone": 0, "path_m": PATH, "coverage_radius_m": R_D, "threshold_users": EPS,
            "sample_period_s": T_S, "speed_m_s": V, "avoidance": AVOID}
    args.update(kw)
    return SweepSearch(**args)


def obs(t, pos, users, *, vel=(0.0, V), index=1, detected=(), neighbours=(), searching=()):
    return Observation(t_s=t, position_m=pos, velocity_m_s=vel, users=users, path_index=index,
                       detected=detected, neighbours=neighbours, searching=searching)


def sweep_to_encounter(s: SweepSearch, jump: int = 11):
    """Two samples T_s apart on the first lane; the second adds ``jump`` users."""
    d1 = s.step(obs(10.0, (0.0, 100.0), 3))
    d2 = s.step(obs(10.5, (0.0, 105.0), 3 + jump))
    return d1, d2


# --- encounter (eq. 11) ------------------------------------------------------------------------


def test_no_encounter_at_exactly_the_threshold():
    s = sweeper()
    d1, d2 = sweep_to_encounter(s, jump=10)
    assert d1.command == FollowMission(from_index=1)
    assert d2.command == FollowMission(from_index=1)
    assert s.phase == "sweep"


def test_encounter_just_above_the_threshold_starts_the_arc_and_keeps_the_breakpoint():
    s = sweeper()
    _, d2 = sweep_to_encounter(s, jump=11)
    assert s.phase == "arc"
    assert s.breakpoint == ((0.0, 105.0), 1)
    assert isinstance(d2.command, GoTo)
    # The arc starts toward the right of the heading (north -> east).
    assert d2.command.position_m[0] > 0.0
    assert d2.reports == ()


def test_samples_further_apart_than_t_s_are_not_compared():
    s = sweeper()
    s.step(obs(10.0, (0.0, 100.0), 3))
    d = s.step(obs(12.0, (0.0, 120.0), 100))  # a gap of 4 samples: no encounter
    assert d.command == FollowMission(from_index=1)


def transit(s: SweepSearch, *, until_y: float, detected=()):
    """Fly north toward the first waypoint (0, 0) from y = -2000 (path index 0), 5 m a sample,
    past a cluster that rises into view by 15 users a sample between y = -1100 and -900."""
    decisions = []
    t, y = 0.0, -2000.0
    while y <= until_y:
        users = 3 + int(15 * min(max(y + 1100.0, 0.0), 200.0) / 5.0)
        decisions.append(s.step(obs(t, (0.0, y), users, index=0, detected=detected)))
        t, y = t + T_S, y + V * T_S
    return decisions, users


def test_a_jump_on_the_way_to_the_path_is_not_searched_far_from_its_start():
    s = sweeper()
    decisions, _ = transit(s, until_y=-700.0)  # the jump ended 900 m before the path
    assert all(d.command == FollowMission(from_index=0) for d in decisions)
    assert s.phase == "sweep"
    # ... and once within R_d of the path's start, that cluster (long out of view: no users
    # left of it) is not searched either.
    d = s.step(obs(1000.0, (0.0, -400.0), 3, index=0))
    assert d.command == FollowMission(from_index=0) and s.phase == "sweep"


def test_a_cluster_at_the_start_of_the_sweep_seen_on_the_way_is_searched_there():
    s = sweeper()
    _, users = transit(s, until_y=-600.0)
    assert s.phase == "sweep"
    d = s.step(obs(1000.0, (0.0, -495.0), users, index=0))  # within R_d of (0, 0), in view
    assert s.phase == "arc" and isinstance(d.command, GoTo)
    assert s.breakpoint == ((0.0, -495.0), 0)


def test_a_cluster_at_the_start_of_the_sweep_already_detected_is_not_searched_again():
    found = (Spot(position_m=(0.0, -900.0), users=3000, drone=1, t_s=0.0),)
    s = sweeper()
    _, users = transit(s, until_y=-600.0, detected=found)
    s.step(obs(1000.0, (0.0, -495.0), users, index=0, detected=found))
    assert s.phase == "sweep"


# --- arc, best spot, return, resume ------------------------------------------------------------


def fly_arc(s: SweepSearch, counts_at):
    """Feed the strategy samples along its arc, moving to each GoTo's direction at speed V."""
    arc = s.arc
    assert arc is not None
    t = 10.5
    pos = arc.encounter_m
    decisions = []
    for _ in range(2000):
        t += T_S
        target = decisions[-1].command.position_m if decisions else arc.samples_m[1]
        dx, dy = target[0] - pos[0], target[1] - pos[1]
        d = math.hypot(dx, dy)
        step = min(V * T_S, d)
        pos = (pos[0] + dx / d * step, pos[1] + dy / d * step) if d > 0 else pos
        dec = s.step(obs(t, pos, counts_at(pos), vel=(dx / d * V, dy / d * V) if d else (0, 0)))
        decisions.append(dec)
        if s.phase != "arc":
            break
    return decisions, t, pos


def test_arc_targets_follow_the_search_path_and_report_the_best_spot():
    s = sweeper()
    sweep_to_encounter(s)
    arc = s.arc
    peak = (arc.encounter_m[0] + 300.0, arc.encounter_m[1] + 400.0)  # on the front half circle

    def counts(p):
        return 4000 - int(math.dist(p, peak))

    decisions, _, _ = fly_arc(s, counts)
    ref = search_arc(arc.encounter_m, arc.heading_rad, R_D, V * T_S)
    for dec in decisions[:-1]:
        assert isinstance(dec.command, GoTo)
        gap = min(math.dist(dec.command.position_m, p) for p in ref.samples_m)
        assert gap <= V * T_S
    # The last arc decision reports the best sample seen, then heads for the breakpoint.
    report = decisions[-1].reports
    assert len(report) == 1
    assert math.dist(report[0].position_m, peak) < 15.0
    assert report[0].users == counts(report[0].position_m)
    # Then back to the breakpoint, or straight on with the sweep if already there.
    if s.phase == "return":
        assert decisions[-1].command == GoTo(position_m=(0.0, 105.0), speed_m_s=V)
    else:
        assert s.phase == "sweep"
        assert decisions[-1].command == FollowMission(from_index=1)


def test_return_then_resume_from_the_breakpoint_index():
    s = sweeper()
    sweep_to_encounter(s)
    _, t, pos = fly_arc(s, lambda p: 50)
    d = s.step(obs(t + T_S, (0.0, 130.0), 50, vel=(0.0, -V)))
    assert d.command == GoTo(position_m=(0.0, 105.0), speed_m_s=V)
    assert s.phase == "return"
    # The sweep resumes only within 1 m of the breakpoint, so the lane is flown where it was left.
    d = s.step(obs(t + 2 * T_S, (0.0, 106.5), 50, vel=(0.0, -1.0)))
    assert d.command == GoTo(position_m=(0.0, 105.0), speed_m_s=V)
    d = s.step(obs(t + 3 * T_S, (0.0, 105.5), 50, vel=(0.0, -1.0)))  # there, still moving
    assert d.command == GoTo(position_m=(0.0, 105.0), speed_m_s=V)
    d = s.step(obs(t + 4 * T_S, (0.0, 105.0), 50, vel=(0.0, 0.0)))  # stopped on it
    assert d.command == FollowMission(from_index=1)
    assert s.phase == "sweep"


def lane_two_encounter(s: SweepSearch, jump: int = 11):
    """Two samples T_s apart on the second lane (south along x = 1000); the second jumps."""
    s.step(obs(900.0, (1000.0, 2005.0), 3, vel=(0.0, -V), index=3))
    return s.step(obs(900.5, (1000.0, 2000.0), 3 + jump, vel=(0.0, -V), index=3))


def fly_side_search(s: SweepSearch, counts_at, t: float = 900.5):
    """Fly a side search's GoTo targets at speed V, stopping on the last, until the strategy
    hands the drone back to its mission; the decisions, the time and the position."""
    pos = s.arc.encounter_m
    decisions = []
    target = s.arc.samples_m[1]
    for _ in range(2000):
        t += T_S
        dx, dy = target[0] - pos[0], target[1] - pos[1]
        d = math.hypot(dx, dy)
        step = min(V * T_S, d)
        pos = (pos[0] + dx / d * step, pos[1] + dy / d * step) if d > 0 else pos
        vel = (dx / d * V, dy / d * V) if d > step else (0.0, 0.0)
        dec = s.step(obs(t, pos, counts_at(pos), vel=vel, index=3))
        decisions.append(dec)
        if not isinstance(dec.command, GoTo):
            break
        target = dec.command.position_m
    return decisions, t, pos


def test_a_side_search_looks_away_from_the_lane_already_flown():
    s = sweeper(arc="side")
    d = lane_two_encounter(s)
    arc = s.arc
    assert s.phase == "arc" and arc is not None
    # South-bound, the first lane (x = 0) is on the right: the left (east) side is searched.
    assert arc.side == 1
    assert arc.encounter_m == (1000.0, 2000.0)
    (bx, by), index = s.breakpoint  # on the lane, R_d - LOOKAHEAD_M on
    assert (bx, by) == pytest.approx((1000.0, 1530.0)) and index == 3
    assert isinstance(d.command, GoTo) and d.command.position_m[0] == pytest.approx(1000.0)
    peak = (1400.0, 1700.0)  # on the searched side

    def counts(p):
        return max(3, 4000 - int(math.dist(p, peak)))

    decisions, t, pos = fly_side_search(s, counts)
    assert min(dec.command.position_m[0] for dec in decisions[:-1]) >= 1000.0 - 1e-6  # never west
    assert decisions[-2].command == GoTo(position_m=(bx, by), speed_m_s=V)  # to the lane
    assert decisions[-1].command == FollowMission(from_index=3)  # then the mission from there
    assert not any(dec.reports for dec in decisions)
    assert s.phase == "arc"  # reported once the lane's count no longer rises
    for k in range(1, 13):  # falling from the breakpoint on: eps_th below its first count
        y = 1530.0 - k * V * T_S
        d = s.step(obs(t + k * T_S, (1000.0, y), counts((1000.0, y)), vel=(0.0, -V), index=3))
        assert d.command == FollowMission(from_index=3)
        if d.reports:
            break
    assert len(d.reports) == 1
    report = d.reports[0]
    assert math.dist(report.position_m, peak) < 120.0 and report.users == counts(
        report.position_m)
    assert s.phase == "sweep" and s.search_in_flight is None
    assert s.arc is not None and s.arc.encounter_m == (1000.0, 2000.0)  # the report's encounter


def test_a_side_search_reports_the_lanes_peak_when_the_cluster_is_ahead_on_the_known_side():
    # The cluster's centre ahead of the lane's point R_d on, beside the lane on the side the
    # first lane swept: the arc sees its edge, the lane passes over it after the search.
    s = sweeper(arc="side")
    lane_two_encounter(s)
    arc_points = [tuple(p) for p in s.arc.samples_m]
    centre = (900.0, 1300.0)  # 707 m from E: met there

    def counts(p):
        return max(3, 4000 - 5 * int(math.dist(p, centre)))

    decisions, t, pos = fly_side_search(s, counts)
    assert not any(dec.reports for dec in decisions)
    reports = []
    y = 1530.0
    while not reports and y > 0:
        t += T_S
        y -= V * T_S
        d = s.step(obs(t, (1000.0, y), counts((1000.0, y)), vel=(0.0, -V), index=3))
        assert d.command == FollowMission(from_index=3)  # no new search on the rise
        reports = d.reports
    assert len(reports) == 1
    assert reports[0].position_m[1] == pytest.approx(1300.0, abs=3 * V * T_S)
    assert reports[0].users == counts(reports[0].position_m)
    assert reports[0].users > max(counts(p) for p in arc_points)  # more than the arc saw
    assert s.encounters == 1 and s.phase == "sweep"


def test_a_side_search_met_off_the_lane_resumes_on_the_lane():
    s = sweeper(arc="side")
    s.step(obs(900.0, (1004.0, 2005.0), 3, vel=(0.0, -V), index=3))
    s.step(obs(900.5, (1004.0, 2000.0), 14, vel=(0.0, -V), index=3))  # 4 m east of its lane
    (bx, by), index = s.breakpoint
    assert (bx, by) == pytest.approx((1000.0, 1530.0)) and index == 3


def test_a_helper_given_lanes_beside_its_own_searches_away_from_them():
    """A handover's helper (its path flown, new lanes 2 R_d east of its last) runs a new
    strategy in the control center: what it carries over says which side it swept."""
    old = sweeper(arc="side")
    old.step(obs(900.0, PATH[-1], 3, vel=(0.0, 0.0), index=len(PATH)))
    assert old.phase == "done"
    new_lane = ((2000.0, 0.0), (2000.0, 5000.0))
    sides = []
    for flown in (True, False):
        s = sweeper(arc="side", path_m=new_lane)
        s.continue_from(old, old_path_flown=flown)
        s.step(obs(10.0, (2000.0, 100.0), 3))
        s.step(obs(10.5, (2000.0, 105.0), 14))
        assert s.arc is not None
        sides.append(s.arc.side)
    # north-bound, its old lane x = 1000 on the left: the right (east) side is searched; not
    # told the old path was flown (a donor's cut path), nothing is known: the half circle
    assert sides == [-1, 0]


def test_the_half_circle_where_no_side_is_known_or_the_arc_is_half():
    s = sweeper(arc="side")  # the first lane, no outline: nothing known on either side
    sweep_to_encounter(s)
    assert s.arc is not None and s.arc.side == 0 and s.breakpoint == ((0.0, 105.0), 1)
    s = sweeper()  # the seed's search by default, also where a side is known
    lane_two_encounter(s)
    assert s.arc is not None and s.arc.side == 0 and s.breakpoint == ((1000.0, 2000.0), 3)
    # A lane ending within R_d ahead: the half circle.
    s = sweeper(arc="side")
    s.step(obs(900.0, (1000.0, 405.0), 3, vel=(0.0, -V), index=3))
    s.step(obs(900.5, (1000.0, 400.0), 14, vel=(0.0, -V), index=3))
    assert s.arc is not None and s.arc.side == 0


def test_a_side_search_on_the_first_lane_beside_the_area_edge():
    # The outline R_d west of the first lane: flying north, the right (east) side is searched.
    s = sweeper(arc="side", outline_m=box(-500.0, -500.0, 1500.0, 5500.0))
    sweep_to_encounter(s)
    assert s.arc is not None and s.arc.side == -1
    (bx, by), index = s.breakpoint
    assert (bx, by) == pytest.approx((0.0, 575.0)) and index == 1


def test_an_unknown_arc_is_refused():
    with pytest.raises(ValueError, match="arc"):
        sweeper(arc="quarter")


def test_resumed_sweep_does_not_search_its_own_cluster_again():
    s = sweeper()
    sweep_to_encounter(s)
    fly_arc(s, lambda p: 3000)
    s.step(obs(400.0, (0.0, 105.0), 300, vel=(0.0, 0.0)))  # back at the breakpoint -> sweep
    assert s.phase == "sweep"
    s.step(obs(400.5, (0.0, 110.0), 300))
    d = s.step(obs(401.0, (0.0, 115.0), 400))  # rising into the same cluster
    assert d.command == FollowMission(from_index=1)
    assert s.skipped == 1


# --- resume after a restart (the vehicle's progress is the truth) -------------------------------


def test_path_progress_is_the_legs_flown_and_the_projection_on_the_current_one():
    assert path_progress_m(PATH, 0, (0.0, 0.0)) == 0.0
    assert path_progress_m(PATH, 1, (3.0, 1200.0)) == 1200.0
    assert path_progress_m(PATH, 2, (400.0, 4990.0)) == 5400.0
    assert path_progress_m(PATH, 2, (-50.0, 5000.0)) == 5000.0  # clamped to its leg
    assert path_progress_m(PATH, 4, (1000.0, 0.0)) == 11000.0


def test_a_sweep_resumed_where_the_vehicle_flies_is_not_sent_back():
    """Saved at (0, 1200) heading for waypoint 1; the vehicle is there still (no time flown
    unattended): it sweeps on at the waypoint its MISSION_CURRENT names, never waypoint 0."""
    s = sweeper()
    s.resume_sweep((0.0, 1200.0), 1)
    d = s.step(obs(100.0, (0.0, 1200.5), 3))
    assert d.command == FollowMission(from_index=1)
    assert s.phase == "sweep"


def test_a_sweep_resumed_flies_again_only_what_it_swept_unattended():
    """Saved at (0, 1200); the vehicle flew on unattended, onto the next lane: back to the last
    point sensed (not to the lane's start), then the mission from its waypoint."""
    s = sweeper()
    s.resume_sweep((0.0, 1200.0), 1)
    d = s.step(obs(100.0, (0.0, 1800.0), 3))
    assert d.command == GoTo(position_m=(0.0, 1200.0), speed_m_s=V)
    assert s.phase == "return"
    s.step(obs(150.0, (0.0, 1200.0), 3, vel=(0.0, 0.0)))
    assert s.phase == "sweep"
    t = sweeper()
    t.resume_sweep((0.0, 4900.0), 1)
    d = t.step(obs(100.0, (300.0, 5000.0), 3, index=2))
    assert d.command == GoTo(position_m=(0.0, 4900.0), speed_m_s=V)
    d = t.step(obs(200.0, (0.0, 4900.0), 3, vel=(0.0, 0.0), index=2))
    assert d.command == FollowMission(from_index=1)


@pytest.mark.parametrize(("saved_index", "vehicle_index", "vehicle_m"), [
    (0, 0, (0.0, -300.0)),  # still on its way to the first waypoint: nothing searched there
    (1, 0, (0.0, -20.0)),   # the vehicle behind the saved index: the vehicle is the truth
    (2, 1, (0.0, 4000.0)),
])
def test_a_resumed_sweep_goes_on_from_the_vehicle_when_nothing_was_left_unsensed(
        saved_index, vehicle_index, vehicle_m):
    s = sweeper()
    s.resume_sweep((0.0, 4500.0), saved_index)
    d = s.step(obs(100.0, vehicle_m, 3, index=vehicle_index))
    assert d.command == FollowMission(from_index=vehicle_index)


def test_a_search_cut_short_by_a_restart_is_flown_again_from_its_encounter():
    s = sweeper()
    s.resume_search((0.0, 1200.0), math.pi / 2, (0.0, 1200.0), 1)
    assert s.phase == "arc" and s.breakpoint == ((0.0, 1200.0), 1)
    d = s.step(obs(100.0, (0.0, 1900.0), 3, index=1))  # flown on unattended: back first
    assert d.command == GoTo(position_m=(0.0, 1200.0), speed_m_s=V)
    peak = (300.0, 1600.0)
    decisions, _, _ = fly_arc(s, lambda p: 4000 - int(math.dist(p, peak)))
    reports = [r for dec in decisions for r in dec.reports]
    assert len(reports) == 1 and math.dist(reports[0].position_m, peak) < 15.0
    assert s.phase in ("return", "sweep")


# --- skip detected -----------------------------------------------------------------------------


def test_skip_an_encounter_explained_by_a_detected_spot():
    spot = Spot(position_m=(600.0, 700.0), users=3900, drone=3, t_s=5.0)
    s = sweeper()
    s.step(obs(10.0, (0.0, 100.0), 3, detected=(spot,)))
    d = s.step(obs(10.5, (0.0, 105.0), 40, detected=(spot,)))
    assert d.command == FollowMission(from_index=1)
    assert s.phase == "sweep" and s.skipped == 1


def test_search_an_encounter_far_from_every_detected_spot():
    spot = Spot(position_m=(0.0, -2000.0), users=3900, drone=3, t_s=5.0)  # far behind
    s = sweeper()
    s.step(obs(10.0, (0.0, 100.0), 3, detected=(spot,)))
    s.step(obs(10.5, (0.0, 105.0), 40, detected=(spot,)))
    assert s.phase == "arc"


@pytest.mark.parametrize(
    ("spot", "explained"),
    [
        ((0.0, 999.0), True),  # ahead, just inside 2 R_d
        ((0.0, 1001.0), False),  # ahead, just outside
        ((700.0, 700.0), True),  # ahead-right, 990 m
        ((600.0, -100.0), True),  # behind, within R_d of the right end (500, 0)
        ((0.0, -600.0), False),  # straight behind
        ((1001.0, -1.0), False),  # behind-right, 501 m from the right end
    ],
)
def test_explained_by_is_the_front_half_circle_grown_by_r_d(spot, explained):
    assert explained_by(spot, (0.0, 0.0), math.pi / 2, R_D) is explained


def test_cluster_seen_from_the_adjacent_strip_is_not_searched_twice():
    """A cluster between two strips: found by the left drone, met again from the right lane."""
    cluster = (2000.0, 2500.0)
    found_by_left = Spot(position_m=(1850.0, 2450.0), users=3900, drone=0, t_s=100.0)
    right = sweeper(path_m=((2500.0, 0.0), (2500.0, 5000.0)))
    # The right drone's disk starts overlapping the cluster ~ R_d + R_c from its centre.
    y = cluster[1] - math.sqrt(750.0**2 - 500.0**2)
    right.step(obs(10.0, (2500.0, y - 5.0), 3, detected=(found_by_left,), index=0))
    d = right.step(obs(10.5, (2500.0, y), 30, detected=(found_by_left,), index=0))
    assert d.command == FollowMission(from_index=0)
    assert right.phase == "sweep"


# --- one search per cluster at a time -----------------------------------------------------------

NORTH = math.pi / 2
# The left neighbour met a cluster on the shared border (x = 1000) from its lane at x = 500.
LEFT_SEARCH = SearchInFlight(drone=1, encounter_m=(500.0, 300.0), heading_rad=NORTH)


@pytest.mark.parametrize(
    ("encounter", "heading", "shared"),
    [
        ((1500.0, 300.0), NORTH, True),  # side by side, lanes 2 R_d apart
        ((1500.0, 900.0), NORTH, True),  # the same border, a little further on
        ((1500.0, 1600.0), NORTH, False),  # half circles 1.1 km apart: another cluster
        ((2500.0, 300.0), NORTH, False),  # two lanes over
        ((1500.0, 1000.0), -NORTH, True),  # coming south towards it
        ((1500.0, 1600.0), -NORTH, False),  # coming south, 560 m short of R_d
    ],
)
def test_may_share_cluster_when_the_front_half_circles_come_within_r_d(encounter, heading,
                                                                       shared):
    assert may_share_cluster(LEFT_SEARCH, encounter, heading, R_D) is shared


def right_of_border(**kw) -> SweepSearch:
    return sweeper(path_m=((1500.0, 0.0), (1500.0, 5000.0)), drone=0, **kw)


def test_an_encounter_another_drone_is_searching_is_deferred_not_searched_beside_it():
    s = right_of_border()
    s.step(obs(10.0, (1500.0, 295.0), 3, searching=(LEFT_SEARCH,)))
    d = s.step(obs(10.5, (1500.0, 300.0), 40, searching=(LEFT_SEARCH,)))
    assert d.command == FollowMission(from_index=1)
    assert s.phase == "sweep" and s.deferred == 1 and s.encounters == 0
    # sweeping on under the search, with more users coming into view: still deferred
    d = s.step(obs(11.0, (1500.0, 305.0), 200, searching=(LEFT_SEARCH,)))
    assert d.command == FollowMission(from_index=1) and s.phase == "sweep"


def test_a_deferred_encounter_the_report_explains_is_skipped():
    s = right_of_border()
    s.step(obs(10.0, (1500.0, 295.0), 3, searching=(LEFT_SEARCH,)))
    s.step(obs(10.5, (1500.0, 300.0), 40, searching=(LEFT_SEARCH,)))
    found = ClusterSpot(position_m=(900.0, 850.0), users=3900, drone=1, t_s=60.0,
                        cluster_m=(1000.0, 900.0))
    d = s.step(obs(60.0, (1500.0, 800.0), 1500, detected=(found,)))
    assert d.command == FollowMission(from_index=1)
    assert s.phase == "sweep" and s.skipped == 1 and s.encounters == 0


def test_a_deferred_encounter_of_another_cluster_is_searched_from_where_it_was_met():
    s = right_of_border()
    s.step(obs(10.0, (1500.0, 295.0), 3, searching=(LEFT_SEARCH,)))
    s.step(obs(10.5, (1500.0, 300.0), 40, searching=(LEFT_SEARCH,)))
    far_west = ClusterSpot(position_m=(-200.0, 900.0), users=300, drone=1, t_s=60.0,
                           cluster_m=(-300.0, 900.0))
    d = s.step(obs(60.0, (1500.0, 800.0), 40, detected=(far_west,)))
    assert s.phase == "arc" and s.encounters == 1
    assert s.breakpoint == ((1500.0, 800.0), 1)  # the sweep resumes where it was left
    assert d.command == GoTo(position_m=(1500.0, 300.0), speed_m_s=V)  # back to the encounter
    assert s.arc.encounter_m == (1500.0, 300.0)
    # there: the arc of that encounter, heading north, starts to its right (east)
    d = s.step(obs(110.0, (1500.0, 310.0), 40, vel=(0.0, -V)))
    assert isinstance(d.command, GoTo) and d.command.position_m[0] > 1500.0
    assert s.search_in_flight == SearchInFlight(drone=0, encounter_m=(1500.0, 300.0),
                                                heading_rad=NORTH)


def test_another_cluster_met_while_deferring_is_searched_at_once_and_the_deferral_kept():
    s = right_of_border()
    s.step(obs(10.0, (1500.0, 295.0), 3, searching=(LEFT_SEARCH,)))
    s.step(obs(10.5, (1500.0, 300.0), 40, searching=(LEFT_SEARCH,)))
    s.step(obs(200.0, (1500.0, 3000.0), 40, searching=(LEFT_SEARCH,)))
    d = s.step(obs(200.5, (1500.0, 3005.0), 400, searching=(LEFT_SEARCH,)))  # far from it
    assert s.phase == "arc" and isinstance(d.command, GoTo) and s.encounters == 1
    assert s.arc.encounter_m == (1500.0, 3005.0) and s.deferred == 1


def test_the_end_of_the_path_waits_for_a_search_deferred_to():
    s = right_of_border()
    s.step(obs(10.0, (1500.0, 295.0), 3, searching=(LEFT_SEARCH,)))
    s.step(obs(10.5, (1500.0, 300.0), 40, searching=(LEFT_SEARCH,)))
    d = s.step(obs(500.0, (1500.0, 5000.0), 3, index=2, searching=(LEFT_SEARCH,)))
    assert d.command == Hold() and s.phase == "sweep"


def test_reported_spots_carry_a_cluster_estimate_near_the_true_centre():
    """Encounter at first contact: the centre is ~R_d + R_c ahead, where the arc's best is."""
    s = sweeper()
    sweep_to_encounter(s)
    centre = (0.0, 105.0 + 700.0)  # cluster of radius 250 just touching the disk's front

    def counts(p):
        return 4000 - int(max(0.0, math.dist(p, centre) - 250.0) * 8)

    decisions, _, _ = fly_arc(s, counts)
    (spot,) = decisions[-1].reports
    assert isinstance(spot, ClusterSpot)
    assert math.dist(spot.cluster_m, centre) <= CLUSTER_TOLERANCE_M


def test_a_cluster_as_big_as_a_detected_one_left_behind_is_searched():
    """The rise was explained by a detected cluster beside the lane; the drone flies on, that
    cluster drops out of reach (its estimate 1.5 R_d + tolerance away), but the users stay:
    another cluster of the same size came in as the first went out."""
    beside = ClusterSpot(position_m=(300.0, 500.0), users=3900, drone=3, t_s=5.0,
                         cluster_m=(400.0, 650.0))
    s = sweeper()
    s.step(obs(10.0, (0.0, 100.0), 300, detected=(beside,)))
    s.step(obs(10.5, (0.0, 105.0), 400, detected=(beside,)))
    assert s.phase == "sweep" and s.skipped == 1
    t, y = 11.0, 110.0
    while math.dist((0.0, y), beside.cluster_m) <= 1.5 * R_D + CLUSTER_TOLERANCE_M:
        s.step(obs(t, (0.0, y), 3900, detected=(beside,)))  # as many as the detected holds
        assert s.phase == "sweep"
        t, y = t + T_S, y + V * T_S
    s.step(obs(t, (0.0, y), 3900, detected=(beside,)))
    assert s.phase == "arc"


def test_a_cluster_next_to_a_detected_one_is_searched_once_the_count_exceeds_it():
    near = ClusterSpot(position_m=(300.0, 500.0), users=3900, drone=3, t_s=5.0,
                       cluster_m=(400.0, 650.0))
    s = sweeper()
    s.step(obs(10.0, (0.0, 100.0), 300, detected=(near,)))
    s.step(obs(10.5, (0.0, 105.0), 400, detected=(near,)))  # rise explained by the detected one
    assert s.phase == "sweep" and s.skipped == 1
    s.step(obs(11.0, (0.0, 110.0), 3915, detected=(near,)))  # within its 3900 + 2 eps_th
    assert s.phase == "sweep"
    s.step(obs(11.5, (0.0, 115.0), 3925, detected=(near,)))  # more than it can hold
    assert s.phase == "arc"


# --- end of sweep, deployment, avoidance -------------------------------------------------------


def test_end_of_path_holds_and_offers_the_best_sweep_sample():
    s = sweeper()
    s.step(obs(1.0, (0.0, 10.0), 7))
    s.step(obs(1.5, (0.0, 15.0), 9))
    s.step(obs(2.0, (0.0, 20.0), 8))
    d = s.step(obs(3.0, (1000.0, 0.0), 2, index=len(PATH)))
    assert d.command == Hold()
    assert s.phase == "done"
    assert [(c.position_m, c.users) for c in d.candidates] == [((0.0, 15.0), 9)]
    assert d.reports == ()  # a candidate labels nothing detected


@pytest.mark.parametrize("handover", ["cut", "given"])
def test_a_path_a_handover_changed_ends_clear_of_the_drone_that_starts_there(handover):
    # The end of a cut path is where its helper starts, the end of a path handed on where an
    # earlier helper starts: hovering there would keep that drone off its waypoint for good.
    s = sweeper()
    if handover == "cut":
        s.cut_path(PATH[:3])  # the last lane is the helper's now
    else:
        s.step(obs(3.0, (1000.0, 0.0), 2, index=len(PATH)))
        s.sweep_more(PATH[:3])
    end = PATH[2]
    back_m = 2.0 * (AVOID.d_safe_m + AVOID.margin_m)
    park = (end[0] - back_m, end[1])  # back along the last leg, (0, 5000) -> (1000, 5000)
    d = s.step(obs(500.0, end, 2, vel=(0.0, 0.0), index=3))
    assert s.phase == "done"
    assert isinstance(d.command, GoTo) and d.command.position_m == pytest.approx(park)
    assert s.step(obs(505.0, (end[0] - 40.0, end[1]), 2, index=3)).command == d.command
    assert s.step(obs(510.0, park, 2, vel=(0.0, 0.0), index=3)).command == Hold()


def test_deploy_order_flies_to_the_spot_and_stays():
    s = sweeper()
    s.step(obs(3.0, (1000.0, 0.0), 2, index=len(PATH)))
    s.deploy((300.0, 400.0))
    d = s.step(obs(4.0, (1000.0, 0.0), 2, vel=(0.0, 0.0), index=len(PATH)))
    assert d.command == GoTo(position_m=(300.0, 400.0), speed_m_s=V)
    assert s.phase == "deploying"
    s.step(obs(100.0, (301.0, 401.0), 2, vel=(0.0, 0.0), index=len(PATH)))
    assert s.phase == "deployed"


def test_head_on_neighbour_gives_a_detour_to_the_right_then_the_mission_again():
    s = sweeper()
    other = Track(position_m=(0.0, 400.0), velocity_m_s=(0.0, -V))  # 20 s away, head-on
    d = s.step(obs(10.0, (0.0, 0.0), 3, neighbours=(other,)))
    assert isinstance(d.command, GoTo)
    assert d.command.position_m[0] > 0.0  # right of north is east
    assert s.avoiding
    # Once the closest approach has passed and nobody is near, back to the mission.
    d = s.step(obs(40.0, (30.0, 300.0), 3))
    assert d.command == FollowMission(from_index=1)
    assert not s.avoiding


def test_no_detour_when_the_pass_is_wide():
    s = sweeper()
    other = Track(position_m=(100.0, 400.0), velocity_m_s=(0.0, -V))  # passes 100 m apart
    d = s.step(obs(10.0, (0.0, 0.0), 3, neighbours=(other,)))
    assert d.command == FollowMission(from_index=1)


def test_a_neighbour_flying_alongside_is_left_behind_and_the_lane_is_kept():
    # Two drones flying alike 35 m apart (as after a launch from one point): c ~ 0, so the PCA
    # puts the closest approach ~1750 s ahead with d_p = 0. The detour must open the gap and
    # let the drone make progress along its lane. (The lock: V + d_VS / tau was V itself and was
    # held for tau, so both drones flew on frozen; in the simulator kilometres off their lanes.)
    s = sweeper()
    me, vel = (0.0, 100.0), (0.0, V)
    other, other_v = (35.0, 100.0), (-0.02, V)  # drifting toward me at 2 cm/s
    gaps, off_lane = [], []
    for k in range(int(120.0 / T_S)):
        o = obs(k * T_S, me, 0, vel=vel,
                neighbours=(Track(position_m=other, velocity_m_s=other_v),))
        cmd = s.step(o).command
        target, speed = (PATH[1], V) if isinstance(cmd, FollowMission) else (
            cmd.position_m, cmd.speed_m_s)
        dx, dy = target[0] - me[0], target[1] - me[1]
        dist = math.hypot(dx, dy)
        step_m_s = min(speed, dist / T_S)  # the vehicle flies its command at once
        vel = (0.0, 0.0) if dist == 0.0 else (dx / dist * step_m_s, dy / dist * step_m_s)
        me = (me[0] + vel[0] * T_S, me[1] + vel[1] * T_S)
        other = (other[0] + other_v[0] * T_S, other[1] + other_v[1] * T_S)
        gaps.append(math.dist(me, other))
        off_lane.append(abs(me[0]))
    assert min(gaps) >= AVOID.d_safe_m
    assert gaps[-1] >= AVOID.d_safe_m + AVOID.margin_m  # the gap was opened, not kept at 35 m
    assert max(off_lane) <= AVOID.d_safe_m + AVOID.margin_m  # a bounded offset off the lane
    assert me[1] >= 100.0 + 0.8 * V * 120.0  # and the drone made progress along it
    assert not s.avoiding  # the detour expired (within the horizon), the mission resumed


# --- quiet stretches consume samples exactly as step() would ----------------------------------


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 60), min_size=1, max_size=40), st.booleans())
def test_sweep_quiet_matches_stepping(counts, with_detected):
    detected = (Spot(position_m=(0.0, 900.0), users=3000, drone=2, t_s=1.0),) if with_detected \
        else ()
    a = sweeper()
    a.step(obs(0.0, (0.0, 0.0), 5, detected=detected))
    b = copy.deepcopy(a)
    ts = [T_S * (q + 1) for q in range(len(counts))]
    ps = [(0.0, V * t) for t in ts]
    used = b.quiet(ts, ps, counts, (0.0, V), 1, detected)
    for q in range(used):
        d = a.step(obs(ts[q], ps[q], counts[q], detected=detected))
        assert d.command == FollowMission(from_index=1) and not d.reports
    assert vars(a) == vars(b)
    if used < len(counts):  # the first sample not consumed is an encounter that is searched
        a.step(obs(ts[used], ps[used], counts[used], detected=detected))
        assert a.phase == "arc"


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(0, 400), min_size=1, max_size=40), st.sampled_from([0, 1]))
def test_walker_quiet_matches_stepping(counts, which):
    cls = (RandomSearch, AttractiveSearch)[which]
    square = [(-5000.0, -5000.0), (5000.0, -5000.0), (5000.0, 5000.0), (-5000.0, 5000.0)]
    a = cls(drone=1, area_vertices_m=square, coverage_radius_m=R_D, threshold_users=EPS,
            speed_m_s=V, avoidance=AVOID, seed=3)
    a.step(obs(0.0, (0.0, 0.0), 5, vel=(0.0, 0.0)))
    hx, hy = a.heading
    b = copy.deepcopy(a)
    ts = [T_S * (q + 1) for q in range(len(counts))]
    ps = [(hx * V * t, hy * V * t) for t in ts]
    used = b.quiet(ts, ps, counts, (hx * V, hy * V), 0)
    for q in range(used):
        d = a.step(obs(ts[q], ps[q], counts[q], vel=(hx * V, hy * V)))
        assert isinstance(d.command, GoTo) and not d.reports
        assert a.heading == (hx, hy)
    assert vars(a.reporter) == vars(b.reporter)
    assert a.heading == b.heading and a.last_users == b.last_users


# --- baselines ---------------------------------------------------------------------------------


SQUARE = [(-5000.0, -5000.0), (5000.0, -5000.0), (5000.0, 5000.0), (-5000.0, 5000.0)]


def walker(cls=RandomSearch, seed=1):
    return cls(drone=0, area_vertices_m=SQUARE, coverage_radius_m=R_D, threshold_users=EPS,
               speed_m_s=V, avoidance=AVOID, seed=seed)


def test_random_search_bounces_off_the_border_when_its_disk_touches_it():
    w = walker()
    w.heading = (1.0, 0.0)
    w.step(obs(1.0, (4400.0, 0.0), 0, vel=(V, 0.0)))  # disk 100 m from the east edge
    assert w.heading == (1.0, 0.0)
    d = w.step(obs(1.5, (4510.0, 0.0), 0, vel=(V, 0.0)))  # disk crosses it
    assert w.heading == (-1.0, 0.0)
    assert d.command.position_m[0] < 4510.0


def test_random_search_bounces_off_another_drones_disk():
    w = walker()
    w.heading = (0.0, 1.0)
    other = Track(position_m=(0.0, 900.0), velocity_m_s=(0.0, 0.0))  # disks overlap
    w.step(obs(1.0, (0.0, 0.0), 0, vel=(0.0, V), neighbours=(other,)))
    assert w.heading[1] < 0.0


def test_random_search_reports_a_peak_once_it_has_left_it():
    w = walker()
    w.heading = (0.0, 1.0)
    counts = [2, 3, 200, 900, 1500, 1400, 1000, 400, 3]
    reports = []
    for q, n in enumerate(counts):
        reports += w.step(obs(0.5 * q, (0.0, 5.0 * q), n, vel=(0.0, V))).reports
    assert [(r.users, r.position_m) for r in reports] == [(1500, (0.0, 20.0))]


def test_attractive_search_turns_back_toward_its_best_known_spot():
    w = walker(AttractiveSearch, seed=5)
    w.heading = (0.0, 1.0)
    w.step(obs(0.0, (0.0, 0.0), 3000, vel=(0.0, V)))  # the best spot, here
    turned = []
    pos = (0.0, 0.0)
    for q in range(1, 200):
        pos = (pos[0] + w.heading[0] * V * T_S, pos[1] + w.heading[1] * V * T_S)
        w.step(obs(q * T_S * 1.0 + 0.0, pos, 5, vel=(w.heading[0] * V, w.heading[1] * V)))
        turned.append(math.dist(pos, (0.0, 0.0)))
    # Far from its best spot with few users, it keeps coming back instead of leaving.
    assert max(turned) < 900.0
    r = walker(RandomSearch, seed=5)
    assert r.steers_at(1e9) is False
