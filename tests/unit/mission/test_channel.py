"""A2G channel model (seed eq. 1-4) against the numbers of DESIGN.md / Al-Hourani 2014."""

from __future__ import annotations

import math

import pytest
from scipy.optimize import minimize_scalar

from mission.channel import (
    DEFAULT_ALTITUDE_M,
    ENVIRONMENTS,
    coverage_radius_m,
    los_probability,
    optimal_altitude,
    optimal_elevation_deg,
    path_loss_db,
    radius_and_altitude,
)
from mission.config import RadioConfig
from mission.errors import InvalidConfig

pytestmark = pytest.mark.unit

F_HZ = 2.0e9
URBAN = ENVIRONMENTS["urban"]
SUBURBAN = ENVIRONMENTS["suburban"]


def test_environment_constants_are_al_hourani_2014():
    got = {k: (e.a, e.b, e.eta_los_db, e.eta_nlos_db) for k, e in ENVIRONMENTS.items()}
    assert got == {
        "suburban": (4.88, 0.43, 0.1, 21.0),
        "urban": (9.61, 0.16, 1.0, 20.0),
        "dense_urban": (12.08, 0.11, 1.6, 23.0),
        "highrise_urban": (27.23, 0.08, 2.3, 34.0),
    }
    assert all(e.name == k for k, e in ENVIRONMENTS.items())


def test_los_probability_takes_degrees():
    # Eq. 1 in degrees: at 45 deg urban P_LoS is about 0.97. Had the angle been used in radians
    # (0.785 "degrees") the result would be about 0.025.
    p = los_probability(45.0, URBAN)
    assert p == pytest.approx(1 / (1 + 9.61 * math.exp(-0.16 * (45.0 - 9.61))), rel=1e-12)
    assert 0.96 < p < 0.975
    assert los_probability(10.0, URBAN) < 0.2
    # At phi = a the exponent vanishes.
    assert los_probability(URBAN.a, URBAN) == pytest.approx(1 / (1 + URBAN.a))


def test_los_probability_grows_with_elevation():
    values = [los_probability(float(phi), SUBURBAN) for phi in range(0, 91, 5)]
    assert all(b > a for a, b in zip(values, values[1:], strict=False))
    assert values[-1] > 0.99


def test_path_loss_straight_below_is_free_space_plus_los_excess():
    h = 100.0
    fspl = 20 * math.log10(4 * math.pi * F_HZ * h / 299_792_458.0)
    p = los_probability(90.0, URBAN)
    expected = fspl + p * 1.0 + (1 - p) * 20.0
    assert path_loss_db(h, 0.0, URBAN, F_HZ) == pytest.approx(expected, abs=1e-9)
    assert fspl == pytest.approx(78.47, abs=0.01)


@pytest.mark.parametrize(
    ("name", "deg"),
    [("suburban", 20.3), ("urban", 42.4), ("dense_urban", 54.6), ("highrise_urban", 75.5)],
)
def test_optimal_elevation_matches_al_hourani(name, deg):
    assert optimal_elevation_deg(ENVIRONMENTS[name]) == pytest.approx(deg, abs=0.1)


@pytest.mark.parametrize(
    ("name", "h_m", "r_m"), [("urban", 646.0, 707.0), ("suburban", 404.0, 1089.0)]
)
def test_optimal_altitude_at_100_db(name, h_m, r_m):
    h, r = optimal_altitude(ENVIRONMENTS[name], F_HZ, 100.0)
    assert h == pytest.approx(h_m, rel=0.01)
    assert r == pytest.approx(r_m, rel=0.01)


@pytest.mark.parametrize("name", list(ENVIRONMENTS))
def test_optimal_altitude_agrees_with_direct_maximisation_of_eq3(name):
    # Independent route: maximise R(h) from eq. 3 numerically over the altitude.
    env = ENVIRONMENTS[name]
    h_star, r_star = optimal_altitude(env, F_HZ, 100.0)
    coarse = max(range(1, 1500, 5), key=lambda h: coverage_radius_m(h, env, F_HZ, 100.0))
    res = minimize_scalar(
        lambda h: -coverage_radius_m(h, env, F_HZ, 100.0),
        bounds=(max(coarse - 5.0, 0.5), coarse + 5.0),
        method="bounded",
        options={"xatol": 1e-3},
    )
    assert -res.fun == pytest.approx(r_star, rel=1e-4)
    assert coverage_radius_m(h_star, env, F_HZ, 100.0) == pytest.approx(r_star, rel=1e-6)
    for factor in (0.8, 0.95, 1.05, 1.25):
        assert coverage_radius_m(h_star * factor, env, F_HZ, 100.0) < r_star


def test_coverage_radius_is_where_loss_meets_threshold():
    for h in (50.0, 300.0, 646.0, 1000.0):
        r = coverage_radius_m(h, URBAN, F_HZ, 100.0)
        assert r > 0
        assert path_loss_db(h, r, URBAN, F_HZ) == pytest.approx(100.0, abs=1e-6)
        assert path_loss_db(h, r * 1.01, URBAN, F_HZ) > 100.0


def test_coverage_radius_zero_when_threshold_below_loss_straight_below():
    assert coverage_radius_m(100.0, URBAN, F_HZ, 70.0) == 0.0
    # Too high: the loss straight below already exceeds 100 dB at 1.1 km.
    assert coverage_radius_m(1100.0, URBAN, F_HZ, 100.0) == 0.0


def test_radius_and_altitude_given_radius():
    assert radius_and_altitude(RadioConfig(coverage_radius_m=500.0)) == (500.0, DEFAULT_ALTITUDE_M)
    assert radius_and_altitude(RadioConfig(coverage_radius_m=500.0), altitude_m=120.0) == (
        500.0,
        120.0,
    )


def test_radius_and_altitude_derived():
    radio = RadioConfig(coverage_radius_m=None, environment="urban", path_loss_threshold_db=100.0)
    r, h = radius_and_altitude(radio)
    assert (h, r) == pytest.approx((646.0, 707.0), rel=0.01)
    r_300, h_300 = radius_and_altitude(radio, altitude_m=300.0)
    assert h_300 == 300.0
    assert r_300 == pytest.approx(coverage_radius_m(300.0, URBAN, F_HZ, 100.0))
    assert r_300 < r


def test_radius_and_altitude_no_coverage_names_the_key():
    radio = RadioConfig(coverage_radius_m=None, path_loss_threshold_db=60.0)
    with pytest.raises(InvalidConfig) as info:
        radius_and_altitude(radio, altitude_m=100.0)
    assert info.value.field == "radio.path_loss_threshold_db"
