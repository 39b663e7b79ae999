"""Time plan_fleet on a 1000-vertex convex polygon (~10 km across) for 50 drones.

Builds the polygon in degrees (an ellipse 10 km x 7 km with 1000 vertices at random angles, near
the Table 2 centre), makes the OperatingArea once (validation and projection, timed separately),
then times plan_fleet (minimum-width direction, decomposition, 50 zigzags) over several runs
and prints the median wall time. Target: well under 1 s.

    .venv/bin/python benchmarks/bench_plan.py [--runs 9] [--drones 50] [--vertices 1000]
                                             [--radius 500] [--split strips|lanes|auto]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from mission.area import area_from_latlon
from mission.config import SPLITS
from mission.frame import LocalFrame
from mission.plan import plan_fleet

CENTRE_DEG = (-33.75, 150.70)


def ellipse_vertices_deg(n: int, *, seed: int = 1) -> list[tuple[float, float]]:
    """n vertices of a 10 km x 7 km ellipse, rotated 20 deg, as (lat, lon), in order."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0.0, 2 * math.pi, n))
    x, y = 5000.0 * np.cos(t), 3500.0 * np.sin(t)
    c, s = math.cos(math.radians(20)), math.sin(math.radians(20))
    frame = LocalFrame(lat0_deg=CENTRE_DEG[0], lon0_deg=CENTRE_DEG[1])
    lat, lon = frame.to_geodetic(x * c - y * s, x * s + y * c)
    return list(zip(lat.tolist(), lon.tolist(), strict=True))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=9)
    parser.add_argument("--drones", type=int, default=50)
    parser.add_argument("--vertices", type=int, default=1000)
    parser.add_argument("--radius", type=float, default=500.0, help="R_d in metres")
    parser.add_argument("--split", choices=SPLITS, default="strips",
                        help="how the fleet shares the area (fleet.split)")
    args = parser.parse_args()

    vertices = ellipse_vertices_deg(args.vertices)
    area_s: list[float] = []
    for _ in range(args.runs):
        t0 = time.perf_counter()
        area = area_from_latlon(vertices)
        area_s.append(time.perf_counter() - t0)
    plan_s: list[float] = []
    for _ in range(args.runs):
        t0 = time.perf_counter()
        plan = plan_fleet(area, drones=args.drones, coverage_radius_m=args.radius,
                          altitude_m=100.0, speed_m_s=10.0, split=args.split)
        plan_s.append(time.perf_counter() - t0)
    lanes = sum(d.lanes for d in plan.drones)
    waypoints = sum(len(d.path_m) for d in plan.drones)
    print(f"polygon: {len(area.polygon_m.exterior.coords) - 1} vertices, "
          f"{area.area_m2 / 1e6:.2f} km^2, min width {plan.min_width_m:.0f} m")
    print(f"plan: {args.drones} drones, R_d {args.radius:g} m, {lanes} lanes, "
          f"{waypoints} waypoints")
    print(f"area_from_latlon median {statistics.median(area_s) * 1e3:.1f} ms "
          f"(min {min(area_s) * 1e3:.1f}, max {max(area_s) * 1e3:.1f}) over {args.runs} runs")
    print(f"plan_fleet       median {statistics.median(plan_s) * 1e3:.1f} ms "
          f"(min {min(plan_s) * 1e3:.1f}, max {max(plan_s) * 1e3:.1f}) over {args.runs} runs")


if __name__ == "__main__":
    main()
