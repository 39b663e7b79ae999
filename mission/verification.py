"""The deployment's second round: the drones' own counts at their spots check the estimate.

At the sweep's end the control center deploys by the density fitted to every sample
(:func:`mission.coverage.counted_or_union`). Where no drone hovered, that estimate errs: the
union choice's own promise runs a few per cent high, and spots valued partly on it can be worse
than the samples' own counts promise. Once deployed, the drones count the users at their
refined spots (:mod:`mission.spot_refinement`), so a second look can compare counts with
counts:

:func:`second_round` refits the density to every sample (the deployment flight's and the
refinement's probes included, so it now knows the counts where the drones are) and makes the
choice again from the reported spots, from the samples and from the drones' spots, each with
union spots swapped in under the guard margin. The fleet moves only if one of them serves more
than the deployment as its drones counted it: a candidate's users counted at a spot or a sample
count in full, its users on the estimate at a discount.

Tried and dropped: a first round with no guard margin (the union choice wherever it promises
more), the second round to correct it. On 300 generated fields it ended at >= 0.99 on 96.0 %
(94.7 % before), but Table 2's two-cluster campaign fell from 0.9990 to 0.9973 at 1.5 T_lb:
there the union spots promise 2-5 % more than the counted ones and serve 0.15 % less, too
little for the second round to see.

Pure: no I/O; the simulator and the control center run it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy.typing as npt
from shapely.geometry.base import BaseGeometry

from mission.coverage import (
    MEASURED_MARGIN,
    DensityEstimate,
    disjoint_sampled_spots,
    hybrid_value,
    measured_or_union,
    union_deployment,
)

Vec = tuple[float, float]

ESTIMATE_DISCOUNT = MEASURED_MARGIN
"""The second round values users on the estimate at this much less than they promise (the
union choice's promise ran 2-8 % high, :data:`mission.coverage.MEASURED_MARGIN`); users counted
by a drone at its spot, or at a sample, count in full."""
MIN_GAIN_SHARE = 0.002
"""The second round moves the fleet only for more than this share of what it serves already
(a move costs a second deployment flight and refinement)."""


def counted_value(spots: Sequence[tuple[Vec, int | None]], est: DensityEstimate,
                  radius_m: float, *, discount: float = ESTIMATE_DISCOUNT) -> float:
    """Users served by ``spots`` (position, users counted there or None), valued low: a
    counted spot at least 2 R_d from every other adds its count (no other disk holds one of its
    users); the rest together add their users on the estimate, less ``discount`` of them."""
    value, counted = hybrid_value(spots, est, radius_m)
    return counted + (1.0 - discount) * (value - counted)


def second_round(deployed: Sequence[tuple[Vec, int | None]],
                 reported: Sequence[tuple[Vec, int]],
                 samples_m: npt.ArrayLike, sample_users: npt.ArrayLike, radius_m: float, *,
                 area: BaseGeometry | None = None,
                 min_gain_share: float = MIN_GAIN_SHARE,
                 ) -> tuple[tuple[Vec, ...], float, float] | None:
    """Where the fleet should move after the first round, or None to stay.

    ``deployed``: each drone's refined spot and the users it counted there (None: not yet
    counted, and no second round); ``reported``: the
    searches' spots, ranked; ``samples_m`` / ``sample_users``: every sample so far, the
    deployment's included, refitted in ``area`` (:func:`mission.coverage.union_deployment`).
    The candidates are :func:`mission.coverage.measured_or_union` from the reported, the
    sampled (:func:`mission.coverage.disjoint_sampled_spots`) and the deployed spots, each
    valued by :func:`counted_value`; the deployment now is valued by its counts, or on the
    estimate where its disks overlap. Returns the best candidate's spots, its value and the
    deployment's, if it gains more than ``min_gain_share``.
    """
    counted = [(p, u) for p, u in deployed if u is not None]
    if not deployed or len(counted) < len(deployed):
        return None
    n = len(counted)
    union, est = union_deployment(samples_m, sample_users, n, radius_m, area=area)
    sampled = disjoint_sampled_spots(samples_m, sample_users, n, radius_m)
    known = {_key(p): u for p, u in (*sampled, *reported, *counted)}
    # the estimate around the drones is fitted to their refinement's probes: not discounted
    now = hybrid_value(counted, est, radius_m)[0]
    candidates = [measured_or_union(union, spots, est, radius_m)[0]
                  for spots in (reported, sampled, counted) if spots]
    best, value = None, now * (1.0 + min_gain_share)
    for spots in candidates:
        v = counted_value([(p, known.get(_key(p))) for p in spots], est, radius_m)
        if v > value:
            best, value = spots, v
    return None if best is None else (tuple(best), value, now)


def _key(p: Vec) -> tuple[float, float]:
    return (round(float(p[0]), 3), round(float(p[1]), 3))
