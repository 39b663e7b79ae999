"""mission.config: TOML text -> validated ScenarioConfig, errors naming the key and the fix."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from mission.config import ScenarioConfig, config_from_dict, config_from_toml
from mission.errors import InvalidConfig

ROOT = Path(__file__).resolve().parents[3]
CONFIGS = ROOT / "configs"


def test_defaults_are_the_seeds_table_2() -> None:
    c = config_from_toml("")
    assert c == ScenarioConfig()
    assert (c.area.width_m, c.area.height_m) == (10_000.0, 10_000.0)
    assert c.fleet.drones == 5 and c.fleet.speed_m_s == 10.0
    assert c.search.sample_period_s == 0.5 and c.search.threshold_users == 10.0
    assert c.radio.coverage_radius_m == 500.0
    assert c.users.cluster_radius_m == 250.0
    assert c.users.cluster_density_per_m2 == 0.02
    assert c.users.background_density_per_m2 == 3e-6


@pytest.mark.parametrize("name, clusters", [("table2-2clusters", 2), ("table2-5clusters", 5)])
def test_table2_configs_hold_the_seeds_values(name: str, clusters: int) -> None:
    c = config_from_toml((CONFIGS / f"{name}.toml").read_text())
    table2 = ScenarioConfig()
    assert c.name == name
    assert c.users.clusters == clusters
    assert c.area.centre_deg is not None
    for section in ("fleet", "radio", "search", "avoidance", "mavlink"):
        assert getattr(c, section) == getattr(table2, section), section
    assert c.users.cluster_radius_m == table2.users.cluster_radius_m
    assert c.users.cluster_density_per_m2 == table2.users.cluster_density_per_m2
    assert (c.area.width_m, c.area.height_m) == (10_000.0, 10_000.0)


def test_demo_config_sweeps_in_a_few_minutes_and_has_500_to_2000_users_per_cluster() -> None:
    c = config_from_toml((CONFIGS / "demo.toml").read_text())
    rd = c.radio.coverage_radius_m
    assert rd is not None
    area_m2 = c.area.width_m * c.area.height_m
    sweep_lower_bound_s = area_m2 / (c.fleet.drones * 2 * rd * c.fleet.speed_m_s)
    assert sweep_lower_bound_s < 600
    users_per_cluster = c.users.cluster_density_per_m2 * math.pi * c.users.cluster_radius_m**2
    assert 500 <= users_per_cluster <= 2000
    assert 2 <= c.users.clusters <= 3
    assert 2 * c.users.cluster_radius_m <= rd  # seed eq. 7: a found spot can serve a cluster


def test_field_template_loads_and_mentions_every_key() -> None:
    text = (CONFIGS / "field-template.toml").read_text()
    config_from_toml(text)  # loadable as it ships
    mentioned = set(re.findall(r"^#?\s*([a-z_0-9]+)\s*=", text, flags=re.MULTILINE))
    default = ScenarioConfig()
    for section, value in vars(default).items():
        if hasattr(value, "__dataclass_fields__"):
            assert f"[{section}]" in text
            for key in value.__dataclass_fields__:
                assert key in mentioned, f"{section}.{key} missing from field-template.toml"
        else:
            assert section in mentioned


@pytest.mark.parametrize(
    "text, field",
    [
        ("[fleet]\ndrone = 3", "fleet.drone"),
        ("[fleet]\ndrones = 0", "fleet.drones"),
        ("[fleet]\ndrones = 2.5", "fleet.drones"),
        ("[fleet]\nspeed_m_s = 0", "fleet.speed_m_s"),
        ("[fleet]\nspeed_m_s = 'fast'", "fleet.speed_m_s"),
        ("[radio]\ncoverage_radius_m = -1", "radio.coverage_radius_m"),
        ("[radio]\nenvironment = 'moon'", "radio.environment"),
        ("[fleet]\nlaunch_deg = [151.2, -33.9, 0]", "fleet.launch_deg"),
        ("[fleet]\nlaunch_deg = [91.0, 0.0]", "fleet.launch_deg"),
        ("[area]\ncentre_deg = [0.0, 181.0]", "area.centre_deg"),
        ("[area]\ncentre_deg = [0.0, 1.0]\nfile = 'a.geojson'", "area"),
        ("[search]\nthreshold_users = -1", "search.threshold_users"),
        ("[search]\narc = 'quarter'", "search.arc"),
        ("[search]\narc = 3", "search.arc"),
        ("fleet = 3", "fleet"),
        ("colour = 'red'", "colour"),
        ("[fleet\ndrones = 3", "config"),
    ],
)
def test_bad_values_name_their_key(text: str, field: str) -> None:
    with pytest.raises(InvalidConfig) as err:
        config_from_toml(text)
    assert err.value.field == field
    assert err.value.fix


@pytest.mark.parametrize(
    "proportions, ok",
    [
        ([0.5, 0.3, 0.2], True),
        ([0.5, 0.3, 0.2000005], True),  # within 1e-6 of 1
        ([0.5, 0.3, 0.20001], False),
        ([0.5, 0.5], False),  # wrong count
        ([0.7, 0.5, -0.2], False),
        ([0.5, 0.5, 0.0], False),
    ],
)
def test_proportions_one_per_drone_positive_summing_to_one(
    proportions: list[float], ok: bool
) -> None:
    data = {"fleet": {"drones": 3, "proportions": proportions}}
    if ok:
        assert config_from_dict(data).fleet.proportions == tuple(proportions)
    else:
        with pytest.raises(InvalidConfig) as err:
            config_from_dict(data)
        assert err.value.field == "fleet.proportions"


def test_with_overrides_validates_again_and_leaves_the_original() -> None:
    c = ScenarioConfig()
    faster = c.with_overrides(fleet={"speed_m_s": 15.0})
    assert faster.fleet.speed_m_s == 15.0 and c.fleet.speed_m_s == 10.0
    with pytest.raises(InvalidConfig) as err:
        c.with_overrides(fleet={"drones": 0})
    assert err.value.field == "fleet.drones"


def test_integers_are_accepted_for_float_keys() -> None:
    c = config_from_toml("[fleet]\nspeed_m_s = 12\n[radio]\ncoverage_radius_m = 300")
    assert c.fleet.speed_m_s == 12.0 and isinstance(c.fleet.speed_m_s, float)
    assert c.radio.coverage_radius_m == 300.0


@pytest.mark.parametrize("section, key, inside, outside", [
    ("fleet", "drones", 100, 101),
    ("search", "sample_period_s", 0.1, 0.099),
    ("search", "sample_period_s", 60.0, 60.1),
    ("fleet", "altitude_m", 5000.0, 5001.0),
    ("mavlink", "users_component", 255, 256),
])
def test_bounds_just_inside_and_just_outside(section, key, inside, outside) -> None:
    config_from_dict({section: {key: inside}})
    with pytest.raises(InvalidConfig, match=rf"{section}\.{key}: must|{section}\.{key}: .*not a"):
        config_from_dict({section: {key: outside}})
