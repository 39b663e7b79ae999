"""gcs.area_io: the operating area from GeoJSON, KML, KMZ, QGroundControl .plan and .poly files.

The same pentagon written in every format reads back as the same area, vertex for vertex; each
way a file can be unusable gives one InvalidArea naming the flag, the file and the problem.
"""

from __future__ import annotations

import json
import logging
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from gcs.area_io import read_area
from gcs.cli import main
from mission.area import OperatingArea, area_from_latlon
from mission.errors import InvalidArea
from tests.shapes import geojson_polygon

# (lat, lon), counter-clockwise, near Canberra: not a rectangle, so vertex order matters.
PENTAGON_DEG = [(-35.3700, 149.1560), (-35.3700, 149.1760), (-35.3590, 149.1800),
                (-35.3520, 149.1660), (-35.3590, 149.1540)]
KML_NS = "http://www.opengis.net/kml/2.2"


def kml_text(rings: list[list[tuple[float, float]]], *, namespace: str | None = KML_NS,
             names: list[str] | None = None, holes: int = 0) -> str:
    """Google Earth's layout: Document/Placemark/Polygon/outerBoundaryIs/LinearRing."""
    placemarks = []
    for n, ring in enumerate(rings):
        closed = [*ring, ring[0]]
        # Google Earth writes lon,lat,alt tuples over several indented lines.
        coords = "\n\t\t\t\t".join(f"{lon!r},{lat!r},0" for lat, lon in closed)
        inner = "".join(
            "<innerBoundaryIs><LinearRing><coordinates>149.16,-35.362,0 149.17,-35.362,0 "
            "149.165,-35.360,0 149.16,-35.362,0</coordinates></LinearRing></innerBoundaryIs>"
            for _ in range(holes))
        name = names[n] if names else f"Area {n + 1}"
        placemarks.append(
            f"<Placemark><name>{name}</name><styleUrl>#m_ylw-pushpin</styleUrl><Polygon>"
            f"<tessellate>1</tessellate><outerBoundaryIs><LinearRing><coordinates>\n\t\t\t\t"
            f"{coords}\n\t\t\t</coordinates></LinearRing></outerBoundaryIs>{inner}</Polygon>"
            f"</Placemark>")
    xmlns = f' xmlns="{namespace}" xmlns:gx="http://www.google.com/kml/ext/2.2"' \
        if namespace else ""
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<kml{xmlns}><Document>'
            f'<name>area.kml</name>{"".join(placemarks)}</Document></kml>\n')


def kmz_bytes(kml: str, path: Path, *, member: str = "doc.kml") -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr(member, kml)
        archive.writestr("files/icon.png", b"\x89PNG")
    return path


def qgc_plan(*, surveys: list[list[tuple[float, float]]] = (),  # type: ignore[assignment]
             fences: list[tuple[bool, list[tuple[float, float]]]] = (),  # type: ignore[assignment]
             circles: list[bool] = ()) -> dict[str, Any]:  # type: ignore[assignment]
    """A QGC 4.x plan: a take-off item, survey ComplexItems, then geofence polygons/circles."""
    items: list[dict[str, Any]] = [{
        "autoContinue": True, "command": 22, "doJumpId": 1, "frame": 3,
        "params": [0, 0, 0, None, -35.36, 149.16, 50], "type": "SimpleItem"}]
    for ring in surveys:
        items.append({
            "TransectStyleComplexItem": {"CameraCalc": {"DistanceToSurface": 50},
                                         "Items": [], "VisualTransectPoints": [], "version": 2},
            "angle": 0, "complexItemType": "survey", "entryLocation": 0,
            "flyAlternateTransects": False, "polygon": [[lat, lon] for lat, lon in ring],
            "splitConcavePolygons": False, "type": "ComplexItem", "version": 5})
    return {
        "fileType": "Plan",
        "geoFence": {
            "circles": [{"circle": {"center": [-35.36, 149.16], "radius": 50}, "inclusion": inc,
                         "version": 1} for inc in circles],
            "polygons": [{"inclusion": inc, "polygon": [[lat, lon] for lat, lon in ring],
                          "version": 1} for inc, ring in fences],
            "version": 2},
        "groundStation": "QGroundControl",
        "mission": {"cruiseSpeed": 15, "firmwareType": 12, "hoverSpeed": 5, "items": items,
                    "plannedHomePosition": [-35.363, 149.165, 584], "vehicleType": 2,
                    "version": 2},
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }


def poly_text(ring: list[tuple[float, float]], *, closed: bool = True) -> str:
    """Mission Planner's .poly: a comment line, then 'lat lon' lines."""
    lines = ["#saved by Mission Planner 1.3.80"]
    lines += [f"{lat!r} {lon!r}" for lat, lon in ring + ring[:1] * closed]
    return "\n".join(lines) + "\n"


Writer = Callable[[Path], Path]


