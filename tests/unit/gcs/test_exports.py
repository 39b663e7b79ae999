"""gcs.exports and gcs.output_dir: what `sweepsearch plan` writes, read back by other tools.

The .plan files go through MAVSDK's own QGroundControl importer (the native mavsdk >= 4
binding, fed one HEARTBEAT as raw bytes so a System exists; no socket, no mavsdk_server) and
the .waypoints files through pymavlink's MAVWPLoader. Both must give back the very items the
drone would be sent.
"""

from __future__ import annotations

import json
import math
import time
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path

import pytest
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.mission_raw.mission_raw import MissionRaw
from pymavlink import mavwp
from pymavlink.dialects.v20 import common as mavlink2
from shapely.geometry import Point as ShapelyPoint
from shapely.geometry import Polygon
from shapely.ops import unary_union

from gcs.area_io import read_area
from gcs.exports import drone_mission_items, launch_deg, write_plan_outputs
from gcs.exports.qgc_plan import FIRMWARE_ARDUPILOT, FIRMWARE_PX4, plan_text
from gcs.exports.wpl import wpl_text
from gcs.output_dir import staged_output
from mission.area import area_from_geojson, area_from_latlon, rectangle_area, with_no_fly
from mission.mission_items import MissionItem
from mission.nofly_zone import NoFlyZone
from mission.plan import FleetPlan, plan_fleet

PENTAGON_DEG = [(-35.3700, 149.1560), (-35.3700, 149.1760), (-35.3590, 149.1800),
                (-35.3520, 149.1660), (-35.3590, 149.1540)]
LATLON_TOL_DEG = 1e-7


def _plan(area_deg: list[tuple[float, float]] | None = None, **kwargs: object) -> FleetPlan:
    area = area_from_latlon(area_deg or PENTAGON_DEG)
    args: dict[str, object] = {"drones": 3, "proportions": (0.4, 0.3, 0.3),
                               "launch_deg": (-35.3632, 149.1652), "coverage_radius_m": 150.0,
                               "altitude_m": 60.0, "speed_m_s": 12.0}
    args.update(kwargs)
    return plan_fleet(area, **args)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def plan() -> FleetPlan:
    return _plan()


@pytest.fixture(scope="module")
def out(plan: FleetPlan, tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("plan")
    write_plan_outputs(plan, folder, name="pentagon")
    return folder


class _Sink:
    def write(self, data: bytes) -> None:
        pass


def _mavsdk_importer(autopilot: int) -> Iterator[MissionRaw]:
    """MAVSDK's mission_raw plugin on a System that exists only from one raw HEARTBEAT."""
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        sdk.add_any_connection("raw://")
        link = mavlink2.MAVLink(_Sink(), srcSystem=1, srcComponent=1)
        heartbeat = link.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, autopilot, 0, 0, 0)
        data = heartbeat.pack(link)
        deadline = time.monotonic() + 5.0
        systems = sdk.get_systems()
        while not systems and time.monotonic() < deadline:
            sdk.pass_received_raw_bytes(data)
            time.sleep(0.02)
            systems = sdk.get_systems()
        assert systems, "MAVSDK did not see the heartbeat"
        yield MissionRaw(systems[0])
    finally:
        sdk.destroy()


@pytest.fixture(scope="module")
def ardupilot_importer() -> Iterator[MissionRaw]:
    yield from _mavsdk_importer(mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA)


@pytest.fixture(scope="module")
def px4_importer() -> Iterator[MissionRaw]:
    yield from _mavsdk_importer(mavlink2.MAV_AUTOPILOT_PX4)


def _same_param(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, abs=1e-6)


def _assert_same_item(ours: MissionItem, command: int, frame: int, params: tuple[float, ...],
                      lat_deg: float, lon_deg: float, alt_m: float, autocontinue: int) -> None:
    assert (command, frame, bool(autocontinue)) == (ours.command, ours.frame, ours.autocontinue)
    for theirs, mine in zip(params, ours.params, strict=True):
        assert _same_param(theirs, mine), (params, ours.params)
    assert abs(lat_deg - ours.lat_deg) <= LATLON_TOL_DEG + 1e-12
    assert abs(lon_deg - ours.lon_deg) <= LATLON_TOL_DEG + 1e-12
    assert alt_m == pytest.approx(ours.alt_m, abs=1e-3)


# --- .plan through MAVSDK's importer ---------------------------------------------------------


