"""Sweep-and-search on fields nobody chose: the demo's three clusters anywhere in its area.

The closed-loop tests place their clusters by hand (on strip borders, by the east edge); here
each seed scatters the demo config's clusters over the whole area (even across its edge), at
least 2.5 R_d apart (the method's premise), and the fleet starts at its launch point. Clusters
at the start of a drone's own sweep (seen first on the way there) or by the launch side are
among them.
"""

from __future__ import annotations

import math
from functools import cache

import pytest

from gcs.config_io import default_scenario
from mission.area import area_from_config
from mission.deployment import best_placement, served_users
from sitl_mock.simulator import fleet_plan, simulate
from sitl_mock.user_field import scattered_user_field

TIME_LIMIT_S = 1500.0


@cache
def demo():
    config = default_scenario()
    area = area_from_config(config.area)
    return config, area, fleet_plan(config, area)


@pytest.mark.parametrize("seed", range(60))
def test_every_cluster_is_found_and_served_wherever_it_is(seed):
    config, area, plan = demo()
    radius = plan.coverage_radius_m
    field = scattered_user_field(area, config.users, seed, min_separation_m=2.5 * radius)
    # The demo's 900 s leave little for the flight to far spots after the sweep (~710 s).
    result = simulate(config, area, field, seed=seed, plan=plan, time_limit_s=TIME_LIMIT_S)
    assert result.ended_s < TIME_LIMIT_S  # swept and deployed
    for c in field.clusters_m:
        assert any(math.dist(s.position_m, c) < radius for s in result.spots), (c, result.spots)
    users = field.users_m
    best = served_users(users, best_placement(users, len(plan.drones), radius), radius)
    assert result.timeline[-1].served >= 0.99 * best