def _text(name: str, text: str) -> Writer:
    def write(folder: Path) -> Path:
        (folder / name).write_text(text, encoding="utf-8")
        return folder / name
    return write


FORMATS: dict[str, Writer] = {
    "geojson": _text("a.geojson", json.dumps(geojson_polygon(PENTAGON_DEG))),
    "kml 2.2": _text("a.kml", kml_text([PENTAGON_DEG])),
    "kml without namespace": _text("a.kml", kml_text([PENTAGON_DEG], namespace=None)),
    "kml Google Earth 2.1 namespace": _text(
        "a.kml", kml_text([PENTAGON_DEG], namespace="http://earth.google.com/kml/2.1")),
    "kmz": lambda folder: kmz_bytes(kml_text([PENTAGON_DEG]), folder / "a.kmz"),
    "kmz with the kml in a folder": lambda folder: kmz_bytes(
        kml_text([PENTAGON_DEG]), folder / "a.kmz", member="area/field.kml"),
    "plan survey polygon": _text("a.plan", json.dumps(qgc_plan(surveys=[PENTAGON_DEG]))),
    "plan inclusion fence": _text("a.plan", json.dumps(qgc_plan(fences=[(True, PENTAGON_DEG)]))),
    "plan survey beats the fence": _text("a.plan", json.dumps(qgc_plan(
        surveys=[PENTAGON_DEG], fences=[(True, [(-35.40, 149.10), (-35.40, 149.25),
                                                (-35.30, 149.20)])]))),
    "poly closed": _text("a.poly", poly_text(PENTAGON_DEG)),
    "poly open": _text("a.poly", poly_text(PENTAGON_DEG, closed=False)),
    "kml named .txt": _text("a.txt", kml_text([PENTAGON_DEG])),
    "plan named .json": _text("a.json", json.dumps(qgc_plan(surveys=[PENTAGON_DEG]))),
}


@pytest.fixture(scope="module")
def reference() -> OperatingArea:
    return area_from_latlon(PENTAGON_DEG)


@pytest.mark.parametrize("fmt", list(FORMATS))
def test_every_format_gives_the_same_area(fmt: str, tmp_path: Path,
                                          reference: OperatingArea) -> None:
    area = read_area(FORMATS[fmt](tmp_path))
    assert area.vertices_deg == reference.vertices_deg
    assert area.polygon_m.equals_exact(reference.polygon_m, tolerance=1e-6)


def test_several_inclusion_fences_use_the_first_and_say_so(
        tmp_path: Path, reference: OperatingArea, caplog: pytest.LogCaptureFixture) -> None:
    other = [(-35.40, 149.10), (-35.40, 149.25), (-35.30, 149.20)]
    path = _text("two.plan", json.dumps(qgc_plan(fences=[(True, PENTAGON_DEG),
                                                         (True, other)])))(tmp_path)
    with caplog.at_level(logging.WARNING, logger="gcs.area_io"):
        area = read_area(path)
    assert area.vertices_deg == reference.vertices_deg
    assert "two.plan: 2 inclusion fences, using the first" in caplog.text


SWAPPED = [(lon, lat) for lat, lon in PENTAGON_DEG]
TWO_POINTS = PENTAGON_DEG[:2]

BAD_FILES: dict[str, tuple[Writer, str]] = {
    "kml without a polygon": (_text("p.kml", f'<kml xmlns="{KML_NS}"><Placemark><name>pin'
                                             "</name><Point><coordinates>149.1,-35.3,0"
                                             "</coordinates></Point></Placemark></kml>"),
                              "no polygon found"),
    "kml with two placemarks": (_text("two.kml", kml_text([PENTAGON_DEG, PENTAGON_DEG],
                                                          names=["North", "South"])),
                                "holds 2 polygons (Placemark 'North', Placemark 'South')"),
    "kml lat,lon swapped": (_text("s.kml", kml_text([SWAPPED])), "swapped"),
    "kml two vertices": (_text("t.kml", kml_text([TWO_POINTS])), "at least 3"),
    "kml bad coordinate": (_text("c.kml", kml_text([PENTAGON_DEG]).replace(
        "149.156,", "149.156;", 1)), "is not lon,lat[,alt]"),
    "not xml": (_text("x.kml", "<kml><Placemark>"), "is not valid KML/XML"),
    "kmz not a zip": (_text("z.kmz", "garbage"), "is not a valid KMZ"),
    "kmz without kml": (lambda folder: _zip_without_kml(folder / "e.kmz"), "no .kml document"),
    "plan with two surveys": (_text("s.plan", json.dumps(qgc_plan(
        surveys=[PENTAGON_DEG, PENTAGON_DEG]))), "(survey item 2, survey item 3)"),
    "plan with no polygon": (_text("n.plan", json.dumps(qgc_plan())), "no polygon found"),
    "plan fence out of range": (_text("r.plan", json.dumps(qgc_plan(
        fences=[(True, [(-95.0, 149.1), (-95.0, 149.2), (-94.9, 149.2)])]))), "out of range"),
    "plan vertex not a pair": (_text("v.plan", json.dumps(qgc_plan(
        fences=[(True, [(-35.3, 149.1)])])).replace("[-35.3, 149.1]", '"x"')),
        "is not [lat, lon]"),
    "poly two vertices": (_text("t.poly", poly_text(TWO_POINTS)), "at least 3"),
    "poly bad line": (_text("b.poly", poly_text(PENTAGON_DEG).replace("-35.359 ", "-35.359;")),
                      "line 4 ('-35.359;149.18')"),
    "poly lat out of range": (_text("r.poly", poly_text([(95.0, 149.1), (95.0, 149.2),
                                                         (94.9, 149.2)])), "out of range"),
    "poly lon lat swapped": (_text("s.poly", poly_text(SWAPPED)), "swapped"),
    "empty poly": (_text("e.poly", "# nothing\n"), "no polygon found"),
    "geojson bad json": (_text("g.geojson", '{"type": "Polygon"'), "is not valid JSON"),
    "missing file": (lambda folder: folder / "missing.kml", "does not exist"),
}


