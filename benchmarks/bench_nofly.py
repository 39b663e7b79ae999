"""Time plan_fleet on a 1000-vertex non-convex polygon with 10 holes (issue 11).

The outline is a five-lobed flower about 12 km across (1000 vertices, radius 5 km +- 25 %),
the holes ten 24-gons of 250-450 m radius at random spots at least 1.2 km apart, inside it,
near the Table 2 centre. Makes the OperatingArea once (validation, projection, the holes
subtracted; timed separately), then times plan_fleet (direction, bisection cuts, band lanes,
contours, the visibility graph and every connection round the holes) over several runs and
prints the median, checks the coverage of the last plan on a 50 m grid, and prints what the
seed's zigzag flies on the outline's convex hull with the same fleet for comparison (with 10
drones on ~12 km, strips ~0.6 km wide take 2 lanes of 2 R_d = 0.5 km either way).

    .venv/bin/python benchmarks/bench_nofly.py [--runs 5] [--drones 10] [--vertices 1000]
                                              [--holes 10] [--radius 250]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon

from mission.area import area_from_latlon
from mission.frame import LocalFrame
from mission.plan import plan_fleet

CENTRE_DEG = (-33.75, 150.70)


def flower_m(n: int) -> Polygon:
    t = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    r = 5000.0 * (1.0 + 0.25 * np.sin(5 * t))
    return Polygon(np.column_stack([r * np.cos(t), 0.8 * r * np.sin(t)]))


def holes_m(outline: Polygon, k: int, *, seed: int = 3) -> list[Polygon]:
    rng = np.random.default_rng(seed)
    inner = outline.buffer(-700.0)
    out: list[Polygon] = []
    while len(out) < k:
        x, y = rng.uniform(-5500, 5500), rng.uniform(-4500, 4500)
        if not inner.contains(Point(x, y)) or any(Point(x, y).distance(h) < 1200 for h in out):
            continue
        radius = rng.uniform(250.0, 450.0)
        a = np.linspace(0.0, 2 * math.pi, 24, endpoint=False)
        out.append(Polygon(np.column_stack([x + radius * np.cos(a), y + radius * np.sin(a)])))
    return out


def to_deg(poly: Polygon) -> list[tuple[float, float]]:
    frame = LocalFrame(lat0_deg=CENTRE_DEG[0], lon0_deg=CENTRE_DEG[1])
    xy = np.asarray(poly.exterior.coords)[:-1]
    lat, lon = frame.to_geodetic(xy[:, 0], xy[:, 1])
    return list(zip(lat.tolist(), lon.tolist(), strict=True))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--drones", type=int, default=10)
    parser.add_argument("--vertices", type=int, default=1000)
    parser.add_argument("--holes", type=int, default=10)
    parser.add_argument("--radius", type=float, default=250.0, help="R_d in metres")
    args = parser.parse_args()

    outline = flower_m(args.vertices)
    rings = [to_deg(h) for h in holes_m(outline, args.holes)]
    area_s: list[float] = []
    for _ in range(args.runs):
        t0 = time.perf_counter()
        area = area_from_latlon(to_deg(outline), holes_deg=rings)
        area_s.append(time.perf_counter() - t0)
    plan_s: list[float] = []
    for _ in range(args.runs):
        area = area_from_latlon(to_deg(outline), holes_deg=rings)  # a fresh visibility graph
        t0 = time.perf_counter()
        plan = plan_fleet(area, drones=args.drones, coverage_radius_m=args.radius,
                          altitude_m=100.0, speed_m_s=10.0)
        plan_s.append(time.perf_counter() - t0)
    poly = area.polygon_m
    minx, miny, maxx, maxy = poly.bounds
    grid = np.mgrid[minx:maxx:50.0, miny:maxy:50.0].reshape(2, -1).T
    grid = grid[shapely.contains_xy(poly, grid[:, 0], grid[:, 1])]
    paths = shapely.union_all([LineString((d.launch_m, *d.path_m)) for d in plan.drones])
    far = shapely.distance(shapely.points(grid), paths)
    inside = sum(LineString((d.launch_m, *d.path_m)).intersects(z)
                 for d in plan.drones for z in area.no_fly_m)
    total_km = sum(d.path_length_m for d in plan.drones) / 1e3
    print(f"polygon: {len(poly.exterior.coords) - 1} outline vertices, {len(poly.interiors)} "
          f"holes, {area.area_m2 / 1e6:.2f} km^2 allowed")
    print(f"plan: {args.drones} drones, R_d {args.radius:g} m, "
          f"{sum(d.lanes for d in plan.drones)} lane pieces, "
          f"{sum(len(d.path_m) for d in plan.drones)} waypoints, {total_km:.1f} km "
          f"(A / 2R_d = {area.area_m2 / (2 * args.radius) / 1e3:.1f} km)")
    hull = plan_fleet(area_from_latlon(to_deg(outline), allow_convex_hull=True),
                      drones=args.drones, coverage_radius_m=args.radius, altitude_m=100.0,
                      speed_m_s=10.0)
    print(f"the outline's convex hull, holes ignored, same fleet (the seed's zigzag): "
          f"{sum(d.path_length_m for d in hull.drones) / 1e3:.1f} km "
          f"(A / 2R_d = {hull.area.area_m2 / (2 * args.radius) / 1e3:.1f} km)")
    print(f"coverage on a 50 m grid: {np.mean(far <= args.radius + 0.5) * 100:.3f} % "
          f"(worst {far.max():.1f} m), legs inside a hole: {inside}")
    print(f"area_from_latlon median {statistics.median(area_s) * 1e3:.1f} ms "
          f"(min {min(area_s) * 1e3:.1f}, max {max(area_s) * 1e3:.1f}) over {args.runs} runs")
    print(f"plan_fleet       median {statistics.median(plan_s) * 1e3:.1f} ms "
          f"(min {min(plan_s) * 1e3:.1f}, max {max(plan_s) * 1e3:.1f}) over {args.runs} runs")


if __name__ == "__main__":
    main()
