"""Deployment by union coverage: the density fitted to every sample, max-coverage on it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import nnls
from scipy.spatial import cKDTree
from shapely.geometry import box

from mission.coverage import (
    DensityEstimate,
    UnionDeployment,
    _Grid,
    counted_or_union,
    disjoint_sampled_spots,
    fit_density,
    grid_cell_m,
    measured_or_union,
    union_deployment,
)
from mission.deployment import Spot, choose_deployment, served_users

pytestmark = pytest.mark.unit

R_M = 500.0
AREA = box(-3000.0, -1000.0, 3000.0, 1000.0)  # lanes along x at y = -500 and y = +500


def _disk(rng: np.random.Generator, centre: tuple[float, float], radius: float,
          count: int) -> np.ndarray:
    r = radius * np.sqrt(rng.uniform(size=count))
    a = rng.uniform(0.0, 2 * math.pi, size=count)
    return np.asarray(centre) + np.c_[r * np.cos(a), r * np.sin(a)]


def _lanes(step_m: float = 10.0, ys: tuple[float, ...] = (-500.0, 500.0)) -> np.ndarray:
    """A zigzag's samples: lanes along x from border to border, 2 R_d apart, R_d inside the
    border. Lanes alone cannot tell users at y from users mirrored about the lane (both are
    seen alike along it): searches and transits tell them apart."""
    x = np.arange(-3000.0, 3000.0 + 1e-9, step_m)
    return np.concatenate([np.c_[x, np.full_like(x, y)] for y in ys])


def _transits(xs: tuple[float, ...], step_m: float = 10.0) -> np.ndarray:
    """Flights across the lanes (from y = -500 to +500) at each x."""
    y = np.arange(-500.0, 500.0 + 1e-9, step_m)
    return np.concatenate([np.c_[np.full_like(y, x), y] for x in xs])


def _counts(users: np.ndarray, points: np.ndarray) -> np.ndarray:
    return np.asarray(cKDTree(users).query_ball_point(points, R_M, return_length=True))


def _field(seed: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cluster A (4000 users) on the centre line, cluster B (2000) near the top lane, and 40
    background users; returns users, A's and B's centres."""
    rng = np.random.default_rng(seed)
    a, b = np.array([-1000.0, 0.0]), np.array([1500.0, 300.0])
    bg = np.c_[rng.uniform(-3000, 3000, 40), rng.uniform(-1000, 1000, 40)]
    users = np.concatenate([_disk(rng, tuple(a), 250.0, 4000), _disk(rng, tuple(b), 250.0, 2000),
                            bg])
    return users, a, b


def test_two_overlapping_spots_over_one_cluster_are_not_both_chosen():
    users, a, b = _field()
    # The case: two hovers 528 m apart over cluster A each count most of it (more than
    # all of B); ranking the spots by their own counts deploys both and drops B.
    hovers = np.array([a + (-264.0, 0.0), a + (264.0, 0.0), b])
    hover_counts = _counts(users, hovers)
    assert hover_counts[0] > hover_counts[2] and hover_counts[1] > hover_counts[2]
    spots = [Spot(position_m=(float(p[0]), float(p[1])), users=int(c), drone=0, t_s=0.0)
             for p, c in zip(hovers, hover_counts, strict=True)]
    ranked = [s.position_m for s in choose_deployment(spots, 2, min_separation_m=R_M)]
    assert served_users(users, ranked, R_M) < 4000 + 1500  # B dropped

    samples = np.concatenate([_lanes(), _transits((a[0] - 400.0, a[0] + 400.0, b[0])), hovers])
    dep, _ = union_deployment(samples, _counts(users, samples), 2, R_M, area=AREA)
    assert len(dep.positions_m) == 2
    near_a = [p for p in dep.positions_m if math.dist(p, a) < R_M]
    near_b = [p for p in dep.positions_m if math.dist(p, b) < R_M]
    assert len(near_a) == 1 and len(near_b) == 1
    assert served_users(users, dep.positions_m, R_M) >= 0.99 * (4000 + 2000)


