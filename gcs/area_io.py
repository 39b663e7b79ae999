"""Operating areas from the files users have: GeoJSON, KML/KMZ, QGroundControl .plan, .poly.

1. :func:`read_area` reads the file and picks the format by its content (a ZIP is KMZ, ``<``
   starts KML, JSON with ``"fileType": "Plan"`` is a QGC plan, other JSON is GeoJSON) and, for
   text that is none of these, by its extension (``.poly``).
2. One parser per format turns the text into :class:`FoundPolygon` candidates, each with its
   exterior ring as (lat, lon), its holes and the file's no-fly zones (a QGC plan's exclusion
   fences): :func:`kml_polygons`, :func:`plan_polygons`, :func:`poly_polygons`.
   GeoJSON goes to :func:`mission.area.area_from_geojson` as before.
3. :func:`choose_polygon` keeps exactly one candidate or refuses with the candidates' names.
4. :func:`mission.area.area_from_latlon` checks the ring (vertex count, range, swapped order,
   self-crossing) as for any area; holes and exclusion fences become no-fly zones (issue 11).

Every error is an :class:`InvalidArea` whose problem starts with the file's name. The parsers
use the standard library only: the four formats need a few dozen lines of ``xml.etree``,
``zipfile`` and ``json``, and a dependency (fastkml, lxml) would add import time and not the
checks a sweep area needs. ElementTree resolves no external entities and the expat it links
refuses entity-expansion bombs; a KMZ member's declared size is checked before it is read.
"""

from __future__ import annotations

import io
import json
import logging
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mission.errors import InvalidArea
from mission.nofly_zone import NoFlyZone, circle_zone

if TYPE_CHECKING:
    from mission.area import OperatingArea

log = logging.getLogger(__name__)

FORMATS_HINT = "give a GeoJSON, KML, KMZ, QGroundControl .plan or Mission Planner .poly file"
# A KMZ member larger than this is not an area drawn by hand (guards against ZIP bombs).
MAX_KML_BYTES = 50_000_000

LatLon = tuple[float, float]


@dataclass(frozen=True, kw_only=True)
class FoundPolygon:
    """One polygon found in a file: its exterior ring, its holes and the file's no-fly zones."""

    label: str  # how the error messages name it: "Placemark 'Field 1'", "survey item 3"
    ring_deg: tuple[LatLon, ...]  # (lat, lon), as in the file (closed or not)
    holes_deg: tuple[tuple[LatLon, ...], ...] = ()  # inner rings: places never to enter
    no_fly: tuple[NoFlyZone, ...] = ()  # a plan's exclusion fences


def _err(file_name: str, problem: str, fix: str, field: str) -> InvalidArea:
    return InvalidArea(field, f"{file_name}: {problem}", fix)


# --- KML / KMZ ----------------------------------------------------------------------------------


def _local(tag: str) -> str:
    """'{http://www.opengis.net/kml/2.2}Polygon' -> 'Polygon': any KML namespace, or none."""
    return tag.rsplit("}", 1)[-1]


def _children(element: ET.Element, name: str) -> list[ET.Element]:
    return [child for child in element if _local(child.tag) == name]


def _kml_ring(text: str, label: str, file_name: str, field: str) -> tuple[LatLon, ...]:
    """KML ``<coordinates>``: whitespace-separated ``lon,lat[,alt]`` tuples."""
    ring: list[LatLon] = []
    for token in text.split():
        parts = token.split(",")
        try:
            lon, lat = float(parts[0]), float(parts[1])
        except (IndexError, ValueError) as exc:
            raise _err(file_name, f"{label}: coordinate {token!r} is not lon,lat[,alt]",
                       "write KML coordinates as lon,lat[,alt] separated by spaces", field
                       ) from exc
        ring.append((lat, lon))
    return tuple(ring)


