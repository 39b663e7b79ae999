"""The fast simulator on the seed's Table 2 scenarios: what a user of the campaign relies on."""

from __future__ import annotations

import itertools
import math
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from gcs.config_io import load_scenario
from mission.area import area_from_config
from mission.deployment import best_placement, served_users
from mission.errors import InvalidConfig
from sitl_mock.simulator import SimulationResult, fleet_plan, simulate
from sitl_mock.user_field import generate_user_field

CONFIGS = Path(__file__).resolve().parents[3] / "configs"
# The default launch is the area's south-west corner, so the far strip's drone flies ~8.5 km
# before sweeping: the sweep with its searches ends between ~2950 s and ~3900 s (Table 2, seeds
# 1-60 per scenario).
SWEEP_LIMIT_S = 4500.0


@cache
def scenario(name: str):
    config = load_scenario(CONFIGS / f"{name}.toml")
    area = area_from_config(config.area)
    return config, area, fleet_plan(config, area)


@cache
def run(name: str, algorithm: str, seed: int, limit_s: float, quiet: bool = True):
    config, area, plan = scenario(name)
    users = generate_user_field(area, config.users, seed)
    result = simulate(config, area, users, algorithm=algorithm, seed=seed, time_limit_s=limit_s,
                      plan=plan, quiet_stretches=quiet)
    return users, result


@cache
def oracle(name: str, seed: int) -> int:
    config, area, _ = scenario(name)
    users = generate_user_field(area, config.users, seed)
    radius = config.radio.coverage_radius_m
    return served_users(users.users_m, best_placement(users.users_m, config.fleet.drones, radius),
                        radius)


@pytest.mark.parametrize(
    ("name", "seeds", "mean_at_least"),
    [
        ("table2-2clusters", range(1, 11), 0.99),
        # Seeds 1-20 (bench_simulator --quality): mean 0.9949, min 0.906 (seed 7: two clusters
        # 727 m apart, whose best spots straddle both).
        ("table2-5clusters", range(1, 11), 0.99),
    ],
)
def test_sweep_search_reaches_99_percent_of_full_knowledge_at_the_end_of_its_sweep(
        name, seeds, mean_at_least):
    ratios = []
    for seed in seeds:
        _, result = run(name, "sweep-search", seed, SWEEP_LIMIT_S)
        assert result.sweep_done_s is not None
        ratios.append(result.served_at(result.sweep_done_s) / oracle(name, seed))
    assert np.mean(ratios) >= mean_at_least, ratios


def _coverage(result: SimulationResult, area, radius_m: float) -> float:
    minx, miny, maxx, maxy = area.polygon_m.bounds
    gx, gy = np.meshgrid(np.arange(minx, maxx + 1, 50.0), np.arange(miny, maxy + 1, 50.0))
    grid = np.column_stack([gx.ravel(), gy.ravel()])
    dist, _ = cKDTree(result.tracks_m.reshape(-1, 2)).query(grid)
    return float((dist <= radius_m + 0.5).mean())


@pytest.mark.parametrize("name", ["table2-2clusters", "table2-5clusters"])
def test_sweep_covers_the_whole_area(name):
    config, area, _ = scenario(name)
    _, result = run(name, "sweep-search", 1, SWEEP_LIMIT_S)
    assert _coverage(result, area, config.radio.coverage_radius_m) == 1.0


@pytest.mark.parametrize("algorithm", ["sweep-search", "random", "attractive"])
def test_no_drone_exceeds_its_speed_and_no_two_come_closer_than_d_safe(algorithm):
    config, _, _ = scenario("table2-2clusters")
    for seed in (1, 2):
        _, result = run("table2-2clusters", algorithm, seed,
                        SWEEP_LIMIT_S if algorithm == "sweep-search" else 3000.0)
        assert result.max_speed_m_s <= config.fleet.speed_m_s + 1e-9
        assert result.min_separation_m >= config.avoidance.d_safe_m


def test_baselines_leave_parts_of_the_area_unseen():
    """Seed section 4: random and attractive search may miss parts of the area."""
    config, area, _ = scenario("table2-2clusters")
    for algorithm in ("random", "attractive"):
        _, result = run("table2-2clusters", algorithm, 1, 3000.0)
        assert _coverage(result, area, config.radio.coverage_radius_m) < 0.95


