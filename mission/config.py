"""Scenario configuration: TOML text loaded once into frozen, validated dataclasses.

Every default is the seed's Table 2 (a 10 km square, 5 drones at 10 m/s, T_s = 0.5 s,
R_c = 250 m, R_d = 500 m, lambda_c = 0.02 /m^2, lambda_nc = 3e-6 /m^2, eps_th = 10 users).
Errors name the key and the fix (:class:`InvalidConfig`). Reading files is the caller's job:
this module only parses text and dictionaries.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

from mission.errors import InvalidConfig

ENVIRONMENTS = ("suburban", "urban", "dense_urban", "highrise_urban")

SPLITS = ("strips", "lanes", "auto")
ARCS = ("half", "side")
"""The search flown at an encounter: the seed's half circle, or a side search where one side of
the lane is known (:func:`mission.search_arc.open_side`)."""
"""How the area is shared between the drones (:func:`mission.plan.plan_fleet`'s ``split``)."""
# Bounds on the numbers a user sets (issue 9: 1e-9 s or 100,000 drones hung every command).
MAX_DRONES = 100
"""Drones are MAVLink systems 1..N, which must stay below the emulator's stand-in id (200) and
the ground station's (255); a 100-drone plan already takes some ten seconds."""
MIN_SAMPLE_PERIOD_S = 0.1
"""The emulator asks positions at 4 per T_s: 40 Hz at 0.1 s, under the mock's 50 Hz stream cap
and about a third of a 57600-baud radio."""
MAX_SAMPLE_PERIOD_S = 60.0
"""At 10 m/s samples 60 s apart are 600 m apart, wider than a cluster: none would be seen."""
MAX_ALTITUDE_M = 5000.0
"""Above the service ceiling of any multirotor base station (and far above every airspace
limit); MAVLink carries altitudes in mm as int32, at most 2,147 km."""


@dataclass(frozen=True, kw_only=True)
class AreaConfig:
    """Where the operating area comes from: exactly one of vertices, file or a rectangle."""

    vertices_deg: tuple[tuple[float, float], ...] | None = None  # (lat, lon) pairs
    file: str | None = None  # GeoJSON, KML/KMZ, QGC .plan or .poly, relative to the config
    centre_deg: tuple[float, float] | None = None  # rectangle centre (lat, lon)
    width_m: float = 10_000.0  # rectangle east-west size
    height_m: float = 10_000.0  # rectangle north-south size
    allow_convex_hull: bool = False


@dataclass(frozen=True, kw_only=True)
class FleetConfig:
    drones: int = 5
    proportions: tuple[float, ...] | None = None  # equal shares when None
    launch_deg: tuple[float, float] | None = None  # (lat, lon); area's south-west corner if None
    speed_m_s: float = 10.0
    max_accel_m_s2: float = 2.5
    altitude_m: float | None = None  # flight altitude; h* from the radio model when None
    acceptance_radius_m: float = 5.0
    battery_capacity_s: float = 4 * 3600.0  # endurance at cruise
    # how the area is shared (mission.plan.SPLITS): "strips", the seed's decomposition,
    # "lanes", one zigzag of the whole area cut by length (mission.lane_split), or "auto",
    # whichever of the two ends the sweep earlier
    split: str = "strips"
    # hover this long on the deployment spots, then fly home and land (mission.recovery);
    # None: stay deployed
    return_after_s: float | None = None


@dataclass(frozen=True, kw_only=True)
class RadioConfig:
    """R_d given directly, or derived from the A2G model (seed eq. 1-4)."""

    coverage_radius_m: float | None = 500.0
    environment: str = "urban"
    frequency_hz: float = 2.0e9
    path_loss_threshold_db: float = 100.0


@dataclass(frozen=True, kw_only=True)
class SearchConfig:
    sample_period_s: float = 0.5  # T_s
    threshold_users: float = 10.0  # eps_th
    lane_spacing_m: float | None = None  # 2 * R_d when None
    arc_step_m: float = 5.0  # sample spacing along the search arc
    # "half", the seed's half circle at every encounter, or "side": where one side of the lane
    # is already known, the quarter circle on the other side (mission.search_arc.open_side)
    arc: str = "half"
    users_gap_warn_s: float = 30.0  # a drone this long without a user count: warned of
    balance: bool = True  # balanced sweeps: a drone done takes over the end of a slower one's path
    refine_deployment: bool = True  # each drone climbs the user count at its spot (spot_refinement)
    # refined, the drones' counts check the deployment and it is chosen again (mission.verification)
    verify_deployment: bool = True


@dataclass(frozen=True, kw_only=True)
class AvoidanceConfig:
    d_safe_m: float = 30.0
    margin_m: float = 10.0  # d*_margin
    shared_position_radius_m: float = 10.0  # r_s; d_safe > 2 r_s (seed eq. 12)
    horizon_s: float = 30.0  # only conflicts closer in time than this are acted on
    vertical_separation_m: float = 15.0  # between the climb-out layers of a shared launch


@dataclass(frozen=True, kw_only=True)
class UsersConfig:
    """The user-field generator of seed section 4, or a CSV of lat,lon."""

    clusters: int = 2
    cluster_radius_m: float = 250.0  # R_c
    cluster_density_per_m2: float = 0.02  # lambda_c
    background_density_per_m2: float = 3e-6  # lambda_nc
    file: str | None = None


@dataclass(frozen=True, kw_only=True)
class MavlinkConfig:
    """Mission-protocol timing (MAVLink spec defaults) and link supervision."""

    mission_timeout_s: float = 1.5
    mission_item_timeout_s: float = 0.25
    mission_retries: int = 5
    command_timeout_s: float = 1.5
    command_retries: int = 5
    heartbeat_period_s: float = 1.0
    link_lost_after_s: float = 5.0
    arm_retry_s: float = 2.0
    arm_attempts: int = 10
    users_component: int = 25  # the user-count payload's MAVLink component (MAV_COMP_ID_USER1)


@dataclass(frozen=True, kw_only=True)
class ScenarioConfig:
    name: str = "table2"
    seed: int = 1
    time_limit_s: float = 3000.0
    area: AreaConfig = field(default_factory=AreaConfig)
    fleet: FleetConfig = field(default_factory=FleetConfig)
    radio: RadioConfig = field(default_factory=RadioConfig)
    search: SearchConfig = field(default_factory=SearchConfig)
    avoidance: AvoidanceConfig = field(default_factory=AvoidanceConfig)
    users: UsersConfig = field(default_factory=UsersConfig)
    mavlink: MavlinkConfig = field(default_factory=MavlinkConfig)

    def with_overrides(self, **sections: Mapping[str, Any]) -> ScenarioConfig:
        """A copy with some keys replaced, validated again (used for CLI flags)."""
        changed: dict[str, Any] = {}
        for section, values in sections.items():
            if values:
                changed[section] = replace(getattr(self, section), **values)
        out = replace(self, **changed)
        validate(out)
        return out


_SECTIONS: dict[str, type] = {
    "area": AreaConfig,
    "fleet": FleetConfig,
    "radio": RadioConfig,
    "search": SearchConfig,
    "avoidance": AvoidanceConfig,
    "users": UsersConfig,
    "mavlink": MavlinkConfig,
}
_TOP_KEYS = {"name": str, "seed": int, "time_limit_s": float}


def _fix_type(key: str, value: Any, default: Any) -> Any:
    """Coerce a TOML value to the type of the dataclass default, or raise naming the key."""
    if isinstance(value, list):
        try:
            return tuple(tuple(v) if isinstance(v, list) else v for v in value)
        except TypeError as exc:
            raise InvalidConfig(key, f"cannot read {value!r}", "give a list of numbers") from exc
    if isinstance(default, bool) or default is None and isinstance(value, bool):
        if not isinstance(value, bool):
            raise InvalidConfig(key, f"{value!r} is not true/false", "write true or false")
        return value
    if isinstance(default, float) or (default is None and isinstance(value, int | float)):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InvalidConfig(key, f"{value!r} is not a number", "give a number")
        return float(value)
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise InvalidConfig(key, f"{value!r} is not an integer", "give a whole number")
        return value
    if isinstance(default, str) or default is None:
        if not isinstance(value, str | int | float):
            raise InvalidConfig(
                key, f"{value!r} has the wrong type", "see configs/field-template.toml"
            )
        return value
    return value


def config_from_dict(data: Mapping[str, Any]) -> ScenarioConfig:
    """Build and validate a :class:`ScenarioConfig` from parsed TOML."""
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key in _TOP_KEYS:
            kwargs[key] = _fix_type(key, value, _TOP_KEYS[key]())
        elif key in _SECTIONS:
            if not isinstance(value, Mapping):
                raise InvalidConfig(key, "must be a table", f"write it as [{key}]")
            cls = _SECTIONS[key]
            defaults = cls()
            section: dict[str, Any] = {}
            for sub, subval in value.items():
                names = [f.name for f in fields(cls)]
                if sub not in names:
                    known = ", ".join(names)
                    raise InvalidConfig(f"{key}.{sub}", "unknown key", f"use one of: {known}")
                section[sub] = _fix_type(f"{key}.{sub}", subval, getattr(defaults, sub))
            kwargs[key] = cls(**section)
        else:
            known = ", ".join([*_TOP_KEYS, *_SECTIONS])
            raise InvalidConfig(key, "unknown key", f"use one of: {known}")
    config = ScenarioConfig(**kwargs)
    validate(config)
    return config


def config_from_toml(text: str) -> ScenarioConfig:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InvalidConfig("config", f"not valid TOML ({exc})", "fix the TOML syntax") from exc
    return config_from_dict(data)


def _positive(key: str, value: float | None, *, allow_none: bool = False) -> None:
    if value is None and allow_none:
        return
    if value is None or not math.isfinite(value) or value <= 0:
        raise InvalidConfig(key, f"must be a positive number, got {value!r}", "give a value > 0")


def _latlon(key: str, value: Any) -> None:
    if value is None:
        return
    if len(value) != 2 or not all(isinstance(v, int | float) for v in value):
        raise InvalidConfig(key, f"{value!r} is not [lat, lon]", "write [lat, lon] in degrees")
    lat, lon = value
    if not -90 <= lat <= 90 or not -180 <= lon <= 180:
        raise InvalidConfig(
            key, f"{value!r} is out of range", "latitude in [-90, 90], longitude in [-180, 180]"
        )


def validate(c: ScenarioConfig) -> None:
    """Check every rule; raise :class:`InvalidConfig` on the first violation."""
    _positive("time_limit_s", c.time_limit_s)
    a = c.area
    given = [a.vertices_deg is not None, a.file is not None, a.centre_deg is not None]
    if sum(given) > 1:
        raise InvalidConfig(
            "area", "more than one of vertices_deg, file, centre_deg", "give exactly one"
        )
    _latlon("area.centre_deg", a.centre_deg)
    _positive("area.width_m", a.width_m)
    _positive("area.height_m", a.height_m)
    f = c.fleet
    if not 1 <= f.drones <= MAX_DRONES:
        raise InvalidConfig("fleet.drones", f"must be in 1..{MAX_DRONES}, got {f.drones}",
                            f"give a drone count in 1..{MAX_DRONES}")
    if f.proportions is not None:
        check_proportions(f.proportions, f.drones, key="fleet.proportions")
    _latlon("fleet.launch_deg", f.launch_deg)
    if f.split not in SPLITS:
        raise InvalidConfig("fleet.split", f"unknown {f.split!r}",
                            f"give one of {', '.join(SPLITS)}")
    _positive("fleet.speed_m_s", f.speed_m_s)
    _positive("fleet.max_accel_m_s2", f.max_accel_m_s2)
    _positive("fleet.altitude_m", f.altitude_m, allow_none=True)
    if f.altitude_m is not None and f.altitude_m > MAX_ALTITUDE_M:
        raise InvalidConfig("fleet.altitude_m", f"must be at most {MAX_ALTITUDE_M:g} m, got "
                            f"{f.altitude_m:g}", f"give an altitude in (0, {MAX_ALTITUDE_M:g}] m")
    _positive("fleet.acceptance_radius_m", f.acceptance_radius_m)
    _positive("fleet.battery_capacity_s", f.battery_capacity_s)
    if f.return_after_s is not None and not (
            math.isfinite(f.return_after_s) and f.return_after_s >= 0):
        raise InvalidConfig("fleet.return_after_s", f"must be >= 0 seconds, got "
                            f"{f.return_after_s!r}", "give the seconds to stay deployed "
                            "before the fleet returns and lands, or leave it out to stay")
    r = c.radio
    _positive("radio.coverage_radius_m", r.coverage_radius_m, allow_none=True)
    if r.environment not in ENVIRONMENTS:
        raise InvalidConfig(
            "radio.environment",
            f"unknown {r.environment!r}",
            f"use one of {', '.join(ENVIRONMENTS)}",
        )
    _positive("radio.frequency_hz", r.frequency_hz)
    _positive("radio.path_loss_threshold_db", r.path_loss_threshold_db)
    s = c.search
    _positive("search.sample_period_s", s.sample_period_s)
    if not MIN_SAMPLE_PERIOD_S <= s.sample_period_s <= MAX_SAMPLE_PERIOD_S:
        raise InvalidConfig("search.sample_period_s", f"must be in {MIN_SAMPLE_PERIOD_S:g}.."
                            f"{MAX_SAMPLE_PERIOD_S:g} s, got {s.sample_period_s:g}",
                            f"give a period in {MIN_SAMPLE_PERIOD_S:g}..{MAX_SAMPLE_PERIOD_S:g} s")
    if not math.isfinite(s.threshold_users) or s.threshold_users < 0:
        raise InvalidConfig("search.threshold_users", "must be >= 0", "give a user count >= 0")
    _positive("search.lane_spacing_m", s.lane_spacing_m, allow_none=True)
    _positive("search.arc_step_m", s.arc_step_m)
    if s.arc not in ARCS:
        raise InvalidConfig("search.arc", f"unknown {s.arc!r}", f"give one of {', '.join(ARCS)}")
    _positive("search.users_gap_warn_s", s.users_gap_warn_s)
    v = c.avoidance
    _positive("avoidance.d_safe_m", v.d_safe_m)
    _positive("avoidance.margin_m", v.margin_m)
    _positive("avoidance.horizon_s", v.horizon_s)
    _positive("avoidance.vertical_separation_m", v.vertical_separation_m)
    if not v.d_safe_m > 2 * v.shared_position_radius_m:
        raise InvalidConfig(
            "avoidance.d_safe_m",
            "must exceed 2 * shared_position_radius_m (seed eq. 12)",
            "raise d_safe_m or lower shared_position_radius_m",
        )
    u = c.users
    if u.clusters < 0:
        raise InvalidConfig("users.clusters", "must be >= 0", "give a cluster count >= 0")
    _positive("users.cluster_radius_m", u.cluster_radius_m)
    for key in ("cluster_density_per_m2", "background_density_per_m2"):
        val = getattr(u, key)
        if not math.isfinite(val) or val < 0:
            raise InvalidConfig(f"users.{key}", "must be >= 0", "give a density >= 0")
    m = c.mavlink
    for key in ("mission_timeout_s", "mission_item_timeout_s", "command_timeout_s",
                "heartbeat_period_s", "link_lost_after_s", "arm_retry_s"):
        _positive(f"mavlink.{key}", getattr(m, key))
    for key in ("mission_retries", "command_retries", "arm_attempts"):
        if getattr(m, key) < 1:
            raise InvalidConfig(f"mavlink.{key}", "must be at least 1", "give a count >= 1")
    if not 1 <= m.users_component <= 255:
        raise InvalidConfig("mavlink.users_component", f"{m.users_component} is not a MAVLink "
                            "component id", "give a component id in 1..255 (the emulator: 25)")


def check_proportions(proportions: tuple[float, ...], drones: int, *, key: str) -> None:
    """Proportions: one per drone, each > 0, summing to 1 (seed eq. 8-9)."""
    if len(proportions) != drones:
        raise InvalidConfig(
            key, f"{len(proportions)} values for {drones} drones", f"give exactly {drones} values"
        )
    if any(not isinstance(p, int | float) or not math.isfinite(p) or p <= 0 for p in proportions):
        raise InvalidConfig(key, f"{list(proportions)} has a value <= 0", "make every share > 0")
    total = math.fsum(proportions)
    if abs(total - 1.0) > 1e-6:
        raise InvalidConfig(key, f"sums to {total:g}, not 1", "make the shares sum to 1")
