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
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

MAX_GRID_CELLS = 1024
"""Largest oracle grid side; wider user spreads get coarser cells (the refinement is exact)."""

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
    # scipy costs ~0.4 s to import: only where it is used
    from scipy.optimize import linear_sum_assignment

    cost = np.linalg.norm(drones[:, None, :] - targets[None, :, :], axis=-1)
    rows, cols = linear_sum_assignment(cost)
    for r, c in zip(rows, cols, strict=True):
        out[int(r)] = int(c)
    return out


def _covered_mask(users: FloatArray, positions: FloatArray, radius_m: float) -> npt.NDArray:
    if len(users) == 0 or len(positions) == 0:
        return np.zeros(len(users), dtype=bool)
    if len(positions) <= 8:  # a handful of disks: direct distances beat building a tree
        r2 = radius_m * radius_m
        out = np.zeros(len(users), dtype=bool)
        for p in positions:
            dx = users[:, 0] - p[0]
            dy = users[:, 1] - p[1]
            out |= dx * dx + dy * dy <= r2
        return out
    from scipy.spatial import cKDTree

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


class _CountGrid:
    """Users within R of every cell centre of a fixed grid: histogram (*) disk, by FFT."""

    def __init__(self, lo: FloatArray, hi: FloatArray, cell_m: float, radius_m: float) -> None:
        self.lo = lo
        self.cell_m = cell_m
        self.shape = (
            max(math.ceil((hi[0] - lo[0]) / cell_m), 1),
            max(math.ceil((hi[1] - lo[1]) / cell_m), 1),
        )
        self.range = [
            [lo[0], lo[0] + self.shape[0] * cell_m],
            [lo[1], lo[1] + self.shape[1] * cell_m],
        ]
        rc = radius_m / cell_m
        self.k = math.ceil(rc)
        ii, jj = np.mgrid[-self.k : self.k + 1, -self.k : self.k + 1]
        kernel = (ii * ii + jj * jj <= rc * rc).astype(float)
        from scipy import fft as sp_fft

        self.fft_shape = tuple(
            sp_fft.next_fast_len(s + 2 * self.k, real=True) for s in self.shape
        )
        self.kernel_fft = sp_fft.rfft2(kernel, s=self.fft_shape)

    def best_cell_centre(self, points: FloatArray) -> FloatArray:
        from scipy import fft as sp_fft

        hist, _, _ = np.histogram2d(points[:, 0], points[:, 1], bins=self.shape, range=self.range)
        full = sp_fft.irfft2(sp_fft.rfft2(hist, s=self.fft_shape) * self.kernel_fft,
                             s=self.fft_shape)
        counts = full[self.k : self.k + self.shape[0], self.k : self.k + self.shape[1]]
        i, j = np.unravel_index(int(np.argmax(counts)), counts.shape)
        return self.lo + (np.array([i, j]) + 0.5) * self.cell_m


def _count_at(tree: cKDTree, point: FloatArray, radius_m: float) -> int:
    return int(tree.query_ball_point(point, radius_m, return_length=True))


def _refine(
    tree: cKDTree, start: FloatArray, radius_m: float, step_m: float, min_step_m: float
) -> tuple[FloatArray, int]:
    """Pattern (compass) search for the centre covering most of the users in ``tree``."""
    best = np.array(start, dtype=float)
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


EXACT_MAX_USERS = 300
"""Up to this many free users the disk is placed exactly (every two-user boundary circle)."""
EXACT_MAX_PAIRS = 20_000
EXACT_NEAR_USERS = 80
"""Sparse neighbourhoods (up to this many users within 2R) are searched exactly near the disk."""


def _pair_centres(points: FloatArray, pairs: npt.NDArray, radius_m: float) -> FloatArray:
    """Centres of the radius-R circles through each pair of points (both sides), plus the
    points themselves: a disk serving a maximal set can be moved until two users, or one,
    sit on its edge, so the best disk is among these. Built with a radius a hair under R so
    both users count as inside."""
    r = radius_m * (1 - 1e-9)
    p, q = points[pairs[:, 0]], points[pairs[:, 1]]
    d = q - p
    half = np.linalg.norm(d, axis=1) / 2
    ok = (half > 0) & (half < r)
    p, d, half = p[ok], d[ok], half[ok]
    mid = p + d / 2
    h = np.sqrt(r * r - half * half)
    nrm = np.stack([-d[:, 1], d[:, 0]], axis=1) / (2 * half)[:, None]
    return np.concatenate([points, mid + h[:, None] * nrm, mid - h[:, None] * nrm])