def test_timeline_every_10_s_at_most_n_positions_from_launch_to_the_limit():
    config, _, _ = scenario("table2-2clusters")
    _, result = run("table2-2clusters", "sweep-search", 1, SWEEP_LIMIT_S)
    ts = np.array([p.t_s for p in result.timeline])
    assert ts[0] == 0.0 and ts[-1] >= SWEEP_LIMIT_S - 10.0
    assert np.all(np.diff(ts) > 0) and np.all(np.diff(ts) <= 10.0 + 1e-9)
    assert all(len(p.deployment_m) <= config.fleet.drones for p in result.timeline)
    assert result.timeline[0].served == 0
    assert result.clusters_found == 2
    # Tracks: one row per sample from t = 0 to the end of the run.
    assert result.tracks_m.shape == (len(result.tracks_t_s), config.fleet.drones, 2)
    assert result.tracks_t_s[-1] == result.ended_s


def test_drones_end_on_their_deployment_spots():
    config, _, _ = scenario("table2-2clusters")
    _, result = run("table2-2clusters", "sweep-search", 1, SWEEP_LIMIT_S)
    assert result.ended_s < SWEEP_LIMIT_S  # everyone arrived: the run stopped early
    final = result.tracks_m[-1]
    for spot in result.final_deployment_m:
        assert np.min(np.hypot(*(final - np.asarray(spot)).T)) <= config.fleet.acceptance_radius_m


def test_deterministic_given_the_seed():
    _, a = run("table2-2clusters", "random", 3, 1000.0)
    config, area, plan = scenario("table2-2clusters")
    users = generate_user_field(area, config.users, 3)
    b = simulate(config, area, users, algorithm="random", seed=3, time_limit_s=1000.0, plan=plan)
    assert np.array_equal(a.tracks_m, b.tracks_m)
    assert a.timeline == b.timeline
    _, c = run("table2-2clusters", "random", 4, 1000.0)
    assert not np.array_equal(a.tracks_m[-1], c.tracks_m[-1])


@pytest.mark.parametrize("algorithm", ["sweep-search", "random", "attractive"])
def test_quiet_stretches_give_exactly_the_stepped_result(algorithm):
    _, fast = run("table2-5clusters", algorithm, 2, 1800.0, True)
    _, slow = run("table2-5clusters", algorithm, 2, 1800.0, False)
    # Closed-form cruise and stepping agree to rounding, so every count, decision and report is
    # the same; a deployment may differ only where two spots lie exactly min_separation (R_d)
    # apart, a tie that rounding breaks either way.
    assert [(s.users, s.drone, s.t_s) for s in fast.spots] == [
        (s.users, s.drone, s.t_s) for s in slow.spots]
    assert np.allclose(fast.tracks_m, slow.tracks_m, atol=1e-3)
    radius = fast.coverage_radius_m
    tie = any(abs(math.dist(a.position_m, b.position_m) - radius) < 1e-6
              for a, b in itertools.combinations(fast.spots, 2))
    for p, q in zip(fast.timeline, slow.timeline, strict=True):
        same = len(p.deployment_m) == len(q.deployment_m) and np.allclose(
            sorted(p.deployment_m), sorted(q.deployment_m), atol=1e-3)
        assert p.served == q.served if same else tie, (p.t_s, p.served, q.served)


def test_bad_time_limit_and_unknown_algorithm_are_refused():
    config, area, plan = scenario("table2-2clusters")
    users = generate_user_field(area, config.users, 1)
    with pytest.raises(InvalidConfig, match="time-limit"):
        simulate(config, area, users, time_limit_s=0.0, plan=plan)
    with pytest.raises(InvalidConfig, match="algorithm"):
        simulate(config, area, users, algorithm="greedy", plan=plan)


def test_the_union_deployment_found_so_far_counts_a_cluster_before_its_search_is_reported():
    config, area, plan = scenario("table2-5clusters")
    users = generate_user_field(area, config.users, 1)
    limit = 2500.0
    runs = {how: simulate(config, area, users, seed=1, time_limit_s=limit, plan=plan,
                          found_so_far=how) for how in ("ranked", "union")}
    for res in runs.values():  # every served count is the true recount of its positions
        for p in res.timeline[::25]:
            assert p.served == served_users(users.users_m,
                                            np.asarray(p.deployment_m).reshape(-1, 2),
                                            plan.coverage_radius_m)
    first_report = next(p.t_s for p in runs["ranked"].timeline if p.deployment_m)
    assert runs["union"].served_at(first_report - 10.0) > 1000  # a cluster's users, found
    grid = np.arange(0.0, limit, 10.0)
    ranked = np.array([runs["ranked"].served_at(t) for t in grid])
    union = np.array([runs["union"].served_at(t) for t in grid])
    assert union.sum() > ranked.sum()


def test_an_unknown_found_so_far_method_is_refused():
    config, area, plan = scenario("table2-5clusters")
    users = generate_user_field(area, config.users, 1)
    with pytest.raises(InvalidConfig, match="found_so_far"):
        simulate(config, area, users, seed=1, time_limit_s=100.0, plan=plan,
                 found_so_far="best")
