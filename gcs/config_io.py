"""Scenario loading at the edge: TOML files, the embedded default, and the shared CLI flags.

:mod:`mission.config` parses text; this module reads files, resolves the paths a config names
(``area.file``, ``users.file``) against the config's own folder, and applies the command-line
flags of DESIGN.md over the config. Every bad value becomes a :class:`SweepSearchError` that
names the flag (or the config key) and says how to fix it.
"""

from __future__ import annotations

import argparse
import logging
import math
import re
from collections.abc import Sequence
from dataclasses import replace
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mission.config import MAX_DRONES, ScenarioConfig, check_proportions, config_from_toml
from mission.errors import InvalidConfig, InvalidFleet, InvalidInput

if TYPE_CHECKING:
    from mission.area import OperatingArea

log = logging.getLogger(__name__)

DEFAULT_CONFIG_NAME = "demo.toml"
AREA_FORMATS = ("a GeoJSON Polygon, a KML/KMZ polygon, a QGroundControl .plan (survey polygon "
                "or inclusion fence) or a Mission Planner .poly")
# What argparse may take as a value although it starts with '-': -5, -0.5, -33.91,151.23
_NEGATIVE_VALUES = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?(,[-+]?[\d.eE+-]*)*$")

# config key -> the flag that overrides it, so an error found by validation names the flag.
FLAG_OF_KEY = {
    "radio.coverage_radius_m": "--coverage-radius",
    "fleet.speed_m_s": "--speed",
    "search.sample_period_s": "--sample-period",
    "search.threshold_users": "--threshold",
    "search.arc": "--arc",
    "fleet.drones": "--drones",
    "fleet.proportions": "--proportions",
    "fleet.launch_deg": "--launch",
    "fleet.split": "--split",
    "fleet.return_after_s": "--return-after",
}


def default_config_text() -> str:
    """The embedded default scenario (a copy of ``configs/demo.toml``)."""
    return (resources.files("gcs") / "default_configs" / DEFAULT_CONFIG_NAME).read_text("utf-8")


def default_scenario() -> ScenarioConfig:
    """The embedded default scenario the ``demo`` command flies."""
    return config_from_toml(default_config_text())


def _resolve(path_text: str | None, folder: Path) -> str | None:
    if path_text is None:
        return None
    path = Path(path_text).expanduser()
    return str(path if path.is_absolute() else (folder / path).resolve())


def load_scenario(path: str | Path | None) -> ScenarioConfig:
    """Read a TOML scenario; ``None`` gives the seed's Table 2 defaults.

    ``area.file`` and ``users.file`` are made absolute, relative to the config's folder.
    """
    if path is None:
        return ScenarioConfig()
    file = Path(path).expanduser()
    try:
        text = file.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise InvalidConfig("--config", f"{file} does not exist",
                            "give the path of a .toml") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise InvalidConfig("--config", f"cannot read {file} ({exc})", "give a readable UTF-8 .toml"
                            ) from exc
    try:
        config = config_from_toml(text)
    except InvalidConfig as exc:
        raise InvalidConfig(f"{file.name}: {exc.field}", exc.problem, exc.fix) from exc
    folder = file.resolve().parent
    area = replace(config.area, file=_resolve(config.area.file, folder))
    users = replace(config.users, file=_resolve(config.users.file, folder))
    return replace(config, area=area, users=users)


def add_common_flags(parser: argparse.ArgumentParser, *, fleet: bool = True) -> None:
    """The flags DESIGN.md lists; each overrides its config key wherever it applies.

    Values are kept as text here and checked by :func:`scenario_from_args`, so a bad value
    gives one error line naming the flag and the fix. ``--launch -33.91,151.23`` (with a
    space) is accepted too: argparse would take the value for an unknown option, so the
    parser's negative-number pattern is widened to comma-separated numbers.
    """
    if hasattr(parser, "_negative_number_matcher"):
        parser._negative_number_matcher = _NEGATIVE_VALUES
    parser.add_argument("--config", metavar="C.toml",
                        help="scenario TOML (default: the seed's Table 2 values)")
    parser.add_argument("--coverage-radius", metavar="M", dest="coverage_radius",
                        help="coverage radius R_d of one drone, metres")
    parser.add_argument("--speed", metavar="M_S", help="cruise ground speed, m/s")
    parser.add_argument("--sample-period", metavar="S", dest="sample_period",
                        help="user-count sample period T_s, seconds")
    parser.add_argument("--threshold", metavar="USERS",
                        help="encounter threshold eps_th, users between two samples")
    parser.add_argument("--arc", metavar="HOW",
                        help="the search at an encounter: half (the paper's half circle; "
                             "default) or side (the quarter circle on the side of the lane "
                             "not yet known, where one is)")
    if fleet:
        parser.add_argument("--drones", metavar="N", help="number of drones")
        parser.add_argument("--proportions", metavar="P1,P2,..",
                            help="share of the area per drone, summing to 1 (default: equal)")
        parser.add_argument("--launch", metavar="LAT,LON",
                            help="launch point in degrees, e.g. --launch=-33.91,151.23 "
                             "(default: the config's, else the area's south-west corner)")
        parser.add_argument("--split", metavar="HOW",
                            help="how the area is shared: strips (the paper's strips of "
                                 "p_i A, whole lanes each; default), lanes (one zigzag of "
                                 "the whole area cut into lengths p_i L; convex areas) or "
                                 "auto (whichever ends the sweep earlier)")
        parser.add_argument("--return-after", metavar="S", dest="return_after",
                            help="stay deployed S seconds, then fly home in altitude layers "
                                 "and land one drone at a time (default: stay deployed)")


