"""The deployment found so far: the union-coverage choice on the samples taken until now."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree
from shapely.geometry import box

from mission.coverage import fit_density
from mission.deployment import served_users
from mission.deployment_so_far import DeploymentSoFar

pytestmark = pytest.mark.unit

R_M = 500.0
AREA = box(-3000.0, -1000.0, 3000.0, 1000.0)
THRESHOLD = 10.0


def _users(seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """One 4000-user cluster of radius 250 m at (-1000, 200), 40 background users."""
    rng = np.random.default_rng(seed)
    centre = np.array([-1000.0, 200.0])
    r = 250.0 * np.sqrt(rng.uniform(size=4000))
    a = rng.uniform(0.0, 2 * math.pi, size=4000)
    bg = np.c_[rng.uniform(-3000, 3000, 40), rng.uniform(-1000, 1000, 40)]
    return np.concatenate([centre + np.c_[r * np.cos(a), r * np.sin(a)], bg]), centre


def _lane(y_m: float, x0_m: float = -3000.0, x1_m: float = 3000.0) -> np.ndarray:
    step = 5.0 if x1_m >= x0_m else -5.0
    x = np.arange(x0_m, x1_m + step / 2, step)
    return np.c_[x, np.full_like(x, y_m)]


def _counts(users: np.ndarray, points: np.ndarray) -> np.ndarray:
    return np.asarray(cKDTree(users).query_ball_point(points, R_M, return_length=True))


def _so_far() -> DeploymentSoFar:
    return DeploymentSoFar(drones=1, radius_m=R_M, area=AREA, threshold_users=THRESHOLD)


def test_a_cluster_two_lanes_passed_is_in_the_deployment_before_any_spot_is_reported():
    # Lanes 2 R_d apart, the cluster 300 m from one and 700 m from the other: neither lane
    # ever sees it whole, the fit places it from both (an arc would then place it exactly).
    users, _ = _users()
    so_far = _so_far()
    assert so_far.current(0.0, ()) == ()
    for k, lane in enumerate((_lane(-500.0), _lane(500.0, 3000.0, -3000.0))):
        so_far.add(0, lane, _counts(users, lane))
        chosen = so_far.current(600.0 * (k + 1), ())
    assert len(chosen) == 1
    assert served_users(users, np.array(chosen), R_M) >= 0.95 * 4000


def test_background_alone_triggers_no_refit():
    users, _ = _users()
    so_far = _so_far()
    lane = _lane(-900.0, -3000.0, 3000.0)  # 1100 m from the cluster: background only
    counts = _counts(users, lane)
    assert counts.max() <= THRESHOLD
    so_far.add(0, lane, counts)
    assert so_far.current(1000.0, ()) == ()
    assert so_far.refits == 0


def test_a_refit_waits_until_the_drone_has_left_the_users_or_the_period_has_passed():
    users, _ = _users()
    so_far = _so_far()
    lane = _lane(-500.0)
    counts = _counts(users, lane)
    inside = np.nonzero(counts > THRESHOLD)[0]
    mid = int(inside[len(inside) // 2])  # halfway over the cluster
    so_far.add(0, lane[: mid + 1], counts[: mid + 1])
    so_far.current(10.0, ())
    assert so_far.refits == 0  # still over the users, and the period has not passed
    so_far.current(10.0 + so_far.refit_period_s, ())
    assert so_far.refits == 1
    so_far.add(0, lane[mid + 1:], counts[mid + 1:])  # leaves the users
    so_far.current(20.0 + so_far.refit_period_s, ())
    assert so_far.refits == 2


def test_a_new_reported_spot_is_taken_at_once_and_counted_as_measured():
    users, centre = _users()
    so_far = _so_far()
    spot = ((float(centre[0]), float(centre[1])), int(_counts(users, centre[None, :])[0]))
    assert so_far.current(5.0, [spot]) == (spot[0],)


def test_warm_refits_explain_the_samples_as_well_as_one_fit_of_every_sample():
    users, _ = _users()
    lanes = [_lane(-500.0), _lane(500.0, 3000.0, -3000.0)]
    so_far = _so_far()
    for k, lane in enumerate(lanes):
        so_far.add(0, lane, _counts(users, lane))
        so_far.current(600.0 * (k + 1), ())
    pts = np.concatenate(lanes)
    cold = fit_density(pts, _counts(users, pts), R_M, support=AREA,
                       cell_m=so_far.estimate.cell_m)
    # Lanes alone leave the fit's users ill-determined (totals differ by ~6 %), not the
    # counts they predict.
    assert so_far.estimate.rms_residual <= 1.25 * cold.rms_residual + 0.5
