"""The ground truth: where the users are, and how many a drone-BS covers from a point.

:func:`generate_user_field` is the generator of seed section 4 (Table 2): k cluster centres drawn
uniformly in the area (each cluster disk kept inside the area and clear of the others), clustered
users a Poisson point process of density lambda_c in each disk (about 3927 users for R_c = 250 m,
lambda_c = 0.02 /m^2), background users a PPP of density lambda_nc over the whole area (about 300
on 10 km x 10 km at 3e-6 /m^2). :func:`load_users_csv` reads a ``lat,lon`` CSV instead.

Counting is a k-d tree ball query (``return_length``), never a Python loop over users.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import numpy.typing as npt
import shapely
from shapely.geometry.base import BaseGeometry

from mission.config import UsersConfig
from mission.errors import InvalidConfig, InvalidUsers
from mission.frame import LocalFrame

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

_MAX_CENTRE_DRAWS = 10_000
_INSIDE_TOLERANCE_M = 0.5  # a user on the border (rounded CSV degrees) still counts as inside


class _AreaLike(Protocol):
    frame: LocalFrame


def area_polygon_m(area: Any) -> BaseGeometry:
    """The area's polygon in its local frame (an OperatingArea, or a shapely polygon as is)."""
    if isinstance(area, BaseGeometry):
        return area
    for name in ("polygon_m", "polygon"):
        poly = getattr(area, name, None)
        if isinstance(poly, BaseGeometry):
            return poly
    raise TypeError(f"cannot get a metric polygon from {type(area).__name__}")


@dataclass(frozen=True, kw_only=True, eq=False)
class UserField:
    """Users (N, 2) in the area's local frame, with the cluster centres they were drawn around."""

    users_m: FloatArray
    frame: LocalFrame
    clusters_m: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    cluster_radius_m: float = 250.0
    _tree: cKDTree = field(init=False, repr=False)

    def __post_init__(self) -> None:
        users = np.asarray(self.users_m, dtype=float).reshape(-1, 2)
        users.setflags(write=False)
        object.__setattr__(self, "users_m", users)
        clusters = np.asarray(self.clusters_m, dtype=float).reshape(-1, 2)
        clusters.setflags(write=False)
        object.__setattr__(self, "clusters_m", clusters)
        # scipy costs ~0.4 s to import: only where it is used
        from scipy.spatial import cKDTree

        object.__setattr__(self, "_tree", cKDTree(users if len(users) else np.zeros((0, 2))))

    @property
    def size(self) -> int:
        return int(self.users_m.shape[0])

    @property
    def tree(self) -> cKDTree:
        return self._tree

    def count_within(self, points_m: npt.ArrayLike, radius_m: float) -> IntArray | int:
        """Users within ``radius_m`` (inclusive) of each point; an int for a single (2,) point."""
        pts = np.asarray(points_m, dtype=float)
        single = pts.ndim == 1
        pts2 = pts.reshape(-1, 2)
        if self.size == 0:
            out = np.zeros(len(pts2), dtype=np.int64)
        else:
            out = np.asarray(
                self._tree.query_ball_point(pts2, radius_m, return_length=True), dtype=np.int64
            )
        return int(out[0]) if single else out

    def users_deg(self) -> tuple[FloatArray, FloatArray]:
        """(lat_deg, lon_deg) arrays of every user."""
        if self.size == 0:
            return np.zeros(0), np.zeros(0)
        return self.frame.to_geodetic(self.users_m[:, 0], self.users_m[:, 1])


def _uniform_in(poly: BaseGeometry, n: int, rng: np.random.Generator) -> FloatArray:
    """``n`` points uniform in a polygon by rejection from its bounding box (vectorised)."""
    out = np.zeros((0, 2))
    if n == 0:
        return out
    minx, miny, maxx, maxy = poly.bounds
    fill = poly.area / max((maxx - minx) * (maxy - miny), 1e-12)
    shapely.prepare(poly)
    chunks = [out]
    have = 0
    while have < n:
        m = int((n - have) / max(fill, 0.05) * 1.2) + 16
        pts = np.column_stack([rng.uniform(minx, maxx, m), rng.uniform(miny, maxy, m)])
        pts = pts[shapely.contains_xy(poly, pts[:, 0], pts[:, 1])]
        chunks.append(pts)
        have += len(pts)
    return np.concatenate(chunks)[:n]


def _cluster_centres(poly: BaseGeometry, k: int, radius_m: float,
                     rng: np.random.Generator, *, inset_m: float | None = None,
                     min_separation_m: float | None = None) -> FloatArray:
    inner = poly.buffer(-(radius_m if inset_m is None else inset_m))
    separation = 2.0 * radius_m if min_separation_m is None else min_separation_m
    if k == 0:
        return np.zeros((0, 2))
    if inner.is_empty or inner.area <= 0:
        raise InvalidConfig("users.cluster_radius_m",
                            f"a cluster of radius {radius_m:g} m does not fit in the area",
                            "use a smaller cluster radius or a larger area")
    centres: list[FloatArray] = []
    for _ in range(_MAX_CENTRE_DRAWS):
        c = _uniform_in(inner, 1, rng)[0]
        if all(math.dist(c, o) >= separation for o in centres):
            centres.append(c)
            if len(centres) == k:
                return np.asarray(centres)
    raise InvalidConfig("users.clusters", f"{k} disjoint clusters of radius {radius_m:g} m do not "
                        "fit in the area", "use fewer or smaller clusters")