def test_plan_reads_back_through_mavsdk_for_ardupilot(
    plan: FleetPlan, out: Path, ardupilot_importer: MissionRaw
) -> None:
    for d in plan.drones:
        ours = drone_mission_items(plan, d.drone)
        data = ardupilot_importer.import_qgroundcontrol_mission(
            str(out / f"drone-{d.drone + 1}.plan"))
        items = data.mission_items
        home_lat, home_lon = launch_deg(plan, d.drone)
        # ArduPilot: MAVSDK puts plannedHomePosition in as seq 0.
        assert items[0].seq == 0 and items[0].command == 16
        assert abs(items[0].x * 1e-7 - home_lat) <= LATLON_TOL_DEG
        assert abs(items[0].y * 1e-7 - home_lon) <= LATLON_TOL_DEG
        assert len(items) == len(ours) + 1
        for theirs, mine in zip(items[1:], ours, strict=True):
            _assert_same_item(mine, theirs.command, theirs.frame,
                              (theirs.param1, theirs.param2, theirs.param3, theirs.param4),
                              theirs.x * 1e-7, theirs.y * 1e-7, theirs.z, theirs.autocontinue)


def test_plan_reads_back_through_mavsdk_for_px4(
    plan: FleetPlan, tmp_path: Path, px4_importer: MissionRaw
) -> None:
    write_plan_outputs(plan, tmp_path, firmware_type=FIRMWARE_PX4)
    doc = json.loads((tmp_path / "drone-2.plan").read_text())
    assert doc["mission"]["firmwareType"] == 12
    ours = drone_mission_items(plan, 1)
    items = px4_importer.import_qgroundcontrol_mission(str(tmp_path / "drone-2.plan"))
    assert [i.seq for i in items.mission_items] == list(range(len(ours)))
    for theirs, mine in zip(items.mission_items, ours, strict=True):
        _assert_same_item(mine, theirs.command, theirs.frame,
                          (theirs.param1, theirs.param2, theirs.param3, theirs.param4),
                          theirs.x * 1e-7, theirs.y * 1e-7, theirs.z, theirs.autocontinue)


def test_plan_file_has_qgcs_layout_and_strict_json(plan: FleetPlan, out: Path) -> None:
    text = (out / "drone-1.plan").read_text()
    assert "NaN" not in text  # NaN params are written null, as QGC does
    doc = json.loads(text)
    assert (doc["fileType"], doc["version"], doc["groundStation"]) == ("Plan", 1, "QGroundControl")
    mission = doc["mission"]
    assert (mission["version"], mission["firmwareType"], mission["vehicleType"]) == (2, 3, 2)
    assert mission["cruiseSpeed"] == plan.speed_m_s
    home = launch_deg(plan, 0)
    assert mission["plannedHomePosition"][:2] == pytest.approx(list(home), abs=1e-12)
    assert [i["doJumpId"] for i in mission["items"]] == list(range(1, len(mission["items"]) + 1))
    for item in mission["items"]:
        assert item["type"] == "SimpleItem" and len(item["params"]) == 7
        assert item["AltitudeMode"] == 1 and item["AMSLAltAboveTerrain"] is None
    takeoff = mission["items"][0]
    assert takeoff["command"] == 22 and takeoff["params"][3] is None
    assert takeoff["Altitude"] == plan.altitude_m
    assert doc["rallyPoints"]["points"] == []
    (fence,) = doc["geoFence"]["polygons"]  # one inclusion fence, the flight envelope
    assert fence["inclusion"] is True and fence["version"] == 1
    assert doc["sweepSearch"]["areaPolygon"] == [list(v) for v in plan.area.vertices_deg]


def _fence_m(plan: FleetPlan, doc: dict[str, object]) -> Polygon:
    ring = doc["geoFence"]["polygons"][0]["polygon"]  # type: ignore[index]
    x, y = plan.area.frame.to_local([p[0] for p in ring], [p[1] for p in ring])
    return Polygon(list(zip(x, y, strict=True)))


def test_plan_fence_holds_the_whole_flight_and_the_area(plan: FleetPlan, out: Path) -> None:
    # PX4 refuses a mission with a waypoint outside an uploaded fence; QGC uploads both.
    fences = []
    for d in plan.drones:
        doc = json.loads((out / f"drone-{d.drone + 1}.plan").read_text())
        fence = _fence_m(plan, doc)
        fences.append(fence)
        assert fence.is_valid and fence.exterior.is_ccw
        assert fence.contains(plan.area.polygon_m)
        for other in plan.drones:  # any drone may take over another's strip
            for point in (other.launch_m, *other.path_m):
                assert fence.exterior.distance(ShapelyPoint(point)) >= plan.coverage_radius_m
                assert fence.contains(ShapelyPoint(point))
    assert all(f.equals_exact(fences[0], 1e-6) for f in fences)  # one fence for the fleet
    grown = plan.area.polygon_m.convex_hull.buffer(2.5 * plan.coverage_radius_m)
    assert grown.contains(fences[0])  # an envelope, not a blanket over the map


