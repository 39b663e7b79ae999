"""A no-fly zone as a user gives it: (lat, lon) vertices and a buffer (issue 11).

Kept apart from :mod:`mission.area` (shapely, numpy) so the file readers in ``gcs`` can build
zones without importing the geometry stack.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

CIRCLE_SIDES = 32
_M_PER_DEG_LAT = 111_320.0  # only to lay a circle's corners out; the frame does the rest


@dataclass(frozen=True, kw_only=True)
class NoFlyZone:
    """A polygon no drone may enter, (lat, lon) vertices not closed, grown by ``buffer_m``."""

    vertices_deg: tuple[tuple[float, float], ...]
    buffer_m: float = 0.0


def circle_zone(centre_deg: tuple[float, float], radius_m: float, *,
                buffer_m: float = 0.0) -> NoFlyZone:
    """A circle (a QGC exclusion circle) as a polygon around it: its sides touch the circle
    from outside, 1 % out (the spherical metres per degree here are that good), so the
    polygon holds the whole circle."""
    lat, lon = centre_deg
    r = 1.01 * radius_m / math.cos(math.pi / CIRCLE_SIDES)
    cos_lat = max(math.cos(math.radians(lat)), 1e-6)
    pts = tuple((lat + r * math.sin(a) / _M_PER_DEG_LAT,
                 lon + r * math.cos(a) / (_M_PER_DEG_LAT * cos_lat))
                for a in (2 * math.pi * (k + 0.5) / CIRCLE_SIDES for k in range(CIRCLE_SIDES)))
    return NoFlyZone(vertices_deg=pts, buffer_m=buffer_m)
