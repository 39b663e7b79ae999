"""How close sweep-and-search gets to the full-knowledge placement on many user fields.

    .venv/bin/python benchmarks/bench_fields.py [--config configs/demo.toml] [--seeds 300]
        [--scattered]

Each seed draws the config's user field (``generate_user_field``: cluster disks inside the area
and disjoint; with ``--scattered``, ``scattered_user_field``: centres anywhere in the area, even
on its edge, >= 2.5 R_d apart) and simulates the fleet from its launch point. Prints served /
best-placement at the end of the run over all seeds, and over the seeds whose clusters all lie
>= 2.5 R_d apart (the method's premise: seed eq. 7 bounds a cluster's own size only), with the
worst seeds.
"""

from __future__ import annotations

import argparse
import itertools
import math
import time
from pathlib import Path

import numpy as np

from gcs.config_io import load_scenario
from mission.area import area_from_config
from mission.deployment import best_placement, served_users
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
    args = parser.parse_args()
    config = load_scenario(Path(args.config))
    area = area_from_config(config.area)
    plan = fleet_plan(config, area)
    radius = plan.coverage_radius_m
    n = len(plan.drones)
    every, separated = {}, {}
    start = time.monotonic()
    for seed in range(1, args.seeds + 1):
        field = (scattered_user_field(area, config.users, seed, min_separation_m=2.5 * radius)
                 if args.scattered else generate_user_field(area, config.users, seed))
        result = simulate(config, area, field, seed=seed, plan=plan)
        users = field.users_m
        best = served_users(users, best_placement(users, n, radius), radius)
        every[seed] = result.timeline[-1].served / max(best, 1)
        centres = [tuple(c) for c in field.clusters_m]
        if all(math.dist(a, b) >= 2.5 * radius for a, b in itertools.combinations(centres, 2)):
            separated[seed] = every[seed]
    took_s = time.monotonic() - start
    kind = "scattered" if args.scattered else "generated"
    print(f"{config.name}: {n} drones, R_d {radius:g} m, {args.seeds} {kind} fields in "
          f"{took_s:.1f} s")
    print(summary("every field", every))
    if separated:
        print(summary("clusters >= 2.5 R_d apart", separated))


if __name__ == "__main__":
    main()