def test_exported_plan_reads_back_as_the_area(plan: FleetPlan, out: Path, tmp_path: Path) -> None:
    for k in range(1, len(plan.drones) + 1):
        area = read_area(out / f"drone-{k}.plan")
        assert area.vertices_deg == plan.area.vertices_deg
    # Saved again by QGC (which drops keys it does not know), the fence is the area.
    doc = json.loads((out / "drone-1.plan").read_text())
    del doc["sweepSearch"]
    (tmp_path / "resaved.plan").write_text(json.dumps(doc))
    area = read_area(tmp_path / "resaved.plan")
    assert area.polygon_m.contains(plan.area.polygon_m.buffer(-1.0))
    assert area.area_m2 > plan.area.area_m2


def test_plan_fence_reads_back_through_mavsdk(
    plan: FleetPlan, out: Path, ardupilot_importer: MissionRaw
) -> None:
    doc = json.loads((out / "drone-1.plan").read_text())
    ring = doc["geoFence"]["polygons"][0]["polygon"]
    data = ardupilot_importer.import_qgroundcontrol_mission(str(out / "drone-1.plan"))
    fence = data.geofence_items
    assert len(fence) == len(ring)
    for theirs, (lat, lon) in zip(fence, ring, strict=True):
        assert theirs.command == mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
        assert theirs.mission_type == mavlink2.MAV_MISSION_TYPE_FENCE
        assert theirs.param1 == len(ring)  # vertex count, on every vertex
        assert abs(theirs.x * 1e-7 - lat) <= LATLON_TOL_DEG
        assert abs(theirs.y * 1e-7 - lon) <= LATLON_TOL_DEG
    assert len(data.mission_items) == len(drone_mission_items(plan, 0)) + 1


# --- .waypoints through pymavlink -------------------------------------------------------------


def test_waypoints_read_back_through_pymavlink(plan: FleetPlan, out: Path) -> None:
    for d in plan.drones:
        ours = drone_mission_items(plan, d.drone)
        loader = mavwp.MAVWPLoader()
        n = loader.load(str(out / f"drone-{d.drone + 1}.waypoints"))
        assert n == len(ours) + 1
        home = loader.wp(0)
        home_lat, home_lon = launch_deg(plan, d.drone)
        assert (home.seq, home.current, home.frame, home.command) == (0, 1, 0, 16)
        assert abs(home.x - home_lat) <= LATLON_TOL_DEG and abs(home.y - home_lon) <= 1e-7
        for seq, mine in enumerate(ours, start=1):
            w = loader.wp(seq)
            assert (w.seq, w.current) == (seq, 0)
            _assert_same_item(mine, w.command, w.frame, (w.param1, w.param2, w.param3, w.param4),
                              w.x, w.y, w.z, w.autocontinue)


def test_waypoints_lines_are_tab_separated_with_8_decimals(out: Path) -> None:
    lines = (out / "drone-1.waypoints").read_text().splitlines()
    assert lines[0] == "QGC WPL 110"
    for line in lines[1:]:
        fields = line.split("\t")
        assert len(fields) == 12
        for coord in fields[8:10]:
            assert len(coord.split(".")[1]) == 8


def test_text_writers_keep_an_antimeridian_mission_in_range() -> None:
    area = rectangle_area((-16.5, 179.995), 3000.0, 2000.0)
    p = plan_fleet(area, drones=2, coverage_radius_m=200.0, altitude_m=50.0, speed_m_s=10.0)
    lons = [lon for d in range(2) for _, lon in p.path_deg(d)]
    assert min(lons) < 0 < max(lons)  # the area straddles 180
    items = drone_mission_items(p, 0)
    home = launch_deg(p, 0)
    for line in wpl_text(items, home_deg=home).splitlines()[1:]:
        lon = float(line.split("\t")[9])
        assert -180.0 <= lon <= 180.0
    doc = json.loads(plan_text(items, home_deg=home, cruise_speed_m_s=10.0,
                               firmware_type=FIRMWARE_ARDUPILOT))
    assert all(-180.0 <= i["params"][5] <= 180.0 for i in doc["mission"]["items"]
               if i["command"] != 178)


