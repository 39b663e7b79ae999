"""The local metric frame of an operating area.

One azimuthal-equidistant projection (pyproj, WGS84 ellipsoid) centred on the area: x east and
y north in metres. Geodetic degrees live only at the boundaries; everything inside works in this
frame. Longitudes are unwrapped around the centre so areas that straddle the antimeridian work.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from pyproj import CRS, Transformer

FloatArray = npt.NDArray[np.float64]


def wrap_lon_deg(lon_deg: npt.ArrayLike) -> FloatArray:
    """Longitude(s) in degrees folded into [-180, 180)."""
    return (np.asarray(lon_deg, dtype=float) + 180.0) % 360.0 - 180.0


def unwrap_lons_deg(lons_deg: Sequence[float] | FloatArray, ref_lon_deg: float) -> FloatArray:
    """Longitudes shifted by multiples of 360 to lie within 180 degrees of ``ref_lon_deg``."""
    lons = np.asarray(lons_deg, dtype=float)
    return ref_lon_deg + wrap_lon_deg(lons - ref_lon_deg)


@dataclass(frozen=True)
class LocalFrame:
    """East-north metric frame centred on (``lat0_deg``, ``lon0_deg``)."""

    lat0_deg: float
    lon0_deg: float
    _fwd: Transformer = field(init=False, repr=False, compare=False)
    _inv: Transformer = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        crs = CRS.from_proj4(
            f"+proj=aeqd +lat_0={self.lat0_deg!r} +lon_0={self.lon0_deg!r} "
            "+x_0=0 +y_0=0 +ellps=WGS84 +units=m +no_defs"
        )
        geo = CRS.from_epsg(4326)
        object.__setattr__(self, "_fwd", Transformer.from_crs(geo, crs, always_xy=True))
        object.__setattr__(self, "_inv", Transformer.from_crs(crs, geo, always_xy=True))

    @classmethod
    def centred_on(cls, lats_deg: Sequence[float], lons_deg: Sequence[float]) -> LocalFrame:
        """Frame centred on the middle of the points' bounding box (antimeridian-safe)."""
        lats = np.asarray(lats_deg, dtype=float)
        lons = unwrap_lons_deg(lons_deg, float(np.asarray(lons_deg, dtype=float)[0]))
        lat0 = 0.5 * (float(lats.min()) + float(lats.max()))
        lon0 = float(wrap_lon_deg(0.5 * (float(lons.min()) + float(lons.max()))))
        return cls(lat0_deg=lat0, lon0_deg=lon0)

    def to_local(
        self, lat_deg: npt.ArrayLike, lon_deg: npt.ArrayLike
    ) -> tuple[FloatArray, FloatArray]:
        """WGS84 degrees to (x_m east, y_m north)."""
        lon = unwrap_lons_deg(np.atleast_1d(np.asarray(lon_deg, dtype=float)), self.lon0_deg)
        lat = np.atleast_1d(np.asarray(lat_deg, dtype=float))
        x, y = self._fwd.transform(lon, lat)
        return np.asarray(x, dtype=float), np.asarray(y, dtype=float)

    def to_geodetic(
        self, x_m: npt.ArrayLike, y_m: npt.ArrayLike
    ) -> tuple[FloatArray, FloatArray]:
        """(x_m east, y_m north) to WGS84 (lat_deg, lon_deg), longitude in [-180, 180)."""
        lon, lat = self._inv.transform(
            np.atleast_1d(np.asarray(x_m, dtype=float)), np.atleast_1d(np.asarray(y_m, dtype=float))
        )
        return np.asarray(lat, dtype=float), wrap_lon_deg(lon)

    def point_to_local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        x, y = self.to_local(lat_deg, lon_deg)
        return float(x[0]), float(y[0])

    def point_to_geodetic(self, x_m: float, y_m: float) -> tuple[float, float]:
        lat, lon = self.to_geodetic(x_m, y_m)
        return float(lat[0]), float(lon[0])
