"""Final deployment: rank the spots found, pick the top n, assign drones (seed section 3.2 end),
and the full-knowledge reference placement ("oracle") the campaign compares against.

Frame: local metres, x east and y north. A user is served by a drone when its horizontal distance
to the drone is at most R_d (``radius_m``).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.optimize import linear_sum_assignment
from scipy.signal import fftconvolve
from scipy.spatial import cKDTree

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

UNASSIGNED = -1
""":func:`assign_drones` value for a drone left without a target."""


@dataclass(frozen=True, kw_only=True)
class Spot:
    """A best spot found on a search arc: where, how many users n_d, by which drone, when."""

    position_m: tuple[float, float]
    users: int
    drone: int
    t_s: float


def rank_spots(spots: Sequence[Spot]) -> list[Spot]:
    """Spots by users served, most first; ties to the earlier find, then the lower drone index."""
    return sorted(spots, key=lambda s: (-s.users, s.t_s, s.drone))


def choose_deployment(spots: Sequence[Spot], n: int, *, min_separation_m: float) -> list[Spot]:
    """The top ``n`` spots by users, skipping any spot within ``min_separation_m`` of a better
    one already chosen (the same cluster reported twice, e.g. by two neighbours).
    """
    chosen: list[Spot] = []
    for spot in rank_spots(spots):
        if len(chosen) >= n:
            break
        if all(
            math.dist(spot.position_m, c.position_m) >= min_separation_m for c in chosen
        ):
            chosen.append(spot)
    return chosen


def assign_drones(
    drone_positions_m: npt.ArrayLike, targets_m: npt.ArrayLike
) -> list[int]:
    """Target index for each drone, minimising the total straight-line travel.

    Returns one entry per drone; with fewer targets than drones the drones left over get
    :data:`UNASSIGNED` (-1). With more targets than drones some targets stay empty.
    """
    drones = np.asarray(drone_positions_m, dtype=float).reshape(-1, 2)
    targets = np.asarray(targets_m, dtype=float).reshape(-1, 2)
    out = [UNASSIGNED] * len(drones)
    if len(drones) == 0 or len(targets) == 0:
        return out
    cost = np.linalg.norm(drones[:, None, :] - targets[None, :, :], axis=-1)
    rows, cols = linear_sum_assignment(cost)
    for r, c in zip(rows, cols, strict=True):
        out[int(r)] = int(c)
    return out


def _covered_mask(users: FloatArray, positions: FloatArray, radius_m: float) -> npt.NDArray:
    if len(users) == 0 or len(positions) == 0:
        return np.zeros(len(users), dtype=bool)
    tree = cKDTree(positions)
    # A hair beyond R so that users exactly on the edge count (distance <= R).
    bound = radius_m * (1 + 1e-12) + 1e-9
    dist, _ = tree.query(users, k=1, distance_upper_bound=bound)
    return dist <= radius_m


def served_users(users_m: npt.ArrayLike, positions_m: npt.ArrayLike, radius_m: float) -> int:
    """Users within ``radius_m`` (inclusive) of at least one position, each counted once."""
    users = np.asarray(users_m, dtype=float).reshape(-1, 2)
    positions = np.asarray(positions_m, dtype=float).reshape(-1, 2)
    return int(np.count_nonzero(_covered_mask(users, positions, radius_m)))


def _disk_kernel(radius_cells: float) -> FloatArray:
    k = math.ceil(radius_cells)
    ii, jj = np.mgrid[-k : k + 1, -k : k + 1]
    return (ii * ii + jj * jj <= radius_cells * radius_cells).astype(float)


def _count_at(tree: cKDTree, point: FloatArray, radius_m: float) -> int:
    return int(tree.query_ball_point(point, radius_m, return_length=True))


def _refine(
    tree: cKDTree, start: FloatArray, radius_m: float, step_m: float, min_step_m: float
) -> tuple[FloatArray, int]:
    """Pattern (compass) search for the centre covering most of the users in ``tree``."""
    best = start.copy()
    best_n = _count_at(tree, best, radius_m)
    dirs = np.array([[1, 0], [-1, 0], [0, 1], [0, -1], [1, 1], [1, -1], [-1, 1], [-1, -1]])
    step = step_m
    while step >= min_step_m:
        improved = False
        for d in dirs:
            cand = best + step * d
            n = _count_at(tree, cand, radius_m)
            if n > best_n:
                best, best_n, improved = cand, n, True
        if not improved:
            step /= 2
    return best, best_n


def best_placement(
    users_m: npt.ArrayLike, n: int, radius_m: float, *, cell_m: float | None = None
) -> FloatArray:
    """Full-knowledge reference: up to ``n`` disk centres (k, 2) that serve the most users.

    Greedy maximum coverage with marginal gains: user counts of every candidate centre on a grid
    of ``cell_m`` (default R/20) come from one FFT convolution of the user histogram with a disk;
    the best candidate is refined exactly (pattern search on a k-d tree of the users not yet
    served), its users are removed, and the next disk is placed. A final pass re-optimises each
    disk against the users the others leave. Stops early when a disk would add no user, so
    k <= n. The seed's eq. 7 clusters (diameter <= R_d) are each served whole.
    """
    users = np.asarray(users_m, dtype=float).reshape(-1, 2)
    if n < 1 or len(users) == 0:
        return np.zeros((0, 2))
    if not radius_m > 0:
        raise ValueError(f"radius_m must be > 0, got {radius_m}")
    cell = radius_m / 20 if cell_m is None else cell_m
    lo = users.min(axis=0) - radius_m
    hi = users.max(axis=0) + radius_m
    shape = np.maximum(np.ceil((hi - lo) / cell).astype(int), 1)
    kernel = _disk_kernel(radius_m / cell)

    remaining = np.ones(len(users), dtype=bool)
    centres: list[FloatArray] = []
    for _ in range(n):
        left = users[remaining]
        if len(left) == 0:
            break
        hist, _, _ = np.histogram2d(
            left[:, 0], left[:, 1], bins=shape, range=[[lo[0], lo[0] + shape[0] * cell],
                                                        [lo[1], lo[1] + shape[1] * cell]]
        )
        counts = fftconvolve(hist, kernel, mode="same")
        i, j = np.unravel_index(int(np.argmax(counts)), counts.shape)
        start = lo + (np.array([i, j]) + 0.5) * cell
        tree = cKDTree(left)
        centre, gain = _refine(tree, start, radius_m, step_m=cell, min_step_m=cell / 64)
        if gain == 0:
            break
        centres.append(centre)
        remaining &= ~_covered_mask(users, centre[None, :], radius_m)

    # Local refinement: move each disk to its best spot given the others (never worse).
    for k in range(len(centres)):
        others = np.array([c for m, c in enumerate(centres) if m != k]).reshape(-1, 2)
        free = users[~_covered_mask(users, others, radius_m)]
        if len(free) == 0:
            continue
        centres[k], _ = _refine(
            cKDTree(free), centres[k], radius_m, step_m=cell, min_step_m=cell / 64
        )
    out = np.array(centres).reshape(-1, 2)
    logger.debug("oracle: %d disks serve %d users", len(out), served_users(users, out, radius_m))
    return out