def _best_of(
    tree: cKDTree, cands: FloatArray, radius_m: float, best: tuple[FloatArray, int]
) -> tuple[FloatArray, int]:
    if len(cands) == 0:
        return best
    counts = np.asarray(tree.query_ball_point(cands, radius_m, return_length=True))
    i = int(np.argmax(counts))
    return (cands[i].copy(), int(counts[i])) if counts[i] > best[1] else best


def _place_one(
    grid: _CountGrid, free: FloatArray, radius_m: float, start: FloatArray | None = None
) -> tuple[FloatArray, int]:
    """Best disk for the ``free`` users: the better of refining ``start`` (if given) and
    refining the grid's best cell; exact among boundary circles when the users are sparse."""
    from scipy.spatial import cKDTree

    tree = cKDTree(free)
    step, min_step = grid.cell_m, grid.cell_m / 64
    best = _refine(tree, grid.best_cell_centre(free), radius_m, step, min_step)
    if start is not None:
        kept = _refine(tree, start, radius_m, step, min_step)
        if kept[1] >= best[1]:
            best = kept
    if len(free) <= EXACT_MAX_USERS:
        pairs = tree.query_pairs(2 * radius_m, output_type="ndarray")
        if len(pairs) <= EXACT_MAX_PAIRS:
            return _best_of(tree, _pair_centres(free, pairs, radius_m), radius_m, best)
    near_idx = tree.query_ball_point(best[0], 2 * radius_m)
    if 1 < len(near_idx) <= EXACT_NEAR_USERS:
        near = free[near_idx]
        i, j = np.triu_indices(len(near), k=1)
        pairs = np.stack([i, j], axis=1)
        best = _best_of(tree, _pair_centres(near, pairs, radius_m), radius_m, best)
    return best


def best_placement(
    users_m: npt.ArrayLike,
    n: int,
    radius_m: float,
    *,
    cell_m: float | None = None,
    rounds: int = 3,
) -> FloatArray:
    """Full-knowledge reference: up to ``n`` disk centres (k, 2) that serve the most users.

    Greedy maximum coverage with marginal gains: the user count at every centre of a grid of
    ``cell_m`` (default R/10, coarser if the users span more than :data:`MAX_GRID_CELLS` cells)
    comes from one FFT convolution of the histogram of the users not yet served with a disk;
    the best cell is refined exactly (pattern search on a k-d tree of those users) and its users
    are removed before the next disk is placed. Then up to ``rounds`` passes of local search:
    each disk in turn is re-placed against the users the others leave (refined where it is, or
    moved to the best free cell, whichever serves more), until a pass gains nothing. Where the
    free users are few (:data:`EXACT_MAX_USERS`) or sparse around the disk
    (:data:`EXACT_NEAR_USERS` within 2R), each placement is exact: the best of the circles of
    radius R through two users. Stops early
    when a disk would add no user, so k <= n. Disjoint clusters that each fit in a disk (seed
    eq. 7) are each served whole when n >= their number.
    """
    users = np.asarray(users_m, dtype=float).reshape(-1, 2)
    if n < 1 or len(users) == 0:
        return np.zeros((0, 2))
    if not radius_m > 0:
        raise ValueError(f"radius_m must be > 0, got {radius_m}")
    lo = users.min(axis=0) - radius_m
    hi = users.max(axis=0) + radius_m
    cell = radius_m / 10 if cell_m is None else cell_m
    cell = max(cell, float((hi - lo).max()) / MAX_GRID_CELLS)
    grid = _CountGrid(lo, hi, cell, radius_m)

    remaining = np.ones(len(users), dtype=bool)
    centres: list[FloatArray] = []
    for _ in range(n):
        if not remaining.any():
            break
        centre, gain = _place_one(grid, users[remaining], radius_m)
        if gain == 0:
            break
        centres.append(centre)
        remaining &= ~_covered_mask(users, centre[None, :], radius_m)

    total = served_users(users, np.array(centres).reshape(-1, 2), radius_m)
    for _ in range(rounds if len(centres) > 1 else 0):
        before = total
        for k in range(len(centres)):
            others = np.array([c for m, c in enumerate(centres) if m != k]).reshape(-1, 2)
            free = users[~_covered_mask(users, others, radius_m)]
            centres[k], _ = _place_one(grid, free, radius_m, start=centres[k])
        total = served_users(users, np.array(centres), radius_m)
        if total <= before:
            break
    out = np.array(centres).reshape(-1, 2)
    logger.debug("oracle: %d disks serve %d users", len(out), total)
    return out
