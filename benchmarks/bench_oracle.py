"""Time the full-knowledge oracle (mission.deployment.best_placement) on the Table 2 field.

Table 2: a 10 km square, R_d = 500 m, 5 drones, clusters of R_c = 250 m at lambda_c = 0.02 /m^2
(about 3927 users each) and lambda_nc = 3e-6 /m^2 background (about 300 users); 2 and 5 clusters,
50 runs each. Prints the time per call and how many users the oracle serves against every
clustered user (the clusters are disjoint and each fits in one disk, so n >= k disks can serve
all of them).

    .venv/bin/python benchmarks/bench_oracle.py [--runs 50]
"""

from __future__ import annotations

import argparse
import statistics
import time
from types import SimpleNamespace

import numpy as np
from shapely.geometry import box

from mission.config import UsersConfig
from mission.deployment import best_placement, served_users
from mission.frame import LocalFrame
from sitl_mock.user_field import generate_user_field

R_D_M = 500.0
DRONES = 5


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=50)
    args = parser.parse_args()
    area = SimpleNamespace(polygon_m=box(-5000, -5000, 5000, 5000), frame=LocalFrame(0.0, 0.0))
    print(f"oracle on Table 2 fields: {DRONES} disks of R_d = {R_D_M:g} m, {args.runs} runs")
    worst = 0.0
    for clusters in (2, 5):
        cfg = UsersConfig(clusters=clusters)
        times, users, served, clustered, short = [], [], [], [], 0
        for seed in range(args.runs):
            field = generate_user_field(area, cfg, seed)
            t0 = time.perf_counter()
            placed = best_placement(field.users_m, DRONES, R_D_M)
            times.append(time.perf_counter() - t0)
            in_cluster = field.users_m[
                np.linalg.norm(
                    field.users_m[:, None, :] - field.clusters_m[None, :, :], axis=-1
                ).min(axis=1)
                <= field.cluster_radius_m
            ]
            got_clustered = served_users(in_cluster, placed, R_D_M)
            short += got_clustered < len(in_cluster)
            users.append(field.size)
            served.append(served_users(field.users_m, placed, R_D_M))
            clustered.append(len(in_cluster))
        worst = max(worst, max(times))
        print(
            f"{clusters} clusters: users {statistics.mean(users):.0f} "
            f"(min {min(users)}, max {max(users)}); "
            f"time mean {statistics.mean(times) * 1e3:.0f} ms, "
            f"median {statistics.median(times) * 1e3:.0f} ms, max {max(times) * 1e3:.0f} ms; "
            f"served mean {statistics.mean(served):.0f}, clustered users mean "
            f"{statistics.mean(clustered):.0f}; runs missing a clustered user: {short}"
        )
    print(f"worst call {worst * 1e3:.0f} ms (target < 300 ms)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
