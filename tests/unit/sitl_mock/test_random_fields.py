"""Sweep-and-search on fields nobody chose: three clusters anywhere in the demo area.

The closed-loop tests place their clusters by hand (on strip borders, by the east edge); here
each seed draws three clusters of 900 users (radius 100 m) anywhere inside the area, at least
2.5 R_d apart, plus a light background, and the fleet starts at its launch point. Clusters at
the start of a drone's own sweep (seen first on the way there) or by the launch side are
among them.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest
import shapely

from gcs.config_io import default_scenario
from mission.area import area_from_config
from mission.deployment import best_placement, served_users
from sitl_mock.simulator import fleet_plan, simulate
from sitl_mock.user_field import UserField

CLUSTERS = 3
CLUSTER_USERS = 900
CLUSTER_RADIUS_M = 100.0
BACKGROUND_USERS = 14


@cache
def demo():
    config = default_scenario()
    area = area_from_config(config.area)
    return config, area, fleet_plan(config, area)


def random_field(seed: int, area, radius_m: float) -> tuple[UserField, list[tuple[float, float]]]:
    rng = np.random.default_rng(seed)
    polygon = area.polygon_m
    minx, miny, maxx, maxy = polygon.bounds
    centres: list[tuple[float, float]] = []
    while len(centres) < CLUSTERS:
        c = (rng.uniform(minx, maxx), rng.uniform(miny, maxy))
        if shapely.contains_xy(polygon, *c) and all(
                math.dist(c, d) > 2.5 * radius_m for d in centres):
            centres.append(c)
    parts = []
    for cx, cy in centres:
        r = CLUSTER_RADIUS_M * np.sqrt(rng.uniform(0, 1, CLUSTER_USERS))
        a = rng.uniform(0, 2 * math.pi, CLUSTER_USERS)
        p = np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)])
        parts.append(p[shapely.contains_xy(polygon, p[:, 0], p[:, 1])])
    parts.append(np.column_stack([rng.uniform(minx, maxx, BACKGROUND_USERS),
                                  rng.uniform(miny, maxy, BACKGROUND_USERS)]))
    users = np.concatenate(parts)
    users = users[shapely.contains_xy(polygon, users[:, 0], users[:, 1])]
    return UserField(users_m=users, frame=area.frame,
                     cluster_radius_m=CLUSTER_RADIUS_M), centres


@pytest.mark.parametrize("seed", range(40))
def test_every_cluster_is_found_and_served_wherever_it_is(seed):
    config, area, plan = demo()
    radius = plan.coverage_radius_m
    field, centres = random_field(seed, area, radius)
    result = simulate(config, area, field, seed=seed, plan=plan)
    assert result.ended_s < config.time_limit_s  # swept and deployed in time
    for c in centres:
        assert any(math.dist(s.position_m, c) < radius for s in result.spots), (c, result.spots)
    users = field.users_m
    best = served_users(users, best_placement(users, len(plan.drones), radius), radius)
    assert result.timeline[-1].served >= 0.99 * best
