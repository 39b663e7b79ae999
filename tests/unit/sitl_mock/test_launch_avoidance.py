"""The fleet launched from one point (drones 5 m apart): the sweep ends, safely and complete.

Regression for the mutual avoidance lock: on these seeds, at dfadb1d, drones 4 and 5 flew in
each other's PCA detours from ~300 s to ~2700 s, up to ~2.7 km (2 clusters, seed 33) and
~12 km (5 clusters, seed 42) outside the area, and the sweep never ended within 4500 s.
Since the fix (seeds 1-60 of both scenarios): sweeps end by 3880 s.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from gcs.config_io import load_scenario
from mission.area import area_from_config
from sitl_mock.simulator import fleet_plan, simulate
from sitl_mock.user_field import generate_user_field

CONFIGS = Path(__file__).resolve().parents[3] / "configs"
LIMIT_S = 4500.0
SWEEP_BOUND_S = 4000.0


@cache
def launched(name: str, seed: int):
    config = load_scenario(CONFIGS / f"{name}.toml")
    area = area_from_config(config.area)
    plan = fleet_plan(config, area)
    users = generate_user_field(area, config.users, seed)
    result = simulate(config, area, users, algorithm="sweep-search", seed=seed,
                      time_limit_s=LIMIT_S, plan=plan)  # default start: the launch point
    return config, area, result


CASES = [("table2-2clusters", 33), ("table2-5clusters", 42)]


@pytest.mark.parametrize(("name", "seed"), CASES)
def test_sweep_from_the_launch_point_ends_in_time(name, seed):
    _, _, result = launched(name, seed)
    assert result.sweep_done_s is not None
    assert result.sweep_done_s < SWEEP_BOUND_S


@pytest.mark.parametrize(("name", "seed"), CASES)
def test_no_two_drones_closer_than_d_safe(name, seed):
    config, _, result = launched(name, seed)
    assert result.min_separation_m >= config.avoidance.d_safe_m


@pytest.mark.parametrize(("name", "seed"), CASES)
def test_whole_area_swept_and_nobody_strays_beyond_a_search_arc(name, seed):
    config, area, result = launched(name, seed)
    radius = config.radio.coverage_radius_m
    minx, miny, maxx, maxy = area.polygon_m.bounds
    gx, gy = np.meshgrid(np.arange(minx, maxx + 1, 50.0), np.arange(miny, maxy + 1, 50.0))
    grid = np.column_stack([gx.ravel(), gy.ravel()])
    pts = result.tracks_m.reshape(-1, 2)
    dist, _ = cKDTree(pts).query(grid)
    assert float((dist <= radius + 0.5).mean()) == 1.0
    # A search arc may reach R_d past the border (a lane R_d inside it); a detour adds at most
    # d_safe + margin. The lock took drones kilometres out.
    out_m = max(minx - pts[:, 0].min(), miny - pts[:, 1].min(), pts[:, 0].max() - maxx,
                pts[:, 1].max() - maxy)
    assert out_m <= radius + config.avoidance.d_safe_m + config.avoidance.margin_m
