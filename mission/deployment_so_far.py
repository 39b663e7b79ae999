"""The deployment found so far: the n spots the control center would send the drones to now.

Issue 10 scores a search at every moment by the users the deployment found so far would serve.
The paper's answer at a moment is the best spots the search arcs reported until then (ranked by
their own counts); this one is the union-coverage choice on everything measured until then
(:func:`mission.coverage.counted_or_union`: the density fitted to every sample, max-coverage
on it, unless the reported spots or the samples' own counts already do as well), the rule the
control center deploys by at the sweep's end, so a cluster a lane has passed counts as found
before any arc was flown to it.

Refitting at every sample would cost a fit per sample. The estimate changes only where new
counts say something: a refit is due once samples above eps_th came in since the last one
(elsewhere the fleet saw background only, which moves no spot) and either a drone has left
the users it was seeing (its passage over them is whole) or ``refit_period_s`` has passed; and
whenever the reported spots changed. Each refit starts from the last estimate on one grid over
the whole area, so it takes a few tens of iterations; the fit's normal equations on that grid
are accumulated as the samples come in (:class:`mission.coverage.NormalEquations`), so a refit
does not go over every sample again.

Pure: no I/O; the simulator's timeline uses it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
from shapely.geometry.base import BaseGeometry

from mission.coverage import (
    REFIT_POWER_STEPS,
    DensityEstimate,
    NormalEquations,
    choose_union_deployment,
    counted_or_union,
    disjoint_sampled_spots,
    empty_estimate,
    solve_density,
)

Vec = tuple[float, float]

REFIT_PERIOD_S = 120.0
"""Longest wait for a passage to end (a cluster passage under a lane lasts ~150 s at Table 2's
R_d 500 m and 10 m/s, an arc ~250 s)."""
ANYTIME_CELLS_PER_RADIUS = 4
"""Cells of R_d / 4 (125 m at Table 2's R_d): a quarter of the final fit's cells per refit; the
spots' sub-cell refinement keeps their placement finer than that."""
REFIT_MAX_ITERATIONS = 60
"""A warm-started refit converges in far fewer iterations than a fit from zero."""


class DeploymentSoFar:
    """Samples in, the deployment found so far out (see the module docstring)."""

    def __init__(self, *, drones: int, radius_m: float, area: BaseGeometry,
                 threshold_users: float, cell_m: float | None = None,
                 refit_period_s: float = REFIT_PERIOD_S) -> None:
        self.drones = drones
        self.radius_m = radius_m
        self.area = area
        self.threshold_users = threshold_users
        self.refit_period_s = refit_period_s
        cell = radius_m / ANYTIME_CELLS_PER_RADIUS if cell_m is None else cell_m
        self._estimate: DensityEstimate = empty_estimate(area, radius_m, cell)
        e = self._estimate
        self._equations = NormalEquations(e.origin_m, (int(e.users.shape[0]),
                                                       int(e.users.shape[1])),
                                          e.cell_m, radius_m, support=area)
        self._news = False  # a sample above eps_th since the last refit
        self._seeing = [False] * drones  # each drone's last sample above eps_th
        self._left = False  # a drone left the users it saw since the last refit
        self._last_fit_s = 0.0  # the run's start
        self._measured: tuple[tuple[Vec, int], ...] = ()
        self._chosen: tuple[Vec, ...] = ()
        self.refits = 0

    @property
    def estimate(self) -> DensityEstimate:
        return self._estimate

    def add(self, drone: int, positions_m: npt.ArrayLike, counts: npt.ArrayLike) -> None:
        """``drone``'s samples since the last call: (M, 2) positions, the users counted there."""
        pts = np.asarray(positions_m, dtype=float).reshape(-1, 2)
        c = np.asarray(counts, dtype=float).reshape(-1)
        if len(pts) == 0:
            return
        self._equations.add(pts, c)
        above = c > self.threshold_users
        if above.any():
            self._news = True
        seeing = bool(above[-1])
        if self._seeing[drone] and not seeing or above.any() and not seeing:
            self._left = True
        self._seeing[drone] = seeing

    def current(self, t_s: float, measured: Sequence[tuple[Vec, int]]) -> tuple[Vec, ...]:
        """The deployment found by ``t_s``; ``measured``: the reported spots ranked (the
        paper's deployment at this moment), each with the users counted there."""
        measured = tuple(measured)
        spots_changed = measured != self._measured
        if spots_changed or self._news and (
                self._left or t_s - self._last_fit_s >= self.refit_period_s):
            self._refit(t_s, measured)
        return self._chosen

    def _refit(self, t_s: float, measured: tuple[tuple[Vec, int], ...]) -> None:
        self._measured = measured
        self._last_fit_s = t_s
        self._news = self._left = False
        if self._equations.samples == 0:
            self._chosen = tuple(p for p, _ in measured)
            return
        # fit_density(every sample so far, grid=self._estimate), without going over them
        self._estimate = solve_density(self._equations, start=self._estimate.users,
                                       power_steps=REFIT_POWER_STEPS,
                                       max_iterations=REFIT_MAX_ITERATIONS)
        self.refits += 1
        union = choose_union_deployment(self._estimate, self.drones, allowed=self.area)
        sampled = disjoint_sampled_spots(self._equations.positions_m, self._equations.counts,
                                         self.drones, self.radius_m)
        chosen, _, _ = counted_or_union(union, measured, sampled, self._estimate, self.radius_m)
        self._chosen = tuple(chosen)
