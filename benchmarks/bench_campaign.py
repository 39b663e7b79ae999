"""Time the whole paper campaign: Table 2 with 2 and 5 clusters x 3 algorithms x 50 seeds.

First one run of each algorithm in this process (the simulator's speed in simulated seconds per
wall second), then the campaign on ``--workers`` local processes (or ``--dask``), writing the
same outputs as ``sweepsearch campaign`` into ``--out``. Prints the wall time against the 60 s
target, the CPU time, the peak memory (this process and the largest worker, from
resource.getrusage), and the paper's claims: the served ratio at the end of the sweep, the
crossover, the ratios at 1x, 1.25x, 1.5x the sweep lower bound.

    .venv/bin/python benchmarks/bench_campaign.py [--seeds 50] [--workers 2] [--start strips]
        [--algorithms sweep-search,random,attractive] [--out runs/bench-campaign]
"""

from __future__ import annotations

import argparse
import resource
import shlex
import sys
import time
from dataclasses import replace
from pathlib import Path

from gcs.commands.campaign import (
    curves_csv,
    figure_png,
    peak_memory_mb,
    runs_csv,
    table_csv,
    table_markdown,
)
from gcs.config_io import load_area, load_scenario
from mission.config import ARCS
from sitl_mock.campaign import (
    LOWER_BOUND_MULTIPLES,
    PAPER_ALGORITHMS,
    SWEEP_FAMILY,
    CampaignScenario,
    run_campaign,
    start_positions,
)
from sitl_mock.simulator import fleet_plan, simulate
from sitl_mock.user_field import generate_user_field

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = (ROOT / "configs" / "table2-2clusters.toml", ROOT / "configs" / "table2-5clusters.toml")
TARGET_S = 60.0


def scenarios(start: str, time_limit_s: float | None,
              arc: str = "half") -> list[CampaignScenario]:
    out = []
    for path in CONFIGS:
        config = load_scenario(path).with_overrides(search={"arc": arc})
        if time_limit_s is not None:
            config = replace(config, time_limit_s=time_limit_s)
        out.append(CampaignScenario(name=path.stem, config=config,
                                    area=load_area(None, config), start=start))
    return out


def one_run_speed(sc: CampaignScenario, algorithm: str, seed: int = 1) -> tuple[float, float]:
    users = generate_user_field(sc.area, sc.config.users, seed)
    plan = fleet_plan(sc.config, sc.area)
    t0 = time.perf_counter()
    result = simulate(sc.config, sc.area, users, algorithm=algorithm, seed=seed, plan=plan,
                      start_m=start_positions(sc))
    wall = time.perf_counter() - t0
    return result.ended_s, wall


def cpu_s() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--dask", default=None, help="tcp://host:port of a Dask scheduler")
    parser.add_argument("--start", choices=("launch", "strips"), default="strips")
    parser.add_argument("--algorithms", default=",".join(PAPER_ALGORITHMS))
    parser.add_argument("--time-limit", type=float, default=None)
    parser.add_argument("--out", type=Path, default=Path("runs/bench-campaign"))
    parser.add_argument("--arc", choices=ARCS, default="half",
                        help="the search at an encounter (search.arc; default half, the paper's)")
    args = parser.parse_args()
    algorithms = tuple(a for a in args.algorithms.split(",") if a)
    scs = scenarios(args.start, args.time_limit, args.arc)

    print("one run each, table2-2clusters seed 1, in this process:")
    for a in algorithms:
        sim_s, wall = one_run_speed(scs[0], a)
        print(f"  {a:20s} {sim_s:6.0f} simulated s in {wall:5.2f} s wall -> "
              f"{sim_s / wall:7.0f} simulated s per wall s")

    done = [0]
    total = len(scs) * args.seeds

    def on_field(_: object) -> None:
        done[0] += 1
        if done[0] % 10 == 0 or done[0] == total:
            print(f"  {done[0]}/{total} fields", file=sys.stderr)

    cpu0 = cpu_s()
    t0 = time.perf_counter()
    result = run_campaign(scs, seeds=range(1, args.seeds + 1), algorithms=algorithms,
                          workers=args.workers, dask_address=args.dask, on_field=on_field)
    wall = time.perf_counter() - t0
    cpu = cpu_s() - cpu0
    command = "python " + " ".join(shlex.quote(a) for a in sys.argv)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "campaign.csv").write_text(table_csv(result), encoding="utf-8")
    (args.out / "campaign.md").write_text(table_markdown(result, command=command),
                                          encoding="utf-8")
    (args.out / "curves.csv").write_text(curves_csv(result), encoding="utf-8")
    (args.out / "runs.csv").write_text(runs_csv(result), encoding="utf-8")
    figure_png(result, args.out / "served-vs-time.png")
    own_mb, child_mb = peak_memory_mb()

    runs = len(result.runs)
    print(f"campaign: {len(scs)} scenarios x {len(algorithms)} algorithms x {args.seeds} seeds = "
          f"{runs} runs, start {args.start}, {args.workers} workers")
    verdict = "within" if wall <= TARGET_S else "OVER"
    print(f"  wall {wall:.1f} s ({verdict} the {TARGET_S:.0f} s target), CPU {cpu:.1f} s "
          f"(workers' own simulate time {sum(r.wall_s for r in result.runs):.1f} s)")
    print(f"  peak memory: {own_mb:.0f} MB this process, {child_mb:.0f} MB largest worker")
    print(f"  simulator: {result.simulated_seconds_per_wall_second():.0f} simulated s per wall s "
          "per run (campaign average)")
    for sc in scs:
        s = result.summary(sc.name)
        print(f"{sc.name}: bound {s.oracle_mean:.0f} users on average, T_lb "
              f"{s.lower_bound_s:.0f} s")
        for a, x in s.algorithms.items():
            ratios = ", ".join(f"{m:g}x {x.ratio_at[m]:.4f}" for m in LOWER_BOUND_MULTIPLES)
            line = f"  {a:20s} {ratios}; t99 {x.time_to_reach_s or float('nan'):.0f} s " \
                   f"({x.reached}/{x.runs})"
            if a in SWEEP_FAMILY:
                cross = {b: v for b, v in x.crossover_s.items()}
                line += (f"; at sweep end {x.sweep_end_ratio:.4f} (sweep done "
                         f"{x.sweep_done_s:.0f} s, {x.sweeps_unfinished} unfinished); "
                         f"crossover {cross}")
            print(line)
    print(f"outputs in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
