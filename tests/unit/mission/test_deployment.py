"""Ranking, top-n deployment, drone assignment, served users and the full-knowledge oracle."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mission.deployment import (
    UNASSIGNED,
    Spot,
    assign_drones,
    best_placement,
    choose_deployment,
    rank_spots,
    served_users,
)

pytestmark = pytest.mark.unit

R_M = 500.0


def _spot(x: float, y: float, users: int, drone: int = 0, t_s: float = 0.0) -> Spot:
    return Spot(position_m=(x, y), users=users, drone=drone, t_s=t_s)


def _disk(rng: np.random.Generator, centre, radius: float, count: int) -> np.ndarray:
    r = radius * np.sqrt(rng.uniform(size=count))
    a = rng.uniform(0.0, 2 * math.pi, size=count)
    return np.asarray(centre) + np.c_[r * np.cos(a), r * np.sin(a)]


def test_rank_spots_most_users_first_then_earliest():
    s = [_spot(0, 0, 10, 1, 5.0), _spot(1, 0, 30, 2, 9.0), _spot(2, 0, 30, 0, 3.0)]
    assert [x.position_m[0] for x in rank_spots(s)] == [2, 1, 0]


def test_choose_deployment_skips_a_cluster_reported_twice():
    spots = [
        _spot(0, 0, 3900, drone=0, t_s=100),
        _spot(60, 40, 3890, drone=1, t_s=400),  # same cluster, seen by the neighbour
        _spot(5000, 0, 2000, drone=2),
        _spot(9000, 0, 50, drone=3),
    ]
    chosen = choose_deployment(spots, 2, min_separation_m=R_M)
    assert [c.users for c in chosen] == [3900, 2000]
    all_of_them = choose_deployment(spots, 10, min_separation_m=R_M)
    assert [c.users for c in all_of_them] == [3900, 2000, 50]
    assert choose_deployment([], 3, min_separation_m=R_M) == []


def test_assign_drones_minimises_total_travel_not_greedy_nearest():
    # Greedy closest-pair-first sends drone 1 (x=10) to x=9 and drone 0 to x=20: 21 m in all.
    # The minimum is drone 0 -> x=9, drone 1 -> x=20: 19 m.
    assert assign_drones([(0.0, 0.0), (10.0, 0.0)], [(9.0, 0.0), (20.0, 0.0)]) == [0, 1]


def test_assign_drones_with_fewer_targets_leaves_drones_unassigned():
    out = assign_drones([(0.0, 0.0), (100.0, 0.0), (200.0, 0.0)], [(190.0, 0.0)])
    assert out == [UNASSIGNED, UNASSIGNED, 0]
    assert assign_drones([(0.0, 0.0)], np.zeros((0, 2))) == [UNASSIGNED]


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 5), st.integers(1, 5), st.integers(0, 10_000))
def test_assign_drones_matches_brute_force(n_drones, n_targets, seed):
    rng = np.random.default_rng(seed)
    drones = rng.uniform(0, 1000, (n_drones, 2))
    targets = rng.uniform(0, 1000, (n_targets, 2))
    out = assign_drones(drones, targets)
    assert len(out) == n_drones
    used = [t for t in out if t != UNASSIGNED]
    assert len(used) == len(set(used)) == min(n_drones, n_targets)

    def cost(pairs):
        return sum(np.linalg.norm(drones[i] - targets[j]) for i, j in pairs)

    got = cost([(i, t) for i, t in enumerate(out) if t != UNASSIGNED])
    if n_drones <= n_targets:
        maps = [list(enumerate(ts)) for ts in itertools.permutations(range(n_targets), n_drones)]
    else:
        maps = [
            [(d, j) for j, d in enumerate(ds)]
            for ds in itertools.permutations(range(n_drones), n_targets)
        ]
    best = min(cost(m) for m in maps)
    assert got == pytest.approx(best)


def test_served_users_counts_each_user_once_and_includes_the_edge():
    users = np.array([[0.0, 0.0], [R_M, 0.0], [R_M + 0.01, 0.0], [250.0, 0.0]])
    # Two overlapping disks both covering (250, 0): still counted once.
    assert served_users(users, [(0.0, 0.0), (500.0, 0.0)], R_M) == 4
    assert served_users(users, [(0.0, 0.0)], R_M) == 3  # (500, 0) is exactly on the edge
    assert served_users(users, np.zeros((0, 2)), R_M) == 0
    assert served_users(np.zeros((0, 2)), [(0.0, 0.0)], R_M) == 0


def test_served_users_matches_brute_force():
    rng = np.random.default_rng(3)
    users = rng.uniform(0, 5000, (3000, 2))
    pos = rng.uniform(0, 5000, (7, 2))
    brute = (np.linalg.norm(users[:, None] - pos[None], axis=-1) <= R_M).any(axis=1).sum()
    assert served_users(users, pos, R_M) == brute


@pytest.mark.parametrize("k", [1, 3, 5])
def test_oracle_serves_every_user_of_separated_clusters(k):
    # eq. 7 clusters (radius 250 m = R/2) well apart, plus Table 2 background: n = k disks
    # must serve every clustered user.
    rng = np.random.default_rng(k)
    centres = [(1500.0 + 3000.0 * (i % 3), 1500.0 + 3500.0 * (i // 3)) for i in range(k)]
    clusters = np.vstack([_disk(rng, c, 250.0, 1000 + 300 * i) for i, c in enumerate(centres)])
    background = rng.uniform(0, 10_000, (300, 2))
    placed = best_placement(np.vstack([clusters, background]), k, R_M)
    assert placed.shape == (k, 2)
    assert served_users(clusters, placed, R_M) == len(clusters)


def test_oracle_with_fewer_drones_than_clusters_takes_the_biggest():
    rng = np.random.default_rng(11)
    sizes = [400, 1500, 900, 1200]
    centres = [(0.0, 0.0), (4000.0, 0.0), (0.0, 4000.0), (4000.0, 4000.0)]
    parts = [_disk(rng, c, 240.0, s) for c, s in zip(centres, sizes, strict=True)]
    placed = best_placement(np.vstack(parts), 2, R_M)
    assert served_users(np.vstack(parts), placed, R_M) == 1500 + 1200


def test_oracle_covers_two_clusters_with_one_disk_when_they_fit():
    # Two tight clusters 700 m apart fit inside one 500 m disk together: the oracle must find
    # the shared centre rather than one cluster alone.
    rng = np.random.default_rng(5)
    users = np.vstack([_disk(rng, (0.0, 0.0), 100.0, 500), _disk(rng, (700.0, 0.0), 100.0, 500)])
    placed = best_placement(users, 1, R_M)
    assert served_users(users, placed, R_M) == 1000


def test_oracle_beats_cluster_centres_on_a_table2_field():
    rng = np.random.default_rng(2)
    centres = rng.uniform(250, 9750, (5, 2))
    users = np.vstack(
        [_disk(rng, c, 250.0, int(rng.poisson(3927))) for c in centres]
        + [rng.uniform(0, 10_000, (300, 2))]
    )
    placed = best_placement(users, 5, R_M)
    assert len(placed) <= 5
    assert served_users(users, placed, R_M) >= served_users(users, centres, R_M)


def test_oracle_stops_when_no_user_is_left():
    users = np.array([[0.0, 0.0], [10.0, 0.0]])
    placed = best_placement(users, 4, R_M)
    assert len(placed) == 1
    assert served_users(users, placed, R_M) == 2
    assert best_placement(np.zeros((0, 2)), 3, R_M).shape == (0, 2)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 100_000), st.integers(3, 40), st.floats(150.0, 800.0))
def test_oracle_single_disk_is_optimal_on_sparse_users(seed, m, spread_m):
    # No centre on a fine grid (R/25) serves more users than the oracle's disk: an independent
    # brute force, in the sparse regime where a coarse local search alone gets stuck.
    r = 100.0
    rng = np.random.default_rng(seed)
    users = rng.uniform(0.0, spread_m, (m, 2))
    got = served_users(users, best_placement(users, 1, r), r)
    g = np.arange(-r, spread_m + r, r / 25)
    gx, gy = np.meshgrid(g, g)
    grid = np.c_[gx.ravel(), gy.ravel()]
    d2 = ((grid[:, None, :] - users[None]) ** 2).sum(axis=-1)
    assert got >= (d2 <= r * r).sum(axis=1).max()
