"""Deployment by union coverage: the user density fitted to every sample the fleet took, then the
n spots that serve the most users *together* on that estimate.

The paper ranks the best spot of each search arc by its own count (seed section 3.2 end); two
overlapping disks over one cluster then count the same users twice. Here:

1. :func:`fit_density` estimates the users on a grid of cells from every user-count sample
   (position, users within R_d there: along every lane, every search arc, every transit). Each
   cell's users sit at its centre; the count a sample predicts is the estimate's users within R_d
   of the cell centres around it, interpolated bilinearly to where it was taken. The fit is a
   non-negative least-squares problem, solved by accelerated projected gradient (FISTA with
   adaptive restart) whose operator is one FFT convolution with the disk and the normal
   equations of the 4-entry interpolation per sample (:class:`NormalEquations`, accumulated
   sample by sample on the grid), so its cost hardly depends on the number of samples.
2. :func:`choose_union_deployment` places up to n disks on the estimate by greedy maximum
   coverage (each disk where it adds the most users not yet served: the (1 - 1/e) guarantee of
   greedy max-coverage), then local search (each disk in turn re-placed against the users the
   others leave) and a sub-cell refinement; candidates are every cell centre in the operating
   area, so a spot may be where no drone hovered. Its estimated served count is the estimate's
   users within R_d of at least one spot, each counted once.

Frame: local metres, x east and y north. Pure: no I/O.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, TypeVar

import numpy as np
import numpy.typing as npt
import shapely
from shapely.geometry.base import BaseGeometry

if TYPE_CHECKING:
    from scipy import sparse

FloatArray = npt.NDArray[np.float64]
_Scalar = TypeVar("_Scalar", bound=np.generic)
Vec = tuple[float, float]

CELLS_PER_RADIUS = 8
"""Grid cell = R_d / this (at least the sample spacing): 62.5 m for Table 2's R_d = 500 m."""
MAX_GRID_SIDE = 320
"""Largest grid side in cells; wider areas get coarser cells."""
FIT_MAX_ITERATIONS = 400
FIT_TOLERANCE = 1e-4
"""The fit stops once an iteration changes the residual norm by less than this share."""
MIN_GAIN_USERS = 0.5
"""A spot that would add fewer estimated users than this is not placed."""


@dataclass(frozen=True, kw_only=True, eq=False)
class DensityEstimate:
    """Estimated users per grid cell, each cell's users at its centre.

    ``users[i, j]`` sits at ``origin_m + cell_m * (i, j)``. ``rms_residual`` is the fitted
    model's root-mean-square count error over the samples it was fitted to.
    """

    origin_m: Vec
    cell_m: float
    radius_m: float
    users: FloatArray
    samples: int
    iterations: int
    rms_residual: float
    # each position's disk of cells (:func:`_disk`): a deployment's spots are valued many times
    _disks: dict[Vec, tuple[slice, slice, npt.NDArray[np.bool_]] | None] = field(
        default_factory=dict, init=False, repr=False)

    @property
    def total(self) -> float:
        return float(self.users.sum())

    def cell_centres_m(self) -> FloatArray:
        """(nx, ny, 2) centre of every cell."""
        nx, ny = self.users.shape
        ii, jj = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
        return np.stack([self.origin_m[0] + ii * self.cell_m,
                         self.origin_m[1] + jj * self.cell_m], axis=-1)

    def predicted_counts(self, points_m: npt.ArrayLike) -> FloatArray:
        """The count the fitted model predicts at each point (what the fit matched)."""
        pts = np.asarray(points_m, dtype=float).reshape(-1, 2)
        grid = _Grid(self.origin_m, self.users.shape, self.cell_m, self.radius_m)
        interp = grid.interpolation(pts)
        return np.asarray(interp @ grid.convolve(self.users).ravel())

    def served(self, positions_m: npt.ArrayLike) -> float:
        """Estimated users within R_d of at least one position, each counted once."""
        pos = np.asarray(positions_m, dtype=float).reshape(-1, 2)
        if len(pos) == 0:
            return 0.0
        return float(self.users[_covered_cells(self, pos)].sum())


@dataclass(frozen=True, kw_only=True)
class UnionDeployment:
    """Up to n spots, their estimated users served together and each spot's share of them."""

    positions_m: tuple[Vec, ...]
    estimated_served: float
    gains: tuple[float, ...]  # users each spot serves that no earlier spot serves


