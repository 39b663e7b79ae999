"""`sweepsearch plan` through the real command line.

Bad input of every kind gives one line on stderr naming the flag or field and the fix, exit
code 2, no traceback, and no output folder content. Every shipped config plans.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from gcs.cli import main
from tests.shapes import (
    ANTIMERIDIAN_GEOJSON,
    BOWTIE_LATLON,
    L_SHAPE_LATLON,
    TABLE2_LATLON,
    geojson_polygon,
)

ROOT = Path(__file__).resolve().parents[3]
CONFIGS = sorted((ROOT / "configs").glob("*.toml"))
_SCRIPT = Path(sys.executable).with_name("sweepsearch")
# The installed console script; `python -m gcs.cli` where the venv has none.
SWEEPSEARCH = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "gcs.cli"]
SMALL_LATLON = [(-33.90, 151.20), (-33.90, 151.22), (-33.89, 151.22), (-33.89, 151.20)]


def _write(tmp_path: Path, name: str, obj: Any) -> Path:
    path = tmp_path / name
    path.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    return path


def _plan(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    rc = main(["plan", *argv])
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


def _assert_nothing_written(out: Path) -> None:
    assert not out.exists()
    leftovers = [p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]
    assert leftovers == []


# --- success ----------------------------------------------------------------------------------


@pytest.mark.parametrize("config", CONFIGS, ids=[c.stem for c in CONFIGS])
def test_every_shipped_config_plans(config: Path, tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    rc, stdout, err = _plan(capsys, "--config", str(config), "--out", str(out))
    assert rc == 0, err
    summary = json.loads((out / "plan.json").read_text())
    n = len(summary["drones"])
    expected = {"areas.geojson", "plan.kml", "plan.json", "map.png"}
    expected |= {f"drone-{k}.{ext}" for k in range(1, n + 1) for ext in ("plan", "waypoints")}
    assert {p.name for p in out.iterdir()} == expected
    assert "drone" in stdout  # the summary table


def test_area_file_drones_proportions_launch(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    area = _write(tmp_path, "a.geojson", geojson_polygon(TABLE2_LATLON))
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    rc, _, err = _plan(capsys, "--area", str(area), "--drones", "2", "--proportions", "0.7,0.3",
                       "--launch=-33.80,150.64", "--coverage-radius", "400", "--out", str(out))
    assert rc == 0, err
    assert (out / "keep.txt").read_text() == "mine"
    summary = json.loads((out / "plan.json").read_text())
    assert [d["proportion"] for d in summary["drones"]] == pytest.approx([0.7, 0.3])
    assert summary["coverage_radius_m"] == 400.0 and summary["lane_spacing_m"] == 800.0
    assert summary["drones"][0]["launch_deg"] == pytest.approx([-33.80, 150.64], abs=1e-9)
    assert not (out / "drone-3.plan").exists()


def test_convex_hull_flag_accepts_a_non_convex_area(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    area = _write(tmp_path, "l.geojson", geojson_polygon(L_SHAPE_LATLON))
    rc, _, err = _plan(capsys, "--area", str(area), "--drones", "2", "--coverage-radius", "100",
                       "--convex-hull", "--out", str(tmp_path / "out"))
    assert rc == 0, err


def test_a_hole_and_a_no_fly_file_are_planned_round_and_exported(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Issue 11: the area's hole and a --no-fly zone become the .plan's exclusion fences and
    holes of the sub-areas; the .plan reads back as the same area with its zones."""
    area = _write(tmp_path, "h.geojson", {"type": "Polygon", "coordinates": [RING, HOLE]})
    zone = [[151.214, -33.899], [151.216, -33.899], [151.216, -33.897], [151.214, -33.899]]
    zones = _write(tmp_path, "z.geojson", {"type": "Feature", "properties": {"buffer_m": 50},
                                           "geometry": {"type": "Polygon",
                                                        "coordinates": [zone]}})
    rc, _, err = _plan(capsys, "--area", str(area), "--no-fly", str(zones), "--drones", "2",
                       "--coverage-radius", "100", "--out", str(tmp_path / "out"))
    assert rc == 0, err
    doc = json.loads((tmp_path / "out" / "drone-1.plan").read_text())
    assert [f["inclusion"] for f in doc["geoFence"]["polygons"]] == [True, False, False]
    rc, _, err = _plan(capsys, "--area", str(tmp_path / "out" / "drone-1.plan"), "--drones",
                       "2", "--coverage-radius", "100", "--out", str(tmp_path / "again"))
    assert rc == 0, err
    first = json.loads((tmp_path / "out" / "plan.json").read_text())
    again = json.loads((tmp_path / "again" / "plan.json").read_text())
    assert [d["area_m2"] for d in again["drones"]] == pytest.approx(
        [d["area_m2"] for d in first["drones"]], rel=1e-4)