def kml_polygons(text: str | bytes, *, file_name: str = "area.kml",
                 field: str = "--area") -> list[FoundPolygon]:
    """Every ``<Polygon>`` of a KML document (in Placemarks, MultiGeometry, Folders), in order.

    Coordinates are ``lon,lat[,alt]``; the altitude is ignored. Namespaces are ignored, so KML
    2.2, Google Earth's older namespaces and un-namespaced files read alike.
    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise _err(file_name, f"is not valid KML/XML ({exc})", FORMATS_HINT, field) from exc
    found: list[FoundPolygon] = []

    def visit(element: ET.Element, placemark: str | None) -> None:
        name = _local(element.tag)
        if name == "Placemark":
            names = _children(element, "name")
            title = (names[0].text or "").strip() if names else ""
            placemark = f"Placemark {title!r}" if title else f"Placemark {len(found) + 1}"
        if name == "Polygon":
            label = placemark or f"Polygon {len(found) + 1}"
            outer = [c for b in _children(element, "outerBoundaryIs")
                     for r in _children(b, "LinearRing") for c in _children(r, "coordinates")]
            if not outer:
                raise _err(file_name, f"{label}: Polygon has no outerBoundaryIs/LinearRing/"
                           "coordinates", "draw the polygon again or export it as KML",
                           field)
            inner = [c for b in _children(element, "innerBoundaryIs")
                     for r in _children(b, "LinearRing") for c in _children(r, "coordinates")]
            ring = _kml_ring(outer[0].text or "", label, file_name, field)
            holes = tuple(_kml_ring(c.text or "", f"{label} inner boundary {k + 1}", file_name,
                                    field) for k, c in enumerate(inner))
            found.append(FoundPolygon(label=label, ring_deg=ring, holes_deg=holes))
            return
        for child in element:
            visit(child, placemark)

    visit(root, None)
    return found


def kmz_kml(data: bytes, *, file_name: str = "area.kmz", field: str = "--area") -> bytes:
    """The KML document inside a KMZ: ``doc.kml`` by convention, else the first ``.kml``."""
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
    except zipfile.BadZipFile as exc:
        raise _err(file_name, "is not a valid KMZ (ZIP) archive", FORMATS_HINT, field) from exc
    with archive:
        members = [i for i in archive.infolist() if i.filename.lower().endswith(".kml")]
        if not members:
            raise _err(file_name, "the KMZ archive holds no .kml document",
                       "save the area from Google Earth as KMZ or KML again", field)
        # Google Earth writes doc.kml at the root; other tools put one .kml anywhere.
        members.sort(key=lambda i: (i.filename.lower() != "doc.kml", i.filename.count("/")))
        member = members[0]
        if member.file_size > MAX_KML_BYTES:
            raise _err(file_name, f"{member.filename} is {member.file_size} bytes unpacked",
                       "give an area file under 50 MB", field)
        return archive.read(member)


# --- QGroundControl .plan -----------------------------------------------------------------------


def _latlon_list(points: Any, label: str, file_name: str, field: str) -> tuple[LatLon, ...]:
    """QGC's [[lat, lon(, alt)], ...] (survey polygons and fences are lat first)."""
    if not isinstance(points, list):
        raise _err(file_name, f"{label}: polygon is not a list of [lat, lon]",
                   "save the plan from QGroundControl again", field)
    ring: list[LatLon] = []
    for i, point in enumerate(points):
        if (not isinstance(point, list) or len(point) < 2
                or not all(isinstance(c, int | float) and not isinstance(c, bool)
                           for c in point[:2])):
            raise _err(file_name, f"{label}: vertex {i} ({point!r}) is not [lat, lon]",
                       "QGroundControl polygons are [lat, lon] pairs", field)
        ring.append((float(point[0]), float(point[1])))
    return tuple(ring)


def _survey_polygon(item: Mapping[str, Any]) -> Any:
    # QGC writes the survey polygon next to TransectStyleComplexItem; accept it inside too.
    if "polygon" in item:
        return item["polygon"]
    transect = item.get("TransectStyleComplexItem")
    return transect.get("polygon") if isinstance(transect, Mapping) else None


def plan_polygons(doc: Any, *, file_name: str = "area.plan",
                  field: str = "--area") -> list[FoundPolygon]:
    """A QGC plan's area: its survey polygons if it has any, else its first inclusion fence.

    A plan ``sweepsearch plan`` wrote gives its exact area (``sweepSearch.areaPolygon``; its
    fence is the flight envelope, see :mod:`gcs.exports.qgc_plan`). Several survey items are
    returned together (the caller refuses the ambiguity); of several inclusion fences the first
    is used, as QGC lists them, with a warning naming it. Exclusion fences (polygons or
    circles) are no-fly zones, carried by every polygon returned.
    """
    if not isinstance(doc, Mapping) or doc.get("fileType") != "Plan":
        raise _err(file_name, 'is not a QGroundControl plan ("fileType": "Plan")', FORMATS_HINT,
                   field)
    fence = doc.get("geoFence") if isinstance(doc.get("geoFence"), Mapping) else {}
    polygons = fence.get("polygons") if isinstance(fence.get("polygons"), list) else []
    circles = fence.get("circles") if isinstance(fence.get("circles"), list) else []
    zones = tuple(_exclusions(polygons, circles, file_name, field))
    found = _plan_areas(doc, fence, polygons, file_name, field)
    return [replace(f, no_fly=zones) for f in found]