# --- areas.geojson, plan.json, plan.kml, map.png --------------------------------------------


def test_areas_geojson_one_feature_per_drone_tiling_the_area(plan: FleetPlan, out: Path) -> None:
    doc = json.loads((out / "areas.geojson").read_text())
    assert doc["type"] == "FeatureCollection"
    feats = doc["features"]
    assert [f["properties"]["drone"] for f in feats] == [1, 2, 3]
    assert [f["properties"]["proportion"] for f in feats] == pytest.approx([0.4, 0.3, 0.3])
    for f in feats:
        assert f["properties"]["sweep_direction_deg"] == pytest.approx(plan.sweep_direction_deg)
        ring = f["geometry"]["coordinates"][0]
        assert ring[0] == ring[-1]
        assert all(149.0 < lon < 149.3 and -35.4 < lat < -35.3 for lon, lat in ring)  # [lon, lat]
    # Each feature is itself a valid area; together they give back the whole, by proportion.
    frame = plan.area.frame
    pieces = []
    for f in feats:
        sub = area_from_geojson(f)
        assert sub.area_m2 == pytest.approx(f["properties"]["proportion"] * plan.area.area_m2,
                                            rel=2e-3)
        lons, lats = zip(*f["geometry"]["coordinates"][0], strict=True)
        xs, ys = frame.to_local(list(lats), list(lons))
        pieces.append(Polygon(zip(xs, ys, strict=True)))
    union = unary_union(pieces)
    assert union.symmetric_difference(plan.area.polygon_m).area < 1e-4 * plan.area.area_m2


def test_plan_json_carries_the_plans_numbers(plan: FleetPlan, out: Path) -> None:
    doc = json.loads((out / "plan.json").read_text())
    assert doc["name"] == "pentagon"
    assert doc["sweep_direction_deg"] == pytest.approx(plan.sweep_direction_deg)
    assert doc["lane_spacing_m"] == plan.lane_spacing_m == 300.0
    assert doc["coverage_radius_m"] == 150.0 and doc["altitude_m"] == 60.0
    for entry, d in zip(doc["drones"], plan.drones, strict=True):
        assert entry["drone"] == d.drone + 1
        assert entry["path_length_m"] == pytest.approx(d.path_length_m)
        assert entry["turns"] == d.turns and entry["lanes"] == d.lanes
        assert entry["estimated_time_s"] == pytest.approx(d.estimated_time_s)
        assert entry["proportion"] == pytest.approx(d.sub_area.proportion)
        assert (out / entry["files"]["plan"]).is_file()
        assert (out / entry["files"]["waypoints"]).is_file()
    assert doc["estimated_time_s"] == pytest.approx(max(d.estimated_time_s for d in plan.drones))


def test_kml_has_each_sub_area_and_path_in_lon_lat(plan: FleetPlan, out: Path) -> None:
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    root = ET.parse(out / "plan.kml").getroot()
    polygons = root.findall(".//k:Polygon", ns)
    lines = root.findall(".//k:LineString", ns)
    assert len(polygons) == len(lines) == len(plan.drones)
    for line, d in zip(lines, plan.drones, strict=True):
        coords = [tuple(map(float, c.split(","))) for c in
                  line.find("k:coordinates", ns).text.split()]  # type: ignore[union-attr]
        assert len(coords) == 1 + len(d.path_m)  # launch, then every waypoint
        lat, lon = plan.path_deg(d.drone)[-1]
        assert coords[-1][:2] == pytest.approx((lon, lat), abs=1e-6)


