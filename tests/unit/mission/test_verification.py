"""The deployment's second round (mission.verification): the drones' counts at their spots
against the choice made again on everything measured."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree
from shapely.geometry import box

from gcs.config_io import load_scenario
from mission.coverage import union_deployment
from mission.deployment import best_placement, served_users
from mission.verification import ESTIMATE_DISCOUNT, counted_value, second_round
from sitl_mock.field_generator import generate_field
from sitl_mock.simulator import fleet_plan, simulate

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[3]
R_M = 500.0
AREA = box(-3000.0, -1000.0, 3000.0, 1000.0)  # lanes along x at y = -500 and y = +500
A = (-1000.0, 0.0)  # between the lanes: both see it
B = (1500.0, 250.0)  # 250 m below the top lane: the lanes see it as at (1500, 750) too


def _users(seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)

    def disk(centre: tuple[float, float], count: int) -> np.ndarray:
        r = 200.0 * np.sqrt(rng.uniform(size=count))
        a = rng.uniform(0.0, 2 * math.pi, size=count)
        return np.asarray(centre) + np.c_[r * np.cos(a), r * np.sin(a)]

    bg = np.c_[rng.uniform(-3000, 3000, 40), rng.uniform(-1000, 1000, 40)]
    return np.concatenate([disk(A, 4000), disk(B, 2000), bg])


def _counts(users: np.ndarray, points: np.ndarray) -> np.ndarray:
    return np.asarray(cKDTree(users).query_ball_point(points, R_M, return_length=True))


def _lanes() -> np.ndarray:
    x = np.arange(-3000.0, 3000.0 + 1e-9, 10.0)
    return np.concatenate([np.c_[x, np.full_like(x, y)] for y in (-500.0, 500.0)])


def _hover(spots: list[tuple[float, float]]) -> np.ndarray:
    """A refinement's probes: each spot and the four points R_d / 5 around it."""
    s = 0.2 * R_M
    return np.array([(x + dx, y + dy) for x, y in spots
                     for dx, dy in ((0, 0), (s, 0), (0, s), (-s, 0), (0, -s))])


def _round_two(users: np.ndarray, spots: list[tuple[float, float]]):
    samples = np.concatenate([_lanes(), _hover(spots)])
    counts = _counts(users, samples)
    deployed = [(p, int(c)) for p, c in zip(spots, _counts(users, np.array(spots)), strict=True)]
    _, est = union_deployment(samples, counts, len(spots), R_M, area=AREA)
    return deployed, second_round(deployed, deployed, samples, counts, R_M, area=AREA), est


def test_a_spot_on_the_mirror_image_of_a_cluster_is_moved_onto_the_cluster():
    users = _users()
    mirror = (B[0], 2 * 500.0 - B[1])  # where the lanes alone could also put B
    deployed, moved, _ = _round_two(users, [A, mirror])
    assert moved is not None
    spots, offered, counted = moved
    assert counted == sum(u for _, u in deployed)  # disjoint disks: their counts add up
    before = served_users(users, np.array([A, mirror]), R_M)
    after = served_users(users, np.array(spots), R_M)
    assert after > before + 1000  # B's 2000 users were mostly missed
    assert after >= 0.99 * served_users(users, np.array([A, B]), R_M)
    assert offered > counted


def test_spots_on_the_clusters_stay():
    users = _users()
    _, moved, _ = _round_two(users, [A, B])
    assert moved is None


def test_overlapping_spots_are_valued_low_on_the_estimate_not_by_their_counts_added():
    users = _users()
    near = (A[0] + 400.0, A[1])
    deployed, _, est = _round_two(users, [A, near])
    total = sum(u for _, u in deployed)
    value = counted_value(deployed, est, R_M)
    assert value == pytest.approx((1 - ESTIMATE_DISCOUNT) * est.served(np.array([A, near])))
    assert value < 0.7 * total  # the same cluster's users, counted twice in the sum
    # a spot 2 R_d from every other adds its count in full
    far = [(A, deployed[0][1]), (B, 2000)]
    assert counted_value(far, est, R_M) == deployed[0][1] + 2000


def test_the_simulator_flies_the_second_round_where_the_first_spots_count_less():
    """Seed 74 of the generated fields (two pairs of clusters, two drones, the ``auto``
    split): the drones' counts at the first round's refined spots fall short of what the
    samples' own counts offer; moved there, the fleet serves 0.9995 of the best placement
    against 0.9953 without the second round."""
    f = generate_field(74, load_scenario(ROOT / "configs" / "table2-5clusters.toml"))
    config = f.config.with_overrides(fleet={"split": "auto"})
    plan = fleet_plan(config, f.area)
    n, radius = len(plan.drones), plan.coverage_radius_m
    users = f.users.users_m
    bound = served_users(users, best_placement(users, n, radius), radius)
    runs = {}
    for verify in (False, True):
        c = config.with_overrides(search={"verify_deployment": verify})
        runs[verify] = simulate(c, f.area, f.users, algorithm="sweep-search", seed=74,
                                plan=plan, time_limit_s=20000.0)
        assert runs[verify].min_separation_m >= c.avoidance.d_safe_m
    assert not runs[False].second_round and runs[True].second_round
    served = {v: served_users(users, np.asarray(r.final_deployment_m), radius)
              for v, r in runs.items()}
    assert runs[True].timeline[-1].served == served[True]
    assert served[False] < 0.996 * bound
    assert served[True] >= 0.999 * bound
