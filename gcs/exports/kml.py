"""``plan.kml`` for Google Earth and friends: sub-area polygons, each drone's path, launch points.

Written with simplekml. Altitudes are relative to the ground (``relativeToGround``), at the
plan's flight altitude for the paths.
"""

from __future__ import annotations

import simplekml

from gcs.exports.geojson_out import parts_deg
from mission.plan import FleetPlan

# KML colours are aabbggrr; one per drone, repeating.
_COLOURS = ("ff1f77b4", "ff0e7fff", "ff2ca02c", "ff2827d6", "ffbd6794", "ff4b568c",
            "ffc277e3", "ff7f7f7f", "ff22bdbc", "ffcfbe17")


def _kml_colour(rgb: str) -> str:
    """matplotlib-style 'ff' + rrggbb -> KML aabbggrr."""
    r, g, b = rgb[2:4], rgb[4:6], rgb[6:8]
    return "ff" + b + g + r


def kml_text(plan: FleetPlan) -> str:
    doc = simplekml.Kml(name="sweep-search plan")
    frame = plan.area.frame
    for d in plan.drones:
        k = d.drone + 1
        colour = _kml_colour(_COLOURS[d.drone % len(_COLOURS)])
        folder = doc.newfolder(name=f"drone {k}")
        for rings in parts_deg(frame, d.sub_area.polygon_m):
            poly = folder.newpolygon(
                name=f"drone {k} sub-area",
                outerboundaryis=[tuple(p) for p in rings[0]],
                innerboundaryis=[[tuple(p) for p in r] for r in rings[1:]],
                description=(f"proportion {d.sub_area.proportion:.4f}, "
                             f"{d.sub_area.area_m2 / 1e6:.3f} km^2, "
                             f"lanes at {d.sub_area.direction.bearing_deg:.1f} deg"),
            )
            poly.style.polystyle.color = "40" + colour[2:]
            poly.style.linestyle.color = colour
        launch_lat, launch_lon = frame.point_to_geodetic(*d.launch_m)
        path = [(launch_lon, launch_lat, 0.0)]
        path.extend((lon, lat, plan.altitude_m) for lat, lon in plan.path_deg(d.drone))
        line = folder.newlinestring(name=f"drone {k} path", coords=path,
                                    altitudemode=simplekml.AltitudeMode.relativetoground)
        line.style.linestyle.color = colour
        line.style.linestyle.width = 2
        folder.newpoint(name=f"drone {k} launch", coords=[(launch_lon, launch_lat)])
    if plan.area.no_fly_m:
        zones = doc.newfolder(name="no-fly zones")
        for n, zone in enumerate(plan.area.no_fly_m, start=1):
            rings = parts_deg(frame, zone)[0]
            poly = zones.newpolygon(name=f"no-fly zone {n}", outerboundaryis=[tuple(p) for p in
                                                                             rings[0]])
            poly.style.polystyle.color = "600000ff"
            poly.style.linestyle.color = "ff0000ff"
    return doc.kml()