@pytest.mark.parametrize(("name", "text", "zones"), [
    ("h.kml", kml_text([PENTAGON_DEG], holes=1), 1),
    ("x.plan", json.dumps(qgc_plan(surveys=[PENTAGON_DEG], fences=[(False, PENTAGON_DEG[:3])])),
     1),
    ("c.plan", json.dumps(qgc_plan(fences=[(True, PENTAGON_DEG)], circles=[False, False])), 2),
])
def test_holes_and_exclusion_fences_become_no_fly_zones(name: str, text: str, zones: int,
                                                         tmp_path: Path,
                                                         reference: OperatingArea) -> None:
    (tmp_path / name).write_text(text)
    area = read_area(tmp_path / name)
    assert len(area.no_fly_m) == zones and len(area.no_fly_deg) == zones
    assert area.area_m2 < reference.area_m2
    assert area.vertices_deg == reference.vertices_deg


def test_an_exclusion_circle_is_held_whole(tmp_path: Path) -> None:
    (tmp_path / "c.plan").write_text(json.dumps(qgc_plan(fences=[(True, PENTAGON_DEG)],
                                                         circles=[False])))
    area = read_area(tmp_path / "c.plan")
    centre = area.frame.point_to_local(-35.36, 149.16)
    from shapely.geometry import Point

    assert area.no_fly_m[0].contains(Point(centre).buffer(49.9))


def _zip_without_kml(path: Path) -> Path:
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("readme.txt", "no kml")
    return path


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_bad_files_name_the_file_and_the_problem(case: str, tmp_path: Path) -> None:
    writer, words = BAD_FILES[case]
    path = writer(tmp_path)
    with pytest.raises(InvalidArea) as err:
        read_area(path)
    assert err.value.field == "--area"
    assert path.name in err.value.problem
    assert words in str(err.value), str(err.value)


def test_swapped_order_is_explained_in_the_files_own_order(tmp_path: Path) -> None:
    with pytest.raises(InvalidArea) as err:
        read_area(_text("s.poly", poly_text(SWAPPED))(tmp_path))
    assert "s.poly is read as 'lat lon' lines" in err.value.fix
    with pytest.raises(InvalidArea) as err:
        read_area(_text("s.kml", kml_text([SWAPPED]))(tmp_path))
    assert "s.kml is read as lon,lat" in err.value.fix


def test_plan_accepts_a_kml_area_and_refuses_two_in_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    area = _text("field.kml", kml_text([PENTAGON_DEG]))(tmp_path)
    out = tmp_path / "out"
    assert main(["plan", "--area", str(area), "--drones", "2", "--coverage-radius", "150",
                 "--out", str(out)]) == 0
    assert (out / "drone-2.plan").exists()
    capsys.readouterr()
    two = _text("two.kml", kml_text([PENTAGON_DEG, PENTAGON_DEG]))(tmp_path)
    rc = main(["plan", "--area", str(two), "--drones", "2", "--out", str(tmp_path / "out2")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert err.startswith("sweepsearch plan: error: --area: two.kml: holds 2 polygons")
    assert not (tmp_path / "out2").exists()


def test_config_area_file_may_be_a_poly(tmp_path: Path, reference: OperatingArea) -> None:
    from gcs.config_io import load_area, load_scenario

    (tmp_path / "field.poly").write_text(poly_text(PENTAGON_DEG))
    (tmp_path / "c.toml").write_text('[area]\nfile = "field.poly"\n')
    area = load_area(None, load_scenario(tmp_path / "c.toml"))
    assert area.vertices_deg == reference.vertices_deg
    (tmp_path / "field.poly").write_text(poly_text(TWO_POINTS))
    with pytest.raises(InvalidArea) as err:
        load_area(None, load_scenario(tmp_path / "c.toml"))
    assert err.value.field == "area.file" and "field.poly" in err.value.problem
