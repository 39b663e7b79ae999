"""gcs.config_io: config files, the embedded default, and flags applied over a config."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from gcs.area_io import read_area
from gcs.config_io import (
    add_common_flags,
    default_config_text,
    default_scenario,
    load_area,
    load_scenario,
    parse_latlon,
    scenario_from_args,
)
from mission.config import ScenarioConfig
from mission.errors import InvalidArea, InvalidConfig, SweepSearchError
from tests.shapes import L_SHAPE_LATLON, TABLE2_GEOJSON, TABLE2_LATLON, geojson_polygon

ROOT = Path(__file__).resolve().parents[3]


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_common_flags(parser)
    return parser.parse_args(list(argv))


def test_embedded_default_is_an_exact_copy_of_configs_demo() -> None:
    assert default_config_text() == (ROOT / "configs" / "demo.toml").read_text(encoding="utf-8")
    assert default_scenario().name == "demo"


def test_no_config_gives_table_2() -> None:
    assert load_scenario(None) == ScenarioConfig()
    assert scenario_from_args(_args()) == ScenarioConfig()


def test_files_named_in_a_config_resolve_against_its_folder(tmp_path: Path) -> None:
    sub = tmp_path / "field"
    sub.mkdir()
    (sub / "c.toml").write_text('[area]\nfile = "areas/a.geojson"\n[users]\nfile = "u.csv"\n')
    c = load_scenario(sub / "c.toml")
    assert c.area.file == str(sub / "areas" / "a.geojson")
    assert c.users.file == str(sub / "u.csv")


def test_missing_or_bad_config_names_the_flag_or_key(tmp_path: Path) -> None:
    with pytest.raises(InvalidConfig) as err:
        load_scenario(tmp_path / "nope.toml")
    assert err.value.field == "--config"
    (tmp_path / "bad.toml").write_text("[fleet]\ndrones = -2\n")
    with pytest.raises(InvalidConfig) as err:
        load_scenario(tmp_path / "bad.toml")
    assert "fleet.drones" in err.value.field and "bad.toml" in err.value.field


def test_flags_override_the_config() -> None:
    args = _args("--config", str(ROOT / "configs" / "demo.toml"), "--coverage-radius", "300",
                 "--speed", "8.5", "--sample-period", "0.25", "--threshold", "20",
                 "--drones", "2", "--proportions", "0.6,0.4", "--launch=-33.91,151.23",
                 "--arc", "side")
    c = scenario_from_args(args)
    assert c.name == "demo"
    assert c.search.arc == "side"
    assert c.radio.coverage_radius_m == 300.0
    assert c.fleet.speed_m_s == 8.5
    assert c.search.sample_period_s == 0.25
    assert c.search.threshold_users == 20.0
    assert c.fleet.drones == 2
    assert c.fleet.proportions == (0.6, 0.4)
    assert c.fleet.launch_deg == (-33.91, 151.23)


def test_drones_flag_drops_config_proportions_of_another_count() -> None:
    args = _args("--config", str(ROOT / "configs" / "field-template.toml"), "--drones", "4")
    c = scenario_from_args(args)
    assert c.fleet.drones == 4 and c.fleet.proportions is None


@pytest.mark.parametrize(
    "argv, flag",
    [
        (["--drones", "0"], "--drones"),
        (["--drones", "-3"], "--drones"),
        (["--drones", "two"], "--drones"),
        (["--drones", "3", "--proportions", "0.5,0.5"], "--proportions"),
        (["--drones", "2", "--proportions", "1.2,-0.2"], "--proportions"),
        (["--drones", "2", "--proportions", "0.5,0.4"], "--proportions"),
        (["--drones", "2", "--proportions", "a,b"], "--proportions"),
        (["--coverage-radius", "0"], "--coverage-radius"),
        (["--coverage-radius", "-5"], "--coverage-radius"),
        (["--coverage-radius", "nan"], "--coverage-radius"),
        (["--speed", "0"], "--speed"),
        (["--sample-period", "x"], "--sample-period"),
        (["--threshold", "-1"], "--threshold"),
        (["--arc", "quarter"], "--arc"),
        (["--launch=151.23,-33.91"], "--launch"),
        (["--launch=-33.91"], "--launch"),
        (["--launch=-95,10"], "--launch"),
        (["--launch=10,200"], "--launch"),
    ],
)
def test_bad_flags_name_the_flag_and_the_fix(argv: list[str], flag: str) -> None:
    with pytest.raises(SweepSearchError) as err:
        scenario_from_args(_args(*argv))
    assert err.value.field == flag
    assert err.value.fix


def test_threshold_zero_is_allowed() -> None:
    assert scenario_from_args(_args("--threshold", "0")).search.threshold_users == 0.0


@pytest.mark.parametrize(
    "text, expected",
    [
        ("-33.91,151.23", (-33.91, 151.23)),
        (" 40.7 , -74.0 ", (40.7, -74.0)),
        ("-90,-180", (-90.0, -180.0)),
        ("90,180", (90.0, 180.0)),
    ],
)
def test_parse_latlon_accepts_signed_degrees(text: str, expected: tuple[float, float]) -> None:
    assert parse_latlon(text, "--launch") == expected


def test_parse_latlon_reports_a_swap() -> None:
    with pytest.raises(SweepSearchError) as err:
        parse_latlon("151.23,-33.91", "--launch")
    assert err.value.field == "--launch" and "swapped" in err.value.problem


def test_read_area_names_the_file_on_bad_json(tmp_path: Path) -> None:
    bad = tmp_path / "area.geojson"
    bad.write_text('{"type": "Polygon", "coordinates": [[[0, 0], [1, 0]]')
    with pytest.raises(InvalidArea) as err:
        read_area(bad)
    assert err.value.field == "--area" and "area.geojson" in err.value.problem
    with pytest.raises(InvalidArea) as err:
        read_area(tmp_path / "missing.geojson")
    assert "missing.geojson" in err.value.problem


def test_negative_values_may_follow_a_space() -> None:
    c = scenario_from_args(_args("--launch", "-33.91,-151.23", "--threshold", "0"))
    assert c.fleet.launch_deg == (-33.91, -151.23)
    with pytest.raises(SweepSearchError) as err:
        scenario_from_args(_args("--coverage-radius", "-5"))
    assert err.value.field == "--coverage-radius"


@settings(max_examples=100, deadline=None)
@given(lat=st.floats(min_value=-90, max_value=90), lon=st.floats(min_value=-180, max_value=180))
def test_parse_latlon_round_trips_any_valid_position(lat: float, lon: float) -> None:
    assert parse_latlon(f"{lat!r},{lon!r}", "--launch") == (lat, lon)
    assert scenario_from_args(_args(f"--launch={lat!r},{lon!r}")).fleet.launch_deg == (lat, lon)


def test_load_area_reads_the_configs_area_file_next_to_it(tmp_path: Path) -> None:
    (tmp_path / "areas").mkdir()
    (tmp_path / "areas" / "t2.geojson").write_text(json.dumps(TABLE2_GEOJSON))
    (tmp_path / "c.toml").write_text('[area]\nfile = "areas/t2.geojson"\n')
    area = load_area(None, load_scenario(tmp_path / "c.toml"))
    assert area.area_m2 == pytest.approx(1.0e8, rel=0.02)  # ~10 km square
    (tmp_path / "areas" / "t2.geojson").write_text("{not json")
    with pytest.raises(InvalidArea) as err:
        load_area(None, load_scenario(tmp_path / "c.toml"))
    assert err.value.field == "area.file" and "t2.geojson" in err.value.problem


def test_no_fly_files_are_subtracted_and_named_in_errors(tmp_path: Path) -> None:
    zone = [(-33.76, 150.69), (-33.76, 150.71), (-33.74, 150.71), (-33.74, 150.69)]
    ring = [[lon, lat] for lat, lon in [*zone, zone[0]]]
    (tmp_path / "z.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"buffer_m": 100},
         "geometry": {"type": "Polygon", "coordinates": [ring]}}]}))
    (tmp_path / "a.geojson").write_text(json.dumps(geojson_polygon(TABLE2_LATLON)))
    args = argparse.Namespace(area=str(tmp_path / "a.geojson"), convex_hull=False,
                              no_fly=[str(tmp_path / "z.geojson")])
    area = load_area(args, ScenarioConfig())
    plain = load_area(argparse.Namespace(area=str(tmp_path / "a.geojson"), convex_hull=False),
                      ScenarioConfig())
    assert len(area.no_fly_m) == 1 and not area.is_convex
    assert plain.area_m2 - area.area_m2 == pytest.approx(area.no_fly_m[0].area, rel=1e-6)
    raw = Polygon([area.frame.point_to_local(lat, lon) for lat, lon in zone])
    assert area.no_fly_m[0].contains(raw.buffer(99.9))  # grown by its buffer_m
    (tmp_path / "bad.geojson").write_text(json.dumps({"type": "Point", "coordinates": [0, 0]}))
    args.no_fly = [str(tmp_path / "bad.geojson")]
    with pytest.raises(InvalidArea) as err:
        load_area(args, ScenarioConfig())
    assert err.value.field == "--no-fly" and "bad.geojson" in err.value.problem


def test_load_area_flag_beats_the_config(tmp_path: Path) -> None:
    (tmp_path / "l.geojson").write_text(json.dumps(geojson_polygon(L_SHAPE_LATLON)))
    args = argparse.Namespace(area=str(tmp_path / "l.geojson"), convex_hull=False)
    assert len(load_area(args, ScenarioConfig()).vertices_deg) == 6  # the L as it is
    args.convex_hull = True
    hull = load_area(args, ScenarioConfig())
    assert len(hull.vertices_deg) == 5  # the L's inner corner is gone
