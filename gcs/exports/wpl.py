"""``QGC WPL 110`` waypoint files, as Mission Planner and MAVProxy write them.

One header line, then one tab-separated line per item: index, current, frame, command,
param1-4, lat, lon, alt, autocontinue. Index 0 is the home position (current = 1, frame 0,
NAV_WAYPOINT); the mission items follow from index 1. Latitude and longitude carry 8
decimals (about 1 mm), as Mission Planner writes them; NaN params are written ``NaN``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from mission.mission_items import FRAME_GLOBAL, NAV_WAYPOINT, MissionItem

HEADER = "QGC WPL 110"


def _num(value: float, decimals: int) -> str:
    return "NaN" if math.isnan(value) else f"{value:.{decimals}f}"


def _line(index: int, current: int, item: MissionItem) -> str:
    fields = [str(index), str(current), str(int(item.frame)), str(int(item.command)),
              *(_num(p, 8) for p in item.params),
              _num(item.lat_deg, 8), _num(item.lon_deg, 8), _num(item.alt_m, 6),
              "1" if item.autocontinue else "0"]
    return "\t".join(fields)


def wpl_text(items: Sequence[MissionItem], *, home_deg: tuple[float, float],
             home_alt_m: float = 0.0) -> str:
    """The whole file: header, home line (index 0), then ``items`` from index 1."""
    home = MissionItem(command=NAV_WAYPOINT, frame=FRAME_GLOBAL, lat_deg=home_deg[0],
                       lon_deg=home_deg[1], alt_m=home_alt_m)
    lines = [HEADER, _line(0, 1, home)]
    lines.extend(_line(n, 0, item) for n, item in enumerate(items, start=1))
    return "\n".join(lines) + "\n"
