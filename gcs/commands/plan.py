"""``sweepsearch plan``: split an area among drones, lay the sweeps, write every export.

    sweepsearch plan --area AREA --drones N [--proportions p1,..] [--launch=LAT,LON]
                     [--convex-hull] [--config C.toml] [--autopilot ardupilot|px4] --out DIR

Without ``--area`` the config's ``[area]`` is used. Everything is checked before anything is
written, and the outputs land in ``DIR`` together or not at all (:mod:`gcs.output_dir`).
"""

from __future__ import annotations

import argparse
import logging
import re
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from gcs.config_io import add_area_flag, add_common_flags, load_area, scenario_from_args
from gcs.output_dir import check_target, staged_output
from mission.config import ScenarioConfig
from mission.errors import InvalidArea

log = logging.getLogger(__name__)
_DRONE_FILE = re.compile(r"drone-(\d+)\.(plan|waypoints)")

if TYPE_CHECKING:  # numpy, shapely, pyproj, scipy, rich: imported where used (a fast --help)
    from rich.table import Table

    from mission.area import OperatingArea
    from mission.feasibility import PlanWarning
    from mission.plan import FleetPlan

# gcs.exports.qgc_plan.FIRMWARE_TYPES' keys, spelled out so the parser needs no gcs.exports.
AUTOPILOTS = ("ardupilot", "px4")


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "plan",
        help="split an area among drones and write QGC/WPL/KML/GeoJSON plans",
        description="Split an area among drones, lay the sweeps, write every export.",
    )
    add_area_flag(p, default="the config's [area]")
    p.add_argument("--convex-hull", dest="convex_hull", action="store_true",
                   help="sweep the convex hull of a non-convex area instead of the area "
                        "itself (holes and no-fly zones are still kept out of)")
    p.add_argument("--autopilot", choices=AUTOPILOTS, default="ardupilot",
                   help="firmwareType written into the .plan files (default: ardupilot)")
    p.add_argument("--out", metavar="DIR", required=True,
                   help="output folder (created if missing; existing files of other names stay)")
    p.add_argument("--force", action="store_true",
                   help="plan an area the fleet needs more than a day to sweep")
    add_common_flags(p)
    p.set_defaults(run=run)


def build_plan(args: argparse.Namespace) -> tuple[FleetPlan, str, list[PlanWarning]]:
    """The fleet plan the flags and config describe, the scenario's name, and its warnings.

    A plan the busiest drone needs more than a day for is refused unless ``--force``.
    """
    config = scenario_from_args(args)
    area = load_area(args, config)
    from mission.channel import radius_and_altitude  # after the flags: bad ones answered at once
    from mission.feasibility import check_one_day, endurance_warnings, launch_warnings

    radius_m, altitude_m = radius_and_altitude(config.radio, config.fleet.altitude_m)
    area_field = "--area" if getattr(args, "area", None) is not None else "area"
    launch_field = "--launch" if getattr(args, "launch", None) is not None else "fleet.launch_deg"
    try:
        plan = _plan_fleet(args, config, area, radius_m, altitude_m, launch_field=launch_field)
        check_one_day(plan, force=bool(getattr(args, "force", False)), field=area_field)
    except InvalidArea as exc:
        if exc.field != "area":
            raise
        raise InvalidArea(area_field, exc.problem, exc.fix) from exc
    warnings = [*endurance_warnings(plan, config.fleet.battery_capacity_s),
                *launch_warnings(plan, config.fleet.launch_deg, field=launch_field)]
    return plan, config.name, warnings


def _plan_fleet(args: argparse.Namespace, config: ScenarioConfig, area: OperatingArea,
                radius_m: float, altitude_m: float, *, launch_field: str) -> FleetPlan:
    from mission.plan import plan_fleet

    return plan_fleet(
        area,
        drones=config.fleet.drones,
        proportions=config.fleet.proportions,
        launch_deg=config.fleet.launch_deg,
        coverage_radius_m=radius_m,
        lane_spacing_m=config.search.lane_spacing_m,
        altitude_m=altitude_m,
        speed_m_s=config.fleet.speed_m_s,
        split=config.fleet.split,
        split_field="--split" if getattr(args, "split", None) is not None else "fleet.split",
        drones_field="--drones" if args.drones is not None else "fleet.drones",
        proportions_field="--proportions" if args.proportions is not None
        else "fleet.proportions",
        launch_field=launch_field,
    )


def _summary(plan: FleetPlan, out: Path) -> Table:
    from rich.table import Table

    table = Table(title=f"plan -> {out}", caption=(
        f"lanes at {plan.sweep_direction_deg:.1f} deg, spacing {plan.lane_spacing_m:.0f} m, "
        f"R_d {plan.coverage_radius_m:.0f} m, altitude {plan.altitude_m:.0f} m"))
    for heading in ("drone", "share", "area km2", "lanes", "turns", "path km", "time min"):
        table.add_column(heading, justify="right")
    for d in plan.drones:
        table.add_row(str(d.drone + 1), f"{d.sub_area.proportion:.3f}",
                      f"{d.sub_area.area_m2 / 1e6:.3f}", str(d.lanes), str(d.turns),
                      f"{d.path_length_m / 1000:.2f}", f"{d.estimated_time_s / 60:.1f}")
    return table


def remove_stale_drone_files(out: Path, drones: int) -> list[Path]:
    """``drone-K.plan`` / ``drone-K.waypoints`` with K > ``drones``: left by a bigger plan."""
    stale = []
    for path in sorted(out.glob("drone-*")):
        match = _DRONE_FILE.fullmatch(path.name)
        if match and int(match.group(1)) > drones and path.is_file():
            path.unlink()
            stale.append(path)
    return stale


def run(args: argparse.Namespace) -> int:
    out = check_target(Path(args.out))
    plan, name, warnings = build_plan(args)
    from rich.console import Console  # after the checks: bad input is answered at once

    from gcs.exports import FIRMWARE_TYPES, write_plan_outputs

    for warning in warnings:
        sys.stderr.write(f"sweepsearch plan: warning: {warning.message}\n")
    with staged_output(out) as staging:
        write_plan_outputs(plan, staging, name=name, firmware_type=FIRMWARE_TYPES[args.autopilot],
                           warnings=warnings)
    # Only after the new files are in: an old drone-3.plan beside a 2-drone plan.json misleads.
    for path in remove_stale_drone_files(out, len(plan.drones)):
        log.info("removed %s, left by an earlier plan with more drones", path.name)
    Console().print(_summary(plan, out))
    return 0
