"""Deployment by union coverage vs the spots ranked by their own counts, on the fields of issue 10.

    .venv/bin/python benchmarks/bench_union.py [--seeds 6] [--kinds table2,unequal,...]
    .venv/bin/python benchmarks/bench_union.py --timing-only

Every field is flown as a user flies it: R_d 500 m, every drone launched from the area's
centroid, time limit 3 T_lb (T_lb = A / (n 2 R_d v)). Per field the full-knowledge bound (the best
placement of n disks knowing every user, :func:`mission.deployment.best_placement`) and two runs
of the fast simulator that differ only in the deployment: ``ranked`` (the paper: the spots by
their own counts) and ``union`` (:func:`mission.coverage.union_deployment`: the density fitted
to every sample, max-coverage on it; at every moment before the sweep's end too,
:mod:`mission.deployment_so_far`). Prints per kind of field the served / bound ratio at
1.0, 1.25, 1.5 T_lb and at the end (median, 5th percentile, worst), the time to 99 % of the bound
over T_lb (median; 'never' counted as infinite), and for the union deployment how far its
estimated served count is from the true one.

Field kinds (as the issue's table): ``table2`` 5 Table-2 clusters on the 10 km square, 5
drones; ``unequal`` 3 clusters, 4 drones, proportions 0.4/0.3/0.2/0.1; ``elongated`` 3 clusters of
axis ratio 3 (same area and density as a Table-2 cluster); ``edge`` 3 clusters whose disk touches
the area's border; ``strip`` a 20 km x 3 km strip at 35 deg, 4 drones, 3 clusters.

Then the fit's cost on one Table 2 field: every sample of the sweep (T_s 0.5 s, ~35k) and the same
tracks sampled every 0.2 s (~10^5), CPU seconds (``time.process_time``) and wall seconds.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from shapely.affinity import rotate
from shapely.geometry import box

from gcs.config_io import load_scenario
from mission.area import OperatingArea, area_from_config, area_from_latlon
from mission.config import ScenarioConfig
from mission.coverage import fit_density, union_deployment
from mission.deployment import best_placement, served_users
from mission.frame import LocalFrame
from sitl_mock.field_generator import ellipse_clusters, launch_at_centroid
from sitl_mock.simulator import SimulationResult, fleet_plan, simulate
from sitl_mock.user_field import UserField, generate_user_field

ROOT = Path(__file__).resolve().parents[1]
KINDS = ("table2", "unequal", "elongated", "edge", "strip")
MARKS = (1.0, 1.25, 1.5)


def _strip_area() -> OperatingArea:
    frame = LocalFrame(lat0_deg=-33.75, lon0_deg=150.70)
    poly = rotate(box(-10_000, -1_500, 10_000, 1_500), 35.0, origin=(0, 0))
    xy = np.asarray(poly.exterior.coords)[:-1]
    lat, lon = frame.to_geodetic(xy[:, 0], xy[:, 1])
    return area_from_latlon(list(zip(lat.tolist(), lon.tolist(), strict=True)))


@dataclass(frozen=True)
class Field:
    kind: str
    seed: int
    config: ScenarioConfig
    area: OperatingArea
    users: UserField


def make_field(kind: str, seed: int, base: ScenarioConfig) -> Field:
    rng = np.random.default_rng(1000 * KINDS.index(kind) + seed)
    u = base.users
    square = area_from_config(base.area)  # Table 2's 10 km square
    config = base
    if kind == "table2":
        area = square
        users = generate_user_field(area, u, rng)
    elif kind == "unequal":
        area = square
        config = replace(base, fleet=replace(base.fleet, drones=4,
                                             proportions=(0.4, 0.3, 0.2, 0.1)))
        users = generate_user_field(area, replace(u, clusters=3), rng)
    elif kind in ("elongated", "edge"):
        area = square
        axes = (250 * math.sqrt(3), 250 / math.sqrt(3)) if kind == "elongated" else (250, 250)
        users = ellipse_clusters(area, 3, rng, semi_axes_m=axes,
                                 density_per_m2=u.cluster_density_per_m2,
                                 background_per_m2=u.background_density_per_m2,
                                 edge=kind == "edge")
    elif kind == "strip":
        area = _strip_area()
        config = replace(base, fleet=replace(base.fleet, drones=4, proportions=None))
        users = ellipse_clusters(area, 3, rng, semi_axes_m=(250, 250),
                                 density_per_m2=u.cluster_density_per_m2,
                                 background_per_m2=u.background_density_per_m2)
    else:
        raise ValueError(kind)
    return Field(kind, seed, launch_at_centroid(config, area), area, users)


@dataclass(frozen=True)
class Outcome:
    marks: tuple[float, ...]  # ratio at MARKS x T_lb
    end: float
    t99: float  # first time at >= 99 % of the bound, over T_lb (inf: never)
    estimated: float | None
    true_final: int


def outcome(result: SimulationResult, bound: int, t_lb: float) -> Outcome:
    ts = np.array([p.t_s for p in result.timeline])
    served = np.array([p.served for p in result.timeline], dtype=float) / max(bound, 1)
    marks = tuple(float(result.served_at(m * t_lb)) / max(bound, 1) for m in MARKS)
    hit = np.nonzero(served >= 0.99)[0]
    t99 = float(ts[hit[0]] / t_lb) if len(hit) else math.inf
    return Outcome(marks, float(served[-1]), t99, result.estimated_served,
                   int(result.timeline[-1].served))


def _dist(values: list[float]) -> str:
    v = np.array(values)
    return f"{np.median(v):.3f} / {np.percentile(v, 5):.3f} / {v.min():.3f}"


def run_fields(kinds: list[str], seeds: int, base: ScenarioConfig) -> None:
    rows: dict[str, dict[str, list[Outcome]]] = {}
    start = time.monotonic()
    for kind in kinds:
        for seed in range(1, seeds + 1):
            f = make_field(kind, seed, base)
            plan = fleet_plan(f.config, f.area)
            n, radius = len(plan.drones), plan.coverage_radius_m
            t_lb = f.area.area_m2 / (n * 2 * radius * f.config.fleet.speed_m_s)
            users = f.users.users_m
            bound = served_users(users, best_placement(users, n, radius), radius)
            for method in ("ranked", "union"):
                res = simulate(f.config, f.area, f.users, seed=seed, plan=plan,
                               time_limit_s=3 * t_lb, deployment_method=method,
                               found_so_far=method)
                rows.setdefault(kind, {}).setdefault(method, []).append(
                    outcome(res, bound, t_lb))
    took = time.monotonic() - start
    print(f"{sum(len(v['union']) for v in rows.values())} fields x 2 deployments in {took:.0f} s"
          " (ratio = served / full-knowledge bound; median / 5th pct / worst)")
    print()
    print("| field | deployment | 1.0 T_lb | 1.25 T_lb | 1.5 T_lb | end | below 0.99 at end "
          "| time to 99 % (median) | estimated / true (median, worst) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for kind, by in rows.items():
        for method, outs in by.items():
            cols = [_dist([o.marks[i] for o in outs]) for i in range(len(MARKS))]
            end = _dist([o.end for o in outs])
            below = sum(o.end < 0.99 for o in outs)
            t99 = float(np.median([o.t99 for o in outs]))
            est = [o.estimated / max(o.true_final, 1) for o in outs if o.estimated is not None]
            est_s = (f"{np.median(est):.3f}, {max(est, key=lambda e: abs(e - 1)):.3f}"
                     if est else "-")
            t99_s = "never" if math.isinf(t99) else f"{t99:.2f}"
            print(f"| {kind} ({len(outs)}) | {method} | {' | '.join(cols)} | {end} | {below} "
                  f"| {t99_s} | {est_s} |")


def timing(base: ScenarioConfig) -> None:
    f = make_field("table2", 1, base)
    plan = fleet_plan(f.config, f.area)
    radius = plan.coverage_radius_m
    res = simulate(f.config, f.area, f.users, seed=1, plan=plan, time_limit_s=8000)
    k = int(round((res.sweep_done_s or res.ended_s) / res.sample_period_s)) + 1
    tracks = res.tracks_m[:k]  # (M, N, 2)
    for label, factor in (("T_s 0.5 s", 1), ("T_s 0.2 s", 2.5)):
        t_old = np.arange(k) * res.sample_period_s
        t_new = np.arange(0, t_old[-1], res.sample_period_s / factor)
        pts = np.concatenate([np.column_stack([np.interp(t_new, t_old, tracks[:, d, 0]),
                                               np.interp(t_new, t_old, tracks[:, d, 1])])
                              for d in range(tracks.shape[1])])
        counts = f.users.count_within(pts, radius)
        cpu0, wall0 = time.process_time(), time.perf_counter()
        est = fit_density(pts, counts, radius, support=f.area.polygon_m)
        cpu1, wall1 = time.process_time(), time.perf_counter()
        dep, _ = union_deployment(pts, counts, len(plan.drones), radius,
                                  area=f.area.polygon_m)
        cpu2 = time.process_time()
        print(f"fit, Table 2 field, {label}: {len(pts)} samples, grid {est.users.shape}, "
              f"{est.iterations} iterations, rms count error {est.rms_residual:.1f}: "
              f"{cpu1 - cpu0:.2f} s CPU ({wall1 - wall0:.2f} s wall); fit + choice "
              f"{cpu2 - cpu1:.2f} s CPU; estimated {dep.estimated_served:.0f}, true "
              f"{served_users(f.users.users_m, np.array(dep.positions_m), radius)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=6)
    parser.add_argument("--kinds", default=",".join(KINDS))
    parser.add_argument("--timing-only", action="store_true")
    args = parser.parse_args()
    base = load_scenario(ROOT / "configs" / "table2-5clusters.toml")
    if not args.timing_only:
        run_fields(args.kinds.split(","), args.seeds, base)
        print()
    timing(base)


if __name__ == "__main__":
    main()
