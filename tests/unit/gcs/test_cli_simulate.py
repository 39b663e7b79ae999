"""`sweepsearch simulate`: the files a user gets, and one-line errors for bad input."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from gcs.cli import main
from mission.frame import LocalFrame
from tests.shapes import TABLE2_CENTRE_DEG, geojson_polygon

LAT0, LON0 = TABLE2_CENTRE_DEG
FRAME = LocalFrame(lat0_deg=LAT0, lon0_deg=LON0)


def square_geojson(tmp_path: Path, half_m: float = 2000.0) -> Path:
    corners = [(-half_m, -half_m), (half_m, -half_m), (half_m, half_m), (-half_m, half_m)]
    latlon = [FRAME.point_to_geodetic(x, y) for x, y in corners]
    path = tmp_path / "area.geojson"
    path.write_text(json.dumps(geojson_polygon(latlon)), encoding="utf-8")
    return path


def users_csv(tmp_path: Path, points_m, header: str = "lat,lon") -> Path:
    path = tmp_path / "users.csv"
    rows = [header]
    for x, y in points_m:
        lat, lon = FRAME.point_to_geodetic(x, y)
        rows.append(f"{lat:.8f},{lon:.8f}")
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")
    return path


def cluster_m(cx: float, cy: float, n: int = 400, r: float = 200.0):
    import numpy as np

    rng = np.random.default_rng(1)
    rad = r * np.sqrt(rng.uniform(0, 1, n))
    ang = rng.uniform(0, 2 * np.pi, n)
    return list(zip(cx + rad * np.cos(ang), cy + rad * np.sin(ang), strict=True))


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    """4 km square, 2 drones, one cluster of 400 users: a quick full run through the CLI."""
    tmp = tmp_path_factory.mktemp("sim")
    area = square_geojson(tmp)
    users = users_csv(tmp, cluster_m(800.0, 600.0) + [(-1500.0, 1500.0)])
    out = tmp / "out"
    code = main(["simulate", "--area", str(area), "--users", str(users), "--drones", "2",
                 "--algorithm", "sweep-search", "--seed", "3", "--time-limit", "1500",
                 "--out", str(out)])
    return code, out


def test_simulate_writes_result_json_with_the_documented_schema(small_run):
    code, out = small_run
    assert code == 0
    result = json.loads((out / "result.json").read_text())
    assert result["algorithm"] == "sweep-search" and result["seed"] == 3
    timeline = result["timeline"]
    ts = [p["t"] for p in timeline]
    assert ts[0] == 0.0 and ts[-1] >= 1490.0
    assert all(0 < b - a <= 10.0 for a, b in zip(ts, ts[1:], strict=False))
    for p in timeline:
        assert len(p["deployment"]) <= 2
        for lat, lon in p["deployment"]:
            assert abs(lat - LAT0) < 0.05 and abs(lon - LON0) < 0.05
    # The one cluster is found and served (>= 99 % of its 400 users) by the end.
    assert result["clusters_found"] == 0  # a CSV carries no cluster truth
    assert timeline[-1]["served"] >= 396
    assert result["full_knowledge_served"] >= timeline[-1]["served"]
    assert result["sweep_done_s"] is not None and result["sweep_done_s"] < 1500
    assert result["users"] == 401


def test_simulate_writes_tracks_csv_every_sample(small_run):
    _, out = small_run
    result = json.loads((out / "result.json").read_text())
    with (out / "tracks.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["t", "drone", "lat", "lon"]
    samples = int(round(result["ended_s"] / result["sample_period_s"])) + 1
    assert len(rows) == samples * 2
    assert {r["drone"] for r in rows} == {"1", "2"}
    assert float(rows[-1]["t"]) == result["ended_s"]
    assert (out / "users.csv").read_text().startswith("lat,lon\n")


def test_simulate_draws_users_from_the_config_without_users(tmp_path):
    out = tmp_path / "out"
    code = main(["simulate", "--area", str(square_geojson(tmp_path)), "--drones", "2",
                 "--algorithm", "random", "--seed", "5", "--time-limit", "60", "--no-oracle",
                 "--out", str(out)])
    assert code == 0
    result = json.loads((out / "result.json").read_text())
    assert result["algorithm"] == "random"
    # Table 2 generator on 16 km^2: two clusters of ~3927 and ~48 background users.
    assert 7000 < result["users"] < 9000
    assert result["clusters"] == 2


def bad(tmp_path, capsys, *extra, users_text=None):
    area = square_geojson(tmp_path)
    args = ["simulate", "--area", str(area), "--drones", "2", "--seed", "1", "--no-oracle",
            "--out", str(tmp_path / "out")]
    if users_text is not None:
        path = tmp_path / "u.csv"
        path.write_text(users_text, encoding="utf-8")
        args += ["--users", str(path)]
    code = main([*args, *extra])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "out").exists()
    return err


def test_users_csv_with_a_missing_column_is_one_line_naming_the_fix(tmp_path, capsys):
    err = bad(tmp_path, capsys, users_text="lat,long\n-33.75,150.70\n")
    assert "line 1" in err and "lat,lon" in err


def test_users_csv_with_a_bad_value_names_the_line(tmp_path, capsys):
    err = bad(tmp_path, capsys, users_text="lat,lon\n-33.75,150.70\n-33.75,east\n")
    assert "line 3" in err


def test_users_outside_the_area_are_refused(tmp_path, capsys):
    lat, lon = FRAME.point_to_geodetic(0.0, 3000.0)  # 1 km north of the 4 km square
    err = bad(tmp_path, capsys, users_text=f"lat,lon\n{LAT0},{LON0}\n{lat},{lon}\n")
    assert "line 3" in err and "outside the area" in err


@pytest.mark.parametrize("limit", ["0", "-5", "soon"])
def test_time_limit_must_be_positive(tmp_path, capsys, limit):
    err = bad(tmp_path, capsys, f"--time-limit={limit}")
    assert "--time-limit" in err


def test_unknown_algorithm(tmp_path, capsys):
    err = bad(tmp_path, capsys, "--algorithm", "greedy")
    assert "--algorithm" in err and "sweep-search" in err


def test_negative_launch_latitude_works(tmp_path):
    lat, lon = FRAME.point_to_geodetic(-1900.0, -1900.0)
    out = tmp_path / "out"
    code = main(["simulate", "--area", str(square_geojson(tmp_path)), "--drones", "1",
                 f"--launch={lat},{lon}", "--algorithm", "attractive", "--time-limit", "20",
                 "--no-oracle", "--out", str(out)])
    assert code == 0
    with (out / "tracks.csv").open() as fh:
        first = next(csv.DictReader(fh))
    assert abs(float(first["lat"]) - lat) < 1e-5 and abs(float(first["lon"]) - lon) < 1e-5
