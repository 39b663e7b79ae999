"""A sweep flown as an autopilot flies it covers each drone's sub-area within R_d.

The vehicle takes each waypoint as reached within its acceptance radius and turns for the next
one there (:func:`sitl_mock.kinematics.fly`, the simulator's AUTO). A strips plan's lanes
overrun their ends by that radius (:func:`mission.zigzag.overrun_lanes`); without it these
shapes are swept up to 4.5 m short of R_d at the corners beyond a lane's end.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from scipy.spatial import cKDTree

from mission.plan import FleetPlan, plan_fleet
from sitl_mock.kinematics import KinematicLimits, KinematicState, fly
from tests.shapes import SHAPES_M, metric_area

R_M = 500.0
ACCEPTANCE_M = 5.0
TOLERANCE_M = 0.5  # the benchmark's: grid and track are sampled
CASES = [("triangle", 3), ("sliver", 1), ("pentagon", 2), ("dodecagon", 3), ("square", 3)]


def _plan(shape: str, drones: int, overrun_m: float) -> FleetPlan:
    return plan_fleet(metric_area(SHAPES_M[shape]), drones=drones, coverage_radius_m=R_M,
                      altitude_m=100.0, speed_m_s=10.0, lane_overrun_m=overrun_m)


def _farthest_beyond_r_m(plan: FleetPlan) -> float:
    """How far beyond R_d the flown track leaves the worst point of a drone's sub-area."""
    limits = KinematicLimits(speed_m_s=10.0, accel_m_s2=2.5)
    worst = -np.inf
    for d in plan.drones:
        state = KinematicState(x_m=d.launch_m[0], y_m=d.launch_m[1], alt_m=100.0)
        index, origin, track = 0, None, []
        while index < len(d.path_m):
            state, reached = fly(state, d.path_m, index, None, 0.5, 0.1, limits,
                                 acceptance_m=ACCEPTANCE_M, origin_m=origin)
            if reached != index:
                origin = d.path_m[reached - 1]
            index = reached
            track.append((state.x_m, state.y_m))
        poly = d.sub_area.polygon_m
        x0, y0, x1, y1 = poly.bounds
        gx, gy = np.meshgrid(np.arange(x0, x1, 25.0), np.arange(y0, y1, 25.0))
        grid = np.column_stack([gx.ravel(), gy.ravel()])
        points = np.concatenate([grid[shapely.contains_xy(poly, grid[:, 0], grid[:, 1])],
                                 shapely.get_coordinates(poly.boundary)])
        dist, _ = cKDTree(np.asarray(track)).query(points)
        worst = max(worst, float(dist.max()) - R_M)
    return worst


@pytest.mark.parametrize(("shape", "drones"), CASES)
def test_the_flown_sweep_covers_every_sub_area_within_r(shape, drones) -> None:
    assert _farthest_beyond_r_m(_plan(shape, drones, ACCEPTANCE_M)) <= TOLERANCE_M


def test_lanes_flown_to_their_exact_ends_leave_corners_beyond_r() -> None:
    beyond = [_farthest_beyond_r_m(_plan(*case, 0.0)) for case in CASES]
    assert max(beyond) > 3.0, beyond