def test_a_cluster_between_two_samples_spots_is_found_where_no_drone_hovered():
    users, a, b = _field()
    # Two drones crossed 400 m either side of cluster A: every sample is >= 400 m from its
    # centre and none sees all of it, yet the spot chosen is over it and serves it whole.
    samples = np.concatenate([_lanes(), _transits((a[0] - 400.0, a[0] + 400.0, b[0]))])
    counts = _counts(users, samples)
    near_a = np.hypot(*(samples - a).T) < 1000.0
    assert counts[near_a].max() < 0.9 * 4000
    dep, _ = union_deployment(samples, counts, 2, R_M, area=AREA)
    first = min(dep.positions_m, key=lambda p: math.dist(p, a))
    assert math.dist(first, a) <= 250.0  # any such disk holds the whole cluster (R_c 250 m)
    assert min(np.hypot(*(samples - first).T)) > 300.0  # where nobody flew
    assert served_users(users, [first], R_M) >= 0.99 * 4000


def test_the_estimate_reproduces_the_counts_it_was_fitted_to():
    users, a, b = _field()
    samples = np.concatenate([_lanes(), _transits((a[0] - 400.0, a[0] + 400.0, b[0]))])
    counts = _counts(users, samples)
    est = fit_density(samples, counts, R_M, support=AREA)
    predicted = est.predicted_counts(samples)
    assert est.rms_residual == pytest.approx(
        float(np.sqrt(np.mean((predicted - counts) ** 2))), rel=1e-3)
    assert np.abs(predicted - counts).max() < 0.03 * counts.max()
    assert est.rms_residual < 0.01 * counts.max()
    # Users only where users can be.
    centres = est.cell_centres_m()[est.users > 1e-6]
    assert AREA.buffer(est.cell_m).contains(box(*centres.min(0), *centres.max(0)))


def test_estimated_served_matches_the_true_count_of_the_spots_chosen():
    users, a, b = _field()
    samples = np.concatenate([_lanes(step_m=5.0), _transits((a[0] - 400.0, a[0] + 400.0,
                                                             b[0]))])
    dep, est = union_deployment(samples, _counts(users, samples), 2, R_M, area=AREA)
    true = served_users(users, dep.positions_m, R_M)
    assert dep.estimated_served == pytest.approx(true, rel=0.05)
    assert dep.estimated_served == pytest.approx(sum(dep.gains))
    assert est.served(dep.positions_m) == pytest.approx(dep.estimated_served)


def test_spots_stay_in_the_operating_area_even_for_a_cluster_on_its_edge():
    rng = np.random.default_rng(3)
    edge = (2900.0, 0.0)  # half the cluster's disk lies outside: those users are not there
    users = _disk(rng, edge, 250.0, 4000)
    users = users[users[:, 0] <= 3000.0]
    samples = _lanes()
    inner = box(-2990.0, -990.0, 2990.0, 990.0)
    dep, _ = union_deployment(samples, _counts(users, samples), 1, R_M, area=inner)
    (x, y), = dep.positions_m
    assert inner.contains(box(x - 1e-6, y - 1e-6, x + 1e-6, y + 1e-6))
    assert served_users(users, dep.positions_m, R_M) >= 0.99 * len(users)


def test_no_samples_or_no_users_give_no_spots():
    dep, est = union_deployment(np.zeros((0, 2)), np.zeros(0), 3, R_M, area=AREA)
    assert dep.positions_m == () and dep.estimated_served == 0.0 and est.total == 0.0
    samples = _lanes()
    dep, _ = union_deployment(samples, np.zeros(len(samples)), 3, R_M, area=AREA)
    assert dep.positions_m == ()


def test_more_drones_than_clusters_place_only_spots_that_add_users():
    rng = np.random.default_rng(5)
    users = _disk(rng, (0.0, 0.0), 250.0, 3000)
    samples = _lanes()
    dep, _ = union_deployment(samples, _counts(users, samples), 4, R_M, area=AREA)
    assert 1 <= len(dep.positions_m) <= 4
    assert all(g >= 0.5 for g in dep.gains)
    assert served_users(users, dep.positions_m[:1], R_M) >= 0.99 * 3000


def test_reported_spots_count_as_samples():
    users, a, b = _field()
    # Only the hovers (as a remote agent's reports): the spots are where the users are.
    hovers = [((float(p[0]), float(p[1])), int(c)) for p, c in
              zip([a, b], _counts(users, np.array([a, b])), strict=True)]
    dep, _ = union_deployment(np.zeros((0, 2)), np.zeros(0), 2, R_M, area=AREA, spots=hovers)
    assert served_users(users, dep.positions_m, R_M) >= 0.99 * 6000


