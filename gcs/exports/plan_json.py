"""``plan.json``: the plan's numbers, for people and for scripts.

Fleet-wide: sweep direction (compass bearing of the lanes), minimum width, lane spacing,
coverage radius R_d, altitude, speed. Per drone (``drone`` 1-based, as in file names): launch
point, proportion, sub-area, lanes, turns, path length and estimated time (seed section 3.1).
``warnings``: what :mod:`mission.feasibility` found (a path beyond the battery's endurance, a
launch point far from the area, swapped coordinates), each with its rule, drone and message.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

from mission.feasibility import PlanWarning
from mission.plan import FleetPlan


def plan_summary(plan: FleetPlan, *, name: str = "",
                 warnings: Sequence[PlanWarning] = ()) -> dict[str, Any]:
    frame = plan.area.frame
    drones = []
    for d in plan.drones:
        launch = frame.point_to_geodetic(*d.launch_m)
        drones.append({
            "drone": d.drone + 1,
            "files": {"plan": f"drone-{d.drone + 1}.plan",
                      "waypoints": f"drone-{d.drone + 1}.waypoints"},
            "launch_deg": [launch[0], launch[1]],
            "proportion": float(d.sub_area.proportion),
            "area_m2": float(d.sub_area.area_m2),
            "lanes": int(d.lanes),
            "turns": int(d.turns),
            "waypoints": len(d.path_m),
            "path_length_m": float(d.path_length_m),
            "estimated_time_s": float(d.estimated_time_s),
        })
    return {
        "name": name,
        "centre_deg": [frame.lat0_deg, frame.lon0_deg],
        "area_m2": float(plan.area.area_m2),
        "sweep_direction_deg": float(plan.sweep_direction_deg),
        "min_width_m": float(plan.min_width_m),
        "lane_spacing_m": float(plan.lane_spacing_m),
        "coverage_radius_m": float(plan.coverage_radius_m),
        "altitude_m": float(plan.altitude_m),
        "speed_m_s": float(plan.speed_m_s),
        "estimated_time_s": max((float(d.estimated_time_s) for d in plan.drones), default=0.0),
        "drones": drones,
        "warnings": [{"rule": w.rule, "drone": w.drone, "message": w.message} for w in warnings],
    }


def plan_json_text(plan: FleetPlan, *, name: str = "",
                   warnings: Sequence[PlanWarning] = ()) -> str:
    return json.dumps(plan_summary(plan, name=name, warnings=warnings), indent=2,
                      allow_nan=False) + "\n"
