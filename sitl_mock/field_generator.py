"""Seeded fields for the search benchmark (issue 10, item 5): like Table 2's, and worse.

:func:`generate_field` turns one integer seed into a whole field, the same on every machine:

1. the cluster layout (``KINDS[seed % 6]``, so any six consecutive seeds give one of each) and
   the area's shape (``SHAPES[(seed // 6) % 5]``: thirty consecutive seeds give every pairing);
2. the fleet: 2 to 6 drones, on equal shares or on unequal ones (each >= :data:`MIN_SHARE`),
   launched at the area's centroid or at one of its vertices;
3. the area: a square, a rectangle, a long strip, a convex polygon of 5-8 vertices or a
   triangle, at any angle, sized so that the sweep lower bound T_lb = A / (n 2 R_d v) lies in
   :data:`T_LB_RANGE_S` (log-uniform), centred anywhere between latitudes -60 and 60 degrees,
   and built from (lat, lon) vertices as a user's area is (:func:`mission.area.area_from_latlon`);
4. 0 to 7 clusters of the base config's density, each of the area of an R_c disk, placed as
   the kind says: ``table2`` disks anywhere; ``elongated`` ellipses of axis ratio 1-4 at any
   angle; ``pairs`` disks in pairs 1-2 R_d apart, centre to centre; ``border`` disks centred on
   the borders between the fleet plan's sub-areas (:func:`sitl_mock.simulator.fleet_plan`);
   ``edge`` disks whose outline touches the area's border from inside; ``mixed`` each cluster
   any of those;
5. the users: a Poisson number in each cluster, uniform in its ellipse, and the background
   (a Poisson number at the base's background density) uniform over the area.

Every cluster lies inside the area and clear of the others. Placement is bounded: a cluster
that cannot be placed as its kind asks within :data:`MAX_DRAWS` draws is placed anywhere, and
dropped if even that fails; both are recorded in ``notes`` and the config's ``users.clusters``
is the number placed. Pure apart from the numpy generator seeded by ``seed``.

:func:`ellipse_clusters` is the simpler generator of ``benchmarks/bench_union.py`` (k clusters of
one shape), kept draw for draw so that its fields stay the same.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt
import shapely
from shapely.affinity import rotate
from shapely.geometry import LineString, Polygon, box
from shapely.geometry.base import BaseGeometry

from mission.area import OperatingArea, area_from_latlon
from mission.channel import radius_and_altitude
from mission.config import ScenarioConfig
from mission.decomposition import parts_of
from mission.frame import LocalFrame
from sitl_mock.simulator import fleet_plan
from sitl_mock.user_field import UserField

FloatArray = npt.NDArray[np.float64]
Vec = tuple[float, float]

KINDS = ("table2", "elongated", "pairs", "border", "edge", "mixed")
SHAPES = ("square", "rectangle", "strip", "polygon", "triangle")
T_LB_RANGE_S = (500.0, 4000.0)
LAT_RANGE_DEG = (-60.0, 60.0)
DRONES_RANGE = (2, 6)  # inclusive
MAX_CLUSTERS = 7
MIN_SHARE = 0.1
MAX_AXIS_RATIO = 4.0
PAIR_DISTANCE_RD = (1.0, 2.0)  # a pair's centre distance, in R_d
RECTANGLE_ASPECT = (1.5, 3.0)
STRIP_ASPECT = (5.0, 8.0)  # 20 km x 3 km is 6.7
POLYGON_VERTICES = (5, 8)  # inclusive
MAX_DRAWS = 500
"""Draws per cluster (and per shape) before the fallback: no placement loops for ever."""
EDGE_GAP_M = 1.0
"""An ``edge`` cluster's outline lies this far inside the border: touching it, to the rounding of
the outline polygon (at most 0.5 m for a 500 m semi-axis)."""
_OUTLINE_VERTICES = 72
_MAX_BACKGROUND_BATCHES = 100


@dataclass(frozen=True, kw_only=True)
class Cluster:
    """One cluster: users uniform in an ellipse (a disk when both semi-axes are equal)."""

    centre_m: Vec
    semi_axes_m: Vec  # (major, minor); their product is R_c^2, the area of an R_c disk
    angle_rad: float  # the major axis, math angle from east
    placed_as: str  # table2 | elongated | pair | border | edge, or 'anywhere' (the fallback)

    def outline(self) -> Polygon:
        """A polygon around the ellipse (circumscribed: it contains every user's point)."""
        return _ellipse_outline(self.centre_m, self.semi_axes_m, self.angle_rad)


@dataclass(frozen=True, kw_only=True, eq=False)
class GeneratedField:
    """One generated field: the scenario as flown (fleet, launch, time limit 3 T_lb), the area
    and the true users, with what was drawn to make them."""

    seed: int
    kind: str  # the cluster layout, one of KINDS
    shape: str  # the area's shape, one of SHAPES
    launch: str  # centroid | vertex
    config: ScenarioConfig
    area: OperatingArea
    users: UserField
    clusters: tuple[Cluster, ...]
    clusters_requested: int
    notes: tuple[str, ...]  # fallbacks taken, if any

    @property
    def drones(self) -> int:
        return self.config.fleet.drones

    @property
    def shares(self) -> str:
        return "equal" if self.config.fleet.proportions is None else "unequal"

    @property
    def coverage_radius_m(self) -> float:
        return radius_and_altitude(self.config.radio, self.config.fleet.altitude_m)[0]

    @property
    def sweep_lower_bound_s(self) -> float:
        """T_lb = A / (n 2 R_d v): the area swept by n lanes of width 2 R_d at speed v."""
        f = self.config.fleet
        return self.area.area_m2 / (f.drones * 2.0 * self.coverage_radius_m * f.speed_m_s)

    @property
    def description(self) -> str:
        """One line: kind, shape, size, place, fleet, clusters and any fallback."""
        lat, lon = self.area.frame.lat0_deg, self.area.frame.lon0_deg
        props = self.config.fleet.proportions
        share_s = "equal" if props is None else "/".join(f"{p:.2f}" for p in props)
        k = len(self.clusters)
        clusters = f"{k} cluster{'' if k == 1 else 's'}"
        if k != self.clusters_requested:
            clusters += f" of {self.clusters_requested}"
        notes = f" ({'; '.join(self.notes)})" if self.notes else ""
        return (f"{self.kind}, {self.shape} {self.area.area_m2 / 1e6:.1f} km^2 at "
                f"({lat:.2f}, {lon:.2f}), {self.drones} drones {share_s}, launch {self.launch}, "
                f"{clusters}, T_lb {self.sweep_lower_bound_s:.0f} s{notes}")


def generate_field(seed: int, base: ScenarioConfig) -> GeneratedField:
    """The field of ``seed`` (>= 0) on ``base``'s radio, speed and user densities (module doc).

    ``base``: e.g. ``configs/table2-5clusters.toml`` (R_d 500 m, 10 m/s, R_c 250 m, 0.02 and
    3e-6 users/m^2). Its area, fleet size, shares, launch, cluster count, seed and time limit
    (3 T_lb) are replaced.
    """
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    rng = np.random.default_rng(seed)
    kind = KINDS[seed % len(KINDS)]
    shape = SHAPES[(seed // len(KINDS)) % len(SHAPES)]
    radius_m = radius_and_altitude(base.radio, base.fleet.altitude_m)[0]
    speed_m_s = base.fleet.speed_m_s

    drones = int(rng.integers(DRONES_RANGE[0], DRONES_RANGE[1] + 1))
    proportions = _shares(drones, rng) if rng.uniform() < 0.5 else None
    lo, hi = T_LB_RANGE_S
    t_lb_s = float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    area_m2 = t_lb_s * drones * 2.0 * radius_m * speed_m_s
    centre_deg = (float(rng.uniform(*LAT_RANGE_DEG)), float(rng.uniform(-180.0, 180.0)))
    area = _area(shape, area_m2, centre_deg, rng)

    config = replace(base, seed=seed, fleet=replace(base.fleet, drones=drones,
                                                    proportions=proportions))
    if rng.uniform() < 0.5:
        launch = "centroid"
        config = launch_at_centroid(config, area)
    else:
        launch = "vertex"
        vertex = area.vertices_deg[int(rng.integers(len(area.vertices_deg)))]
        config = replace(config, fleet=replace(config.fleet, launch_deg=vertex))

    k_min = {"pairs": 2, "table2": 0, "mixed": 0}.get(kind, 1)
    requested = int(rng.integers(k_min, MAX_CLUSTERS + 1))
    borders = _sub_area_borders(config, area) if kind in ("border", "mixed") else []
    clusters, notes = place_clusters(area.polygon_m, _modes(kind, requested, rng), rng,
                                     cluster_radius_m=base.users.cluster_radius_m,
                                     coverage_radius_m=radius_m, borders=borders)

    u = base.users
    parts = [_ellipse_users(rng, c.centre_m, c.semi_axes_m, u.cluster_density_per_m2,
                            c.angle_rad) for c in clusters]
    n_bg = int(rng.poisson(u.background_density_per_m2 * area.area_m2))
    parts.append(background_users(area.polygon_m, n_bg, rng))
    # clusters_found counts a cluster's users by distance to its centre: take the longest
    # semi-axis, so that an ellipse's users all count.
    member_m = max([c.semi_axes_m[0] for c in clusters], default=u.cluster_radius_m)
    users = UserField(users_m=np.concatenate(parts), frame=area.frame,
                      clusters_m=np.array([c.centre_m for c in clusters]).reshape(-1, 2),
                      cluster_radius_m=member_m)
    t_lb_actual = area.area_m2 / (drones * 2.0 * radius_m * speed_m_s)
    config = replace(config, time_limit_s=3.0 * t_lb_actual,
                     users=replace(u, clusters=len(clusters)))
    return GeneratedField(seed=seed, kind=kind, shape=shape, launch=launch, config=config,
                          area=area, users=users, clusters=tuple(clusters),
                          clusters_requested=requested, notes=tuple(notes))


def launch_at_centroid(config: ScenarioConfig, area: OperatingArea) -> ScenarioConfig:
    """``config`` with every drone launched from the area's centroid."""
    c = area.polygon_m.centroid
    lat, lon = area.frame.point_to_geodetic(c.x, c.y)
    return replace(config, fleet=replace(config.fleet, launch_deg=(float(lat), float(lon))))


# --- the fleet and the area ---------------------------------------------------------------------


def _shares(drones: int, rng: np.random.Generator) -> tuple[float, ...]:
    """Unequal shares: MIN_SHARE each plus a Dirichlet split of the rest (summing to 1)."""
    rest = 1.0 - MIN_SHARE * drones
    return tuple(float(p) for p in MIN_SHARE + rest * rng.dirichlet(np.full(drones, 1.5)))


def _arc_gaps(rng: np.random.Generator, count: int, lo_rad: float, hi_rad: float) -> FloatArray:
    """``count`` gaps round a circle (summing to 2 pi), each in [lo, hi]; equal ones if the
    draws fail."""
    for _ in range(MAX_DRAWS):
        gaps = rng.dirichlet(np.full(count, 6.0)) * 2.0 * math.pi
        if gaps.min() >= lo_rad and gaps.max() <= hi_rad:
            return gaps
    return np.full(count, 2.0 * math.pi / count)


def _unit_outline(shape: str, rng: np.random.Generator) -> Polygon:
    """The shape about the origin, any size, at a random angle."""
    if shape == "square":
        poly, turn = box(-0.5, -0.5, 0.5, 0.5), rng.uniform(0.0, 90.0)
    elif shape in ("rectangle", "strip"):
        aspect = rng.uniform(*(RECTANGLE_ASPECT if shape == "rectangle" else STRIP_ASPECT))
        poly, turn = box(-0.5 * aspect, -0.5, 0.5 * aspect, 0.5), rng.uniform(0.0, 180.0)
    elif shape in ("polygon", "triangle"):
        if shape == "polygon":
            m = int(rng.integers(POLYGON_VERTICES[0], POLYGON_VERTICES[1] + 1))
            # vertices on an ellipse: strictly convex, none nearly on its neighbours' chord
            gaps = _arc_gaps(rng, m, math.radians(20.0), math.radians(150.0))
            stretch = rng.uniform(1.0, 2.0)
        else:  # arcs of 80-160 deg: every angle of the triangle 40-80 deg, none a sliver
            m = 3
            gaps = _arc_gaps(rng, m, math.radians(80.0), math.radians(160.0))
            stretch = 1.0
        t = rng.uniform(0.0, 2.0 * math.pi) + np.concatenate([[0.0], np.cumsum(gaps[:-1])])
        poly = Polygon(np.column_stack([stretch * np.cos(t), np.sin(t)]))
        turn = rng.uniform(0.0, 180.0)
    else:
        raise ValueError(f"unknown shape {shape!r}; use one of {', '.join(SHAPES)}")
    return rotate(poly, turn, origin=(0.0, 0.0))


def _area(shape: str, area_m2: float, centre_deg: Vec, rng: np.random.Generator
          ) -> OperatingArea:
    """The shape scaled to ``area_m2``, its vertices to degrees about ``centre_deg`` and back
    (the area's own frame is centred on their bounding box, as for any user's area)."""
    poly = _unit_outline(shape, rng)
    xy = np.asarray(poly.exterior.coords)[:-1] * math.sqrt(area_m2 / poly.area)
    lat, lon = LocalFrame(lat0_deg=centre_deg[0], lon0_deg=centre_deg[1]).to_geodetic(
        xy[:, 0], xy[:, 1])
    return area_from_latlon(list(zip(lat.tolist(), lon.tolist(), strict=True)))


def _sub_area_borders(config: ScenarioConfig, area: OperatingArea) -> list[LineString]:
    """The borders between the fleet plan's sub-areas (the cuts), as lines."""
    subs = [d.sub_area.polygon_m for d in fleet_plan(config, area).drones]
    outer = area.polygon_m.boundary.buffer(1.0)
    out: list[LineString] = []
    for i, a in enumerate(subs):
        for b in subs[i + 1:]:
            # a cut is computed once per side: match the two within a metre, off the outline
            shared = a.boundary.intersection(b.buffer(1.0)).difference(outer)
            out.extend(g for g in getattr(shared, "geoms", [shared])
                       if isinstance(g, LineString) and g.length > 1.0)
    return out


# --- the clusters --------------------------------------------------------------------------------


def _modes(kind: str, k: int, rng: np.random.Generator) -> list[str]:
    """How each of the ``k`` clusters is to be placed; a 'pair' entry stands for two."""
    if kind == "pairs":
        return ["pair"] * (k // 2) + ["table2"] * (k % 2)
    if kind != "mixed":
        return [kind] * k
    modes: list[str] = []
    left = k
    while left > 0:
        mode = str(rng.choice(("elongated", "pair", "border", "edge")))
        if mode == "pair" and left < 2:
            mode = "elongated"
        modes.append(mode)
        left -= 2 if mode == "pair" else 1
    return modes


def place_clusters(area_m: BaseGeometry, modes: Sequence[str], rng: np.random.Generator, *,
                   cluster_radius_m: float, coverage_radius_m: float,
                   borders: Sequence[LineString] = ()) -> tuple[list[Cluster], list[str]]:
    """One cluster per mode (two for ``pair``), each inside ``area_m`` and clear of the others:
    ``table2`` a disk anywhere, ``elongated`` an ellipse of axis ratio 1-4, ``pair`` two disks
    1-2 R_d apart, ``border`` a disk centred on one of ``borders``, ``edge`` a disk touching the
    area's border. :data:`MAX_DRAWS` draws each, then a disk anywhere, then dropped; returns the
    clusters and a note per fallback taken."""
    placer = _Placer(area_m, borders, rng, cluster_radius_m=cluster_radius_m,
                     coverage_radius_m=coverage_radius_m)
    return placer.place(modes)


def _ellipse_outline(centre_m: Vec, semi_axes_m: Vec, angle_rad: float) -> Polygon:
    # the unit circle's circumscribed polygon, mapped: the image contains the ellipse
    t = np.linspace(0.0, 2.0 * math.pi, _OUTLINE_VERTICES, endpoint=False)
    r = 1.0 / math.cos(math.pi / _OUTLINE_VERTICES)
    ex, ey = semi_axes_m[0] * r * np.cos(t), semi_axes_m[1] * r * np.sin(t)
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return Polygon(np.column_stack([centre_m[0] + ex * c - ey * s, centre_m[1] + ex * s + ey * c]))


def _support_m(semi_axes_m: Vec, angle_rad: float, direction: Vec) -> float:
    """How far the ellipse reaches from its centre along the unit vector ``direction``."""
    a, b = semi_axes_m
    along = direction[0] * math.cos(angle_rad) + direction[1] * math.sin(angle_rad)
    across = -direction[0] * math.sin(angle_rad) + direction[1] * math.cos(angle_rad)
    return math.sqrt((a * along) ** 2 + (b * across) ** 2)


class _Placer:
    """Clusters placed one by one, each inside the area and clear of those placed before."""

    def __init__(self, area_m: BaseGeometry, borders: Sequence[LineString],
                 rng: np.random.Generator, *, cluster_radius_m: float,
                 coverage_radius_m: float) -> None:
        self.area = area_m
        shapely.prepare(self.area)
        self.borders = list(borders)
        self.rng = rng
        self.r_c = cluster_radius_m
        self.r_d = coverage_radius_m
        self.placed: list[Cluster] = []
        self.outlines: list[Polygon] = []
        self.edges = [(p, q) for part in parts_of(area_m)
                      for p, q in zip(part.exterior.coords[:-1], part.exterior.coords[1:],
                                      strict=True)]

    def place(self, modes: Sequence[str]) -> tuple[list[Cluster], list[str]]:
        fallback: dict[str, int] = {}
        dropped = 0
        for mode in modes:
            if self._try(mode) is not None:
                continue
            for _ in range(2 if mode == "pair" else 1):  # a pair's two, each on its own
                if self._try("anywhere") is None:
                    dropped += 1
                else:
                    fallback[mode] = fallback.get(mode, 0) + 1
        notes = [f"{n} {mode} cluster(s) placed anywhere instead" for mode, n in fallback.items()]
        if dropped:
            notes.append(f"{dropped} cluster(s) dropped: no room")
        return self.placed, notes

    def _try(self, mode: str) -> list[Cluster] | None:
        for _ in range(MAX_DRAWS):
            drawn = self._draw(mode)
            if drawn is not None and self._fits(drawn):
                for c in drawn:
                    self.placed.append(c)
                    self.outlines.append(c.outline())
                return drawn
        return None

    def _fits(self, clusters: Sequence[Cluster]) -> bool:
        outlines = [c.outline() for c in clusters]
        if not all(self.area.contains(o) for o in outlines):
            return False
        others = self.outlines + outlines[:-1]
        return not any(o.intersects(p) for i, o in enumerate(outlines)
                       for p in others[: len(self.outlines) + i])

    def _disk(self, centre: Vec, mode: str) -> Cluster:
        return Cluster(centre_m=centre, semi_axes_m=(self.r_c, self.r_c), angle_rad=0.0,
                       placed_as=mode)

    def _anywhere(self) -> Vec:
        minx, miny, maxx, maxy = self.area.bounds
        return float(self.rng.uniform(minx, maxx)), float(self.rng.uniform(miny, maxy))

    def _draw(self, mode: str) -> list[Cluster] | None:
        rng = self.rng
        if mode in ("table2", "anywhere"):
            return [self._disk(self._anywhere(), mode)]
        if mode == "elongated":
            ratio = rng.uniform(1.0, MAX_AXIS_RATIO)
            axes = (self.r_c * math.sqrt(ratio), self.r_c / math.sqrt(ratio))
            return [Cluster(centre_m=self._anywhere(), semi_axes_m=axes,
                            angle_rad=float(rng.uniform(0.0, math.pi)), placed_as=mode)]
        if mode == "pair":
            first = self._anywhere()
            d = rng.uniform(*PAIR_DISTANCE_RD) * self.r_d
            t = rng.uniform(0.0, 2.0 * math.pi)
            second = (first[0] + d * math.cos(t), first[1] + d * math.sin(t))
            return [self._disk(first, mode), self._disk(second, mode)]
        if mode == "border":
            if not self.borders:
                return None
            lengths = np.array([b.length for b in self.borders])
            line = self.borders[int(rng.choice(len(lengths), p=lengths / lengths.sum()))]
            p = line.interpolate(rng.uniform(0.0, line.length))
            return [self._disk((p.x, p.y), mode)]
        if mode == "edge":
            lengths = np.array([math.dist(p, q) for p, q in self.edges])
            p, q = self.edges[int(rng.choice(len(lengths), p=lengths / lengths.sum()))]
            s = rng.uniform(0.0, 1.0)
            ux, uy = (q[0] - p[0]) / math.dist(p, q), (q[1] - p[1]) / math.dist(p, q)
            inward = (-uy, ux)  # exteriors run counter-clockwise: the inside is on the left
            axes = (self.r_c, self.r_c)
            reach = _support_m(axes, 0.0, inward) + EDGE_GAP_M
            return [self._disk((p[0] + s * (q[0] - p[0]) + reach * inward[0],
                                p[1] + s * (q[1] - p[1]) + reach * inward[1]), mode)]
        raise ValueError(f"unknown placement {mode!r}")


# --- the users -----------------------------------------------------------------------------------


def _ellipse_users(rng: np.random.Generator, centre_m: Vec, semi_axes_m: Vec,
                   density_per_m2: float, angle_rad: float | None = None) -> FloatArray:
    """A Poisson number of users (mean density x the ellipse's area), uniform in the ellipse.
    ``angle_rad`` None: drawn after the points (the order bench_union's fields were drawn in)."""
    a, b = semi_axes_m
    m = int(rng.poisson(density_per_m2 * math.pi * a * b))
    r = np.sqrt(rng.uniform(0, 1, m))
    t = rng.uniform(0, 2 * math.pi, m)
    phi = float(rng.uniform(0, math.pi)) if angle_rad is None else angle_rad
    ex, ey = a * r * np.cos(t), b * r * np.sin(t)
    cx, cy = centre_m
    return np.column_stack([cx + ex * math.cos(phi) - ey * math.sin(phi),
                            cy + ex * math.sin(phi) + ey * math.cos(phi)])


def background_users(area_m: BaseGeometry, n: int, rng: np.random.Generator) -> FloatArray:
    """``n`` points uniform in the polygon: rejection from its bounding box, 4 n + 16 draws at
    first and more batches while short (a thin strip at an angle fills a fifth of its box)."""
    x0, y0, x1, y1 = area_m.bounds
    shapely.prepare(area_m)
    chunks: list[FloatArray] = []
    have = 0
    batch = 4 * n + 16
    for _ in range(_MAX_BACKGROUND_BATCHES):
        pts = np.column_stack([rng.uniform(x0, x1, batch), rng.uniform(y0, y1, batch)])
        pts = pts[shapely.contains_xy(area_m, pts[:, 0], pts[:, 1])]
        chunks.append(pts)
        have += len(pts)
        if have >= n:
            return np.concatenate(chunks)[:n]
    raise RuntimeError(f"{n} background users: the area fills too little of its bounding box")


def ellipse_clusters(area: OperatingArea, k: int, rng: np.random.Generator, *,
                     semi_axes_m: Vec, density_per_m2: float, background_per_m2: float,
                     edge: bool = False) -> UserField:
    """k clusters of one shape (random orientation), centres at least 2 a + 10 m apart, plus the
    background; ``edge``: each one's outline within 50 m of the area's border, inside. The
    fields of ``benchmarks/bench_union.py``. After :data:`MAX_DRAWS` x k centre draws it keeps
    the clusters it has."""
    a, b = semi_axes_m
    poly = area.polygon_m
    inner = poly.buffer(-a)
    band = inner.difference(poly.buffer(-a - 50.0)) if edge else inner
    minx, miny, maxx, maxy = band.bounds
    centres: list[Vec] = []
    for _ in range(MAX_DRAWS * max(k, 1)):
        if len(centres) == k:
            break
        p = (float(rng.uniform(minx, maxx)), float(rng.uniform(miny, maxy)))
        if shapely.contains_xy(band, *p) and all(math.dist(p, q) >= 2 * a + 10 for q in centres):
            centres.append(p)
    parts = [_ellipse_users(rng, c, (a, b), density_per_m2) for c in centres]
    parts.append(background_users(poly, int(rng.poisson(background_per_m2 * poly.area)), rng))
    return UserField(users_m=np.concatenate(parts), frame=area.frame,
                     clusters_m=np.asarray(centres).reshape(-1, 2), cluster_radius_m=a)