def test_the_fit_reaches_the_nonnegative_least_squares_optimum():
    # A small problem whose model matrix can be written out (in double precision: users within
    # R_d of the cell centres around each sample, interpolated bilinearly): the fit's residual
    # is within a few per cent of scipy's exact NNLS on the same cells.
    rng = np.random.default_rng(7)
    users = np.concatenate([_disk(rng, (0.0, 0.0), 150.0, 500), _disk(rng, (700.0, 300.0),
                                                                        100.0, 200)])
    x = np.arange(-800, 1500, 20.0)
    samples = np.concatenate([np.c_[x, np.full_like(x, -300.0)], np.c_[x, np.full_like(x, 500.0)],
                              np.c_[np.full(40, 300.0), np.linspace(-300, 500, 40)]])
    counts = _counts(users, samples)
    est = fit_density(samples, counts, R_M, cell_m=125.0, max_iterations=4000,
                      tolerance=1e-9)
    grid = _Grid(est.origin_m, est.users.shape, est.cell_m, R_M)
    centres = est.cell_centres_m().reshape(-1, 2)
    disk = (np.hypot(*(centres[:, None, :] - centres[None, :, :]).transpose(2, 0, 1))
            <= R_M * (1 + 1e-9)).astype(float)
    model = grid.interpolation(samples) @ disk
    _, exact_residual = nnls(model, counts.astype(float), maxiter=50 * len(centres))
    ours = float(np.linalg.norm(model @ est.users.ravel() - counts))
    assert ours <= exact_residual * 1.05 + 1.0


def test_cell_size_follows_the_radius_the_sample_spacing_and_the_extent():
    assert grid_cell_m(500.0, 5.0, 10_000.0) == pytest.approx(62.5)
    assert grid_cell_m(500.0, 100.0, 10_000.0) == pytest.approx(100.0)
    assert grid_cell_m(500.0, 5.0, 100_000.0) == pytest.approx(100_000.0 / 320)


def _point_masses(masses: dict[tuple[float, float], float]) -> DensityEstimate:
    """An estimate holding ``masses`` (users) at cell centres 100 m apart, x -4000..4000."""
    users = np.zeros((81, 11))
    for (x, y), m in masses.items():
        users[round((x + 4000.0) / 100.0), round((y + 500.0) / 100.0)] = m
    return DensityEstimate(origin_m=(-4000.0, -500.0), cell_m=100.0, radius_m=R_M, users=users,
                           samples=0, iterations=0, rms_residual=0.0)


def _union_on(est: DensityEstimate, positions: list[tuple[float, float]]) -> UnionDeployment:
    return UnionDeployment(positions_m=tuple(positions), estimated_served=est.served(positions),
                           gains=())


def test_a_cluster_no_drone_hovered_over_is_swapped_in_for_the_weakest_measured_spot():
    # Two clusters counted, a third only seen from the lanes: the estimate's spot on it
    # replaces the 10-user spot, the counted ones stay where they were counted. The whole
    # union choice promises only 6 % more than the counts, under the margin.
    est = _point_masses({(-3000.0, 0.0): 4000.0, (0.0, 0.0): 3900.0, (3000.0, 0.0): 500.0})
    measured = [((-3010.0, 0.0), 4000), ((10.0, 0.0), 3900), ((1500.0, 0.0), 10)]
    union = _union_on(est, [(-3000.0, 0.0), (0.0, 0.0), (3000.0, 0.0)])
    chosen, value, how = measured_or_union(union, measured, est, R_M)
    assert how == "mixed"
    assert set(chosen) == {(-3010.0, 0.0), (10.0, 0.0), (3000.0, 0.0)}
    assert value == pytest.approx(4000 + 3900 + 500)


def test_a_few_per_cent_of_a_cluster_smeared_beside_it_does_not_replace_a_counted_spot():
    # The estimate's 150 users 1 km beside the big cluster (under 5 % of its 4000) gain more
    # than the 10 counted at the third spot, but not by enough to trust over the count.
    est = _point_masses({(-3000.0, 0.0): 4000.0, (-2000.0, 0.0): 150.0, (0.0, 0.0): 3900.0})
    measured = [((-3000.0, 0.0), 4000), ((0.0, 0.0), 3900), ((3000.0, 0.0), 10)]
    union = _union_on(est, [(-3000.0, 0.0), (0.0, 0.0), (-2000.0, 0.0)])
    chosen, value, how = measured_or_union(union, measured, est, R_M)
    assert how == "measured"
    assert chosen == ((-3000.0, 0.0), (0.0, 0.0), (3000.0, 0.0))
    assert value == 7910


