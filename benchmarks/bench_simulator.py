"""Time the fast simulator on the seed's Table 2 scenarios: simulated seconds per CPU second.

One run = user field + plan + simulate (no oracle). The paper campaign is 2 scenarios x 3
algorithms x 50 seeds; within 60 s on 2 cores that is 0.4 s of CPU per run at most, oracle and
all. Prints, per scenario and algorithm, the CPU time per run (mean and worst), the simulated
seconds per CPU second, and the same for quiet stretches off (every sample stepped).

    .venv/bin/python benchmarks/bench_simulator.py [--runs 5] [--time-limit 3000] [--profile]
    .venv/bin/python benchmarks/bench_simulator.py --quality [--runs 20]

``--quality`` instead checks what the brief asks of the runs, per scenario and algorithm over
seeds 1..runs: served users (at the end of the sweep for sweep-search, run to 6000 s; at the
time limit for the baselines) against the full-knowledge bound
(:func:`mission.deployment.best_placement`), the share of a 50 m grid of the area within R_d
of a track, the top speed and the closest two drones came.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import tempfile
import time
from pathlib import Path

from gcs.config_io import load_scenario
from mission.area import area_from_config
from sitl_mock.simulator import fleet_plan, simulate
from sitl_mock.user_field import generate_user_field

PROFILE_PATH = str(Path(tempfile.gettempdir()) / "bench_sim.prof")

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
SCENARIOS = ("table2-2clusters", "table2-5clusters")
ALGORITHMS = ("sweep-search", "random", "attractive")


def one_run(name: str, algorithm: str, seed: int, limit_s: float, quiet: bool) -> tuple[float,
                                                                                     float]:
    """(CPU seconds, simulated seconds) of one run, user field and plan included."""
    start = time.process_time()
    config = load_scenario(CONFIGS / f"{name}.toml")
    area = area_from_config(config.area)
    users = generate_user_field(area, config.users, seed)
    plan = fleet_plan(config, area)
    result = simulate(config, area, users, algorithm=algorithm, seed=seed, time_limit_s=limit_s,
                      plan=plan, quiet_stretches=quiet)
    return time.process_time() - start, result.ended_s


def quality(runs: int, limit_s: float) -> int:
    import numpy as np
    from scipy.spatial import cKDTree

    from mission.deployment import best_placement, served_users

    print(f"quality over seeds 1..{runs}; baselines to {limit_s:g} s, sweep-search to its end")
    print(f"{'scenario':18} {'algorithm':13} {'served/bound':>13} {'min':>6} {'coverage min':>13}"
          f" {'max speed':>10} {'min sep m':>10} {'sweep end s':>12}")
    for name in SCENARIOS:
        config = load_scenario(CONFIGS / f"{name}.toml")
        area = area_from_config(config.area)
        plan = fleet_plan(config, area)
        radius = plan.coverage_radius_m
        minx, miny, maxx, maxy = area.polygon_m.bounds
        gx, gy = np.meshgrid(np.arange(minx, maxx + 1, 50.0), np.arange(miny, maxy + 1, 50.0))
        grid = np.column_stack([gx.ravel(), gy.ravel()])
        grid = grid[[area.polygon_m.covers(_point(x, y)) for x, y in grid]]
        for algorithm in ALGORITHMS:
            ratios, covs, speeds, seps, ends = [], [], [], [], []
            for seed in range(1, runs + 1):
                users = generate_user_field(area, config.users, seed)
                sweep = algorithm == "sweep-search"
                result = simulate(config, area, users, algorithm=algorithm, seed=seed,
                                  time_limit_s=6000.0 if sweep else limit_s, plan=plan)
                bound = served_users(users.users_m,
                                     best_placement(users.users_m, len(plan.drones), radius),
                                     radius)
                at = result.sweep_done_s if sweep and result.sweep_done_s else limit_s
                ratios.append(result.served_at(at) / bound)
                dist, _ = cKDTree(result.tracks_m.reshape(-1, 2)).query(grid)
                covs.append(float((dist <= radius + 0.5).mean()))
                speeds.append(result.max_speed_m_s)
                seps.append(result.min_separation_m)
                ends.append(at)
            print(f"{name:18} {algorithm:13} {np.mean(ratios):13.4f} {min(ratios):6.3f} "
                  f"{min(covs):13.5f} {max(speeds):10.3f} {min(seps):10.1f} "
                  f"{np.mean(ends):12.0f}")
    return 0


def _point(x: float, y: float):
    from shapely.geometry import Point

    return Point(x, y)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5, help="seeds per scenario and algorithm")
    parser.add_argument("--time-limit", type=float, default=3000.0, dest="limit")
    parser.add_argument("--profile", action="store_true",
                        help="profile one sweep-search run and print the top functions")
    parser.add_argument("--quality", action="store_true",
                        help="served/bound, coverage, speed and separation over the seeds")
    args = parser.parse_args()
    if args.quality:
        return quality(args.runs, args.limit)
    if args.profile:
        cProfile.runctx("one_run('table2-5clusters', 'sweep-search', 1, args.limit, True)",
                        globals(), {"args": args, "one_run": one_run}, PROFILE_PATH)
        pstats.Stats(PROFILE_PATH).sort_stats("tottime").print_stats(15)
        return 0
    print(f"fast simulator, Table 2, time limit {args.limit:g} s, {args.runs} seeds each")
    print(f"{'scenario':18} {'algorithm':13} {'cpu/run s':>10} {'worst s':>8} "
          f"{'sim s/cpu s':>12} {'stepped cpu/run s':>18}")
    all_cpu = []
    for name in SCENARIOS:
        for algorithm in ALGORITHMS:
            cpu, sim = [], []
            for seed in range(1, args.runs + 1):
                c, s = one_run(name, algorithm, seed, args.limit, True)
                cpu.append(c)
                sim.append(s)
            stepped, _ = one_run(name, algorithm, 1, args.limit, False)
            all_cpu += cpu
            print(f"{name:18} {algorithm:13} {statistics.mean(cpu):10.3f} {max(cpu):8.3f} "
                  f"{sum(sim) / sum(cpu):12.0f} {stepped:18.3f}")
    print(f"all runs: mean {statistics.mean(all_cpu):.3f} s CPU, worst {max(all_cpu):.3f} s; "
          f"campaign of 300 runs ~ {300 * statistics.mean(all_cpu) / 2:.0f} s on 2 cores "
          "(without the oracle)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