def test_installed_console_script_plans(tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = subprocess.run([*SWEEPSEARCH, "plan", "--config", str(ROOT / "configs/demo.toml"),
                           "--autopilot", "px4", "--out", str(out)],
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((out / "drone-1.plan").read_text())
    assert doc["mission"]["firmwareType"] == 12


# --- bad input --------------------------------------------------------------------------------

RING = [[151.20, -33.90], [151.22, -33.90], [151.22, -33.89], [151.20, -33.89], [151.20, -33.90]]
HOLE = [[151.205, -33.898], [151.21, -33.898], [151.21, -33.895], [151.205, -33.898]]

BAD_AREAS: dict[str, tuple[Any, str]] = {
    "self-intersecting": (geojson_polygon(BOWTIE_LATLON), "crosses itself"),
    "lat/lon swapped": ({"type": "Polygon", "coordinates": [[[lat, lon] for lon, lat in RING]]},
                        "swapped"),
    "out of range": ({"type": "Polygon", "coordinates": [[[200.0, -33.9], [200.1, -33.9],
                                                          [200.1, -33.8], [200.0, -33.9]]]},
                     "out of range"),
    "two vertices": ({"type": "Polygon", "coordinates": [[[151.2, -33.9], [151.3, -33.9],
                                                          [151.2, -33.9]]]}, "at least three"),
    "smaller than one coverage disk": (geojson_polygon([(-33.9, 151.2), (-33.9, 151.201),
                                                        (-33.899, 151.201), (-33.899, 151.2)]),
                                       "coverage disk"),
    "bad JSON": ('{"type": "Polygon", "coordinates": [[[151.2, -33.9]', "not valid JSON"),
    "not a polygon": ({"type": "Point", "coordinates": [151.2, -33.9]}, "Polygon"),
}


@pytest.mark.parametrize("case", list(BAD_AREAS))
def test_bad_area_one_line_exit_2_nothing_written(case: str, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    obj, words = BAD_AREAS[case]
    area = _write(tmp_path, "a.geojson", obj)
    out = tmp_path / "out"
    rc, stdout, err = _plan(capsys, "--area", str(area), "--drones", "3", "--out", str(out))
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("sweepsearch plan: error: --area")
    assert words in err
    assert "Traceback" not in err + stdout
    _assert_nothing_written(out)


BAD_FLAGS: dict[str, tuple[list[str], str]] = {
    "zero drones": (["--drones", "0"], "--drones"),
    "negative drones": (["--drones=-2"], "--drones"),
    "proportions wrong count": (["--drones", "3", "--proportions", "0.5,0.5"], "--proportions"),
    "proportions negative": (["--drones", "2", "--proportions", "1.5,-0.5"], "--proportions"),
    "proportions not summing to 1": (["--drones", "2", "--proportions", "0.5,0.6"],
                                     "--proportions"),
    "coverage radius zero": (["--coverage-radius", "0"], "--coverage-radius"),
    "coverage radius negative": (["--coverage-radius=-50"], "--coverage-radius"),
    "launch swapped": (["--launch=151.23,-33.91"], "--launch"),
    "launch one number": (["--launch=-33.91"], "--launch"),
    "speed zero": (["--speed", "0"], "--speed"),
    "missing config": (["--config", "/nonexistent/c.toml"], "--config"),
}


@pytest.mark.parametrize("case", list(BAD_FLAGS))
def test_bad_flag_one_line_exit_2_nothing_written(case: str, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    flags, field = BAD_FLAGS[case]
    area = _write(tmp_path, "a.geojson", geojson_polygon(SMALL_LATLON))
    out = tmp_path / "out"
    rc, stdout, err = _plan(capsys, "--area", str(area), "--out", str(out), *flags)
    assert rc == 2
    assert err.count("\n") == 1
    assert err.startswith(f"sweepsearch plan: error: {field}"), err
    assert "; " in err  # problem; fix
    assert "Traceback" not in err + stdout
    _assert_nothing_written(out)


def test_bad_config_value_names_the_key(tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    config = _write(tmp_path, "c.toml", "[fleet]\nproportions = [0.5, 0.5]\ndrones = 3\n")
    out = tmp_path / "out"
    rc, _, err = _plan(capsys, "--config", str(config), "--out", str(out))
    assert rc == 2 and err.count("\n") == 1
    assert "fleet.proportions" in err
    _assert_nothing_written(out)


def test_bad_input_through_the_console_script_has_no_traceback(tmp_path: Path) -> None:
    area = _write(tmp_path, "a.geojson", geojson_polygon(BOWTIE_LATLON))
    out = tmp_path / "out"
    proc = subprocess.run([*SWEEPSEARCH, "plan", "--area", str(area), "--drones", "2",
                           "--out", str(out)],
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert proc.stderr.startswith("sweepsearch plan: error: --area")
    _assert_nothing_written(out)


def test_out_that_is_a_file_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = _write(tmp_path, "out", "not a folder")
    rc, _, err = _plan(capsys, "--config", str(CONFIGS[0]), "--out", str(out))
    assert rc == 2 and err.startswith("sweepsearch plan: error: --out")
    assert out.read_text() == "not a folder"


def test_area_across_the_antimeridian_plans(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    area = _write(tmp_path, "fiji.geojson", ANTIMERIDIAN_GEOJSON)
    out = tmp_path / "out"
    rc, _, err = _plan(capsys, "--area", str(area), "--drones", "2", "--coverage-radius", "500",
                       "--launch=-17.04,179.96", "--out", str(out))
    assert rc == 0, err
    areas = json.loads((out / "areas.geojson").read_text())
    kinds = []
    for feature in areas["features"]:
        geometry = feature["geometry"]
        kinds.append(geometry["type"])
        polygons = geometry["coordinates"] if geometry["type"] == "MultiPolygon" \
            else [geometry["coordinates"]]
        for (ring,) in polygons:  # RFC 7946 3.1.9: no ring crosses the antimeridian
            lons = [lon for lon, _ in ring]
            assert all(-180.0 <= lon <= 180.0 for lon in lons)
            assert max(lons) - min(lons) < 1.0
        # each Feature reads back as its sub-area, the cut parts joined again
        sub = tmp_path / f"sub-{feature['properties']['drone']}.geojson"
        sub.write_text(json.dumps(feature))
        assert _plan(capsys, "--area", str(sub), "--drones", "1", "--coverage-radius", "500",
                     "--launch=-17.04,179.96", "--out", str(tmp_path / "again"))[0] == 0
        again = json.loads((tmp_path / "again" / "plan.json").read_text())
        assert again["area_m2"] == pytest.approx(feature["properties"]["area_m2"], rel=1e-4)
    assert "MultiPolygon" in kinds  # the area straddles 180 deg, so some strip is cut there
    summary = json.loads((out / "plan.json").read_text())
    assert sum(d["area_m2"] for d in summary["drones"]) == pytest.approx(summary["area_m2"])
    assert 1.1e8 < summary["area_m2"] < 1.2e8  # 0.1 deg x 0.1 deg near 17 S


def test_demo_sweeps_in_a_few_minutes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    rc, _, err = _plan(capsys, "--config", str(ROOT / "configs" / "demo.toml"), "--out", str(out))
    assert rc == 0, err
    summary = json.loads((out / "plan.json").read_text())
    assert summary["estimated_time_s"] < 360.0  # sweep plus transit, before any search


# --- honest planning --------------------------------------------------------------------------


def test_replanning_with_fewer_drones_removes_the_old_drone_files(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    area = _write(tmp_path, "a.geojson", geojson_polygon(SMALL_LATLON))
    out = tmp_path / "out"
    assert _plan(capsys, "--area", str(area), "--drones", "3", "--coverage-radius", "100",
                 "--out", str(out))[0] == 0
    (out / "drone-notes.txt").write_text("mine")
    assert _plan(capsys, "--area", str(area), "--drones", "2", "--coverage-radius", "100",
                 "--out", str(out))[0] == 0
    names = {p.name for p in out.iterdir()}
    assert "drone-2.plan" in names and "drone-2.waypoints" in names
    assert "drone-3.plan" not in names and "drone-3.waypoints" not in names
    assert (out / "drone-notes.txt").read_text() == "mine"


def test_a_path_beyond_the_battery_is_planned_with_a_warning(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = _write(tmp_path, "c.toml", "[fleet]\ndrones = 2\nbattery_capacity_s = 1500.0\n"
                                        "[radio]\ncoverage_radius_m = 30.0\n")
    area = _write(tmp_path, "a.geojson", geojson_polygon(SMALL_LATLON))
    out = tmp_path / "out"
    rc, _, err = _plan(capsys, "--config", str(config), "--area", str(area), "--out", str(out))
    assert rc == 0, err
    lines = err.splitlines()
    assert len(lines) == 2
    assert all(line.startswith("sweepsearch plan: warning: drone ") for line in lines)
    assert "beyond its endurance of 25.0 min" in lines[0]
    summary = json.loads((out / "plan.json").read_text())
    assert [(w["rule"], w["drone"]) for w in summary["warnings"]] == [("endurance", 1),
                                                                      ("endurance", 2)]
    assert all(d["estimated_time_s"] > 1500.0 for d in summary["drones"])


def test_a_plan_within_the_battery_has_no_warnings(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    area = _write(tmp_path, "a.geojson", geojson_polygon(SMALL_LATLON))
    out = tmp_path / "out"
    rc, _, err = _plan(capsys, "--area", str(area), "--drones", "2", "--out", str(out))
    assert rc == 0 and err == ""
    assert json.loads((out / "plan.json").read_text())["warnings"] == []


# A 1 deg x 1 deg square (~10 000 km^2): one drone at 10 m/s with R_d 500 m needs ~280 h.
ONE_DEGREE_LATLON = [(-34.0, 150.0), (-34.0, 151.0), (-33.0, 151.0), (-33.0, 150.0)]


def test_an_area_beyond_a_day_is_refused_unless_forced(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    area = _write(tmp_path, "big.geojson", geojson_polygon(ONE_DEGREE_LATLON))
    out = tmp_path / "out"
    rc, stdout, err = _plan(capsys, "--area", str(area), "--drones", "1", "--out", str(out))
    assert rc == 2 and err.count("\n") == 1
    assert err.startswith("sweepsearch plan: error: --area: the busiest of the 1 drones needs")
    assert "more than one day" in err and "--force" in err
    _assert_nothing_written(out)
    rc, _, err = _plan(capsys, "--area", str(area), "--drones", "1", "--force",
                       "--out", str(out))
    assert rc == 0, err
    assert json.loads((out / "plan.json").read_text())["estimated_time_s"] > 24 * 3600


def test_a_launch_far_from_the_area_is_planned_with_a_warning(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    area = _write(tmp_path, "a.geojson", geojson_polygon(SMALL_LATLON))
    out = tmp_path / "out"
    rc, _, err = _plan(capsys, "--area", str(area), "--drones", "2", "--launch=-34.40,151.21",
                       "--out", str(out))
    assert rc == 0
    assert err.startswith("sweepsearch plan: warning: the launch point (--launch) is 55 km")
    rules = [w["rule"] for w in json.loads((out / "plan.json").read_text())["warnings"]]
    assert rules == ["far_launch"]


def test_swapped_coordinates_are_named_when_the_launch_gives_them_away(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # Cape Town as [lat, lon] in a GeoJSON file: a valid spot in the Atlantic, 8000 km away.
    cape_town = [(-33.95, 18.40), (-33.95, 18.45), (-33.92, 18.45), (-33.92, 18.40)]
    ring = [[lat, lon] for lat, lon in cape_town] + [[cape_town[0][0], cape_town[0][1]]]
    area = _write(tmp_path, "swapped.geojson", {"type": "Polygon", "coordinates": [ring]})
    out = tmp_path / "out"
    rc, _, err = _plan(capsys, "--area", str(area), "--launch=-33.93,18.42", "--out", str(out))
    assert rc == 2 and err.count("\n") == 1
    assert err.startswith("sweepsearch plan: error: --area: lies 8")
    assert "with latitude and longitude swapped" in err
    _assert_nothing_written(out)
