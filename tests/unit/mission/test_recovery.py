"""Recovery: home in layers, landing one at a time per launch site."""

from __future__ import annotations

from mission.recovery import landing_turns, recovery_slots
from mission.separation import ALTITUDE_HOLD_M

ARGS = {"alt_m": 100.0, "d_safe_m": 30.0, "clearance_m": 35.0, "vertical_separation_m": 15.0}


def test_one_site_returns_in_layers_nearest_lowest_and_lands_in_that_order():
    homes = [(0.0, 0.0), (5.0, 0.0), (10.0, 0.0), (15.0, 0.0)]
    positions = [(2000.0, 0.0), (500.0, 500.0), (1000.0, -800.0), (-300.0, 0.0)]
    slots = recovery_slots(positions, homes, **ARGS)
    assert [s.return_alt_m for s in slots] == [100.0 + k * (15.0 + ALTITUDE_HOLD_M)
                                               for k in (3, 1, 2, 0)]
    assert [s.land_after for s in slots] == [2, 3, 1, None]


def test_landing_waits_until_the_one_before_is_a_vertical_separation_down():
    homes = [(0.0, 0.0), (5.0, 0.0)]
    slots = recovery_slots([(100.0, 0.0), (900.0, 0.0)], homes, **ARGS)  # 0 lands first
    assert slots[1].land_after == 0
    slots = dict(enumerate(slots))
    over = {0: "over home", 1: "over home"}
    assert landing_turns(over, {0: 100.0, 1: 115.0}, slots, set(),
                         vertical_separation_m=15.0) == [0]
    landing = {0: "landing", 1: "over home"}
    assert landing_turns(landing, {0: 90.0, 1: 115.0}, slots, set(),
                         vertical_separation_m=15.0) == []  # 10 m down: not yet
    assert landing_turns(landing, {0: 85.0, 1: 115.0}, slots, set(),
                         vertical_separation_m=15.0) == [1]
    assert landing_turns(landing, {0: 0.0, 1: 115.0}, slots, {0},
                         vertical_separation_m=15.0) == [1]
    assert landing_turns({0: "landing", 1: "homebound"}, {0: 0.0, 1: 115.0}, slots, {0},
                         vertical_separation_m=15.0) == []  # not over its home yet


def test_drones_of_sites_apart_land_at_once_and_one_passing_over_a_site_waits_above_it():
    # site A: drones 0, 1 at the origin; site B: drone 2 at 1 km east, whose way home from
    # 2 km west passes over site A
    homes = [(0.0, 0.0), (5.0, 0.0), (1000.0, 0.0)]
    positions = [(300.0, 300.0), (-300.0, 600.0), (-2000.0, 0.0)]
    slots = recovery_slots(positions, homes, **ARGS)
    assert slots[2].land_after is None and slots[0].land_after is None
    assert slots[2].return_alt_m >= max(slots[0].return_alt_m, slots[1].return_alt_m) + 15.0