def test_map_is_a_png(out: Path) -> None:
    data = (out / "map.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"


# --- output_dir: all or nothing ---------------------------------------------------------------


def test_staged_output_lands_whole_and_keeps_other_files(tmp_path: Path) -> None:
    target = tmp_path / "out"
    target.mkdir()
    (target / "notes.txt").write_text("mine")
    (target / "plan.json").write_text("old")
    with staged_output(target) as staging:
        (staging / "plan.json").write_text("new")
        (staging / "map.png").write_bytes(b"png")
        assert not (target / "map.png").exists()  # nothing visible before the end
    assert (target / "notes.txt").read_text() == "mine"
    assert (target / "plan.json").read_text() == "new"
    assert (target / "map.png").read_bytes() == b"png"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no staging folder left


def test_staged_output_failure_leaves_nothing(tmp_path: Path) -> None:
    target = tmp_path / "fresh"
    with pytest.raises(RuntimeError), staged_output(target) as staging:
        (staging / "plan.json").write_text("half")
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
    existing = tmp_path / "existing"
    existing.mkdir()
    (existing / "plan.json").write_text("old")
    with pytest.raises(RuntimeError), staged_output(existing) as staging:
        (staging / "plan.json").write_text("half")
        raise RuntimeError("boom")
    assert [p.name for p in existing.iterdir()] == ["plan.json"]
    assert (existing / "plan.json").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["existing"]


def test_staged_output_failure_removes_the_parents_it_created(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError), staged_output(tmp_path / "a" / "b" / "out") as staging:
        (staging / "x").write_text("half")
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_a_ring_across_the_antimeridian_is_cut_there_and_joined_on_reading() -> None:
    from gcs.exports.geojson_out import split_at_antimeridian
    from tests.shapes import ANTIMERIDIAN_LATLON

    ring = [[lon, lat] for lat, lon in ANTIMERIDIAN_LATLON] + [[179.95, -17.05]]
    geometry = split_at_antimeridian(ring)
    assert geometry["type"] == "MultiPolygon" and len(geometry["coordinates"]) == 2
    sides = []
    for (part,) in geometry["coordinates"]:
        lons = [lon for lon, _ in part]
        assert part[0] == part[-1]
        assert max(lons) - min(lons) == pytest.approx(0.05, abs=1e-9)
        sides.append(1 if min(lons) > 0 else -1)
    assert sorted(sides) == [-1, 1]
    joined = area_from_geojson(geometry)
    assert joined.vertices_deg == area_from_latlon(ANTIMERIDIAN_LATLON).vertices_deg
    # a ring that does not cross stays one Polygon, as written
    east = [[179.90, -17.05], [179.95, -17.05], [179.95, -16.95], [179.90, -17.05]]
    assert split_at_antimeridian(east) == {"type": "Polygon", "coordinates": [east]}


def test_a_multipolygon_not_cut_at_the_antimeridian_is_still_refused() -> None:
    from mission.errors import InvalidArea

    a = [[[150.0, -30.0], [150.1, -30.0], [150.1, -29.9], [150.0, -30.0]]]
    b = [[[151.0, -30.0], [151.1, -30.0], [151.1, -29.9], [151.0, -30.0]]]
    with pytest.raises(InvalidArea, match="MultiPolygon with 2 parts"):
        area_from_geojson({"type": "MultiPolygon", "coordinates": [a, b]})


def test_exclusion_fences_read_back_through_mavsdk(tmp_path: Path,
                                                   ardupilot_importer: MissionRaw) -> None:
    """Issue 11: a no-fly zone is an exclusion fence of the .plan, and MAVSDK's own importer
    reads it as one (after the inclusion fence, each vertex carrying the vertex count)."""
    zone = NoFlyZone(vertices_deg=((-35.3640, 149.1640), (-35.3640, 149.1680),
                                   (-35.3610, 149.1680), (-35.3610, 149.1640)))
    area = with_no_fly(area_from_latlon(PENTAGON_DEG), [zone])
    plan = plan_fleet(area, drones=2, proportions=(0.5, 0.5), launch_deg=(-35.3690, 149.1600),
                      coverage_radius_m=150.0, altitude_m=60.0, speed_m_s=12.0)
    write_plan_outputs(plan, tmp_path, name="zone")
    doc = json.loads((tmp_path / "drone-1.plan").read_text())
    polygons = doc["geoFence"]["polygons"]
    assert [p["inclusion"] for p in polygons] == [True, False]
    data = ardupilot_importer.import_qgroundcontrol_mission(str(tmp_path / "drone-1.plan"))
    fence = data.geofence_items
    inclusion, exclusion = polygons[0]["polygon"], polygons[1]["polygon"]
    assert len(fence) == len(inclusion) + len(exclusion)
    theirs = fence[len(inclusion):]
    for item, (lat, lon) in zip(theirs, exclusion, strict=True):
        assert item.command == mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
        assert item.param1 == len(exclusion)
        assert abs(item.x * 1e-7 - lat) <= LATLON_TOL_DEG
        assert abs(item.y * 1e-7 - lon) <= LATLON_TOL_DEG
    # the exclusion ring holds the zone (grown by nothing here): the fence QGC shows is the zone
    ring = Polygon([(lon, lat) for lat, lon in exclusion])
    assert ring.buffer(1e-7).contains(Polygon([(lon, lat) for lat, lon in zone.vertices_deg]))
