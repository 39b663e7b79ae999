"""Issue 11 in the fast simulator: a non-convex field with a hole and a no-fly zone, flown by
sweep and search end to end (sweep, transits, search arcs, deployment): no sample inside a
zone beyond the acceptance radius, and every point of the allowed area within R_d of a track."""

from __future__ import annotations

from dataclasses import replace
from functools import cache
from pathlib import Path

import numpy as np
import pytest
import shapely

from gcs.config_io import load_scenario
from mission.area import NoFlyZone, area_from_latlon, with_no_fly
from mission.frame import LocalFrame
from sitl_mock.simulator import fleet_plan, simulate
from sitl_mock.user_field import UserField, generate_user_field
from tests.shapes import TABLE2_CENTRE_DEG, U_SHAPE_M, latlon_ring, regular_polygon

CONFIGS = Path(__file__).resolve().parents[3] / "configs"


ZONE_CENTRE_M = (4500.0, 1800.0)


def _clusters_at_the_zone(area, config) -> UserField:
    """A cluster inside the zone (people under a fire's smoke) and one just outside it, so the
    search arcs meet the zone and the best spot lies in it; plus the usual background."""
    layout = LocalFrame(lat0_deg=TABLE2_CENTRE_DEG[0], lon0_deg=TABLE2_CENTRE_DEG[1])
    rng = np.random.default_rng(5)
    users = []
    centres = []
    for cx, cy in (ZONE_CENTRE_M, (ZONE_CENTRE_M[0] + 1150.0, ZONE_CENTRE_M[1])):
        x, y = area.frame.point_to_local(*layout.point_to_geodetic(cx, cy))
        centres.append((x, y))
        r = config.users.cluster_radius_m * np.sqrt(rng.uniform(0, 1, 3927))
        a = rng.uniform(0, 2 * np.pi, 3927)
        users.append(np.column_stack([x + r * np.cos(a), y + r * np.sin(a)]))
    minx, miny, maxx, maxy = area.polygon_m.bounds
    back = np.column_stack([rng.uniform(minx, maxx, 600), rng.uniform(miny, maxy, 600)])
    users.append(back[shapely.contains_xy(area.polygon_m, back[:, 0], back[:, 1])])
    return UserField(users_m=np.vstack(users), frame=area.frame, clusters_m=np.array(centres),
                     cluster_radius_m=config.users.cluster_radius_m)


@cache
def flight(field: str = "generated"):
    config = load_scenario(CONFIGS / "table2-2clusters.toml")
    config = replace(config, fleet=replace(config.fleet, drones=3, proportions=None,
                                           launch_deg=None))
    # The U, scaled to 9 km x 7.5 km, with a hole in its right arm and a zone (grown by
    # 150 m) across the first strip border.
    outline = shapely.affinity.scale(U_SHAPE_M, 1.5, 1.5, origin=(0, 0))
    area = area_from_latlon(latlon_ring(outline),
                            holes_deg=[latlon_ring(regular_polygon((7500, 5000), 500, 6))])
    area = with_no_fly(area, [NoFlyZone(
        vertices_deg=tuple(latlon_ring(regular_polygon(ZONE_CENTRE_M, 700, 7))), buffer_m=150.0)])
    plan = fleet_plan(config, area)
    users = (generate_user_field(area, config.users, 4) if field == "generated"
             else _clusters_at_the_zone(area, config))
    result = simulate(config, area, users, seed=4, time_limit_s=6000.0, plan=plan)
    return config, area, plan, result


FIELDS = pytest.mark.parametrize("field", ["generated", "at the zone"])


@FIELDS
def test_no_sample_inside_a_no_fly_zone(field):
    config, area, _, result = flight(field)
    tracks = result.tracks_m.reshape(-1, 2)
    zones = shapely.union_all(area.no_fly_m)
    depth = shapely.distance(shapely.points(tracks), zones.boundary)
    inside = shapely.contains_xy(zones, tracks[:, 0], tracks[:, 1])
    assert float(np.max(np.where(inside, depth, 0.0))) <= config.fleet.acceptance_radius_m


@FIELDS
def test_the_allowed_area_is_covered(field):
    config, area, _, result = flight(field)
    radius = config.radio.coverage_radius_m
    poly = area.polygon_m
    minx, miny, maxx, maxy = poly.bounds
    grid = np.mgrid[minx:maxx:50.0, miny:maxy:50.0].reshape(2, -1).T
    grid = grid[shapely.contains_xy(poly, grid[:, 0], grid[:, 1])]
    tracks = shapely.linestrings(np.transpose(result.tracks_m, (1, 0, 2)))
    far = shapely.distance(shapely.points(grid), shapely.union_all(tracks))
    assert float(np.max(far)) <= radius + 1.0


@FIELDS
def test_the_deployment_is_outside_the_zones(field):
    _, area, _, result = flight(field)
    assert result.final_deployment_m
    for spot in result.final_deployment_m:
        assert not area.nofly.keep_out_m.buffer(-1.0).contains(shapely.Point(spot))


def test_the_flight_skirts_the_zone():
    """The field at the zone makes the sweep, its contours and the search arcs meet the zone:
    the drones fly along its margin (so the tests above test something)."""
    _, area, _, result = flight("at the zone")
    zone = shapely.union_all(area.no_fly_m)
    d = shapely.distance(shapely.points(result.tracks_m.reshape(-1, 2)), zone)
    assert float(np.min(d)) <= 2.0 * area.nofly.margin_m
    assert result.clusters_found >= 1
