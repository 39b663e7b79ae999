"""Mission items as plain values: what a drone's uploaded mission holds.

Pure data with MAVLink's own numbers (MAV_CMD, MAV_FRAME) as ints, so exports (.plan,
.waypoints) and the MAVLink uploader share one representation. Degrees and metres here; the
int x1e7 encoding happens only in the MAVLink codec. Sequence numbers are positions in the
list; an ArduPilot home item at seq 0 is added by the codec or the export that needs it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

# MAV_CMD
NAV_WAYPOINT = 16
NAV_LOITER_UNLIM = 17
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
DO_CHANGE_SPEED = 178
# MAV_FRAME
FRAME_GLOBAL = 0
FRAME_MISSION = 2
FRAME_GLOBAL_RELATIVE_ALT = 3

NAV_COMMANDS = frozenset({NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_RETURN_TO_LAUNCH, NAV_LAND,
                          NAV_TAKEOFF})


@dataclass(frozen=True, kw_only=True)
class MissionItem:
    command: int
    frame: int = FRAME_GLOBAL_RELATIVE_ALT
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0
    autocontinue: bool = True

    @property
    def is_nav(self) -> bool:
        return self.command in NAV_COMMANDS

    @property
    def params(self) -> tuple[float, float, float, float]:
        return (self.param1, self.param2, self.param3, self.param4)


def waypoint(lat_deg: float, lon_deg: float, alt_m: float, *, hold_s: float = 0.0,
             acceptance_m: float = 0.0) -> MissionItem:
    """NAV_WAYPOINT; yaw NaN = keep the autopilot's own heading behaviour (MAVLink convention)."""
    return MissionItem(command=NAV_WAYPOINT, param1=hold_s, param2=acceptance_m, param4=math.nan,
                       lat_deg=lat_deg, lon_deg=lon_deg, alt_m=alt_m)


def takeoff(lat_deg: float, lon_deg: float, alt_m: float) -> MissionItem:
    return MissionItem(command=NAV_TAKEOFF, param4=math.nan, lat_deg=lat_deg, lon_deg=lon_deg,
                       alt_m=alt_m)


def change_speed(speed_m_s: float) -> MissionItem:
    """DO_CHANGE_SPEED, ground speed (param1 = 1), no throttle change (param3 = -1)."""
    return MissionItem(command=DO_CHANGE_SPEED, frame=FRAME_MISSION, param1=1.0,
                       param2=speed_m_s, param3=-1.0)


def sweep_mission(path_deg: Sequence[tuple[float, float]], *, alt_m: float, speed_m_s: float,
                  launch_deg: tuple[float, float] | None = None) -> list[MissionItem]:
    """Take-off at the launch point, set the cruise speed, then fly the path's waypoints.

    ``path_deg`` is (lat, lon) pairs: the route to the sub-area followed by its zigzag.
    """
    items: list[MissionItem] = []
    if launch_deg is not None:
        items.append(takeoff(launch_deg[0], launch_deg[1], alt_m))
    items.append(change_speed(speed_m_s))
    items.extend(waypoint(lat, lon, alt_m) for lat, lon in path_deg)
    return items


def nav_index_of_waypoint(items: Sequence[MissionItem], path_index: int) -> int:
    """Mission seq (0-based, no home item) of the ``path_index``-th NAV_WAYPOINT."""
    n = -1
    for seq, item in enumerate(items):
        if item.command == NAV_WAYPOINT:
            n += 1
            if n == path_index:
                return seq
    raise IndexError(f"mission has no waypoint {path_index}")