class _Grid:
    """Cell geometry, the disk kernel and the bilinear interpolation of one grid."""

    def __init__(self, origin_m: Vec, shape: tuple[int, int], cell_m: float,
                 radius_m: float) -> None:
        self.origin = np.asarray(origin_m, dtype=float)
        self.shape = shape
        self.cell_m = cell_m
        rc = radius_m / cell_m
        self.k = math.floor(rc + 1e-9)
        ii, jj = np.mgrid[-self.k: self.k + 1, -self.k: self.k + 1]
        self.kernel = (ii * ii + jj * jj <= rc * rc + 1e-9).astype(float)
        from scipy import fft as sp_fft  # scipy costs ~0.4 s to import: only where used

        self.fft_shape = tuple(sp_fft.next_fast_len(s + 2 * self.k, real=True) for s in shape)
        self.kernel_fft = sp_fft.rfft2(self.kernel.astype(np.float32), s=self.fft_shape)

    def convolve(self, w: FloatArray) -> FloatArray:
        """Users within R_d of every cell centre (the disk is symmetric: its own adjoint).

        In single precision (twice as fast; errors ~1e-6 of the largest count)."""
        from scipy import fft as sp_fft

        nx, ny = self.shape
        full = sp_fft.irfft2(sp_fft.rfft2(w.astype(np.float32), s=self.fft_shape)
                             * self.kernel_fft, s=self.fft_shape)
        return np.asarray(full[self.k: self.k + nx, self.k: self.k + ny], dtype=float)

    def corner_weights(self, points: FloatArray) -> tuple[npt.NDArray[np.int64], FloatArray]:
        """(samples, 4) flat indices of the four cell centres around each point, ascending,
        and their bilinear weights (the rows of :meth:`interpolation`)."""
        nx, ny = self.shape
        u = (points - self.origin) / self.cell_m
        i0 = np.clip(np.floor(u[:, 0]).astype(np.int64), 0, nx - 2)
        j0 = np.clip(np.floor(u[:, 1]).astype(np.int64), 0, ny - 2)
        tx = np.clip(u[:, 0] - i0, 0.0, 1.0)
        ty = np.clip(u[:, 1] - j0, 0.0, 1.0)
        cols = np.stack([i0 * ny + j0, i0 * ny + j0 + 1, (i0 + 1) * ny + j0,
                         (i0 + 1) * ny + j0 + 1], axis=1)
        weights = np.stack([(1 - tx) * (1 - ty), (1 - tx) * ty, tx * (1 - ty), tx * ty], axis=1)
        return cols, weights

    def interpolation(self, points: FloatArray) -> sparse.csr_matrix:
        """(samples, cells) bilinear weights of the four cell centres around each point."""
        from scipy import sparse

        cols, weights = self.corner_weights(points)
        rows = np.repeat(np.arange(len(points)), 4)
        return sparse.csr_matrix((weights.ravel(), (rows, cols.ravel())),
                                 shape=(len(points), self.shape[0] * self.shape[1]))


def grid_cell_m(radius_m: float, sample_spacing_m: float, extent_m: float) -> float:
    """The fit's cell: R_d / :data:`CELLS_PER_RADIUS`, no finer than the sample spacing (finer
    cells than the samples resolve buy nothing) but never coarser than R_d / 4 for sparse
    samples (a few reported spots), and coarser when the area would need more than
    :data:`MAX_GRID_SIDE` cells a side."""
    return max(min(max(radius_m / CELLS_PER_RADIUS, sample_spacing_m), radius_m / 4),
               extent_m / MAX_GRID_SIDE)


