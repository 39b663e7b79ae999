"""How close sweep-and-search gets to the full-knowledge placement on many user fields.

    .venv/bin/python benchmarks/bench_fields.py [--config configs/demo.toml] [--seeds 300]
        [--scattered] [--drones 2-8] [--no-defer]
        [--pca-trigger-share 0.5] [--return-after S]

Each seed draws the config's user field (``generate_user_field``: cluster disks inside the area
and disjoint; with ``--scattered``, ``scattered_user_field``: centres anywhere in the area, even
on its edge, >= 2.5 R_d apart) and simulates the fleet from its launch point. Prints served /
best-placement at the end of the run over all seeds, and over the seeds whose clusters all lie
>= 2.5 R_d apart (the method's premise: seed eq. 7 bounds a cluster's own size only), with the
worst seeds. With ``--drones A-B`` seed k flies A + k mod (B - A + 1) drones on unequal
proportions (drawn from the seed). Also prints the sweep time, the deferred encounters and the
closest two drones came (horizontally, at less than the vertical separation, away from
home); ``--no-defer`` runs without deferring an encounter to another drone's search of its
cluster and ``--pca-trigger-share 0`` acts on conflicts only below d_safe (the paper's eq. 17),
for the cost of each; ``--return-after S`` flies the recovery too (home in layers, landing in
turn) and the closest pair counts it.
"""

from __future__ import annotations

import argparse
import itertools
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from gcs.config_io import load_scenario
from mission.area import area_from_config
from mission.deployment import best_placement, served_users
from mission.strategies import SweepSearch
from mission.strategies import base as strategy_base
from sitl_mock.simulator import fleet_plan, simulate
from sitl_mock.user_field import generate_user_field, scattered_user_field

ROOT = Path(__file__).resolve().parents[1]


def summary(label: str, ratios: dict[int, float]) -> str:
    r = np.array(list(ratios.values()))
    worst = sorted(ratios.items(), key=lambda kv: kv[1])[:3]
    return (f"{label}: {len(r)} fields, served/best mean {r.mean():.4f}, 5th pct "
            f"{np.percentile(r, 5):.4f}, min {r.min():.4f}, below 0.99: {int((r < 0.99).sum())}; "
            f"worst seeds {', '.join(f'{s} ({v:.3f})' for s, v in worst)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(ROOT / "configs" / "demo.toml"))
    parser.add_argument("--seeds", type=int, default=300)
    parser.add_argument("--scattered", action="store_true",
                        help="cluster centres anywhere in the area, >= 2.5 R_d apart")
    parser.add_argument("--drones", default=None, help="A-B: a fleet size per seed")
    parser.add_argument("--no-defer", action="store_true",
                        help="search every encounter, also one another drone is searching")
    parser.add_argument("--return-after", type=float, default=None, metavar="S",
                        help="after the deployment, hover S s, then fly home and land")
    parser.add_argument("--pca-trigger-share", type=float, default=None,
                        help="act on predicted passes below d_safe + this share of the margin")
    args = parser.parse_args()
    if args.pca_trigger_share is not None:
        strategy_base.TRIGGER_MARGIN_SHARE = args.pca_trigger_share
    if args.no_defer:
        SweepSearch._searched_by_other = lambda *_: False  # type: ignore[method-assign]
    base = load_scenario(Path(args.config))
    if args.return_after is not None:  # time for the way home and the landings too
        base = replace(base, fleet=replace(base.fleet, return_after_s=args.return_after),
                       time_limit_s=3.0 * base.time_limit_s)
    area = area_from_config(base.area)
    every, separated = {}, {}
    sweep_s, deferred, holds, landed, closest = [], 0, 0, 0, []
    start = time.monotonic()
    for seed in range(1, args.seeds + 1):
        config = base
        if args.drones:
            lo, hi = (int(x) for x in args.drones.split("-"))
            drones = lo + seed % (hi - lo + 1)
            shares = np.random.default_rng(seed).uniform(1.0, 3.0, drones)
            config = replace(base, fleet=replace(base.fleet, drones=drones, proportions=tuple(
                float(x) for x in shares / shares.sum())))
        plan = fleet_plan(config, area)
        radius = plan.coverage_radius_m
        n = len(plan.drones)
        field = (scattered_user_field(area, config.users, seed, min_separation_m=2.5 * radius)
                 if args.scattered else generate_user_field(area, config.users, seed))
        result = simulate(config, area, field, seed=seed, plan=plan)
        deferred += result.deferred_encounters
        holds += result.separation_holds
        if result.tracks_alt_m is not None and (result.tracks_alt_m[-1] < 0.1).all():
            landed += 1
        if result.sweep_done_s is not None:
            sweep_s.append(result.sweep_done_s)
        pair = result.closest_pair(2 * config.fleet.acceptance_radius_m,
                                   config.avoidance.vertical_separation_m)
        if pair is not None:
            d, (a, b), t = pair
            closest.append((d, seed, n, f"{a + 1}-{b + 1} {result.phase_at(a, t)}/"
                            f"{result.phase_at(b, t)} at {t:.0f} s"))
        users = field.users_m
        best = served_users(users, best_placement(users, n, radius), radius)
        every[seed] = result.timeline[-1].served / max(best, 1)
        centres = [tuple(c) for c in field.clusters_m]
        if all(math.dist(a, b) >= 2.5 * radius for a, b in itertools.combinations(centres, 2)):
            separated[seed] = every[seed]
    took_s = time.monotonic() - start
    kind = "scattered" if args.scattered else "generated"
    fleet = args.drones or str(base.fleet.drones)
    print(f"{base.name}: {fleet} drones, {args.seeds} {kind} fields in {took_s:.1f} s")
    print(f"sweeps ended: {len(sweep_s)}, mean {np.mean(sweep_s):.1f} s; deferred encounters: "
          f"{deferred}; separation holds: {holds}"
          + (f"; fleets landed: {landed}" if args.return_after is not None else ""))
    closest.sort()
    print("closest two drones (m, seed, drones, pair phases): " + "; ".join(
        f"{d:.1f} ({s}, {k}, {what})" for d, s, k, what in closest[:5]))
    print(summary("every field", every))
    if separated:
        print(summary("clusters >= 2.5 R_d apart", separated))


if __name__ == "__main__":
    main()