def add_area_flag(parser: argparse.ArgumentParser, *, default: str) -> None:
    """``--area FILE``, the same in every command that takes it (formats: :mod:`gcs.area_io`)."""
    parser.add_argument("--area", metavar="AREA",
                        help=f"operating area: {AREA_FORMATS} (default: {default})")
    parser.add_argument("--no-fly", metavar="FILE", dest="no_fly", action="append",
                        help="no-fly zones to keep out of: GeoJSON polygons (a Feature's "
                             "buffer_m property grows its zone) or a QGroundControl .plan's "
                             "exclusion fences; may be given more than once")


def parse_float(text: str, field: str, *, unit: str, positive: bool = True) -> float:
    """A finite number from a flag; ``positive`` also refuses 0 and negatives."""
    try:
        value = float(text)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(field, f"{text!r} is not a number", f"give a number in {unit}") from exc
    if not math.isfinite(value):
        raise InvalidInput(field, f"{text!r} is not finite", f"give a number in {unit}")
    if positive and value <= 0:
        raise InvalidInput(field, f"must be > 0, got {text}", f"give a positive number in {unit}")
    if not positive and value < 0:
        raise InvalidInput(field, f"must be >= 0, got {text}", f"give a number >= 0 in {unit}")
    return value


MIN_SPEEDUP = 0.1
MAX_SPEEDUP = 100.0
"""The mock ticks at best every 2 ms of wall time: at 100x a drone at 10 m/s moves 2 m a tick,
inside the 5 m waypoint acceptance radius; much faster it would step past waypoints (and 1e9
hung the fleet). Below 0.1x a 1.5 s protocol timeout takes 15 s of wall time."""


def parse_speedup(text: str, field: str = "--speedup") -> float:
    """A simulator speedup (the vehicles' clock over the wall clock) in its allowed range."""
    value = parse_float(text, field, unit="times real time")
    if not MIN_SPEEDUP <= value <= MAX_SPEEDUP:
        raise InvalidInput(field, f"must be in {MIN_SPEEDUP:g}..{MAX_SPEEDUP:g}, got {text}",
                           f"give a speedup in {MIN_SPEEDUP:g}..{MAX_SPEEDUP:g} times real time")
    return value


def parse_drones(text: str, field: str = "--drones") -> int:
    try:
        value = int(text)
    except (TypeError, ValueError) as exc:
        raise InvalidFleet(field, f"{text!r} is not a whole number",
                           f"give a drone count in 1..{MAX_DRONES}") from exc
    if not 1 <= value <= MAX_DRONES:
        raise InvalidFleet(field, f"must be in 1..{MAX_DRONES}, got {value}",
                           f"give a drone count in 1..{MAX_DRONES}")
    return value


def parse_proportions(text: str, field: str = "--proportions") -> tuple[float, ...]:
    """``0.5,0.3,0.2`` -> (0.5, 0.3, 0.2); the count and sum are checked against the fleet."""
    parts = [p.strip() for p in text.split(",")]
    try:
        values = tuple(float(p) for p in parts)
    except ValueError as exc:
        raise InvalidFleet(field, f"{text!r} is not a list of numbers",
                           "write the shares as P1,P2,.. e.g. 0.5,0.3,0.2") from exc
    return values


