"""A fleet's plan: every drone's sub-area, zigzag and route, in the local frame and in degrees.

:func:`plan_fleet` is the pipeline of seed section 3.1: decompose the area by the given
proportions along the minimum-width direction, lay a zigzag in each sub-area, and route each
drone from its launch point to the start of its zigzag.
"""

from __future__ import annotations

from dataclasses import dataclass

from mission.area import OperatingArea
from mission.decomposition import SubArea


@dataclass(frozen=True, kw_only=True)
class DronePlan:
    drone: int  # 0-based drone index
    sub_area: SubArea
    launch_m: tuple[float, float]  # launch point in the area's local frame
    route_m: tuple[tuple[float, float], ...]  # launch -> first zigzag point (excl. launch)
    zigzag_m: tuple[tuple[float, float], ...]  # the sweep path, lane ends in order
    lanes: int
    path_length_m: float  # launch -> end of zigzag
    turns: int
    estimated_time_s: float  # path_length / speed plus a per-turn allowance

    @property
    def path_m(self) -> tuple[tuple[float, float], ...]:
        """Every waypoint the drone flies after take-off: route then zigzag."""
        return self.route_m + self.zigzag_m


@dataclass(frozen=True, kw_only=True)
class FleetPlan:
    area: OperatingArea
    drones: tuple[DronePlan, ...]
    sweep_direction_deg: float  # compass bearing of the lanes, [0, 180)
    min_width_m: float
    lane_spacing_m: float
    coverage_radius_m: float
    altitude_m: float
    speed_m_s: float

    def path_deg(self, drone: int) -> list[tuple[float, float]]:
        """(lat, lon) of every waypoint of one drone's path."""
        frame = self.area.frame
        return [frame.point_to_geodetic(x, y) for x, y in self.drones[drone].path_m]
