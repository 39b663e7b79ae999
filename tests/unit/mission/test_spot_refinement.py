"""Refined deployment spots (mission.spot_refinement): each drone climbs the user count it
measures at its spot, within a cell that keeps the fleet's disks from overlapping more."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree
from shapely.geometry import Point, box

from gcs.config_io import load_scenario
from mission.config import AvoidanceConfig
from mission.deployment import best_placement, served_users
from mission.spot_refinement import (
    LEASH_SHARES_OF_RADIUS,
    STEP_SHARES_OF_RADIUS,
    SpotRefinement,
    refinement_cells,
)
from mission.strategies import SweepSearch
from mission.strategies.observation import GoTo, Observation
from sitl_mock.field_generator import generate_field
from sitl_mock.simulator import fleet_plan, simulate

pytestmark = pytest.mark.unit

R = 500.0
ROOT = Path(__file__).resolve().parents[3]


def _elongated_cluster(rng: np.random.Generator, centre: tuple[float, float], n: int = 3000,
                       axes_m: tuple[float, float] = (600.0, 150.0)) -> np.ndarray:
    r = np.sqrt(rng.uniform(0, 1, n))
    a = rng.uniform(0, 2 * np.pi, n)
    return np.column_stack([centre[0] + axes_m[0] * r * np.cos(a),
                            centre[1] + axes_m[1] * r * np.sin(a)])


def _climb(start, cell, tree) -> tuple[SpotRefinement, float]:
    """Fly a refinement on exact counts; returns it and the metres flown."""
    ref = SpotRefinement(start, cell, R)
    pos, flown = start, 0.0
    while not ref.done:
        flown += math.dist(pos, ref.target_m)
        pos = ref.target_m
        ref.measured(int(tree.query_ball_point(pos, R, return_length=True)))
    return ref, flown + math.dist(pos, ref.best_m)


def test_a_spot_300_m_off_an_elongated_cluster_climbs_to_the_best_disk():
    rng = np.random.default_rng(3)
    users = _elongated_cluster(rng, (0.0, 0.0))
    tree = cKDTree(users)
    best = served_users(users, best_placement(users, 1, R), R)
    start = (-300.0, 120.0)
    before = served_users(users, np.array([start]), R)
    ref, flown = _climb(start, Point(start).buffer(R), tree)
    assert before < 0.9 * best
    assert ref.best_users == served_users(users, np.array([ref.best_m]), R)
    assert ref.best_users >= 0.99 * best
    assert flown < 4000.0  # a few minutes at 10 m/s, not a sweep


@pytest.mark.parametrize("seed", range(20))
def test_the_count_never_falls_and_the_drone_stays_in_its_cell(seed):
    rng = np.random.default_rng(seed)
    users = np.concatenate([_elongated_cluster(rng, tuple(rng.uniform(-800, 800, 2)),
                                               n=int(rng.integers(200, 3000)),
                                               axes_m=(rng.uniform(100, 700), rng.uniform(80, 250)))
                            for _ in range(3)] + [rng.uniform(-3000, 3000, (200, 2))])
    tree = cKDTree(users)
    spots = [tuple(rng.uniform(-1500, 1500, 2)) for _ in range(3)]
    cells = refinement_cells(spots, R, box(-2000, -2000, 2000, 2000))
    for spot, cell in zip(spots, cells, strict=True):
        start = int(tree.query_ball_point(spot, R, return_length=True))
        ref, _ = _climb(spot, cell, tree)
        assert ref.best_users is not None and ref.best_users >= start
        assert cell.buffer(1e-6).contains(Point(ref.best_m))


def test_cells_keep_apart_disks_apart_and_close_ones_no_closer():
    spots = [(0.0, 0.0), (1400.0, 0.0), (700.0, 700.0), (-800.0, 0.0)]
    cells = refinement_cells(spots, R)
    for (i, a), (j, b) in itertools.combinations(enumerate(spots), 2):
        d = math.dist(a, b)
        gap = cells[i].distance(cells[j])
        # two drones anywhere in their cells: disks that were apart stay apart, and no pair
        # comes closer than it started
        assert gap >= min(2 * R, d) - 1e-6, (i, j, d, gap)
    for spot, cell in zip(spots, cells, strict=True):
        assert cell.buffer(1e-6).contains(Point(spot))
        assert cell.hausdorff_distance(Point(spot)) <= LEASH_SHARES_OF_RADIUS * R + 1e-6


def test_a_cell_stays_inside_the_allowed_area():
    allowed = box(0, 0, 2000, 1000)
    (cell,) = refinement_cells([(100.0, 100.0)], R, allowed)
    assert allowed.buffer(1e-6).contains(cell)


def test_the_steps_shrink_from_a_fifth_to_a_twentieth_of_the_radius():
    ref = SpotRefinement((0.0, 0.0), Point(0, 0).buffer(R), R)
    assert ref.steps_m == tuple(s * R for s in STEP_SHARES_OF_RADIUS) == (100.0, 50.0, 25.0)


def _obs(t, pos, users):
    return Observation(t_s=t, position_m=pos, velocity_m_s=(0.0, 0.0), users=users,
                       path_index=2)


def test_a_deploying_drone_counts_each_probe_on_its_second_sample_there_then_hovers_at_the_best():
    s = SweepSearch(drone=0, path_m=((0.0, 0.0), (0.0, 100.0)), coverage_radius_m=R,
                    threshold_users=10.0, sample_period_s=0.5, speed_m_s=10.0,
                    avoidance=AvoidanceConfig())
    s.step(_obs(0.0, (0.0, 100.0), 0))  # its path is flown
    spot = (1000.0, 0.0)
    ref = SpotRefinement(spot, Point(spot).buffer(R), R, step_shares=(0.2,))
    s.deploy(spot, 80.0, ref)
    d = s.step(_obs(1.0, (0.0, 100.0), 0))
    assert d.command == GoTo(position_m=spot, speed_m_s=10.0, alt_m=80.0)  # its transit layer

    def count(p):  # most users 200 m east of the spot
        return 1000 - int(abs(p[0] - spot[0] - 200.0))

    t, pos = 2.0, spot
    for _ in range(50):
        # the first sample there may be taken while closing in: not the point's count
        d = s.step(_obs(t, pos, 0))
        if s.phase == "deployed":
            break
        assert isinstance(d.command, GoTo) and d.command.position_m == pos
        d = s.step(_obs(t + 0.5, pos, count(pos)))
        assert isinstance(d.command, GoTo) and d.command.alt_m is None  # on the spot: mission alt
        t, pos = t + 1.0, d.command.position_m
    assert s.phase == "deployed"
    assert s.deployed_spot_m == pos == (1200.0, 0.0)
    assert s.deployed_users == 1000
    # the start, then 1100 / 1200 / 1300 east and the three other sides of each
    assert 6 <= ref.probes <= 12


def test_the_simulator_refines_the_spots_of_a_mixed_cluster_field():
    """Seed 77 of the generated fields: six clusters of mixed kinds (a pair, an elongated one,
    two at the edge, one on a border), two drones; the spots chosen at the sweep's end serve
    0.95 of the best placement, refined 0.99."""
    f = generate_field(77, load_scenario(ROOT / "configs" / "table2-5clusters.toml"))
    plan = fleet_plan(f.config, f.area)
    n = len(plan.drones)
    bound = served_users(f.users.users_m, best_placement(f.users.users_m, n, R), R)
    served = {}
    for refine in (False, True):
        config = replace(f.config, search=replace(f.config.search, refine_deployment=refine))
        r = simulate(config, f.area, f.users, algorithm="sweep-search", seed=77, plan=plan,
                     time_limit_s=20000.0)
        served[refine] = served_users(f.users.users_m, np.asarray(r.final_deployment_m), R)
        assert r.timeline[-1].served == served[refine]
        assert r.min_separation_m >= config.avoidance.d_safe_m
    assert served[False] < 0.96 * bound
    assert served[True] >= 0.99 * bound