def _sample_spacing(points: FloatArray) -> float:
    """Median distance from a sample to its nearest other sample (on up to 2000 of them)."""
    if len(points) < 2:
        return 0.0
    from scipy.spatial import cKDTree

    probe = points[:: max(1, len(points) // 2000)]
    dist, _ = cKDTree(points).query(probe, k=2)
    d = dist[:, 1]
    d = d[d > 0]
    return float(np.median(d)) if len(d) else 0.0


def fit_density(
    positions_m: npt.ArrayLike,
    counts: npt.ArrayLike,
    radius_m: float,
    *,
    support: BaseGeometry | None = None,
    cell_m: float | None = None,
    grid: DensityEstimate | None = None,
    max_iterations: int = FIT_MAX_ITERATIONS,
    tolerance: float = FIT_TOLERANCE,
) -> DensityEstimate:
    """Non-negative users per cell that best reproduce every sample's count (least squares).

    ``positions_m`` (M, 2) where each sample was taken (their spacing sets the finest cell);
    ``counts`` (M,) the users within ``radius_m`` of each. ``support``: where users can be
    (the operating area); cells whose centre is farther than half a cell diagonal from it, or
    farther than R_d from every sample (nothing measured them), hold no users. ``cell_m``
    overrides :func:`grid_cell_m`. ``grid``: an earlier estimate whose grid (origin, shape,
    cell) is kept and whose users start the iteration (a refit after more samples came in,
    :class:`mission.deployment_so_far.DeploymentSoFar`); its radius must be ``radius_m``.
    """
    pts = np.asarray(positions_m, dtype=float).reshape(-1, 2)
    c = np.asarray(counts, dtype=float).reshape(-1)
    if len(pts) != len(c):
        raise ValueError(f"{len(pts)} positions but {len(c)} counts")
    if not radius_m > 0:
        raise ValueError(f"radius_m must be > 0, got {radius_m}")
    if len(pts) == 0:
        return DensityEstimate(origin_m=(0.0, 0.0), cell_m=radius_m, radius_m=radius_m,
                               users=np.zeros((2, 2)), samples=0, iterations=0,
                               rms_residual=0.0)
    if grid is not None:
        if grid.radius_m != radius_m:
            raise ValueError(f"the grid's radius is {grid.radius_m}, not {radius_m}")
        origin, cell = grid.origin_m, grid.cell_m
        shape = (int(grid.users.shape[0]), int(grid.users.shape[1]))
    else:
        origin, shape, cell = _grid_over(pts, radius_m, support, cell_m)
    equations = NormalEquations(origin, shape, cell, radius_m, support=support)
    equations.add(pts, c)
    start = None if grid is None else grid.users
    return solve_density(equations, start=start,
                         power_steps=POWER_STEPS if grid is None else REFIT_POWER_STEPS,
                         max_iterations=max_iterations, tolerance=tolerance)


POWER_STEPS = 30
"""Power iterations for the fit operator's largest eigenvalue (the FISTA step)."""
REFIT_POWER_STEPS = 10
"""A refit's operator differs from its grid's last one by a few samples: fewer power steps."""

# Where each of a sample's four interpolation cells sits relative to each other one, as an
# index into the 3 x 3 neighbourhood a gram row holds: (di + 1) * 3 + (dj + 1). The cells are
# in ascending flat index, (i0, j0), (i0, j0 + 1), (i0 + 1, j0), (i0 + 1, j0 + 1), as are the
# neighbourhood's offsets, so a row's entries come out in ascending column.
_CORNERS = ((0, 0), (0, 1), (1, 0), (1, 1))
_PAIR_OFFSET = np.array([[(qi - pi + 1) * 3 + (qj - pj + 1) for qi, qj in _CORNERS]
                         for pi, pj in _CORNERS], dtype=np.int64)


class NormalEquations:
    """The fit's least-squares normal equations on one fixed grid, accumulated as samples come in.

    With S the (samples, cells) bilinear interpolation (:meth:`_Grid.interpolation`), it holds
    S^T S (each cell's weights against its 3 x 3 neighbours), S^T counts and which cells some
    sample weighs, so a refit costs the same however many samples came before
    (:class:`mission.deployment_so_far.DeploymentSoFar`). Every sum is accumulated sample by
    sample in arrival order, the order scipy's sparse products sum in: the equations are the
    same, to the bit, as building S from every sample at once. The samples' weights are kept
    for the fitted model's residual. ``support``: as :func:`fit_density`'s.
    """

    def __init__(self, origin_m: Vec, shape: tuple[int, int], cell_m: float, radius_m: float,
                 *, support: BaseGeometry | None = None) -> None:
        self.origin_m = origin_m
        self.shape = shape
        self.cell_m = cell_m
        self.radius_m = radius_m
        self.grid = _Grid(origin_m, shape, cell_m, radius_m)
        cells = shape[0] * shape[1]
        self._gram = np.zeros((cells, 9))
        self._rhs = np.zeros(cells)
        self._touched = np.zeros(cells, dtype=bool)
        # Cells whose centre is within half a cell diagonal of the support: fixed with the grid.
        self.inside: npt.NDArray[np.bool_] | None = None
        if support is not None and not support.is_empty:
            centres = _centres(origin_m, shape, cell_m)
            near = support.buffer(cell_m * math.sqrt(0.5))
            self.inside = shapely.contains_xy(near, centres[..., 0], centres[..., 1])
        self.samples = 0
        self._cols: npt.NDArray[np.int64] = np.zeros((0, 4), dtype=np.int64)
        self._weights: FloatArray = np.zeros((0, 4))
        self._positions: FloatArray = np.zeros((0, 2))
        self._counts: FloatArray = np.zeros(0)

    def add(self, positions_m: npt.ArrayLike, counts: npt.ArrayLike) -> None:
        """(M, 2) positions, the users counted at each."""
        pts = np.asarray(positions_m, dtype=float).reshape(-1, 2)
        c = np.asarray(counts, dtype=float).reshape(-1)
        if len(pts) != len(c):
            raise ValueError(f"{len(pts)} positions but {len(c)} counts")
        if len(pts) == 0:
            return
        cols, weights = self.grid.corner_weights(pts)
        # np.add.at adds in index order, one sample after another (as the sparse products).
        np.add.at(self._rhs, cols.ravel(), (weights * c[:, None]).ravel())
        np.add.at(self._gram.ravel(), (cols[:, :, None] * 9 + _PAIR_OFFSET).ravel(),
                  (weights[:, :, None] * weights[:, None, :]).ravel())
        self._touched[cols[weights > 0]] = True
        self._cols = _grown(self._cols, cols, self.samples)
        self._weights = _grown(self._weights, weights, self.samples)
        self._positions = _grown(self._positions, pts, self.samples)
        self._counts = _grown(self._counts, c, self.samples)
        self.samples += len(pts)

    @property
    def positions_m(self) -> FloatArray:
        """(samples, 2) where each sample was taken, in arrival order."""
        return self._positions[: self.samples]

    @property
    def counts(self) -> FloatArray:
        """The users each sample counted."""
        return self._counts[: self.samples]

    @property
    def rhs(self) -> FloatArray:
        """S^T counts, per cell."""
        return self._rhs.reshape(self.shape)

    @property
    def touched(self) -> npt.NDArray[np.bool_]:
        """Cells some sample weighs."""
        return self._touched.reshape(self.shape)

    def gram(self) -> sparse.csr_matrix:
        """S^T S as scipy builds it: each row's nonzero entries in ascending column."""
        from scipy import sparse

        nx, ny = self.shape
        cells = nx * ny
        offsets = np.array([di * ny + dj for di in (-1, 0, 1) for dj in (-1, 0, 1)])
        nonzero = self._gram != 0
        cols = (np.arange(cells)[:, None] + offsets)[nonzero]
        indptr = np.concatenate([[0], np.cumsum(nonzero.sum(axis=1))])
        return sparse.csr_matrix((self._gram[nonzero], cols, indptr), shape=(cells, cells))

    def residual(self, model: FloatArray) -> FloatArray:
        """Each sample's predicted count from ``model`` (per cell) minus its count."""
        cols = self._cols[: self.samples]
        weights = self._weights[: self.samples]
        flat = model.ravel()
        predicted = weights[:, 0] * flat[cols[:, 0]]
        for e in range(1, 4):  # corner by corner, as a sparse row sums
            predicted += weights[:, e] * flat[cols[:, e]]
        return predicted - self.counts


def _grown(buffer: npt.NDArray[_Scalar], rows: npt.NDArray[_Scalar],
           used: int) -> npt.NDArray[_Scalar]:
    """``buffer`` with ``rows`` written after its first ``used`` rows, doubled when full."""
    need = used + len(rows)
    if need > len(buffer):
        bigger = np.zeros((max(need, 2 * len(buffer)), *buffer.shape[1:]), dtype=buffer.dtype)
        bigger[:used] = buffer[:used]
        buffer = bigger
    buffer[used: need] = rows
    return buffer


def solve_density(equations: NormalEquations, *, start: FloatArray | None = None,
                  power_steps: int = POWER_STEPS, max_iterations: int = FIT_MAX_ITERATIONS,
                  tolerance: float = FIT_TOLERANCE) -> DensityEstimate:
    """The non-negative users per cell that best reproduce ``equations``' samples (the fit of
    :func:`fit_density`), starting from ``start`` (users per cell; zero when None) and its
    operator's largest eigenvalue estimated in ``power_steps`` power iterations."""
    shape, g = equations.shape, equations.grid
    origin, cell, radius_m = equations.origin_m, equations.cell_m, equations.radius_m
    gram = equations.gram()
    rhs = equations.rhs

    # Cells some sample measured (within R_d of the cell centres it interpolates) and inside
    # the support: the only ones that may hold users.
    mask = g.convolve(equations.touched.astype(float)) > 0.5
    if equations.inside is not None:
        mask &= equations.inside

    def normal(w: FloatArray) -> FloatArray:
        # K^T S^T S K w, with the disk K its own adjoint.
        return g.convolve(np.asarray(gram @ g.convolve(w).ravel()).reshape(shape)) * mask

    krhs = g.convolve(rhs) * mask
    lipschitz = _largest_eigenvalue(normal, mask, power_steps)
    if lipschitz <= 0:
        residual = equations.residual(np.zeros(shape))
        return DensityEstimate(origin_m=origin, cell_m=cell, radius_m=radius_m,
                               users=np.zeros(shape), samples=equations.samples, iterations=0,
                               rms_residual=float(np.sqrt(np.mean(residual * residual))))
    start = np.zeros(shape) if start is None else start * mask
    w, iterations = _projected_fista(normal, krhs, mask, 1.0 / lipschitz, max_iterations,
                                     tolerance, start)
    residual = equations.residual(g.convolve(w))
    rms = float(np.sqrt(np.mean(residual * residual)))
    return DensityEstimate(origin_m=origin, cell_m=cell, radius_m=radius_m, users=w,
                           samples=equations.samples, iterations=iterations, rms_residual=rms)


def _projected_fista(normal: Callable[[FloatArray], FloatArray], krhs: FloatArray,
                     mask: npt.NDArray[np.bool_], step: float, max_iterations: int,
                     tolerance: float, start: FloatArray) -> tuple[FloatArray, int]:
    """min 1/2 w^T N w - krhs^T w over w >= 0 (0 off ``mask``): FISTA with the gradient
    restart of O'Donoghue and Candes (momentum dropped when it points uphill). Stops when an
    iteration moves w by less than ``tolerance`` of its norm. ``start``: the first w."""
    w = start
    y = w
    theta = 1.0
    iterations = 0
    for iterations in range(1, max_iterations + 1):  # noqa: B007 (returned)
        w_new = np.maximum(y - step * (normal(y) - krhs), 0.0) * mask
        delta = w_new - w
        if float(((y - w_new) * delta).sum()) > 0:  # momentum points uphill: restart
            theta = 1.0
            y = w_new
        else:
            theta_new = 0.5 * (1.0 + math.sqrt(1.0 + 4.0 * theta * theta))
            y = w_new + ((theta - 1.0) / theta_new) * delta
            theta = theta_new
        w = w_new
        if _norm(delta) <= tolerance * max(_norm(w), 1e-9):
            break
    return w, iterations


def empty_estimate(support: BaseGeometry, radius_m: float, cell_m: float) -> DensityEstimate:
    """No users yet, on a grid over the whole ``support``: the grid a run's refits keep."""
    x0, y0, x1, y1 = support.bounds
    origin, shape, cell = _grid_over(np.array([[x0, y0], [x1, y1]]), radius_m, support, cell_m)
    return DensityEstimate(origin_m=origin, cell_m=cell, radius_m=radius_m,
                           users=np.zeros(shape), samples=0, iterations=0, rms_residual=0.0)


def _grid_over(pts: FloatArray, radius_m: float, support: BaseGeometry | None,
               cell_m: float | None) -> tuple[Vec, tuple[int, int], float]:
    """Origin, shape and cell of a grid over the samples' reach, clipped to the support's."""
    lo = pts.min(axis=0) - radius_m
    hi = pts.max(axis=0) + radius_m
    if support is not None and not support.is_empty:
        b = support.bounds
        lo = np.maximum(lo, np.array(b[:2]) - radius_m / CELLS_PER_RADIUS)
        hi = np.minimum(hi, np.array(b[2:]) + radius_m / CELLS_PER_RADIUS)
        hi = np.maximum(hi, lo)
    cell = cell_m if cell_m is not None else grid_cell_m(
        radius_m, _sample_spacing(pts), float((hi - lo).max()))
    shape = (max(math.ceil((hi[0] - lo[0]) / cell) + 2, 2),
             max(math.ceil((hi[1] - lo[1]) / cell) + 2, 2))
    return (float(lo[0] - cell / 2), float(lo[1] - cell / 2)), shape, cell


def _centres(origin: Vec, shape: tuple[int, int], cell: float) -> FloatArray:
    ii, jj = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
    return np.stack([origin[0] + ii * cell, origin[1] + jj * cell], axis=-1)


def _norm(a: FloatArray) -> float:
    """Euclidean norm without BLAS (whose idle threads cost more CPU than the sum itself)."""
    return math.sqrt(float(np.square(a).sum()))


def _largest_eigenvalue(op: object, mask: npt.NDArray[np.bool_], iterations: int = 30) -> float:
    """Largest eigenvalue of a symmetric positive operator (power iteration, with a margin)."""
    rng = np.random.default_rng(0)
    v = rng.uniform(size=mask.shape) * mask
    norm = _norm(v)
    if norm == 0:
        return 0.0
    v /= norm
    lam = 0.0
    for _ in range(iterations):
        u = op(v)  # type: ignore[operator]
        lam = _norm(u)
        if lam == 0:
            return 0.0
        v = u / lam
    return 1.1 * lam


def _disk(est: DensityEstimate, px: float, py: float
          ) -> tuple[slice, slice, npt.NDArray[np.bool_]] | None:
    """The cells whose centre is within R_d (inclusive) of (px, py): the window of the grid
    around it and which of the window's cells (None: no cell)."""
    key = (float(px), float(py))
    if key not in est._disks:
        est._disks[key] = _disk_cells(est, *key)
    return est._disks[key]


def _disk_cells(est: DensityEstimate, px: float, py: float
                ) -> tuple[slice, slice, npt.NDArray[np.bool_]] | None:
    nx, ny = est.users.shape
    r = est.radius_m
    ox, oy = est.origin_m
    h = est.cell_m
    r2 = r * r * (1 + 1e-12)
    i_lo = max(math.ceil((px - r - ox) / h), 0)
    i_hi = min(math.floor((px + r - ox) / h), nx - 1)
    j_lo = max(math.ceil((py - r - oy) / h), 0)
    j_hi = min(math.floor((py + r - oy) / h), ny - 1)
    if i_lo > i_hi or j_lo > j_hi:
        return None
    xs = ox + h * np.arange(i_lo, i_hi + 1) - px
    ys = oy + h * np.arange(j_lo, j_hi + 1) - py
    return (slice(i_lo, i_hi + 1), slice(j_lo, j_hi + 1),
            xs[:, None] ** 2 + ys[None, :] ** 2 <= r2)


def _covered_cells(est: DensityEstimate, positions: FloatArray) -> npt.NDArray[np.bool_]:
    """Cells whose centre is within R_d (inclusive) of at least one position."""
    out = np.zeros(est.users.shape, dtype=bool)
    for px, py in positions:
        disk = _disk(est, px, py)
        if disk is not None:
            out[disk[0], disk[1]] |= disk[2]
    return out


def _gain_at(est: DensityEstimate, free: FloatArray, p: FloatArray) -> float:
    """``free``'s users within R_d of ``p``. On the disk's window only: the same cells in the
    same order as masking the whole grid, so the same sum."""
    disk = _disk(est, p[0], p[1])
    return 0.0 if disk is None else float(free[disk[0], disk[1]][disk[2]].sum())


def _take_out(est: DensityEstimate, free: FloatArray, p: FloatArray) -> None:
    """Zero ``free`` within R_d of ``p`` (in place)."""
    disk = _disk(est, p[0], p[1])
    if disk is not None:
        free[disk[0], disk[1]][disk[2]] = 0.0


def _refine_spot(est: DensityEstimate, free: FloatArray, start: FloatArray, gain: float,
                 allowed: BaseGeometry | None) -> tuple[FloatArray, float]:
    """Pattern search below the cell size for the position covering most of ``free``."""
    best, best_gain = start.copy(), gain
    step = est.cell_m / 2
    dirs = np.array([[1, 0], [-1, 0], [0, 1], [0, -1], [1, 1], [1, -1], [-1, 1], [-1, -1]],
                    dtype=float)
    while step >= est.cell_m / 16:
        improved = False
        for d in dirs:
            cand = best + step * d
            if allowed is not None and not shapely.contains_xy(allowed, cand[0], cand[1]):
                continue
            g = _gain_at(est, free, cand)
            if g > best_gain + 1e-9:
                best, best_gain, improved = cand, g, True
        if not improved:
            step /= 2
    return best, best_gain


def choose_union_deployment(
    estimate: DensityEstimate,
    n: int,
    *,
    allowed: BaseGeometry | None = None,
    rounds: int = 4,
    min_gain_users: float = MIN_GAIN_USERS,
) -> UnionDeployment:
    """Up to ``n`` spots that serve the most estimated users together.

    Greedy maximum coverage over every cell centre inside ``allowed`` (the operating area; any
    cell when None): each spot where it adds the most users no earlier spot serves (one FFT
    convolution of the users left per spot). Then up to ``rounds`` passes of local search, each
    spot in turn moved to the best cell against the users the others leave, until a pass gains
    nothing, and a pattern search below the cell size. Stops early when a spot would add fewer
    than ``min_gain_users``, so fewer than ``n`` spots may come back. Spots are returned in the
    greedy order (largest first gain first).
    """
    if n < 1 or estimate.total <= 0:
        return UnionDeployment(positions_m=(), estimated_served=0.0, gains=())
    w = estimate.users
    shape = (int(w.shape[0]), int(w.shape[1]))
    grid = _Grid(estimate.origin_m, shape, estimate.cell_m, estimate.radius_m)
    centres = estimate.cell_centres_m()
    if allowed is None:
        ok = np.ones(shape, dtype=bool)
    else:
        ok = shapely.contains_xy(allowed, centres[..., 0], centres[..., 1])
        if not ok.any():
            return UnionDeployment(positions_m=(), estimated_served=0.0, gains=())

    # The users left free are w less those within R_d of a set of spots, whatever the order
    # they were taken out in: the best cell against a set already tried is looked up (local
    # search tries the same sets again, about half of its convolutions).
    best: dict[tuple[Vec, ...], tuple[FloatArray, float]] = {}

    def best_cell(free: FloatArray, taken: Sequence[FloatArray]) -> tuple[FloatArray, float]:
        """The best cell against ``free``: w less the users within R_d of ``taken``."""
        key = tuple(sorted({(float(x), float(y)) for x, y in taken}))
        if key not in best:
            cover = np.where(ok, grid.convolve(free), -np.inf)
            i, j = np.unravel_index(int(np.argmax(cover)), shape)
            best[key] = centres[i, j].copy(), float(cover[i, j])
        p, gain = best[key]
        return p.copy(), gain

    spots: list[FloatArray] = []
    free = w.copy()
    for _ in range(n):
        p, gain = best_cell(free, spots)
        if gain < min_gain_users:
            break
        spots.append(p)
        _take_out(estimate, free, p)
    if not spots:
        return UnionDeployment(positions_m=(), estimated_served=0.0, gains=())

    def others(group: Sequence[int]) -> list[FloatArray]:
        return [s for m, s in enumerate(spots) if m not in group]

    def others_free(group: Sequence[int]) -> FloatArray:
        rest = np.array(others(group)).reshape(-1, 2)
        f = w.copy()
        if len(rest):
            f[_covered_cells(estimate, rest)] = 0.0
        return f

    # Local search: every spot, then every pair of spots (a greedy first spot astride two
    # close clusters needs both it and the spot mopping up behind it moved at once), re-placed
    # greedily against the users the others leave, while that gains anything.
    groups = [(k,) for k in range(len(spots))] + list(itertools.combinations(range(len(spots)), 2))
    eps = 1e-6 * max(estimate.total, 1.0)
    for _ in range(rounds if len(spots) > 1 else 0):
        moved = False
        for group in groups:
            f = others_free(group)
            taken = others(group)
            here = float(f[_covered_cells(estimate, np.array([spots[k] for k in group]))].sum())
            new, gain = [], 0.0
            for _k in group:
                p, g = best_cell(f, taken)
                new.append(p)
                gain += g
                _take_out(estimate, f, p)
                taken.append(p)
            if gain > here + eps:
                for k, p in zip(group, new, strict=True):
                    spots[k] = p
                moved = True
        if not moved:
            break
    for k in range(len(spots)):
        f = others_free((k,))
        spots[k], _ = _refine_spot(estimate, f, spots[k], _gain_at(estimate, f, spots[k]),
                                   allowed)
    gains = []
    covered = np.zeros(shape, dtype=bool)
    for s in spots:
        mask = _covered_cells(estimate, s[None, :])
        gains.append(float(w[mask & ~covered].sum()))
        covered |= mask
    return UnionDeployment(
        positions_m=tuple((float(s[0]), float(s[1])) for s in spots),
        estimated_served=float(w[covered].sum()), gains=tuple(gains))


def union_deployment(
    positions_m: npt.ArrayLike,
    counts: npt.ArrayLike,
    n: int,
    radius_m: float,
    *,
    area: BaseGeometry | None = None,
    spots: Sequence[tuple[Vec, int]] = (),
) -> tuple[UnionDeployment, DensityEstimate]:
    """Fit every sample (and every reported spot, itself a sample: users within R_d of where it
    was found) and choose ``n`` spots in ``area`` on the estimate."""
    pts = np.asarray(positions_m, dtype=float).reshape(-1, 2)
    cnt = np.asarray(counts, dtype=float).reshape(-1)
    if spots:
        pts = np.concatenate([pts, np.array([p for p, _ in spots], dtype=float)])
        cnt = np.concatenate([cnt, np.array([u for _, u in spots], dtype=float)])
    est = fit_density(pts, cnt, radius_m, support=area)
    return choose_union_deployment(est, n, allowed=area), est


MEASURED_MARGIN = 0.10
"""How much more the whole union choice must promise than the measured spots count before it
replaces them: its served count ran 2-8 % high on the issue-10 fields
(``benchmarks/bench_union.py``), and it can put a disk on a cluster's mirror image about its
lane, too far for a refinement (:mod:`mission.spot_refinement`) to climb back. Without it,
Table 2 with two clusters lost 0.17 % at 1.5 T_lb (0.9990 to 0.9973)."""
UNION_SPOT_MIN_SHARE = 0.05
"""A single union spot is swapped in for a measured one (:func:`measured_or_union`) only if it
gains more than this share of the largest measured count: the fit spreads a few per cent of a
big cluster into the disks around it (about 3 % of a 3900-user cluster on Table 2 with two
clusters), users no drone would find there."""


def hybrid_value(spots: Sequence[tuple[Vec, int | None]], est: DensityEstimate,
                 radius_m: float) -> tuple[float, float]:
    """Users served by ``spots`` (position, users counted there or None), and the counted part:
    a counted spot at least 2 R_d from every other shares no user with them, so its count is a
    count; the rest are valued on the estimate together."""
    counted, rest = 0.0, []
    for k, (p, users) in enumerate(spots):
        if users is not None and all(math.dist(p, q) >= 2 * radius_m
                                     for m, (q, _) in enumerate(spots) if m != k):
            counted += users
        else:
            rest.append(p)
    return counted + est.served(np.array(rest, dtype=float)), counted


def measured_or_union(union: UnionDeployment, measured: Sequence[tuple[Vec, int]],
                      est: DensityEstimate, radius_m: float, *,
                      margin: float = MEASURED_MARGIN,
                      min_share: float = UNION_SPOT_MIN_SHARE,
                      ) -> tuple[tuple[Vec, ...], float, str]:
    """The measured spots with union-coverage spots swapped in, or the whole union choice.

    ``measured``: the n best spots the drones hovered at (the paper's ranking), with the users
    counted there. Each round swaps in the union spot, for the measured spot it replaces (or
    into a free place while there are fewer than n), that gains the most
    (:func:`hybrid_value`), if it gains more than ``min_share`` of the largest measured count:
    a cluster no drone hovered over joins the counted ones. The whole union choice then
    replaces the result if it promises more by ``margin`` times the result's counted part.
    Returns the positions, their served count (counted and estimated) and ``"measured"``,
    ``"mixed"`` or ``"union"``.
    """
    if not measured:
        return union.positions_m, union.estimated_served, "union"
    n = max(len(union.positions_m), len(measured))
    least_gain = min_share * max(u for _, u in measured)
    kept: list[tuple[Vec, int | None]] = [((float(p[0]), float(p[1])), u) for p, u in measured]
    value, counted = hybrid_value(kept, est, radius_m)
    swapped = False
    for _ in range(n):
        best_gain, best = least_gain, None
        for u in union.positions_m:
            if any(math.dist(u, p) < 1e-6 for p, _ in kept):
                continue
            for k in range(len(kept) + 1 if len(kept) < n else len(kept)):
                trial = kept[:k] + kept[k + 1:] + [((float(u[0]), float(u[1])), None)]
                gain = hybrid_value(trial, est, radius_m)[0] - value
                if gain > best_gain:
                    best_gain, best = gain, trial
        if best is None:
            break
        kept = best
        value, counted = hybrid_value(kept, est, radius_m)
        swapped = True
    if union.estimated_served > value + margin * counted:
        return union.positions_m, union.estimated_served, "union"
    return tuple(p for p, _ in kept), value, "mixed" if swapped else "measured"


SAMPLED_CANDIDATES = 4096
"""Samples :func:`disjoint_sampled_spots` looks at first (the largest counts)."""


def disjoint_sampled_spots(positions_m: npt.ArrayLike, counts: npt.ArrayLike, n: int,
                           radius_m: float) -> tuple[tuple[Vec, int], ...]:
    """Up to ``n`` samples pairwise more than 2 R_d apart, each the largest count far enough
    from the ones taken before it (greedy; samples of no user are not taken).

    Disks that far apart share no user, so the spots' total is what they serve together,
    counted by the drones rather than estimated. (A pass moving each spot to a larger count
    far from the others never moves one: greedy already took the largest of those.)
    """
    pts = np.asarray(positions_m, dtype=float).reshape(-1, 2)
    c = np.asarray(counts, dtype=float).reshape(-1)
    if len(pts) != len(c):
        raise ValueError(f"{len(pts)} positions but {len(c)} counts")
    apart2 = (2.0 * radius_m) ** 2 * (1.0 + 1e-9)
    # Greedy walks the samples from the largest count down and stops after n: the ones counting
    # at least the SAMPLED_CANDIDATES-th largest are mostly enough (a refit of the deployment
    # found so far does this every few samples), all of them otherwise.
    if len(c) > SAMPLED_CANDIDATES:
        top = np.flatnonzero(c >= np.partition(c, -SAMPLED_CANDIDATES)[-SAMPLED_CANDIDATES])
        chosen = _greedy_apart(pts[top], c[top], n, apart2)
        if len(chosen) == n:
            return chosen
    return _greedy_apart(pts, c, n, apart2)


def _greedy_apart(pts: FloatArray, c: FloatArray, n: int,
                  apart2: float) -> tuple[tuple[Vec, int], ...]:
    """Up to n of the samples, each the largest count (ties: the earlier) farther than
    sqrt(apart2) from those taken before it; none of no user."""
    order = np.argsort(-c, kind="stable")
    p, cc = pts[order], c[order]
    allowed = cc > 0
    chosen: list[tuple[Vec, int]] = []
    while len(chosen) < n and allowed.any():
        j = int(np.argmax(allowed))
        chosen.append(((float(p[j, 0]), float(p[j, 1])), int(cc[j])))
        allowed &= ((p - p[j]) ** 2).sum(axis=1) > apart2
    return tuple(chosen)


def counted_or_union(union: UnionDeployment, reported: Sequence[tuple[Vec, int]],
                     sampled: Sequence[tuple[Vec, int]], est: DensityEstimate,
                     radius_m: float) -> tuple[tuple[Vec, ...], float, str]:
    """:func:`measured_or_union` from the reported spots and from the
    :func:`disjoint_sampled_spots`, whichever serves more on the estimate.

    Both are valued on the same estimate, so its bias (a few per cent high, spread beyond the
    clusters) falls on both alike; each one's own value mixes counts and estimates in different
    parts. Ties go to the reported spots (the paper's). Returns as :func:`measured_or_union`.
    """
    from_reports = measured_or_union(union, reported, est, radius_m)
    if not sampled:
        return from_reports
    from_samples = measured_or_union(union, sampled, est, radius_m)
    if est.served(np.array(from_samples[0]).reshape(-1, 2)) > est.served(
            np.array(from_reports[0]).reshape(-1, 2)):
        return from_samples
    return from_reports
