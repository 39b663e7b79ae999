"""LocalFrame: round trips under 1 cm and distances that agree with pyproj.Geod.

Straddles the equator, a high latitude, a UTM zone edge (6 deg E) and the antimeridian.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pyproj import Geod

from mission.frame import LocalFrame, unwrap_lons_deg, wrap_lon_deg

GEOD = Geod(ellps="WGS84")
CENTRES = {
    "equator": (0.0, 30.0),
    "lat65": (65.0, 25.0),
    "utm_edge": (47.0, 6.0),
    "antimeridian": (-17.0, 180.0),
    "south_west": (-33.91, -70.65),
}


def _grid_deg(lat0: float, lon0: float, half_km: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """A grid of points within about half_km of (lat0, lon0), longitudes wrapped."""
    dlat = half_km / 111.0
    dlon = half_km / (111.0 * math.cos(math.radians(lat0)))
    lats, lons = np.meshgrid(np.linspace(lat0 - dlat, lat0 + dlat, 9),
                             np.linspace(lon0 - dlon, lon0 + dlon, 9))
    return lats.ravel(), wrap_lon_deg(lons.ravel())


@pytest.mark.parametrize("name", CENTRES)
def test_round_trip_is_under_one_centimetre(name: str) -> None:
    lat0, lon0 = CENTRES[name]
    frame = LocalFrame(lat0_deg=lat0, lon0_deg=lon0)
    lats, lons = _grid_deg(lat0, lon0)
    x, y = frame.to_local(lats, lons)
    lat2, lon2 = frame.to_geodetic(x, y)
    _, _, err_m = GEOD.inv(lons, lats, lon2, lat2)
    assert np.max(err_m) < 0.01


@pytest.mark.parametrize("name", CENTRES)
def test_distance_from_centre_is_the_geodesic_distance(name: str) -> None:
    """Azimuthal equidistant: distance and azimuth from the centre are exact."""
    lat0, lon0 = CENTRES[name]
    frame = LocalFrame(lat0_deg=lat0, lon0_deg=lon0)
    lats, lons = _grid_deg(lat0, lon0)
    x, y = frame.to_local(lats, lons)
    az, _, dist = GEOD.inv(np.full_like(lats, lon0), np.full_like(lats, lat0), lons, lats)
    np.testing.assert_allclose(np.hypot(x, y), dist, atol=1e-3)
    far = dist > 1.0
    bearing = np.degrees(np.arctan2(x[far], y[far]))
    assert np.max(np.abs((bearing - az[far] + 180.0) % 360.0 - 180.0)) < 1e-6


@pytest.mark.parametrize("name", CENTRES)
def test_pairwise_distances_agree_with_geod(name: str) -> None:
    """Within a 20 km area the frame distorts distances by far less than 1e-5."""
    lat0, lon0 = CENTRES[name]
    frame = LocalFrame(lat0_deg=lat0, lon0_deg=lon0)
    lats, lons = _grid_deg(lat0, lon0)
    x, y = frame.to_local(lats, lons)
    i, j = np.triu_indices(len(lats), k=1)
    _, _, geo = GEOD.inv(lons[i], lats[i], lons[j], lats[j])
    local = np.hypot(x[i] - x[j], y[i] - y[j])
    assert np.max(np.abs(local - geo) / geo) < 1e-5


def test_x_is_east_and_y_is_north() -> None:
    frame = LocalFrame(lat0_deg=-33.75, lon0_deg=150.70)
    x, y = frame.point_to_local(-33.75, 150.71)
    assert x > 900 and abs(y) < 5
    x, y = frame.point_to_local(-33.74, 150.70)
    assert y > 1100 and abs(x) < 1e-6


def test_centred_on_an_area_across_the_antimeridian_stays_near_180() -> None:
    frame = LocalFrame.centred_on([-17.05, -16.95, -16.95, -17.05], [179.95, 179.95, -179.95,
                                                                     -179.95])
    assert abs(abs(frame.lon0_deg) - 180.0) < 1e-9
    x, _ = frame.to_local([-17.0, -17.0], [179.95, -179.95])
    width_m = x[1] - x[0]
    _, _, geo = GEOD.inv(179.95, -17.0, -179.95, -17.0)
    assert width_m == pytest.approx(geo, rel=1e-6)  # 10.6 km, not 38 000 km the other way


def test_to_geodetic_wraps_longitude_into_range() -> None:
    frame = LocalFrame(lat0_deg=-17.0, lon0_deg=179.99)
    _, lon = frame.point_to_geodetic(5000.0, 0.0)
    assert -180.0 <= lon < 180.0
    assert lon == pytest.approx(-179.963, abs=1e-3)


def test_wrap_and_unwrap_longitudes() -> None:
    np.testing.assert_allclose(wrap_lon_deg([180.0, -180.0, 190.0, -190.0, 0.0]),
                               [-180.0, -180.0, -170.0, 170.0, 0.0])
    np.testing.assert_allclose(unwrap_lons_deg([179.9, -179.9], 179.9), [179.9, 180.1])