def _exclusions(polygons: list[Any], circles: list[Any], file_name: str,
                field: str) -> list[NoFlyZone]:
    out: list[NoFlyZone] = []
    for k, f in enumerate(polygons):
        if isinstance(f, Mapping) and f.get("inclusion") is False:
            label = f"exclusion fence {k + 1}"
            out.append(NoFlyZone(vertices_deg=_latlon_list(f.get("polygon"), label, file_name,
                                                           field)))
    for k, f in enumerate(circles):
        if isinstance(f, Mapping) and f.get("inclusion") is False:
            label = f"exclusion circle {k + 1}"
            circle = f.get("circle") if isinstance(f.get("circle"), Mapping) else {}
            centre = _latlon_list([circle.get("center")], label, file_name, field)[0]
            radius = circle.get("radius")
            if isinstance(radius, bool) or not isinstance(radius, int | float) or radius <= 0:
                raise _err(file_name, f"{label}: radius {radius!r} is not a distance > 0",
                           "give the circle's radius in metres", field)
            out.append(circle_zone(centre, float(radius)))
    return out


def _plan_areas(doc: Mapping[str, Any], fence: Mapping[str, Any], polygons: list[Any],
                file_name: str, field: str) -> list[FoundPolygon]:
    ours = doc.get("sweepSearch")
    if isinstance(ours, Mapping) and "areaPolygon" in ours:
        label = "sweepSearch.areaPolygon"
        return [FoundPolygon(label=label, ring_deg=_latlon_list(ours["areaPolygon"], label,
                                                                file_name, field))]
    mission = doc.get("mission") if isinstance(doc.get("mission"), Mapping) else {}
    items = mission.get("items") if isinstance(mission.get("items"), list) else []
    surveys = [
        FoundPolygon(label=f"survey item {n}",
                     ring_deg=_latlon_list(_survey_polygon(item), f"survey item {n}", file_name,
                                           field))
        for n, item in enumerate(items, start=1)
        if isinstance(item, Mapping) and item.get("type") == "ComplexItem"
        and str(item.get("complexItemType", "")).lower() == "survey"
    ]
    if surveys:
        return surveys
    inclusions = [f for f in polygons if isinstance(f, Mapping) and f.get("inclusion", True)]
    if len(inclusions) > 1:
        log.warning("%s: %d inclusion fences, using the first as the area", file_name,
                    len(inclusions))
    if inclusions:
        label = "inclusion fence 1"
        return [FoundPolygon(label=label, ring_deg=_latlon_list(inclusions[0].get("polygon"),
                                                                label, file_name, field))]
    if isinstance(fence.get("polygon"), list) and fence["polygon"]:  # geoFence version 1
        return [FoundPolygon(label="geofence polygon",
                             ring_deg=_latlon_list(fence["polygon"], "geofence polygon",
                                                   file_name, field))]
    return []


# --- Mission Planner .poly ----------------------------------------------------------------------


def poly_polygons(text: str, *, file_name: str = "area.poly",
                  field: str = "--area") -> list[FoundPolygon]:
    """Mission Planner's polygon file: one ``lat lon`` per line, ``#`` starts a comment."""
    ring: list[LatLon] = []
    for number, line in enumerate(text.splitlines(), start=1):
        content = line.split("#", 1)[0].strip()
        if not content:
            continue
        parts = content.replace(",", " ").split()
        try:
            if len(parts) != 2:
                raise ValueError(content)
            ring.append((float(parts[0]), float(parts[1])))
        except ValueError as exc:
            raise _err(file_name, f"line {number} ({line.strip()!r}) is not 'lat lon'",
                       "write one 'lat lon' pair in degrees per line", field) from exc
    return [FoundPolygon(label="polygon", ring_deg=tuple(ring))] if ring else []


# --- choosing and reading -----------------------------------------------------------------------


def choose_polygon(found: Sequence[FoundPolygon], *, file_name: str,
                   field: str = "--area") -> FoundPolygon:
    """The one polygon of a file; none or several are refused by name."""
    if not found:
        raise _err(file_name, "no polygon found", FORMATS_HINT + " holding the area's polygon",
                   field)
    if len(found) > 1:
        names = ", ".join(p.label for p in found[:5]) + (", ..." if len(found) > 5 else "")
        raise _err(file_name, f"holds {len(found)} polygons ({names}), expected exactly one",
                   "keep only the operating area's polygon in the file", field)
    return found[0]


# The coordinate order each format is read in, for the messages about range and swapped order.
_ORDER = {"kml": "lon,lat", "kmz": "lon,lat", "json": "[lat, lon]", "poly": "'lat lon' lines"}


