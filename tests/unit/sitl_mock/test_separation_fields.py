"""Separation in every phase on fields nobody chose (issue 13): one launch site, 2-8 drones.

Each field is ``scattered_user_field`` on the demo area (or issue 13's hexagon), the fleet set
down 5 m apart at the config's launch point on unequal shares, flown through the whole cycle:
the staggered launch, sweep, searches, deployment, then home in layers and landing in turn.
Held: no two drones closer than d_safe horizontally at less than the vertical separation once
both are two acceptance radii from home, every drone landed within the acceptance radius of
where it started, and every cluster found.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gcs.config_io import load_scenario
from mission.area import area_from_config
from sitl_mock.simulator import fleet_plan, simulate
from sitl_mock.user_field import scattered_user_field

CONFIGS = Path(__file__).resolve().parents[3] / "configs"


def fly(config_name: str, seed: int, drones: int, split: str = "strips"):
    base = load_scenario(CONFIGS / config_name)
    shares = np.random.default_rng(seed).uniform(1.0, 3.0, drones)
    config = replace(base, time_limit_s=3 * base.time_limit_s, fleet=replace(
        base.fleet, drones=drones, proportions=tuple(float(x) for x in shares / shares.sum()),
        return_after_s=30.0, split=split))
    area = area_from_config(config.area)
    plan = fleet_plan(config, area)
    field = scattered_user_field(area, config.users, seed,
                                 min_separation_m=2.5 * plan.coverage_radius_m)
    return config, field, simulate(config, area, field, seed=seed, plan=plan)


@pytest.mark.parametrize(("config_name", "seed", "drones", "split"), [
    *(("demo.toml", seed, 2 + seed % 7, "strips")
      for seed in (99, 204, 276, 115, 50, 130, 271, 17)),
    *(("hexagon-4drones.toml", seed, 4, "strips") for seed in (1, 2)),
    # one zigzag cut between the drones (fleet.split = "lanes"): pieces meet inside lanes
    *(("demo.toml", seed, 2 + seed % 7, "lanes") for seed in (99, 204, 115, 17)),
    ("hexagon-4drones.toml", 1, 4, "lanes"),
])
def test_the_whole_cycle_keeps_separation_and_lands_every_drone_at_home(config_name, seed,
                                                                       drones, split):
    config, field, result = fly(config_name, seed, drones, split)
    av, acceptance = config.avoidance, config.fleet.acceptance_radius_m
    pair = result.closest_pair(2 * acceptance, av.vertical_separation_m)
    assert pair is not None
    d, (a, b), t = pair
    assert d >= av.d_safe_m, (d, a + 1, b + 1, result.phase_at(a, t), result.phase_at(b, t), t)
    assert result.sweep_done_s is not None and result.clusters_found == len(field.clusters_m)
    assert result.tracks_alt_m is not None and (result.tracks_alt_m[-1] < 0.1).all()
    home_gap = np.hypot(*(result.tracks_m[-1] - result.tracks_m[0]).T)
    assert (home_gap <= acceptance).all(), home_gap
    assert {changes[-1][1] for changes in result.phase_changes} == {"landing"}
