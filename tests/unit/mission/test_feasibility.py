"""mission.feasibility: each rule just inside and just outside its limit."""

from __future__ import annotations

import pytest

from mission.area import area_from_latlon, haversine_m, swapped_distance_m
from mission.errors import InvalidArea
from mission.feasibility import check_one_day, endurance_warnings, launch_warnings
from mission.plan import FleetPlan, plan_fleet

SQUARE_DEG = [(-33.90, 151.20), (-33.90, 151.22), (-33.89, 151.22), (-33.89, 151.20)]
# Cape Town, written with latitude and longitude swapped: still a valid (Atlantic) area.
CAPE_TOWN_SWAPPED = [(18.40, -33.95), (18.45, -33.95), (18.45, -33.92), (18.40, -33.92)]


def _plan(launch_deg: tuple[float, float] | None = None, drones: int = 2) -> FleetPlan:
    return plan_fleet(area_from_latlon(SQUARE_DEG), drones=drones, launch_deg=launch_deg,
                      coverage_radius_m=100.0, altitude_m=60.0, speed_m_s=10.0)


def test_endurance_warns_only_for_a_drone_beyond_its_battery() -> None:
    plan = _plan()
    longest = max(plan.drones, key=lambda d: d.estimated_time_s)
    assert endurance_warnings(plan, longest.estimated_time_s + 1.0) == []
    (warning,) = [w for w in endurance_warnings(plan, longest.estimated_time_s - 1.0)
                  if w.drone == longest.drone + 1]
    assert warning.rule == "endurance"
    assert f"drone {longest.drone + 1}'s sweep takes" in warning.message
    assert "fleet.battery_capacity_s" in warning.message
    every = endurance_warnings(plan, 1.0)
    assert [w.drone for w in every] == [1, 2]


def test_one_day_refused_just_beyond_unless_forced() -> None:
    plan = _plan()
    longest_s = max(d.estimated_time_s for d in plan.drones)
    check_one_day(plan, limit_s=longest_s + 1.0)
    with pytest.raises(InvalidArea) as err:
        check_one_day(plan, limit_s=longest_s - 1.0, field="--area")
    assert err.value.field == "--area" and "more than one day" in err.value.problem
    assert "--force" in err.value.fix
    check_one_day(plan, limit_s=longest_s - 1.0, force=True)


def test_far_launch_warns_just_beyond_the_limit() -> None:
    launch = (-34.40, 151.21)  # ~55 km south
    plan = _plan(launch)
    area = plan.area
    from shapely.geometry import Point

    away_m = area.polygon_m.distance(Point(plan.drones[0].launch_m))
    assert 50_000 < away_m < 60_000
    assert launch_warnings(plan, launch, far_m=away_m + 1.0) == []
    (warning,) = launch_warnings(plan, launch, field="--launch", far_m=away_m - 1.0)
    assert warning.rule == "far_launch" and "--launch" in warning.message
    assert launch_warnings(plan, None) == []  # the default launch lies on the area


def test_swapped_distance() -> None:
    area = area_from_latlon(CAPE_TOWN_SWAPPED)
    assert swapped_distance_m(area, (-33.93, 18.42)) < 5_000
    assert swapped_distance_m(area_from_latlon(SQUARE_DEG), (0.0, 0.0)) is None  # lon 151
    assert haversine_m((0.0, 0.0), (1.0, 0.0)) == pytest.approx(111_195, rel=1e-3)


def test_a_swapped_area_far_from_the_launch_is_refused_as_swapped() -> None:
    area = area_from_latlon(CAPE_TOWN_SWAPPED)
    with pytest.raises(InvalidArea) as err:
        plan_fleet(area, drones=2, launch_deg=(-33.93, 18.42), coverage_radius_m=100.0,
                   altitude_m=60.0, speed_m_s=10.0)
    assert "latitude and longitude swapped" in err.value.problem
    assert "lon,lat" in err.value.fix
