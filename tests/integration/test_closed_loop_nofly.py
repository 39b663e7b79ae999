"""Issue 11 over real UDP sockets: a non-convex field with a no-fly zone, flown end to end.

The embedded demo (3 km x 1.5 km, 3 drones, R_d 250 m) with its north-east corner cut away
(an L) and a no-fly zone (a hexagon grown by a 50 m buffer) in the middle strip, across the
lanes. Mock fleet and user-field emulator in a subprocess, control center and agents here.
Checked from the run's own tlog: no airborne position inside the zone beyond the 5 m
acceptance radius, and 100 % coverage of the allowed area (every point of a 25 m grid within
R_d plus the acceptance radius of a track).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon

from gcs.commands.demo import start_mock_fleet
from gcs.commands.run import fly
from mission.area import NoFlyZone, area_from_config, area_from_latlon, with_no_fly
from sitl_mock.user_field import UserField
from tests.integration.loop_harness import (
    LoopRun,
    coverage_fraction,
    local_tracks,
    loop_config,
    write_inputs,
)

pytestmark = pytest.mark.integration

ZONE_CENTRE_M = (-300.0, 20.0)


def _l_with_a_zone(config, seed):
    demo = area_from_config(config.area)
    frame = demo.frame
    outline = Polygon([(-1500, -750), (1500, -750), (1500, 250), (500, 250), (500, 750),
                       (-1500, 750)])
    lat, lon = frame.to_geodetic(*np.asarray(outline.exterior.coords)[:-1].T)
    area = area_from_latlon(list(zip(lat.tolist(), lon.tolist(), strict=True)))
    hexagon = [(ZONE_CENTRE_M[0] + 180 * math.cos(k * math.pi / 3),
                ZONE_CENTRE_M[1] + 180 * math.sin(k * math.pi / 3)) for k in range(6)]
    zone = NoFlyZone(vertices_deg=tuple(frame.point_to_geodetic(x, y) for x, y in hexagon),
                     buffer_m=50.0)
    area = with_no_fly(area, [zone])
    rng = np.random.default_rng(seed)
    # A cluster just north of the zone (the arc meets it) and one in the L's corner.
    parts = []
    for cx, cy in ((-300.0, 330.0), (300.0, -400.0)):
        x, y = area.frame.point_to_local(*frame.point_to_geodetic(cx, cy))
        r = 100.0 * np.sqrt(rng.uniform(0, 1, 900))
        a = rng.uniform(0, 2 * math.pi, 900)
        parts.append(np.column_stack([x + r * np.cos(a), y + r * np.sin(a)]))
    field = UserField(users_m=np.concatenate(parts), frame=area.frame, cluster_radius_m=100.0)
    return area, field, np.zeros((0, 2))


async def test_the_loop_keeps_out_of_the_zone_and_covers_the_allowed_area(tmp_path):
    config = loop_config()
    area, field, clusters, users_csv, config_path = write_inputs(tmp_path, config,
                                                                 make=_l_with_a_zone)
    fleet = start_mock_fleet(config_path=config_path, users_csv=users_csv,
                             drones=config.fleet.drones, autopilot="px4", speedup=30.0,
                             log_path=tmp_path / "sitl.log")
    try:
        result = await fly(config, area, fleet.connections, tmp_path / "out", users=field,
                           speedup=30.0, connect_timeout_s=30.0, report=False)
    finally:
        fleet.stop()
    run = LoopRun(out=tmp_path / "out", result=result, users=field, clusters_m=clusters,
                  area=area, config=config)
    assert result["outcome"] == "deployed", result.get("failed")
    zones = shapely.union_all(area.no_fly_m)
    depth = []
    nearest = math.inf
    for track in local_tracks(run, min_alt_m=1.0).values():
        pts = track[:, 1:3]
        nearest = min(nearest, float(np.min(shapely.distance(shapely.points(pts), zones))))
        inside = shapely.contains_xy(zones, pts[:, 0], pts[:, 1])
        depth.append(np.where(inside, shapely.distance(shapely.points(pts), zones.boundary),
                              0.0))
    assert float(np.max(np.concatenate(depth))) <= config.fleet.acceptance_radius_m
    assert nearest <= 3.0 * area.nofly.margin_m  # the flight went round the zone, close by
    covered, miss = coverage_fraction(run)
    assert covered == 1.0, f"{len(miss)} grid points unswept, e.g. {miss[:3].tolist()}"
    assert result["detected"]
