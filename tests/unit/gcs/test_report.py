"""report.html: one valid page with the spot table, the interactive map and the plot inlined."""

from __future__ import annotations

import json
import re

import pytest

from gcs.report_map import grid_step_deg
from tests.report_pages import check_page, simulate_run


@pytest.fixture(scope="module")
def run_out(tmp_path_factory):
    return simulate_run(tmp_path_factory.mktemp("report"))


def test_simulate_writes_the_report(run_out):
    for name in ("report.html", "report.md", "report-map.png", "report-served.png"):
        assert (run_out / name).stat().st_size > 0, name


def test_report_html_is_a_valid_page(run_out):
    page = check_page((run_out / "report.html").read_text(encoding="utf-8"))
    assert page.doctype.lower() == "doctype html"
    assert page.errors == []


def test_the_spot_table_is_a_table_with_a_header_and_one_row_per_spot(run_out):
    result = json.loads((run_out / "result.json").read_text(encoding="utf-8"))
    page = check_page((run_out / "report.html").read_text(encoding="utf-8"))
    assert len(page.tables) == 1
    table = page.tables[0]
    assert table["thead"] == [["#", "lat", "lon", "users", "drone", "t (s)"]]
    assert len(result["spots"]) >= 2  # the two clusters
    assert len(table["tbody"]) == len(result["spots"])
    for k, (row, spot) in enumerate(zip(table["tbody"], result["spots"], strict=True), 1):
        assert row == [str(k), f"{spot['lat']:.6f}", f"{spot['lon']:.6f}", str(spot["users"]),
                       str(spot["drone"]), f"{spot['t']:.0f}"]


def test_report_html_fetches_nothing(run_out):
    """Leaflet inlined, the plot a data: URI: no script, style or image from anywhere."""
    text = (run_out / "report.html").read_text(encoding="utf-8")
    assert not re.search(r"<(?:script|link|img)[^>]+(?:src|href)=\"(?!data:)", text)
    for host in ("jsdelivr", "cdnjs", "code.jquery", "googleapis"):  # folium's defaults
        assert host not in text, host
    assert "L.map(" in text and "leafletjs.com" in text  # Leaflet itself is in the page


def test_the_map_has_every_layer(run_out):
    text = (run_out / "report.html").read_text(encoding="utf-8")
    result = json.loads((run_out / "result.json").read_text(encoding="utf-8"))
    for name in ("operating area", "sub-areas", "tracks", "search arcs",
                 f"clusters found: {len(result['spots'])}",
                 f"final deployment: {result['served']} served", "lat/lon grid",
                 "OpenStreetMap (online)"):
        assert f'"{name}"' in text, name
    assert text.count("L.circle(") == len(result["final_deployment"])  # the R_d circles


@pytest.mark.parametrize(("span", "step"), [(0.1, 0.02), (0.04, 0.005), (1.0, 0.2),
                                            (0.0008, 0.0001)])
def test_grid_step_is_round_and_gives_at_most_eight_lines(span, step):
    assert grid_step_deg(span) == pytest.approx(step)
    assert span / grid_step_deg(span) <= 8
