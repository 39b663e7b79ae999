"""``sweepsearch simulate``: one run of the fast simulator: result.json, tracks.csv and the report.

    sweepsearch simulate --area AREA [--users U.csv] --drones N [--proportions ..]
        [--launch=LAT,LON] --algorithm sweep-search|random|attractive --seed S
        --time-limit T --out DIR [--config C.toml] [common flags]

Without ``--users`` the users come from the config's ``users.file`` or, if none, from its
generator (seed section 4) with the seed; they are written to ``DIR/users.csv`` either way, so
the run can be repeated. The report (``report.html`` with its interactive map, ``report.md``
and the two figures, :func:`gcs.report.write_report`) is written as for a flown run.
Everything is checked before anything is written, and the outputs land
in ``DIR`` together or not at all.
"""

from __future__ import annotations

import argparse
import logging
import time
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from gcs.config_io import (
    add_area_flag,
    add_common_flags,
    load_area,
    parse_float,
    scenario_from_args,
)
from gcs.output_dir import check_target, staged_output
from mission.config import ScenarioConfig
from mission.errors import InvalidInput, InvalidUsers

if TYPE_CHECKING:  # the simulator, numpy, shapely, rich: imported where used (a fast --help)
    from rich.table import Table

    from mission.area import OperatingArea
    from sitl_mock.simulator import SimulationResult
    from sitl_mock.user_field import UserField

# mission.strategies.ALGORITHMS, spelled out so the parser needs no strategy module (a test
# holds the two equal).
ALGORITHMS = ("sweep-search", "random", "attractive")

log = logging.getLogger(__name__)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="run the fast simulator once: result.json, tracks.csv and report.html",
        description=__doc__.splitlines()[0],
    )
    add_area_flag(p, default="the config's [area]")
    p.add_argument("--convex-hull", dest="convex_hull", action="store_true",
                   help="sweep the convex hull of a non-convex area instead of the area "
                        "itself (holes and no-fly zones are still kept out of)")
    p.add_argument("--users", metavar="U.csv",
                   help="users as CSV with a header lat,lon (default: drawn from the config's "
                        "generator with the seed)")
    p.add_argument("--algorithm", default="sweep-search", metavar="|".join(ALGORITHMS),
                   help="search strategy (default: sweep-search)")
    p.add_argument("--seed", metavar="S", help="random seed (default: the config's seed)")
    p.add_argument("--time-limit", dest="time_limit", metavar="T",
                   help="simulated seconds from launch (default: the config's time_limit_s)")
    p.add_argument("--no-oracle", dest="oracle", action="store_false",
                   help="skip the full-knowledge reference placement in result.json")
    p.add_argument("--out", metavar="DIR", required=True,
                   help="output folder (created if missing; existing files of other names stay)")
    add_common_flags(p)
    p.set_defaults(run=run)


def _seed(text: str | None, default: int) -> int:
    if text is None:
        return default
    try:
        return int(text)
    except ValueError:
        raise InvalidInput("--seed", f"{text!r} is not a whole number",
                           "give an integer seed, e.g. --seed 7") from None


def _algorithm(text: str) -> str:
    if text not in ALGORITHMS:
        raise InvalidInput("--algorithm", f"unknown algorithm {text!r}",
                           f"use one of {', '.join(ALGORITHMS)}")
    return text


def load_users(path: str | None, config: ScenarioConfig, area: OperatingArea, seed: int,
               *, field: str = "--users") -> UserField:
    """Users from a CSV (``--users`` or the config's ``users.file``) or drawn with ``seed``."""
    from sitl_mock.user_field import generate_user_field, load_users_csv

    if path is None and config.users.file is not None:
        path, field = config.users.file, "users.file"
    if path is None:
        return generate_user_field(area, config.users, seed)
    file = Path(path).expanduser()
    try:
        text = file.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InvalidUsers(field, f"{file} does not exist", "give the path of a lat,lon CSV"
                           ) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InvalidUsers(field, f"cannot read {file} ({exc})", "give a readable UTF-8 CSV"
                           ) from None
    return load_users_csv(text, area.frame, area, cluster_radius_m=config.users.cluster_radius_m,
                          source=f"{field} {file.name}")


def _summary(result: SimulationResult, out: Path, oracle: int | None, wall_s: float,
             config: ScenarioConfig) -> Table:
    from rich.table import Table

    table = Table(title=f"simulate {result.algorithm} (seed {result.seed}) -> {out}")
    table.add_column("")
    table.add_column("value", justify="right")
    last = result.timeline[-1] if result.timeline else None
    table.add_row("users served at the end", str(last.served if last else 0))
    if result.estimated_served is not None:
        table.add_row("  as estimated from the samples", f"{result.estimated_served:.0f}")
    if oracle is not None:
        table.add_row("full-knowledge placement", str(oracle))
    table.add_row("clusters found", str(result.clusters_found))
    table.add_row("sweep done at", "-" if result.sweep_done_s is None
                  else f"{result.sweep_done_s:.0f} s")
    table.add_row("simulated", f"{result.ended_s:.0f} s in {wall_s:.2f} s wall")
    table.add_row("max speed", f"{result.max_speed_m_s:.2f} m/s")
    table.add_row("closest two drones", f"{result.min_separation_m:.1f} m")
    av = config.avoidance
    pair = result.closest_pair(2.0 * config.fleet.acceptance_radius_m, av.vertical_separation_m)
    if pair is not None:  # issue 13's rule: away from home, less than the vertical separation
        d, (a, b), t = pair
        table.add_row("  away from home", f"{d:.1f} m, drones {a + 1} and {b + 1} "
                      f"({result.phase_at(a, t)}, {result.phase_at(b, t)}) at {t:.0f} s; "
                      f"{result.separation_holds} separation hold(s)")
    return table


def run(args: argparse.Namespace) -> int:
    out = check_target(Path(args.out))
    algorithm = _algorithm(args.algorithm)
    config = scenario_from_args(args)
    seed = _seed(args.seed, config.seed)
    if args.time_limit is not None:
        config = replace(config, time_limit_s=parse_float(args.time_limit, "--time-limit",
                                                          unit="seconds"))
    config = replace(config, seed=seed)
    area = load_area(args, config)
    users = load_users(args.users, config, area, seed)
    from rich.console import Console

    from gcs.report import simulation_tracks, write_report
    from gcs.result_io import write_result_json, write_tracks_csv, write_users_csv
    from mission.deployment import best_placement, served_users
    from sitl_mock.simulator import simulate

    start = time.perf_counter()
    result = simulate(config, area, users, algorithm=algorithm, seed=seed)
    wall_s = time.perf_counter() - start
    oracle = None
    if args.oracle:
        placement = best_placement(users.users_m, result.drones, result.coverage_radius_m)
        oracle = served_users(users.users_m, placement, result.coverage_radius_m)
    with staged_output(out) as staging:
        data = write_result_json(staging / "result.json", result, area.frame, users=users,
                                 full_knowledge_served=oracle)
        write_tracks_csv(staging / "tracks.csv", result, area.frame)
        write_users_csv(staging / "users.csv", users)
        tracks, phases = simulation_tracks(result, area.frame)
        write_report(staging, plan=result.plan, result=data, users=users, tracks=tracks,
                     phases=phases)
    Console().print(_summary(result, out, oracle, wall_s, config))
    return 0