def generate_user_field(area: Any, users_cfg: UsersConfig,
                        rng: np.random.Generator | int) -> UserField:
    """Draw a user field as seed section 4 does (Table 2 defaults: ~3927 per cluster, ~300 else).

    ``area`` is an OperatingArea (its ``polygon_m`` and ``frame``); ``rng`` a numpy Generator or
    a seed. Cluster centres are uniform over the area shrunk by R_c, so every cluster disk lies
    inside the area, and redrawn until the disks are disjoint (so each cluster is one disk of
    lambda_c as in the paper, and eq. 7 holds for each).
    """
    return _draw_field(area, users_cfg, rng)


def scattered_user_field(area: Any, users_cfg: UsersConfig, rng: np.random.Generator | int,
                         *, min_separation_m: float) -> UserField:
    """Like :func:`generate_user_field`, but the cluster centres anywhere in the area, at least
    ``min_separation_m`` apart: a cluster may straddle the border (its users outside are not
    drawn). For fields beyond the paper's generator: clusters at an edge, by the launch point,
    at the start of a drone's sweep."""
    return _draw_field(area, users_cfg, rng, inset_m=0.0, min_separation_m=min_separation_m)


def _draw_field(area: Any, users_cfg: UsersConfig, rng: np.random.Generator | int, *,
                inset_m: float | None = None,
                min_separation_m: float | None = None) -> UserField:
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    poly = area_polygon_m(area)
    radius = users_cfg.cluster_radius_m
    centres = _cluster_centres(poly, users_cfg.clusters, radius, gen, inset_m=inset_m,
                               min_separation_m=min_separation_m)
    parts = []
    mean_cluster = users_cfg.cluster_density_per_m2 * math.pi * radius * radius
    for c in centres:
        n = int(gen.poisson(mean_cluster))
        r = radius * np.sqrt(gen.uniform(0.0, 1.0, n))
        a = gen.uniform(0.0, 2.0 * math.pi, n)
        parts.append(np.column_stack([c[0] + r * np.cos(a), c[1] + r * np.sin(a)]))
    n_bg = int(gen.poisson(users_cfg.background_density_per_m2 * poly.area))
    parts.append(_uniform_in(poly, n_bg, gen))
    users = np.concatenate(parts) if parts else np.zeros((0, 2))
    if inset_m is not None and inset_m < radius:
        users = users[shapely.contains_xy(poly, users[:, 0], users[:, 1])]
    return UserField(users_m=users, frame=area.frame, clusters_m=centres, cluster_radius_m=radius)


def load_users_csv(text: str, frame: LocalFrame, area: Any, *,
                   cluster_radius_m: float = 250.0, source: str = "users CSV") -> UserField:
    """Users from CSV text with a header ``lat,lon`` (degrees; other columns are ignored).

    Raises :class:`InvalidUsers` naming the line for a missing header column, a value that is
    not a number or out of range, or a user outside the area.
    """
    reader = csv.reader(io.StringIO(text))
    try:
        header = [h.strip().lower() for h in next(reader)]
    except StopIteration:
        raise InvalidUsers(source, "is empty", "write a header line 'lat,lon' then one user per "
                           "line") from None
    if "lat" not in header or "lon" not in header:
        raise InvalidUsers(f"{source} line 1", f"header {','.join(header)!r} lacks "
                           "'lat' and 'lon'", "start the file with the header 'lat,lon'")
    i_lat, i_lon = header.index("lat"), header.index("lon")
    lats: list[float] = []
    lons: list[float] = []
    lines: list[int] = []
    for row in reader:
        line = reader.line_num
        if not row or all(not c.strip() for c in row):
            continue
        try:
            lat = float(row[i_lat])
            lon = float(row[i_lon])
        except (IndexError, ValueError):
            raise InvalidUsers(f"{source} line {line}", f"cannot read lat,lon from {row!r}",
                               "give two numbers in degrees, e.g. -33.91,151.23") from None
        if not (math.isfinite(lat) and math.isfinite(lon)) or not -90 <= lat <= 90 or not (
            -180 <= lon <= 180
        ):
            raise InvalidUsers(f"{source} line {line}", f"({lat}, {lon}) is out of range",
                               "latitude in [-90, 90], longitude in [-180, 180]")
        lats.append(lat)
        lons.append(lon)
        lines.append(line)
    if not lats:
        return UserField(users_m=np.zeros((0, 2)), frame=frame, cluster_radius_m=cluster_radius_m)
    x, y = frame.to_local(np.asarray(lats), np.asarray(lons))
    poly = area_polygon_m(area)
    grown = poly.buffer(_INSIDE_TOLERANCE_M)
    shapely.prepare(grown)
    inside = shapely.contains_xy(grown, x, y)
    if not inside.all():
        k = int(np.argmin(inside))
        raise InvalidUsers(f"{source} line {lines[k]}",
                           f"user ({lats[k]}, {lons[k]}) lies outside the area",
                           "remove users outside the operating area or use a larger area")
    return UserField(users_m=np.column_stack([x, y]), frame=frame,
                     cluster_radius_m=cluster_radius_m)