def parse_latlon(text: str, field: str) -> tuple[float, float]:
    """``LAT,LON`` in degrees -> (lat, lon); south and west are negative.

    A value whose latitude is outside [-90, 90] while its longitude would fit there is
    reported as swapped.
    """
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) != 2:
        raise InvalidInput(field, f"{text!r} is not LAT,LON",
                           f"write {field}=LAT,LON in degrees, e.g. {field}=-33.91,151.23")
    try:
        lat, lon = float(parts[0]), float(parts[1])
    except ValueError as exc:
        raise InvalidInput(field, f"{text!r} is not two numbers",
                           f"write {field}=LAT,LON in degrees, e.g. {field}=-33.91,151.23"
                           ) from exc
    if not (math.isfinite(lat) and math.isfinite(lon)):
        raise InvalidInput(field, f"{text!r} is not finite", "give LAT,LON in degrees")
    if not -90.0 <= lat <= 90.0:
        if -90.0 <= lon <= 90.0 and -180.0 <= lat <= 180.0:
            raise InvalidInput(field, f"latitude {lat:g} is out of range (lat and lon swapped?)",
                               "write LAT first, then LON")
        raise InvalidInput(field, f"latitude {lat:g} is out of range",
                           "give a latitude in [-90, 90]")
    if not -180.0 <= lon <= 180.0:
        raise InvalidInput(field, f"longitude {lon:g} is out of range",
                           "give a longitude in [-180, 180]")
    return lat, lon


def _flag(args: argparse.Namespace | None, name: str) -> Any:
    return getattr(args, name, None)


def scenario_from_args(args: argparse.Namespace) -> ScenarioConfig:
    """The ``--config`` scenario (or Table 2) with the common flags applied over it."""
    config = load_scenario(_flag(args, "config"))
    fleet: dict[str, Any] = {}
    radio: dict[str, Any] = {}
    search: dict[str, Any] = {}
    if _flag(args, "coverage_radius") is not None:
        radio["coverage_radius_m"] = parse_float(args.coverage_radius, "--coverage-radius",
                                                 unit="metres")
    if _flag(args, "speed") is not None:
        fleet["speed_m_s"] = parse_float(args.speed, "--speed", unit="m/s")
    if _flag(args, "sample_period") is not None:
        search["sample_period_s"] = parse_float(args.sample_period, "--sample-period",
                                                unit="seconds")
    if _flag(args, "threshold") is not None:
        search["threshold_users"] = parse_float(args.threshold, "--threshold", unit="users",
                                                positive=False)
    if _flag(args, "arc") is not None:
        search["arc"] = args.arc
    drones = config.fleet.drones
    if _flag(args, "drones") is not None:
        drones = parse_drones(args.drones)
        fleet["drones"] = drones
    if _flag(args, "proportions") is not None:
        proportions = parse_proportions(args.proportions)
        try:
            check_proportions(proportions, drones, key="--proportions")
        except InvalidConfig as exc:
            raise InvalidFleet(exc.field, exc.problem, exc.fix) from exc
        fleet["proportions"] = proportions
    elif "drones" in fleet and config.fleet.proportions is not None and len(
            config.fleet.proportions) != drones:
        log.info("--drones %d: the config's %d proportions do not apply, using equal shares",
                 drones, len(config.fleet.proportions))
        fleet["proportions"] = None
    if _flag(args, "launch") is not None:
        fleet["launch_deg"] = parse_latlon(args.launch, "--launch")
    if _flag(args, "split") is not None:
        fleet["split"] = args.split
    if _flag(args, "return_after") is not None:
        fleet["return_after_s"] = parse_float(args.return_after, "--return-after",
                                              unit="seconds", positive=False)
    try:
        return config.with_overrides(fleet=fleet, radio=radio, search=search)
    except InvalidConfig as exc:
        flag = FLAG_OF_KEY.get(exc.field)
        if flag is None:
            raise
        raise InvalidConfig(flag, exc.problem, exc.fix) from exc


def load_area(args: argparse.Namespace | None, config: ScenarioConfig) -> OperatingArea:
    """The operating area: ``--area FILE`` when given, else the config's ``[area]``.

    The file (``--area`` or ``area.file``) may be GeoJSON, KML/KMZ, a QGroundControl ``.plan``
    or a Mission Planner ``.poly`` (:mod:`gcs.area_io`). ``--convex-hull`` (or
    ``area.allow_convex_hull``) replaces a non-convex polygon by its convex hull instead of
    refusing it.
    """
    from gcs.area_io import read_area
    from mission.area import area_from_config

    allow_hull = bool(_flag(args, "convex_hull")) or config.area.allow_convex_hull
    area_path = _flag(args, "area")
    if area_path is not None:
        area = read_area(area_path, field="--area", allow_convex_hull=allow_hull)
    elif config.area.file is not None:
        area = read_area(config.area.file, field="area.file", allow_convex_hull=allow_hull)
    else:
        area = area_from_config(replace(config.area, allow_convex_hull=allow_hull))
    return with_no_fly_files(area, _flag(args, "no_fly") or ())


def with_no_fly_files(area: OperatingArea, paths: Sequence[str]) -> OperatingArea:
    """The area with the zones of every ``--no-fly FILE`` (:func:`gcs.area_io.read_no_fly`)."""
    from gcs.area_io import read_no_fly
    from mission.area import with_no_fly

    zones = [z for path in paths for z in read_no_fly(path)]
    return with_no_fly(area, zones, field="--no-fly") if zones else area
