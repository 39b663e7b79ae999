"""What the plan lets any deployment know: the sensed-users reference on the generated fields.

Issue 10 asks for ratios to the full-knowledge bound at 1, 1.25 and 1.5 T_lb. No deployment can
know a user before a drone has come within R_d of it, so this script measures the best any
deployment could do on the fleet's plan, searches aside: the drones fly their planned paths
(launch transit, then sweep) at cruise speed, without searches or turns; a user counts as
sensed from the first moment a drone is within R_d of it; at each time the reference places n
disks by :func:`mission.deployment.best_placement` on the users sensed so far and counts every
user they serve. Its ratio to the full-knowledge bound is what sweep and search could reach
with perfect use of what the plan has sensed (not a strict bound: disks placed on sensed users
may also serve unsensed ones).

The same fields as ``bench_search_fields.py`` (:func:`sitl_mock.field_generator.generate_field`),
flown with ``--split`` (``fleet.split``)::

    .venv/bin/python benchmarks/bench_sensing_bound.py [--fields 300] [--split strips|lanes|auto]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import shapely
from scipy.spatial import cKDTree

from gcs.config_io import load_scenario
from mission.config import SPLITS, ScenarioConfig
from mission.deployment import best_placement, served_users
from sitl_mock.field_generator import generate_field
from sitl_mock.simulator import fleet_plan

BASE_CONFIG = Path(__file__).resolve().parents[1] / "configs" / "table2-5clusters.toml"
MARKS_LB = (1.0, 1.15, 1.25, 1.5)
STEP_M = 25.0  # points along each path where the drone senses


def first_sensed_s(users_m: np.ndarray, paths_m: Sequence[Sequence[tuple[float, float]]],
                   radius_m: float, speed_m_s: float) -> np.ndarray:
    """For each user, when a drone flying ``paths_m`` at ``speed_m_s`` first comes within
    ``radius_m`` of it (inf: never)."""
    tree = cKDTree(users_m)
    first = np.full(len(users_m), math.inf)
    for path in paths_m:
        pts = shapely.get_coordinates(shapely.segmentize(shapely.LineString(path), STEP_M))
        along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
        for near, s in zip(tree.query_ball_point(pts, radius_m), along, strict=True):
            if near:
                idx = np.asarray(near)
                first[idx] = np.minimum(first[idx], s / speed_m_s)
    return first


def field_ratios(seed: int, base: ScenarioConfig, split: str) -> tuple[float, ...]:
    f = generate_field(seed, base)
    config = f.config.with_overrides(fleet={"split": split})
    plan = fleet_plan(config, f.area)
    n, radius, v = len(plan.drones), plan.coverage_radius_m, config.fleet.speed_m_s
    t_lb = f.area.area_m2 / (n * 2.0 * radius * v)
    users = f.users.users_m
    bound = served_users(users, best_placement(users, n, radius), radius)
    first = first_sensed_s(users, [(d.launch_m, *d.path_m) for d in plan.drones], radius, v)
    out = []
    for mark in MARKS_LB:
        sensed = users[first <= mark * t_lb]
        placed = best_placement(sensed, n, radius) if len(sensed) else np.empty((0, 2))
        out.append(served_users(users, placed, radius) / bound if bound else 1.0)
    return tuple(out)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fields", type=int, default=300, help="seeds 0 .. N-1 (default 300)")
    parser.add_argument("--split", choices=SPLITS, default="strips",
                        help="how the fleet shares each area (fleet.split; default strips)")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    base = load_scenario(BASE_CONFIG)
    ratios = np.array([field_ratios(seed, base, args.split) for seed in range(args.fields)])
    print(f"# Sensed-users reference, {args.fields} generated fields, split {args.split} "
          f"({time.perf_counter() - start:.0f} s)\n")
    print("| at | median | 5th percentile | fields at >= 0.99 |")
    print("|---|---|---|---|")
    for k, mark in enumerate(MARKS_LB):
        x = ratios[:, k]
        print(f"| {mark:g} T_lb | {np.median(x):.3f} | {np.percentile(x, 5):.3f} | "
              f"{100.0 * np.mean(x >= 0.99):.1f} % |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
