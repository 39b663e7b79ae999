"""Is a plan one a fleet can fly? Small rules, each returning its warnings or raising.

After PX4's mission feasibility checker: one function per rule, each tested just inside and
just outside its limit.

- :func:`endurance_warnings`: a drone whose estimated sweep outlasts its battery.
- :func:`launch_warnings`: a launch point far from the area, or an area that looks like it
  was given with latitude and longitude swapped (swapped, it would lie at the launch point).
- :func:`check_one_day`: refuses a plan whose busiest drone needs more than a day, a sign of
  a wrong area or coverage radius rather than a job, unless forced.

Warnings are values (:class:`PlanWarning`), for the CLI to print and ``plan.json`` to keep.
"""

from __future__ import annotations

from dataclasses import dataclass

from shapely.geometry import Point as ShapelyPoint

from mission.area import swapped_distance_m
from mission.errors import InvalidArea
from mission.plan import FleetPlan

ONE_DAY_S = 24 * 3600.0
# A launch point farther than this from the area is worth a second look (plan_fleet refuses
# one beyond MAX_LAUNCH_DISTANCE_M = 100 km outright).
FAR_LAUNCH_M = 50_000.0


@dataclass(frozen=True, kw_only=True)
class PlanWarning:
    rule: str  # "endurance", "far_launch", "swapped"
    message: str
    drone: int | None = None  # 1-based, as in the file names; None for the whole plan


def endurance_warnings(plan: FleetPlan, battery_capacity_s: float,
                       *, field: str = "fleet.battery_capacity_s") -> list[PlanWarning]:
    """One warning per drone whose estimated time exceeds ``battery_capacity_s``."""
    out = []
    for d in plan.drones:
        if d.estimated_time_s > battery_capacity_s:
            out.append(PlanWarning(
                rule="endurance", drone=d.drone + 1,
                message=(f"drone {d.drone + 1}'s sweep takes {d.estimated_time_s / 60:.1f} min "
                         f"({d.path_length_m / 1000:.1f} km), beyond its endurance of "
                         f"{battery_capacity_s / 60:.1f} min ({field} = {battery_capacity_s:g}); "
                         "add drones, give it a smaller share, or plan a battery change")))
    return out


def launch_warnings(plan: FleetPlan, launch_deg: tuple[float, float] | None,
                    *, field: str = "fleet.launch_deg",
                    far_m: float = FAR_LAUNCH_M) -> list[PlanWarning]:
    """The launch point lies more than ``far_m`` from the area; the hint if it looks swapped."""
    if launch_deg is None or not plan.drones:
        return []
    launch_m = plan.drones[0].launch_m
    away_m = plan.area.polygon_m.distance(ShapelyPoint(launch_m))
    if away_m <= far_m:
        return []
    out = [PlanWarning(rule="far_launch",
                       message=(f"the launch point ({field}) is {away_m / 1000:.0f} km from the "
                                "area; check both (south and west are negative)"))]
    swapped_m = swapped_distance_m(plan.area, launch_deg)
    if swapped_m is not None and swapped_m < away_m / 10:
        out.append(PlanWarning(
            rule="swapped",
            message=(f"with latitude and longitude swapped the area would lie "
                     f"{swapped_m / 1000:.1f} km from the launch point: check the area's order "
                     "(GeoJSON and KML are lon,lat; .plan and .poly lat,lon)")))
    return out


def check_one_day(plan: FleetPlan, *, force: bool = False, field: str = "area",
                  limit_s: float = ONE_DAY_S) -> None:
    """Refuse a plan whose busiest drone flies longer than ``limit_s``, unless ``force``."""
    longest_s = max((d.estimated_time_s for d in plan.drones), default=0.0)
    if force or longest_s <= limit_s:
        return
    total_s = sum(d.estimated_time_s for d in plan.drones)
    raise InvalidArea(
        field,
        f"the busiest of the {len(plan.drones)} drones needs {longest_s / 3600:.0f} h to sweep "
        f"its share ({total_s / 3600:.0f} h of flight in all, {plan.area.area_m2 / 1e6:.0f} "
        f"km^2), more than one day",
        "check the area, give more drones or a larger --coverage-radius, or pass --force to "
        "plan it anyway",
    )
