"""Everything ``sweepsearch plan`` writes, from one :class:`~mission.plan.FleetPlan`.

:func:`write_plan_outputs` writes into a folder: ``areas.geojson``, per drone ``drone-K.plan``
(QGroundControl) and ``drone-K.waypoints`` (QGC WPL 110) with K = 1..N, ``plan.kml``,
``plan.json`` and ``map.png``. Drone numbers in file names and in the files' ``drone`` fields
are 1-based; :class:`~mission.plan.DronePlan.drone` is 0-based.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from shapely.geometry import MultiPoint

from gcs.exports.geojson_out import areas_text
from gcs.exports.kml import kml_text
from gcs.exports.plan_json import plan_json_text
from gcs.exports.qgc_plan import FIRMWARE_ARDUPILOT, FIRMWARE_TYPES, plan_text
from gcs.exports.wpl import wpl_text
from mission.decomposition import parts_of
from mission.feasibility import PlanWarning
from mission.mission_items import MissionItem, sweep_mission
from mission.plan import FleetPlan

__all__ = ["FIRMWARE_TYPES", "drone_mission_items", "fence_deg", "launch_deg",
           "write_plan_outputs"]

# The fence may cut inside the envelope by at most this much where it drops vertices.
FENCE_SIMPLIFY_M = 5.0


def launch_deg(plan: FleetPlan, drone: int) -> tuple[float, float]:
    """(lat, lon) of a drone's launch point (0-based ``drone``)."""
    return plan.area.frame.point_to_geodetic(*plan.drones[drone].launch_m)


def drone_mission_items(plan: FleetPlan, drone: int) -> list[MissionItem]:
    """The mission a drone flies: take-off at launch, cruise speed, route and zigzag."""
    return sweep_mission(plan.path_deg(drone), alt_m=plan.altitude_m,
                         speed_m_s=plan.speed_m_s, launch_deg=launch_deg(plan, drone))


def fence_deg(plan: FleetPlan) -> list[tuple[float, float]]:
    """The fleet's flight envelope as (lat, lon), counter-clockwise, not closed.

    The convex hull of the area, every launch point and every waypoint of every drone (the
    whole fleet's, not one drone's: takeovers, search arcs and the deployment take a drone
    anywhere in the area), grown by R_d, since a search arc reaches R_d to the side of the
    path. Convex areas only, as the planner is today.
    """
    frame = plan.area.frame
    points = [c for part in parts_of(plan.area.polygon_m) for c in part.exterior.coords]
    for d in plan.drones:
        points.append(d.launch_m)
        points.extend(d.path_m)
    hull = MultiPoint(points).convex_hull
    grown = hull.buffer(plan.coverage_radius_m + FENCE_SIMPLIFY_M, join_style="mitre")
    ring = grown.simplify(FENCE_SIMPLIFY_M).exterior
    xs, ys = ring.xy
    if not ring.is_ccw:
        xs, ys = xs[::-1], ys[::-1]
    lats, lons = frame.to_geodetic(list(xs)[:-1], list(ys)[:-1])
    return [(float(lat), float(lon)) for lat, lon in zip(lats, lons, strict=True)]


def exclusions_deg(plan: FleetPlan) -> list[list[tuple[float, float]]]:
    """Each no-fly zone (grown by its buffer) as (lat, lon), counter-clockwise, not closed."""
    frame = plan.area.frame
    out = []
    for zone in plan.area.no_fly_m:
        ring = zone.exterior
        xs, ys = ring.xy
        if not ring.is_ccw:
            xs, ys = xs[::-1], ys[::-1]
        lats, lons = frame.to_geodetic(list(xs)[:-1], list(ys)[:-1])
        out.append([(float(a), float(o)) for a, o in zip(lats, lons, strict=True)])
    return out


def write_plan_outputs(plan: FleetPlan, folder: Path, *, name: str = "",
                       firmware_type: int = FIRMWARE_ARDUPILOT,
                       warnings: Sequence[PlanWarning] = ()) -> list[Path]:
    """Write every plan output into ``folder`` (which must exist); return the files written."""
    folder = Path(folder)
    written: list[Path] = []

    def put(filename: str, text: str) -> None:
        path = folder / filename
        path.write_text(text, encoding="utf-8")
        written.append(path)

    from gcs.exports.map_figure import save_map  # matplotlib: only when a map is drawn

    put("areas.geojson", areas_text(plan))
    fence = fence_deg(plan)
    exclusions = exclusions_deg(plan)
    for d in plan.drones:
        k = d.drone + 1
        items = drone_mission_items(plan, d.drone)
        home = launch_deg(plan, d.drone)
        put(f"drone-{k}.plan", plan_text(items, home_deg=home, cruise_speed_m_s=plan.speed_m_s,
                                         firmware_type=firmware_type, fence_deg=fence,
                                         area_deg=plan.area.vertices_deg,
                                         exclusions_deg=exclusions))
        put(f"drone-{k}.waypoints", wpl_text(items, home_deg=home))
    put("plan.kml", kml_text(plan))
    put("plan.json", plan_json_text(plan, name=name, warnings=warnings))
    save_map(plan, folder / "map.png")
    written.append(folder / "map.png")
    return written
