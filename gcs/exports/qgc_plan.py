"""QGroundControl ``.plan`` files (JSON) from mission items.

The layout is QGC's own (fileType "Plan", version 1; mission version 2): every item is a
"SimpleItem" with its MAV_CMD, MAV_FRAME and the seven MAVLink params, NaN written as
``null`` as QGC does. QGC, MAVSDK's ``import_qgroundcontrol_mission`` and ArduPilot/PX4
ground stations read it back. The home position goes in ``plannedHomePosition``, not in the
items: for ArduPilot the importer adds it as seq 0 itself.

The geofence carries one inclusion polygon, ``fence_deg``, so QGC draws where the fleet flies.
QGC uploads a plan's fence with its mission, and PX4 refuses a mission with a waypoint outside
an uploaded fence ("Geofence violation for waypoint N"); lane ends reach up to R_d beyond the
area's border and the launch point may lie outside it, so the fence is the fleet's flight
envelope (:func:`gcs.exports.fence_deg`), not the bare area. The exact area goes in a key of
our own, ``sweepSearch.areaPolygon`` ([lat, lon] like QGC's polygons), which QGC and MAVSDK
ignore and ``--area`` reads first (:func:`gcs.area_io.plan_polygons`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

from mission.mission_items import MissionItem

FIRMWARE_ARDUPILOT = 3  # MAV_AUTOPILOT_ARDUPILOTMEGA
FIRMWARE_PX4 = 12  # MAV_AUTOPILOT_PX4
FIRMWARE_TYPES = {"ardupilot": FIRMWARE_ARDUPILOT, "px4": FIRMWARE_PX4}
VEHICLE_MULTIROTOR = 2  # MAV_TYPE_QUADROTOR
ALTITUDE_MODE_RELATIVE = 1  # QGC's AltitudeMode: relative to home


def _json_number(value: float) -> float | None:
    return None if math.isnan(value) else float(value)


def _item(item: MissionItem, jump_id: int) -> dict[str, Any]:
    params = [item.param1, item.param2, item.param3, item.param4,
              item.lat_deg, item.lon_deg, item.alt_m]
    return {
        "AMSLAltAboveTerrain": None,
        "Altitude": _json_number(item.alt_m),
        "AltitudeMode": ALTITUDE_MODE_RELATIVE,
        "autoContinue": bool(item.autocontinue),
        "command": int(item.command),
        "doJumpId": jump_id,
        "frame": int(item.frame),
        "params": [_json_number(p) for p in params],
        "type": "SimpleItem",
    }


def plan_document(items: Sequence[MissionItem], *, home_deg: tuple[float, float],
                  home_alt_m: float = 0.0, cruise_speed_m_s: float,
                  hover_speed_m_s: float | None = None,
                  firmware_type: int = FIRMWARE_ARDUPILOT,
                  fence_deg: Sequence[tuple[float, float]] = (),
                  area_deg: Sequence[tuple[float, float]] = (),
                  exclusions_deg: Sequence[Sequence[tuple[float, float]]] = ()
                  ) -> dict[str, Any]:
    """The ``.plan`` JSON document for one drone's mission (home = its launch point).

    ``fence_deg``: the inclusion fence's vertices (lat, lon), not closed; ``area_deg``: the
    operating area's, kept under ``sweepSearch`` so ``--area`` reads the area back exactly;
    ``exclusions_deg``: the no-fly zones (grown by their buffers), as exclusion fences, which
    ``--area`` reads back as no-fly zones.
    """
    if firmware_type not in FIRMWARE_TYPES.values():
        raise ValueError(f"firmware_type {firmware_type} is not ArduPilot (3) or PX4 (12)")
    polygons = [{"inclusion": True, "polygon": _latlon_pairs(fence_deg), "version": 1}
                ] if fence_deg else []
    polygons += [{"inclusion": False, "polygon": _latlon_pairs(z), "version": 1}
                 for z in exclusions_deg]
    extra = {"sweepSearch": {"areaPolygon": _latlon_pairs(area_deg), "version": 1}
             } if area_deg else {}
    return {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": polygons, "version": 2},
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": float(cruise_speed_m_s),
            "firmwareType": firmware_type,
            "globalPlanAltitudeMode": ALTITUDE_MODE_RELATIVE,
            "hoverSpeed": float(hover_speed_m_s if hover_speed_m_s is not None
                                else cruise_speed_m_s),
            "items": [_item(item, n) for n, item in enumerate(items, start=1)],
            "plannedHomePosition": [float(home_deg[0]), float(home_deg[1]), float(home_alt_m)],
            "vehicleType": VEHICLE_MULTIROTOR,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        **extra,
        "version": 1,
    }


def _latlon_pairs(points: Sequence[tuple[float, float]]) -> list[list[float]]:
    return [[float(lat), float(lon)] for lat, lon in points]


def plan_text(items: Sequence[MissionItem], **kwargs: Any) -> str:
    """:func:`plan_document` as indented JSON text (strict JSON: no NaN tokens)."""
    return json.dumps(plan_document(items, **kwargs), indent=4, allow_nan=False) + "\n"
