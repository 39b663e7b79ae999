"""Sweep and search past the paper: the short return keeps 100 % sweep coverage and ends the
sweep sooner; early serving sends finished drones to distinct detected spots."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mission.area import area_from_config
from mission.config import config_from_dict
from mission.deployment import Spot
from mission.search_arc import search_arc
from mission.strategies.variants import SWEEP_VARIANTS, ServeBoard, front_half
from sitl_mock.simulator import SimulationResult, fleet_plan, simulate
from sitl_mock.user_field import generate_user_field
from tests.shapes import distance_to_paths, sample_points

R_D = 500.0
# 4 km x 2 km, two drones: one 4 km lane each, two clusters.
SMALL = {"name": "small", "time_limit_s": 900.0,
         "area": {"centre_deg": [-33.75, 150.70], "width_m": 4000.0, "height_m": 2000.0},
         "fleet": {"drones": 2}, "radio": {"coverage_radius_m": R_D}, "users": {"clusters": 2}}


def run(algorithm: str, seed: int, clusters: int = 2) -> tuple[SimulationResult, object]:
    config = config_from_dict({**SMALL, "users": {"clusters": clusters}})
    area = area_from_config(config.area)
    plan = fleet_plan(config, area)
    users = generate_user_field(area, config.users, seed)
    result = simulate(config, area, users, algorithm=algorithm, seed=seed, plan=plan,
                      start_m=[d.zigzag_m[0] for d in plan.drones])
    return result, area


def sweep_coverage_gap_m(result: SimulationResult, area: object) -> float:
    """Largest distance from a point of the area to the tracks flown until the sweep ended."""
    assert result.sweep_done_s is not None
    k = round(result.sweep_done_s / result.sample_period_s)
    pts = sample_points(area.polygon_m, n_interior=800, n_boundary=400, seed=1)  # type: ignore[attr-defined]
    return float(distance_to_paths(pts, [result.tracks_m[: k + 1, i]
                                         for i in range(result.drones)]).max())


def test_front_half_ends_on_the_left_side_point() -> None:
    arc = search_arc((100.0, 200.0), 0.3, R_D, 5.0)
    half = front_half(arc)
    assert half.length_m == pytest.approx((1 + math.pi) * R_D)
    left = (100.0 + R_D * math.cos(0.3 + math.pi / 2), 200.0 + R_D * math.sin(0.3 + math.pi / 2))
    assert half.samples_m[-1] == pytest.approx(left)
    assert half.waypoints_m[-1] == pytest.approx(left)
    n = len(half.samples_m)
    assert np.array_equal(half.samples_m[: n - 1], arc.samples_m[: n - 1])


@pytest.mark.parametrize("seed", [2, 5])
def test_short_return_keeps_full_coverage_and_ends_the_sweep_sooner(seed: int) -> None:
    paper, area = run("sweep-search", seed)
    short, _ = run("sweep-search-short", seed)
    assert paper.encounters == short.encounters == 2  # one arc per drone, both clusters
    # Each arc saves the back leg (R_d) and the re-flown lane (1.6 R_d) for the diagonal
    # sqrt(1.6^2 + 1) R_d: 2.6 - 1.887 = 0.71 R_d, about 36 s at 10 m/s.
    assert paper.sweep_done_s - short.sweep_done_s == pytest.approx(0.71 * R_D / 10.0, abs=6.0)
    assert sweep_coverage_gap_m(paper, area) <= R_D + 1.0
    assert sweep_coverage_gap_m(short, area) <= R_D + 1.0
    assert short.timeline[-1].served == paper.timeline[-1].served
    assert short.max_speed_m_s <= 10.0 + 1e-6
    assert short.min_separation_m >= 30.0


def test_early_drone_serves_a_detected_spot_while_the_other_still_searches() -> None:
    # One cluster (seed 6) in drone 0's lane: drone 0 flies the arc, drone 1 (its cluster taken
    # for drone 0's) finishes its lane ~250 s before the fleet does.
    paper, _ = run("sweep-search", 6, clusters=1)
    early, _ = run("sweep-search-early", 6, clusters=1)
    assert early.sweep_done_s == paper.sweep_done_s
    spot = early.spots[0].position_m  # the report (candidates follow)
    k = round(early.sweep_done_s / early.sample_period_s)
    # When the sweep ends the early drone 1 already hovers over the spot; the paper's drone 1
    # still waits at the end of its lane.
    assert math.dist(tuple(early.tracks_m[k, 1]), spot) < 5.0
    assert math.dist(tuple(paper.tracks_m[k, 1]), spot) > 1000.0
    assert early.timeline[-1].served == paper.timeline[-1].served
    assert early.min_separation_m >= 30.0


def test_serve_board_gives_finished_drones_distinct_spots() -> None:
    spots = [Spot(position_m=(0.0, 0.0), users=4000, drone=0, t_s=1.0),
             Spot(position_m=(3000.0, 0.0), users=3900, drone=1, t_s=2.0),
             Spot(position_m=(100.0, 0.0), users=3950, drone=2, t_s=3.0)]  # same cluster as #0
    board = ServeBoard(drones=3, min_separation_m=R_D)
    assert board.claim(0, spots) == (0.0, 0.0)
    assert board.claim(1, spots) == (3000.0, 0.0)
    assert board.claim(2, spots) is None  # the only other spot is the first cluster again
    assert board.claim(0, spots) == (0.0, 0.0)  # a drone choosing again keeps its own


def test_every_variant_is_an_algorithm_of_the_simulator() -> None:
    assert set(SWEEP_VARIANTS) == {"sweep-search-short", "sweep-search-early",
                                   "sweep-search-plus"}
    for name in SWEEP_VARIANTS:
        result, _ = run(name, 2)
        assert result.sweep_done_s is not None and result.clusters_found == 2