def _kind(file: Path, data: bytes) -> str:
    if data[:4] == b"PK\x03\x04":
        return "kmz"
    head = data.lstrip()[:1]
    if head == b"<":
        return "kml"
    if head in (b"{", b"[") or file.suffix.lower() in (".geojson", ".json", ".plan"):
        return "json"
    if file.suffix.lower() in (".kml", ".kmz"):
        return file.suffix.lower()[1:]
    return "poly"


def read_area(path: str | Path, *, field: str = "--area",
              allow_convex_hull: bool = False) -> OperatingArea:
    """The operating area in a file of any supported format (see the module docstring)."""
    from mission.area import area_from_geojson, area_from_latlon

    file = Path(path).expanduser()
    name = file.name
    try:
        data = file.read_bytes()
    except FileNotFoundError as exc:
        raise InvalidArea(field, f"{file} does not exist", FORMATS_HINT) from exc
    except OSError as exc:
        raise InvalidArea(field, f"cannot read {file} ({exc.strerror})", FORMATS_HINT) from exc
    kind = _kind(file, data)
    try:
        if kind == "json":
            try:
                doc = json.loads(data.decode("utf-8-sig"))
            except UnicodeDecodeError as exc:
                raise _err(name, "is not UTF-8 text", FORMATS_HINT, field) from exc
            except json.JSONDecodeError as exc:
                raise _err(name, f"is not valid JSON (line {exc.lineno}: {exc.msg})",
                           "give a GeoJSON Polygon or a FeatureCollection with one", field
                           ) from exc
            if not (isinstance(doc, Mapping) and doc.get("fileType") == "Plan"):
                return area_from_geojson(doc, allow_convex_hull=allow_convex_hull, field=field)
            found = plan_polygons(doc, file_name=name, field=field)
        elif kind in ("kml", "kmz"):
            kml = kmz_kml(data, file_name=name, field=field) if kind == "kmz" else data
            found = kml_polygons(kml, file_name=name, field=field)
        else:
            try:
                text = data.decode("utf-8-sig")
            except UnicodeDecodeError as exc:
                raise _err(name, "is not a text file", FORMATS_HINT, field) from exc
            found = poly_polygons(text, file_name=name, field=field)
        chosen = choose_polygon(found, file_name=name, field=field)
        try:
            return area_from_latlon(chosen.ring_deg, allow_convex_hull=allow_convex_hull,
                                    holes_deg=chosen.holes_deg, no_fly=chosen.no_fly,
                                    field=field)
        except InvalidArea as exc:
            fix = exc.fix  # mission.area's hints speak of GeoJSON's order; say this file's
            if "swapped" in exc.problem:
                fix = f"{name} is read as {_ORDER[kind]}: swap the two numbers of each vertex"
            elif "out of range" in exc.problem:
                fix = (f"{name} is read as {_ORDER[kind]}; latitude in [-90, 90], "
                       "longitude in [-180, 180]")
            raise _err(name, f"{chosen.label}: {exc.problem}", fix, exc.field) from exc
    except InvalidArea as exc:
        if exc.problem.startswith(f"{name}: "):
            raise
        raise _err(name, exc.problem, exc.fix, exc.field) from exc


def read_no_fly(path: str | Path, *, field: str = "--no-fly") -> list[NoFlyZone]:
    """No-fly zones in a file: GeoJSON polygons (:func:`mission.area.no_fly_from_geojson`,
    a Feature's ``buffer_m`` grows its zone) or a QGroundControl plan's exclusion fences."""
    from mission.area import no_fly_from_geojson

    file = Path(path).expanduser()
    try:
        data = file.read_bytes()
    except OSError as exc:
        raise InvalidArea(field, f"cannot read {file} ({exc.strerror or exc})",
                          "give a GeoJSON file of no-fly polygons") from exc
    try:
        doc = json.loads(data.decode("utf-8-sig"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise _err(file.name, f"is not JSON ({exc})",
                   "give a GeoJSON file of no-fly polygons or a QGC .plan", field) from exc
    try:
        if isinstance(doc, Mapping) and doc.get("fileType") == "Plan":
            fence = doc.get("geoFence") if isinstance(doc.get("geoFence"), Mapping) else {}
            polygons = fence.get("polygons") if isinstance(fence.get("polygons"), list) else []
            circles = fence.get("circles") if isinstance(fence.get("circles"), list) else []
            zones = _exclusions(polygons, circles, file.name, field)
            if not zones:
                raise _err(file.name, "has no exclusion fence", "draw the no-fly zones as "
                           "exclusion fences in QGroundControl", field)
            return zones
        return no_fly_from_geojson(doc, field=field)
    except InvalidArea as exc:
        if exc.problem.startswith(f"{file.name}: "):
            raise
        raise _err(file.name, exc.problem, exc.fix, exc.field) from exc
