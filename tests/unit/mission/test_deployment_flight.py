"""The deployment flight's plan: spots apart, and transits that come near each other layered."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from shapely.geometry import LineString, Point

from mission.deployment_flight import plan_deployment_flight, spread_spots, transit_layers
from mission.separation import ALTITUDE_HOLD_M

CLEARANCE_M = 35.0


def test_spots_closer_than_the_clearance_are_pushed_apart_and_far_ones_kept() -> None:
    spots = [(0.0, 0.0), (10.0, 0.0), (10.0, 0.0), (900.0, 900.0)]
    out = spread_spots(spots, CLEARANCE_M)
    for a, b in itertools.combinations(out, 2):
        assert math.dist(a, b) >= CLEARANCE_M - 1e-6
    assert out[3] == (900.0, 900.0)
    assert spread_spots([(0.0, 0.0), (500.0, 0.0)], CLEARANCE_M) == [(0.0, 0.0), (500.0, 0.0)]


def test_side_by_side_transits_fly_in_different_layers() -> None:
    starts = [(0.0, 0.0), (0.0, 20.0)]
    layers = transit_layers(starts, [(1000.0, 0.0), (1000.0, 300.0)], clearance_m=CLEARANCE_M)
    assert layers[0] != layers[1]


def test_a_transit_over_another_drones_spot_flies_above_it() -> None:
    # drone 0 hovers at (500, 0); drone 1 flies over it to (1500, 0); drone 2 stays (no spot)
    starts = [(400.0, 300.0), (0.0, 0.0), (800.0, 10.0)]
    spots = [(500.0, 0.0), (1500.0, 0.0), None]
    layers = transit_layers(starts, spots, clearance_m=CLEARANCE_M)
    assert layers[1] > layers[0]
    assert layers[1] > layers[2] == 0


def test_transits_far_apart_stay_at_the_sweep_altitude() -> None:
    layers = transit_layers([(0.0, 0.0), (2000.0, 0.0)], [(0.0, 800.0), (2000.0, 800.0)],
                            clearance_m=CLEARANCE_M)
    assert layers == [0, 0]


@pytest.mark.parametrize("seed", range(40))
def test_every_pair_near_each_other_is_a_layer_apart(seed: int) -> None:
    """Drones spread as at a sweep's end, spots anywhere: the plan's rules hold for every pair
    (the rare cycle of passes, where no layering can hold, is left to PCA and allowed)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 9))
    positions = [tuple(p) for p in rng.uniform(0, 1500, (n, 2))]
    spots = [tuple(p) for p in rng.uniform(0, 1500, (int(rng.integers(1, n + 1)), 2))]
    flight = plan_deployment_flight(positions, spots, alt_m=100.0, clearance_m=CLEARANCE_M,
                                    vertical_separation_m=15.0)
    targets = [None if o is None else o.spot_m for o in flight.orders]
    assert sorted(t for t in targets if t is not None) == sorted(flight.spots_m)
    route = [LineString([p, t]) if t is not None else Point(p)
             for p, t in zip(positions, targets, strict=True)]
    layer = [0 if o is None else o.layer for o in flight.orders]
    for o in flight.orders:
        if o is not None:
            assert o.transit_alt_m == pytest.approx(100.0 + (15.0 + ALTITUDE_HOLD_M) * o.layer)
    for i, j in itertools.permutations(range(n), 2):
        ends = [Point(positions[i])] + ([] if targets[i] is None else [Point(targets[i])])
        j_passes_i = targets[j] is not None and any(route[j].distance(e) < CLEARANCE_M
                                                    for e in ends)
        i_passes_j = targets[i] is not None and any(
            route[i].distance(e) < CLEARANCE_M for e in
            [Point(positions[j])] + ([] if targets[j] is None else [Point(targets[j])]))
        if j_passes_i and not i_passes_j:
            assert layer[j] > layer[i], (i, j, layer)
        elif route[i].distance(route[j]) < CLEARANCE_M and not (j_passes_i and i_passes_j):
            assert layer[i] != layer[j], (i, j, layer)