def test_the_whole_union_choice_replaces_the_measured_spots_only_by_the_margin():
    # Two overlapping counted spots on one elongated cluster, a second cluster unvisited: one
    # union disk takes the first cluster, the other the second. Swapping one spot at a time
    # cannot get there (each swap alone gains little); the whole choice promises 12 % more.
    masses = {(-3200.0, 0.0): 2000.0, (-2800.0, 0.0): 2000.0, (3000.0, 0.0): 500.0}
    est = _point_masses(masses)
    measured = [((-3600.0, 0.0), 2000), ((-2400.0, 0.0), 2000)]
    union = _union_on(est, [(-3000.0, 0.0), (3000.0, 0.0)])
    chosen, value, how = measured_or_union(union, measured, est, R_M)
    assert how == "union"
    assert chosen == ((-3000.0, 0.0), (3000.0, 0.0))
    assert value == pytest.approx(4500.0)
    *_, how = measured_or_union(union, measured, est, R_M, margin=0.2)
    assert how == "measured"


def test_sampled_spots_are_counts_of_disjoint_disks_the_largest_first():
    users, a, b = _field()
    samples = np.concatenate([_lanes(), _transits((-1000.0, 1500.0))])
    counts = _counts(users, samples)
    spots = disjoint_sampled_spots(samples, counts, 3, R_M)
    positions = np.array([p for p, _ in spots])
    assert spots[0][1] == counts.max()
    assert all(math.dist(p, q) > 2 * R_M for k, p in enumerate(positions)
               for q in positions[k + 1:])
    # disjoint disks: their counts add up to the users they serve together
    assert sum(u for _, u in spots) == served_users(users, positions, R_M)
    assert math.dist(positions[0], a) <= 300.0 and math.dist(positions[1], b) < 500.0
    assert disjoint_sampled_spots(samples, np.zeros(len(samples)), 3, R_M) == ()


def test_at_the_sweep_end_the_counted_samples_beat_spots_reported_on_one_cluster_twice():
    # The arcs reported the big cluster twice, 600 m apart; the lanes counted the second
    # cluster. On the estimate the sampled spots serve both clusters.
    est = _point_masses({(-3000.0, 0.0): 4000.0, (3000.0, 0.0): 3000.0})
    reported = [((-3300.0, 0.0), 4000), ((-2700.0, 0.0), 4000)]
    sampled = [((-3000.0, 0.0), 4000), ((3000.0, 0.0), 3000)]
    union = _union_on(est, [(-3000.0, 0.0)])  # a union choice of one spot, promising less
    chosen, value, _ = counted_or_union(union, reported, sampled, est, R_M)
    assert set(chosen) == {(-3000.0, 0.0), (3000.0, 0.0)}
    assert value == 7000
    # as good on the estimate: the reported spots stay (the paper's)
    chosen, _, _ = counted_or_union(union, sampled[::-1], sampled, est, R_M)
    assert chosen == ((3000.0, 0.0), (-3000.0, 0.0))


@pytest.mark.parametrize("seed", range(4))
def test_sampled_spots_from_the_largest_counts_first_are_the_greedy_choice_over_all(seed):
    rng = np.random.default_rng(seed)
    samples = rng.uniform(-6000.0, 6000.0, size=(9000, 2))
    # many ties and a few large counts, so the shortcut meets both its cases
    counts = rng.poisson(2.0 if seed % 2 else 40.0, size=len(samples))
    if seed == 3:  # the 5000 largest counts within 400 m: the first candidates give one spot
        samples = np.concatenate([samples, _disk(rng, (0.0, 0.0), 400.0, 5000)])
        counts = np.concatenate([counts, 100 + rng.poisson(5.0, size=5000)])
    n = 3 + seed * 4
    order = np.argsort(-counts, kind="stable")
    expected: list[tuple[tuple[float, float], int]] = []
    for j in order:
        if len(expected) == n or counts[j] == 0:
            break
        if all(math.dist(samples[j], p) > 2 * R_M for p, _ in expected):
            expected.append(((float(samples[j, 0]), float(samples[j, 1])), int(counts[j])))
    assert disjoint_sampled_spots(samples, counts, n, R_M) == tuple(expected)
