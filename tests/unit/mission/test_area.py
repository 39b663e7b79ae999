"""Operating areas: every validation rule just inside and just outside its limit, every error
naming its field, and the areas users give (GeoJSON, vertices, rectangle, antimeridian)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from pyproj import Geod
from shapely.geometry import Polygon

from mission.area import (
    CONVEX_DEPTH_FRACTION,
    DEFAULT_CENTRE_DEG,
    MIN_AREA_M2,
    area_from_config,
    area_from_geojson,
    area_from_latlon,
    check_nonzero_area,
    check_not_swapped,
    check_range,
    is_nearly_convex,
    rectangle_area,
)
from mission.config import AreaConfig
from mission.errors import InvalidArea
from mission.frame import LocalFrame
from tests.shapes import (
    ANTIMERIDIAN_GEOJSON,
    ANTIMERIDIAN_LATLON,
    BOWTIE_LATLON,
    L_SHAPE_LATLON,
    TABLE2_CENTRE_DEG,
    TABLE2_GEOJSON,
    TABLE2_LATLON,
    convex_polygons,
    feature_collection,
    geojson_polygon,
)

GEOD = Geod(ellps="WGS84")


def _geod_area_m2(latlon: list[tuple[float, float]]) -> float:
    area, _ = GEOD.polygon_area_perimeter([p[1] for p in latlon], [p[0] for p in latlon])
    return abs(area)


def _raises(field: str, match: str) -> pytest.RaisesContext:  # type: ignore[type-arg]
    return pytest.raises(InvalidArea, match=rf"^{field}: .*{match}")


# --- the rules at their limits -----------------------------------------------------------------


def test_three_distinct_vertices_are_enough_two_are_not() -> None:
    area_from_latlon([(0.0, 0.0), (0.0, 0.01), (0.01, 0.01)], field="--area")
    with _raises("--area", "2 distinct vertices"):
        area_from_latlon([(0.0, 0.0), (0.0, 0.01), (0.0, 0.0), (0.0, 0.01)], field="--area")


def test_non_finite_coordinates_are_refused() -> None:
    with _raises("area.vertices_deg", "not a finite number"):
        area_from_latlon([(0.0, 0.0), (math.nan, 0.01), (0.01, 0.01)],
                         field="area.vertices_deg")


def test_swapped_rule_at_its_limit() -> None:
    check_not_swapped([(90.0, 10.0), (89.0, 11.0), (89.0, 10.0)], field="f")
    with _raises("f", "look swapped.*GeoJSON order is \\[lon, lat\\]"):
        check_not_swapped([(90.01, 10.0), (89.0, 11.0), (89.0, 10.0)], field="f")


def test_geojson_written_lat_lon_is_called_swapped() -> None:
    swapped = {"type": "Polygon", "coordinates": [[[lat, lon] for lat, lon in TABLE2_LATLON]]}
    with _raises("--area", "GeoJSON order is \\[lon, lat\\]"):
        area_from_geojson(swapped, field="--area")


def test_range_rule_at_its_limit() -> None:
    check_range([(-90.0, 180.0), (90.0, -180.0)], field="f")
    with _raises("f", "out of range"):
        check_range([(10.0, 180.01)], field="f")
    with _raises("f", "out of range"):
        check_range([(-90.01, 100.0)], field="f")
    with _raises("area", "out of range"):
        area_from_latlon([(0.0, 179.0), (0.0, 181.0), (1.0, 180.0)])


def test_zero_area_rule_at_its_limit() -> None:
    def triangle(area_m2: float) -> np.ndarray:
        return np.array([(0.0, 0.0), (2.0, 0.0), (0.0, area_m2)])  # base 2 m, height = area

    check_nonzero_area(triangle(MIN_AREA_M2 * 1.1), field="f")
    with _raises("f", "zero area"):
        check_nonzero_area(triangle(MIN_AREA_M2 * 0.9), field="f")


def test_collinear_vertices_have_zero_area() -> None:
    with _raises("--area", "zero area"):
        area_from_latlon([(0.0, 0.0), (0.0, 0.01), (0.0, 0.02)], field="--area")


def test_self_intersecting_boundary_is_refused() -> None:
    with _raises("--area", "crosses itself"):
        area_from_latlon(BOWTIE_LATLON, field="--area")


def test_holes_become_no_fly_zones() -> None:
    hole = [[150.69, -33.76], [150.71, -33.76], [150.71, -33.74], [150.69, -33.76]]
    full = area_from_geojson(geojson_polygon(TABLE2_LATLON), field="--area")
    area = area_from_geojson(geojson_polygon(TABLE2_LATLON, holes=[hole]), field="--area")
    assert len(area.no_fly_m) == 1 and len(area.polygon_m.interiors) == 1
    assert full.area_m2 - area.area_m2 == pytest.approx(area.no_fly_m[0].area, rel=1e-9)
    assert not area.is_convex and full.is_convex


def _dented_square(depth_m: float) -> np.ndarray:
    """A 10 km square with a fifth vertex on the top edge pushed depth_m inwards."""
    return np.array([(0.0, 0.0), (10_000.0, 0.0), (10_000.0, 10_000.0),
                     (5_000.0, 10_000.0 - depth_m), (0.0, 10_000.0)])


def test_convexity_rule_at_its_limit() -> None:
    """Just inside the limit a polygon is held as its hull (as before issue 11), beyond it as
    it is."""
    limit_m = CONVEX_DEPTH_FRACTION * math.hypot(10_000.0, 10_000.0)
    assert is_nearly_convex(_dented_square(0.98 * limit_m))
    assert not is_nearly_convex(_dented_square(1.02 * limit_m))


def test_non_convex_area_is_kept_as_it_is() -> None:
    area = area_from_latlon(L_SHAPE_LATLON, field="--area")
    full = area_from_latlon([(0.0, 0.0), (0.0, 0.02), (0.02, 0.02), (0.02, 0.0)])
    assert area.area_m2 == pytest.approx(full.area_m2 * 3 / 4, rel=1e-3)
    assert not area.is_convex and area.polygon_m.exterior.is_ccw
    assert sorted(area.vertices_deg) == sorted(L_SHAPE_LATLON)


def test_convex_hull_is_used_when_allowed() -> None:
    area = area_from_latlon(L_SHAPE_LATLON, allow_convex_hull=True)
    full = area_from_latlon([(0.0, 0.0), (0.0, 0.02), (0.02, 0.02), (0.02, 0.0)])
    # The hull of the L drops one corner square: 1/8 of the full square.
    assert area.area_m2 == pytest.approx(full.area_m2 * 7 / 8, rel=1e-3)
    assert len(area.vertices_deg) == 5
    assert (0.01, 0.01) not in area.vertices_deg


def test_edges_along_a_parallel_at_60_deg_count_as_convex() -> None:
    """A vertex on a 10 km edge along a parallel lies ~3 m inside the hull in metres."""
    lat, dlat, dlon = 60.0, 0.09, 0.18
    verts = [(lat, 10.0), (lat, 10.0 + dlon), (lat + dlat, 10.0 + dlon),
             (lat + dlat, 10.0 + dlon / 2), (lat + dlat, 10.0)]
    area = area_from_latlon(verts)
    assert area.area_m2 == pytest.approx(_geod_area_m2(verts), rel=1e-3)


# --- what users give ---------------------------------------------------------------------------


def test_table2_square_from_geojson() -> None:
    area = area_from_geojson(TABLE2_GEOJSON)
    assert area.area_m2 == pytest.approx(_geod_area_m2(TABLE2_LATLON), rel=1e-5)
    assert area.polygon_m.exterior.is_ccw
    assert area.polygon_m.is_valid


def test_vertices_deg_follow_polygon_m() -> None:
    clockwise = TABLE2_LATLON[::-1]
    area = area_from_latlon(clockwise)
    assert area.polygon_m.exterior.is_ccw
    xy = np.asarray(area.polygon_m.exterior.coords)[:-1]
    lats = [v[0] for v in area.vertices_deg]
    lons = [v[1] for v in area.vertices_deg]
    x, y = area.frame.to_local(lats, lons)
    np.testing.assert_allclose(np.column_stack([x, y]), xy, atol=1e-6)
    assert set(area.vertices_deg) == set(TABLE2_LATLON)


def test_feature_and_feature_collection_and_multipolygon() -> None:
    expected = area_from_geojson(TABLE2_GEOJSON).area_m2
    feature = {"type": "Feature", "properties": {"name": "x"}, "geometry": TABLE2_GEOJSON}
    assert area_from_geojson(feature).area_m2 == pytest.approx(expected)
    collection = feature_collection(TABLE2_GEOJSON, {"type": "Point", "coordinates": [0, 0]})
    assert area_from_geojson(collection).area_m2 == pytest.approx(expected)
    multi = {"type": "MultiPolygon", "coordinates": [TABLE2_GEOJSON["coordinates"]]}
    assert area_from_geojson(multi).area_m2 == pytest.approx(expected)


def test_unclosed_ring_and_altitudes_are_accepted() -> None:
    ring = [[lon, lat, 120.0] for lat, lon in TABLE2_LATLON]
    area = area_from_geojson({"type": "Polygon", "coordinates": [ring]})
    assert area.area_m2 == pytest.approx(area_from_geojson(TABLE2_GEOJSON).area_m2)


def test_feature_collection_with_two_polygons_is_refused() -> None:
    with _raises("--area", "holds 2 polygons"):
        area_from_geojson(feature_collection(TABLE2_GEOJSON, ANTIMERIDIAN_GEOJSON),
                          field="--area")


@pytest.mark.parametrize("obj", [
    {"type": "Point", "coordinates": [150.7, -33.7]},
    {"type": "Polygon", "coordinates": []},
    {"type": "Polygon", "coordinates": [[["a", "b"], [1, 2], [2, 3]]]},
    [1, 2, 3],
])
def test_malformed_geojson_names_the_field(obj: object) -> None:
    with pytest.raises(InvalidArea) as info:
        area_from_geojson(obj, field="--area")  # type: ignore[arg-type]
    assert info.value.field == "--area"
    assert str(info.value).startswith("--area: ")


def test_area_across_the_antimeridian() -> None:
    area = area_from_geojson(ANTIMERIDIAN_GEOJSON)
    assert area.area_m2 == pytest.approx(_geod_area_m2(ANTIMERIDIAN_LATLON), rel=1e-5)
    assert 1.0e8 < area.area_m2 < 1.3e8  # ~10.6 km x 11.1 km, not a band round the globe
    assert abs(abs(area.frame.lon0_deg) - 180.0) < 1e-6
    assert set(area.vertices_deg) == set(ANTIMERIDIAN_LATLON)


def test_rectangle_area() -> None:
    area = rectangle_area(TABLE2_CENTRE_DEG, 10_000.0, 6_000.0)
    assert area.area_m2 == pytest.approx(6.0e7)
    assert area.polygon_m.bounds == pytest.approx((-5000.0, -3000.0, 5000.0, 3000.0))
    for (lat, lon), xy in zip(area.vertices_deg, area.polygon_m.exterior.coords, strict=False):
        assert area.frame.point_to_local(lat, lon) == pytest.approx(xy, abs=1e-6)
    with _raises("area.width_m", "must be > 0"):
        rectangle_area(TABLE2_CENTRE_DEG, 0.0, 6_000.0)
    with _raises("area.centre_deg", "out of range"):
        rectangle_area((-33.75, 200.0), 100.0, 100.0)


def test_area_from_config() -> None:
    default = area_from_config(AreaConfig())
    assert default.area_m2 == pytest.approx(1.0e8)
    assert (default.frame.lat0_deg, default.frame.lon0_deg) == DEFAULT_CENTRE_DEG
    given = area_from_config(AreaConfig(vertices_deg=tuple(TABLE2_LATLON)))
    assert given.area_m2 == pytest.approx(_geod_area_m2(TABLE2_LATLON), rel=1e-5)
    assert not area_from_config(AreaConfig(vertices_deg=tuple(L_SHAPE_LATLON))).is_convex
    hull = area_from_config(AreaConfig(vertices_deg=tuple(L_SHAPE_LATLON),
                                       allow_convex_hull=True))
    assert len(hull.vertices_deg) == 5
    from_file = area_from_config(AreaConfig(file="a.geojson"), geojson=ANTIMERIDIAN_GEOJSON)
    assert from_file.area_m2 == pytest.approx(_geod_area_m2(ANTIMERIDIAN_LATLON), rel=1e-5)
    with _raises("area.file", "not loaded"):
        area_from_config(AreaConfig(file="a.geojson"))


def test_frame_is_centred_on_the_area() -> None:
    area = area_from_geojson(TABLE2_GEOJSON)
    cx, cy = area.polygon_m.centroid.coords[0]
    assert math.hypot(cx, cy) < 50.0
    assert isinstance(area.frame, LocalFrame)


@settings(max_examples=60, deadline=None)
@given(polygon=convex_polygons(max_size_m=30_000.0),
       lat0=st.floats(min_value=-70.0, max_value=70.0),
       lon0=st.sampled_from([0.0, 6.0, 151.2, 179.99, -179.99, -70.6]))
def test_any_convex_polygon_anywhere_round_trips(polygon: Polygon, lat0: float,
                                                 lon0: float) -> None:
    """A convex polygon laid out in metres anywhere (incl. across the antimeridian) comes back
    with the same area and no vertex moved by more than 1 cm."""
    frame = LocalFrame(lat0_deg=lat0, lon0_deg=lon0)
    xy = np.asarray(polygon.exterior.coords)[:-1]
    lat, lon = frame.to_geodetic(xy[:, 0], xy[:, 1])
    verts = list(zip(lat.tolist(), lon.tolist(), strict=True))
    area = area_from_latlon(verts)
    # a sliver's area moves by its outline times the round trip's sub-mm rounding
    slack_m2 = 1e-3 * polygon.length
    assert area.area_m2 == pytest.approx(polygon.area, rel=1e-4, abs=slack_m2)
    assert area.area_m2 == pytest.approx(_geod_area_m2(verts), rel=1e-4, abs=slack_m2)
    x2, y2 = frame.to_local([v[0] for v in area.vertices_deg], [v[1] for v in area.vertices_deg])
    moved = polygon.exterior.distance(shapely.points(np.column_stack([x2, y2])))
    assert np.max(moved) < 0.01


def test_an_area_at_most_150_km_across() -> None:
    from mission.area import MAX_RADIUS_M, rectangle_area

    side_m = MAX_RADIUS_M * math.sqrt(2.0)  # corners exactly MAX_RADIUS_M from the centre
    rectangle_area((-33.9, 151.2), side_m - 1.0, side_m - 1.0)
    with pytest.raises(InvalidArea, match="150 km across"):
        rectangle_area((-33.9, 151.2), side_m + 1.0, side_m + 1.0)
    with pytest.raises(InvalidArea, match="spans 2,"):  # 20 deg across the antimeridian
        area_from_latlon([(0.0, -170.0), (0.0, 170.0), (10.0, 170.0), (10.0, -170.0)])
