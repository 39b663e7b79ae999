"""Air-to-ground channel model: coverage radius R_d and optimal altitude h* (seed eq. 1-4).

The model is Al-Hourani et al. 2014 ("Optimal LAP altitude for maximum coverage"), as used by the
seed paper: a LoS probability that depends on the elevation angle (in DEGREES, eq. 1), a mean path
loss that adds the free-space loss and the LoS/NLoS excess losses (eq. 2), the coverage radius as
the horizontal distance where the path loss reaches the threshold (eq. 3), and the altitude that
maximises that radius (eq. 4).

Conventions: altitudes and distances in metres, angles in degrees, frequency in hertz, losses in
dB, logarithms base 10.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

from mission.config import RadioConfig
from mission.errors import InvalidConfig

logger = logging.getLogger(__name__)

SPEED_OF_LIGHT_M_S = 299_792_458.0
DEFAULT_ALTITUDE_M = 100.0
"""Flight altitude used when R_d is given directly and no altitude is configured."""


@dataclass(frozen=True, kw_only=True)
class Environment:
    """Constants of one propagation environment (Al-Hourani 2014, Table I).

    ``a`` and ``b`` shape the LoS probability (eq. 1); ``eta_los_db`` and ``eta_nlos_db`` are the
    mean excess losses of LoS and NLoS links (eq. 2).
    """

    name: str
    a: float
    b: float
    eta_los_db: float
    eta_nlos_db: float


ENVIRONMENTS: dict[str, Environment] = {
    "suburban": Environment(name="suburban", a=4.88, b=0.43, eta_los_db=0.1, eta_nlos_db=21.0),
    "urban": Environment(name="urban", a=9.61, b=0.16, eta_los_db=1.0, eta_nlos_db=20.0),
    "dense_urban": Environment(
        name="dense_urban", a=12.08, b=0.11, eta_los_db=1.6, eta_nlos_db=23.0
    ),
    "highrise_urban": Environment(
        name="highrise_urban", a=27.23, b=0.08, eta_los_db=2.3, eta_nlos_db=34.0
    ),
}


def los_probability(elevation_deg: float, env: Environment) -> float:
    """P_LoS = 1 / (1 + a exp(-b (phi - a))) with phi the elevation angle in degrees (eq. 1).

    The seed writes ``180/pi * phi`` with phi in radians; this function takes degrees directly.
    """
    return 1.0 / (1.0 + env.a * math.exp(-env.b * (elevation_deg - env.a)))


def _excess_loss_db(elevation_deg: float, env: Environment) -> float:
    """P_LoS eta_LoS + P_NLoS eta_NLoS, the environment term of eq. 2."""
    p = los_probability(elevation_deg, env)
    return p * env.eta_los_db + (1.0 - p) * env.eta_nlos_db


def _free_space_db(distance_m: float, frequency_hz: float) -> float:
    """20 log10(4 pi f d / c), the free-space term of eq. 2."""
    return 20.0 * math.log10(4.0 * math.pi * frequency_hz * distance_m / SPEED_OF_LIGHT_M_S)


def path_loss_db(
    altitude_m: float, distance_m: float, env: Environment, frequency_hz: float
) -> float:
    """Mean A2G path loss L_P(h, r) in dB at horizontal distance ``distance_m`` (eq. 2).

    L_P = 20 log10(4 pi f sqrt(h^2 + r^2) / c) + P_LoS eta_LoS + P_NLoS eta_NLoS, with the
    elevation phi = atan(h / r) (90 degrees straight below the drone).
    """
    if altitude_m <= 0:
        raise ValueError(f"altitude_m must be > 0, got {altitude_m}")
    if distance_m < 0:
        raise ValueError(f"distance_m must be >= 0, got {distance_m}")
    elevation_deg = math.degrees(math.atan2(altitude_m, distance_m))
    slant_m = math.hypot(altitude_m, distance_m)
    return _free_space_db(slant_m, frequency_hz) + _excess_loss_db(elevation_deg, env)


def coverage_radius_m(
    altitude_m: float, env: Environment, frequency_hz: float, threshold_db: float
) -> float:
    """R_d = r such that L_P(h, r) = L_th (eq. 3); 0 if even r = 0 exceeds the threshold.

    L_P grows monotonically with r at a fixed altitude (longer slant range, lower elevation and
    so a lower LoS probability), so the root is unique and found by bracketing.
    """
    from scipy.optimize import brentq  # 0.4 s to import: only when R_d is derived

    if path_loss_db(altitude_m, 0.0, env, frequency_hz) >= threshold_db:
        return 0.0
    # Free-space loss alone reaches the threshold at this slant range: an upper bracket.
    slant_max_m = SPEED_OF_LIGHT_M_S / (4.0 * math.pi * frequency_hz) * 10 ** (threshold_db / 20)
    hi_m = max(slant_max_m, altitude_m) * 1.01

    def excess(r_m: float) -> float:
        return path_loss_db(altitude_m, r_m, env, frequency_hz) - threshold_db

    return float(brentq(excess, 0.0, hi_m, xtol=1e-6, rtol=1e-12))


def optimal_elevation_deg(env: Environment) -> float:
    """Elevation angle theta* of the coverage edge at the optimal altitude (eq. 4).

    On the edge L_th = 20 log10(4 pi f d / c) + E(theta) with d the slant range, so
    ln R_d = ln d + ln cos(theta) = const - E(theta) ln(10) / 20 + ln cos(theta): the best angle
    depends on the environment only, not on frequency or threshold. Found by a bounded 1-D
    maximisation after a coarse scan (the LoS term can make the objective multi-modal).
    """
    from scipy.optimize import minimize_scalar


    def neg_log_radius(theta_deg: float) -> float:
        return _excess_loss_db(theta_deg, env) * math.log(10) / 20 - math.log(
            math.cos(math.radians(theta_deg))
        )

    grid = [0.05 + 0.1 * k for k in range(899)]  # 0.05 .. 89.85 degrees
    best = min(grid, key=neg_log_radius)
    res = minimize_scalar(
        neg_log_radius,
        bounds=(max(best - 0.1, 1e-6), min(best + 0.1, 90.0 - 1e-6)),
        method="bounded",
        options={"xatol": 1e-7},
    )
    return float(res.x)


def optimal_altitude(
    env: Environment, frequency_hz: float, threshold_db: float
) -> tuple[float, float]:
    """(h*, R_d at h*): the altitude that maximises the coverage radius (eq. 4).

    With theta* from :func:`optimal_elevation_deg`, the edge slant range d solves
    20 log10(4 pi f d / c) + E(theta*) = L_th; then h* = d sin(theta*), R = d cos(theta*).
    """
    theta_rad = math.radians(optimal_elevation_deg(env))
    free_space_budget_db = threshold_db - _excess_loss_db(math.degrees(theta_rad), env)
    slant_m = SPEED_OF_LIGHT_M_S / (4.0 * math.pi * frequency_hz) * 10 ** (
        free_space_budget_db / 20
    )
    return slant_m * math.sin(theta_rad), slant_m * math.cos(theta_rad)


def radius_and_altitude(
    radio: RadioConfig, altitude_m: float | None = None
) -> tuple[float, float]:
    """(coverage radius R_d in m, flight altitude in m) for a radio config.

    - ``radio.coverage_radius_m`` given: that radius, flown at ``altitude_m`` or, if None,
      :data:`DEFAULT_ALTITUDE_M` (100 m).
    - otherwise derived from the A2G model of ``radio.environment``: at ``altitude_m`` if given
      (eq. 3), else at the optimal altitude h* (eq. 4).

    Raises :class:`InvalidConfig` if the derived radius is zero (the threshold is below the
    path loss straight under the drone).
    """
    if radio.coverage_radius_m is not None:
        alt = DEFAULT_ALTITUDE_M if altitude_m is None else altitude_m
        return radio.coverage_radius_m, alt
    try:
        env = ENVIRONMENTS[radio.environment]
    except KeyError as exc:
        raise InvalidConfig(
            "radio.environment",
            f"unknown {radio.environment!r}",
            f"use one of {', '.join(ENVIRONMENTS)}",
        ) from exc
    if altitude_m is None:
        alt, radius = optimal_altitude(env, radio.frequency_hz, radio.path_loss_threshold_db)
    else:
        alt = altitude_m
        radius = coverage_radius_m(alt, env, radio.frequency_hz, radio.path_loss_threshold_db)
    if radius <= 0:
        raise InvalidConfig(
            "radio.path_loss_threshold_db",
            f"{radio.path_loss_threshold_db} dB gives no coverage at {alt:.0f} m",
            "raise the threshold, fly lower, or give radio.coverage_radius_m",
        )
    logger.debug("R_d %.1f m at %.1f m (%s)", radius, alt, env.name)
    return radius, alt
