"""A shared launch site: one drone at a time, each in its own climb-out layer."""

from __future__ import annotations

from mission.launch import launch_slots, with_climb_out
from mission.mission_items import NAV_TAKEOFF, NAV_WAYPOINT, sweep_mission
from mission.separation import ALTITUDE_HOLD_M


def test_drones_set_down_together_leave_in_order_the_first_highest():
    homes = [(i * 5.0, 0.0) for i in range(4)]
    slots = launch_slots(homes, alt_m=100.0, d_safe_m=30.0, vertical_separation_m=15.0)
    assert [s.after for s in slots] == [None, 0, 1, 2]
    assert [s.climb_out_alt_m for s in slots] == [100.0 + k * (15.0 + ALTITUDE_HOLD_M)
                                                 for k in (3, 2, 1, 0)]


def test_drones_far_apart_climb_at_once_to_the_sweep_altitude():
    homes = [(0.0, 0.0), (500.0, 0.0), (505.0, 0.0), (2000.0, 0.0)]
    slots = launch_slots(homes, alt_m=80.0, d_safe_m=30.0, vertical_separation_m=15.0)
    assert [s.after for s in slots] == [None, None, 1, None]
    assert [s.climb_out_alt_m for s in slots] == [80.0, 80.0 + 15.0 + ALTITUDE_HOLD_M, 80.0, 80.0]


def test_a_chain_of_close_homes_is_one_site():
    homes = [(0.0, 0.0), (25.0, 0.0), (50.0, 0.0)]  # 0 and 2 are 50 m apart, linked by 1
    slots = launch_slots(homes, alt_m=100.0, d_safe_m=30.0, vertical_separation_m=10.0)
    assert [s.after for s in slots] == [None, 0, 1]


def test_climbs_keep_the_vertical_separation_until_the_layers():
    # same climb rate, each starts when the one before is sep up: the gap never shrinks
    # below sep, and no drone climbs through a layer above its own
    sep, rate = 15.0, 2.5
    slots = launch_slots([(0.0, 0.0), (5.0, 0.0), (10.0, 0.0)], alt_m=100.0, d_safe_m=30.0,
                         vertical_separation_m=sep)
    start = [0.0, sep / rate, 2 * sep / rate]
    for t in (x * 0.5 for x in range(200)):
        alts = [min(max(0.0, (t - s) * rate), slot.climb_out_alt_m)
                for s, slot in zip(start, slots, strict=True)]
        for upper, lower in zip(alts, alts[1:], strict=False):
            if lower > 0:
                assert upper - lower >= sep - 1e-9


def test_only_the_take_off_and_the_first_waypoint_fly_the_layer():
    items = sweep_mission([(-33.91, 151.23), (-33.91, 151.24), (-33.92, 151.24)], alt_m=100.0,
                          speed_m_s=10.0, launch_deg=(-33.9, 151.2))
    out = with_climb_out(items, 130.0)
    alts = [(it.command, it.alt_m) for it in out if it.command in (NAV_TAKEOFF, NAV_WAYPOINT)]
    assert alts == [(NAV_TAKEOFF, 130.0), (NAV_WAYPOINT, 130.0), (NAV_WAYPOINT, 100.0),
                    (NAV_WAYPOINT, 100.0)]
    assert with_climb_out(items, 100.0) == items


def test_a_drone_passing_over_anothers_first_leg_leaves_first_and_flies_above_it():
    """Drone 0 settles at the start of a near strip; drone 1's transit to a farther strip
    passes over that first leg, so drone 1 leaves first, in the higher layer."""
    homes = [(0.0, 0.0), (5.0, 0.0), (10.0, 0.0)]
    paths = [[(0.0, 500.0), (400.0, 500.0)],  # near strip, first leg eastward at y = 500
             [(200.0, 1500.0), (600.0, 1500.0)],  # its transit crosses drone 0's first leg
             [(-2000.0, 0.0), (-2000.0, 500.0)]]  # westward, clear of both
    slots = launch_slots(homes, alt_m=100.0, d_safe_m=30.0, vertical_separation_m=15.0,
                         paths_m=paths, clearance_m=35.0)
    assert slots[1].climb_out_alt_m > slots[0].climb_out_alt_m
    assert slots[1].after is None  # first to leave
    assert sorted(s.climb_out_alt_m for s in slots) == [100.0 + k * (15.0 + ALTITUDE_HOLD_M)
                                                       for k in (0, 1, 2)]
    # without the paths: drone order, drone 0 highest
    plain = launch_slots(homes, alt_m=100.0, d_safe_m=30.0, vertical_separation_m=15.0)
    assert plain[0].climb_out_alt_m > plain[1].climb_out_alt_m
