"""The report's interactive map: Leaflet through folium, working with no network.

What is on it, one layer each (the layer control switches them): the operating area, the
sub-areas (one colour per drone), the no-fly zones (when the run has any), the tracks as flown
with the search arcs drawn thicker, the clusters found, the final deployment with its R_d
circles (the served count in the layer's name and each circle's tooltip), a lat/lon grid, and
an OpenStreetMap basemap that is off until ticked (it needs the network; its tiles are never
asked for while it is off, so an offline page logs no failed load).

1. :func:`map_layers` turns a plan, a result dict (``result.json``'s keys) and tracks into
   plain :class:`MapLayers` in degrees: everything the map shows, testable without a browser.
2. :func:`folium_map` draws them on a ``folium.Map`` with no tile layer by default.
3. :func:`map_parts` renders it into the three pieces a page needs (head, body, script) with
   folium's CDN links replaced by Leaflet's own files, inlined from ``gcs/assets/leaflet``
   (Leaflet 1.9.4's ``dist``, BSD-2-Clause, its LICENSE beside them). folium's default jQuery,
   Bootstrap and Font Awesome are dropped: nothing drawn here uses them.
"""

from __future__ import annotations

import base64
import html
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from mission.plan import FleetPlan

if TYPE_CHECKING:  # folium: imported where used
    import folium

FloatArray = npt.NDArray[np.float64]
LatLon = tuple[float, float]

TRACK_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
                 "#7f7f7f", "#bcbd22", "#17becf")
ARC_PHASES = frozenset({"arc"})
"""Phases (``SimulationResult.phase_changes``) drawn as search arcs."""

TRACK_TOLERANCE_DEG = 1e-5
"""Tracks are simplified to within this (about 1 m): a sample a second is a megabyte of page."""

GRID_LINES_MAX = 8
"""At most this many grid lines each way."""

OSM_TILES = "https://tile.openstreetmap.org/{z}/{x}/{y}.png"
OSM_ATTRIBUTION = "&copy; OpenStreetMap contributors"


@dataclass(frozen=True, kw_only=True)
class MapLayers:
    """Everything the map shows, in degrees WGS84 (lat, lon)."""

    area_deg: tuple[LatLon, ...]
    sub_areas_deg: tuple[tuple[int, float, tuple[LatLon, ...]], ...]  # (drone 1-based, p, ring)
    no_fly_deg: tuple[tuple[LatLon, ...], ...] = ()
    tracks_deg: Mapping[int, tuple[LatLon, ...]] = field(default_factory=dict)  # drone: track
    arcs_deg: Mapping[int, tuple[tuple[LatLon, ...], ...]] = field(default_factory=dict)
    spots: tuple[Mapping[str, Any], ...] = ()  # result.json's detected (or spots) entries
    deployment_deg: tuple[LatLon, ...] = ()
    coverage_radius_m: float = 0.0
    served: int = 0
    launches_deg: tuple[LatLon, ...] = ()

    def bounds_deg(self) -> tuple[LatLon, LatLon]:
        """((south, west), (north, east)) of the area, the tracks and the deployment."""
        pts = [*self.area_deg, *self.deployment_deg, *self.launches_deg]
        for track in self.tracks_deg.values():
            pts.extend(track)
        lats = [p[0] for p in pts]
        lons = [p[1] for p in pts]
        return (min(lats), min(lons)), (max(lats), max(lons))


def _ring_deg(plan: FleetPlan, polygon_m: Any) -> tuple[LatLon, ...]:
    from mission.decomposition import parts_of

    xs, ys = parts_of(polygon_m)[0].exterior.xy
    lat, lon = plan.area.frame.to_geodetic(list(xs), list(ys))
    return tuple((float(a), float(o)) for a, o in zip(lat, lon, strict=True))


def _simplified(rows: Any) -> tuple[LatLon, ...]:
    """(lat, lon) of rows (t, lat, lon, ...), simplified to within TRACK_TOLERANCE_DEG."""
    from shapely.geometry import LineString

    pts = np.asarray(rows, dtype=float)[:, 1:3]
    if len(pts) < 3:
        return tuple((float(a), float(o)) for a, o in pts)
    line = LineString(pts).simplify(TRACK_TOLERANCE_DEG, preserve_topology=False)
    return tuple((float(a), float(o)) for a, o in line.coords)


def _split_arcs(track: FloatArray, phases: Sequence[tuple[float, str]]
                ) -> tuple[tuple[LatLon, ...], ...]:
    """The stretches of ``track`` (rows t, lat, lon, ...) flown in a search-arc phase."""
    arcs = []
    bounds = [*phases, (math.inf, "")]
    for (t0, phase), (t1, _) in zip(bounds, bounds[1:], strict=False):
        if phase not in ARC_PHASES:
            continue
        rows = track[(track[:, 0] >= t0) & (track[:, 0] <= t1)]
        if len(rows) >= 2:
            arcs.append(_simplified(rows))
    return tuple(arcs)


def map_layers(plan: FleetPlan, result: Mapping[str, Any], tracks: Mapping[int, FloatArray], *,
               phases: Mapping[int, Sequence[tuple[float, str]]] | None = None,
               no_fly_deg: Sequence[Sequence[LatLon]] = ()) -> MapLayers:
    """The map's content from a plan, a result dict and tracks.

    ``tracks`` maps a drone (1-based, or a system id) to rows of (t_s, lat_deg, lon_deg, ...);
    ``phases`` the same keys to (t_s, new phase) changes, whose ``arc`` stretches are the
    search arcs (the tlog of a closed-loop run has none, and its arcs are drawn as track).
    """
    frame = plan.area.frame
    launches = {frame.point_to_geodetic(*d.launch_m) for d in plan.drones}
    spots = result.get("detected", result.get("spots", []))
    return MapLayers(
        area_deg=tuple((float(a), float(o)) for a, o in plan.area.vertices_deg),
        sub_areas_deg=tuple((d.drone + 1, float(d.sub_area.proportion),
                             _ring_deg(plan, d.sub_area.polygon_m)) for d in plan.drones),
        no_fly_deg=tuple(tuple((float(a), float(o)) for a, o in ring) for ring in no_fly_deg)
        or tuple(_ring_deg(plan, z) for z in plan.area.no_fly_m),
        tracks_deg={k: _simplified(tr) for k, tr in sorted(tracks.items()) if len(tr)},
        arcs_deg={k: _split_arcs(tr, (phases or {}).get(k, ()))
                  for k, tr in sorted(tracks.items()) if len(tr)},
        spots=tuple(spots),
        deployment_deg=tuple((float(a), float(o)) for a, o in result.get("final_deployment", [])),
        coverage_radius_m=float(result.get("coverage_radius_m", plan.coverage_radius_m)),
        served=int(result.get("served", 0)),
        launches_deg=tuple(sorted((float(a), float(o)) for a, o in launches)),
    )


def grid_step_deg(span_deg: float) -> float:
    """A round step (1, 2 or 5 times a power of ten) giving at most GRID_LINES_MAX lines."""
    span_deg = max(span_deg, 1e-6)
    step = 10.0 ** math.floor(math.log10(span_deg / GRID_LINES_MAX))
    for factor in (1.0, 2.0, 5.0, 10.0):
        if span_deg / (step * factor) <= GRID_LINES_MAX:
            return step * factor
    return step * 10.0


def _grid(group: Any, bounds: tuple[LatLon, LatLon]) -> None:
    import folium

    (s, w), (n, e) = bounds
    step = grid_step_deg(max(n - s, e - w))
    decimals = max(0, -math.floor(math.log10(step)))
    style = {"color": "#555555", "weight": 0.6, "opacity": 0.6, "dash_array": "4 4"}
    lat = math.floor(s / step) * step
    while lat <= n + step:
        folium.PolyLine([(lat, w - step), (lat, e + step)], tooltip=f"{lat:.{decimals}f}°",
                        **style).add_to(group)
        folium.Marker((lat, w - step), icon=folium.DivIcon(
            html=f'<span class="grid-label">{lat:.{decimals}f}°</span>', icon_size=(60, 14),
            icon_anchor=(0, 14))).add_to(group)
        lat += step
    lon = math.floor(w / step) * step
    while lon <= e + step:
        folium.PolyLine([(s - step, lon), (n + step, lon)], tooltip=f"{lon:.{decimals}f}°",
                        **style).add_to(group)
        folium.Marker((s - step, lon), icon=folium.DivIcon(
            html=f'<span class="grid-label">{lon:.{decimals}f}°</span>', icon_size=(60, 14),
            icon_anchor=(0, 0))).add_to(group)
        lon += step


def folium_map(layers: MapLayers, *, basemap: bool = True) -> folium.Map:
    """A folium map of ``layers``: no tiles shown; ``basemap`` adds OSM as a layer left off."""
    import folium

    bounds = layers.bounds_deg()
    (s, w), (n, e) = bounds
    m = folium.Map(location=((s + n) / 2, (w + e) / 2), tiles=None, control_scale=True,
                   zoom_start=14, width="100%", height="100%", prefer_canvas=False)
    if basemap:
        folium.TileLayer(OSM_TILES, attr=OSM_ATTRIBUTION, name="OpenStreetMap (online)",
                         overlay=True, show=False, max_zoom=19).add_to(m)

    area = folium.FeatureGroup(name="operating area").add_to(m)
    folium.Polygon(layers.area_deg, color="black", weight=2, fill=False,
                   tooltip="operating area").add_to(area)
    for lat, lon in layers.launches_deg:
        folium.CircleMarker((lat, lon), radius=6, color="black", weight=2, fill=True,
                            fill_color="white", fill_opacity=1.0, tooltip="launch").add_to(area)

    subs = folium.FeatureGroup(name="sub-areas").add_to(m)
    for drone, p, ring in layers.sub_areas_deg:
        colour = TRACK_COLOURS[(drone - 1) % len(TRACK_COLOURS)]
        folium.Polygon(ring, color=colour, weight=1, fill=True, fill_color=colour,
                       fill_opacity=0.12, tooltip=f"sub-area of drone {drone}: p = {p:.2f}"
                       ).add_to(subs)

    if layers.no_fly_deg:
        nofly = folium.FeatureGroup(name="no-fly zones").add_to(m)
        for ring in layers.no_fly_deg:
            folium.Polygon(ring, color="#b00000", weight=2, fill=True, fill_color="#b00000",
                           fill_opacity=0.3, tooltip="no-fly zone").add_to(nofly)

    tracks = folium.FeatureGroup(name="tracks").add_to(m)
    arcs = folium.FeatureGroup(name="search arcs").add_to(m)
    for i, (drone, track) in enumerate(layers.tracks_deg.items()):
        colour = TRACK_COLOURS[i % len(TRACK_COLOURS)]
        folium.PolyLine(track, color=colour, weight=1.5, opacity=0.9,
                        tooltip=f"track of drone {drone}").add_to(tracks)
        for arc in layers.arcs_deg.get(drone, ()):
            folium.PolyLine(arc, color=colour, weight=5, opacity=0.6,
                            tooltip=f"search arc of drone {drone}").add_to(arcs)

    found = folium.FeatureGroup(name=f"clusters found: {len(layers.spots)}").add_to(m)
    for k, spot in enumerate(layers.spots, 1):
        text = (f"#{k}: {spot['users']} users, drone {spot['drone']}, "
                f"t = {float(spot['t']):.0f} s")
        folium.CircleMarker((spot["lat"], spot["lon"]), radius=9, color="#d00000", weight=3,
                            fill=False, tooltip=text).add_to(found)  # a ring: a base station
        # may stand on it

    dep = folium.FeatureGroup(
        name=f"final deployment: {layers.served} served").add_to(m)
    for k, (lat, lon) in enumerate(layers.deployment_deg, 1):
        folium.Circle((lat, lon), radius=layers.coverage_radius_m, color="#008000", weight=2,
                      fill=True, fill_opacity=0.08,
                      tooltip=f"base station {k}: R_d = {layers.coverage_radius_m:g} m"
                      ).add_to(dep)
        folium.CircleMarker((lat, lon), radius=5, color="#006000", fill=True,
                            fill_color="#00a000", fill_opacity=1.0,
                            tooltip=f"base station {k} ({layers.served} users served by "
                                    "the deployment)").add_to(dep)

    grid = folium.FeatureGroup(name="lat/lon grid").add_to(m)
    _grid(grid, bounds)

    folium.LayerControl(collapsed=False, position="topright").add_to(m)
    # room on the right for the layer control, so it does not cover the area
    m.fit_bounds([[s, w], [n, e]], padding_top_left=(20, 20), padding_bottom_right=(280, 20))
    return m


@dataclass(frozen=True, kw_only=True)
class MapParts:
    """A rendered map: ``head`` for ``<head>``, ``body`` (the map's div), ``script``."""

    head: str
    body: str
    script: str


def _asset(name: str) -> str:
    return (resources.files("gcs") / "assets" / "leaflet" / name).read_text(encoding="utf-8")


def leaflet_css() -> str:
    """Leaflet's CSS with its images as data: URIs (nothing for the page to fetch)."""
    def inline(match: re.Match[str]) -> str:
        png = (resources.files("gcs") / "assets" / "leaflet" / match.group(1)).read_bytes()
        return f"url(data:image/png;base64,{base64.b64encode(png).decode('ascii')})"

    return re.sub(r"url\((images/[\w.-]+\.png)\)", inline, _asset("leaflet.css"))


def leaflet_js() -> str:
    """Leaflet's script, without its source-map comment (there is no map file to fetch)."""
    return re.sub(r"//# sourceMappingURL=\S+\s*$", "", _asset("leaflet.js"))


def map_parts(m: folium.Map) -> MapParts:
    """``m`` rendered for a page of our own, with Leaflet inlined and no CDN link."""
    m.default_js = []
    m.default_css = []
    root: Any = m.get_root()  # a branca Figure: header, html and script
    root.render()
    head = root.header.render()
    if re.search(r"<(?:script|link)[^>]+(?:src|href)=", head):  # would fail offline
        raise ValueError("the map's head links to a file or CDN: an element drawn here needs "
                         "a plugin that is not inlined")
    head = re.sub(r"<meta[^>]*>", "", head)  # the page has its own <meta> tags
    # folium's page-wide rules (html, body at 100 %, no margin) and its glyph font from a CDN
    # are for a page that is only a map: dropped.
    head = re.sub(r"<style>(?:(?!</style>).)*(?:html, body|https?://)(?:(?!</style>).)*</style>",
                  "", head, flags=re.DOTALL)
    body = root.html.render()
    script = root.script.render()
    style = (f"<style>{leaflet_css()}</style>\n"
             "<style>.grid-label{font:10px sans-serif;color:#333;white-space:nowrap}</style>")
    return MapParts(head=f"{style}\n<script>{leaflet_js()}</script>\n{head}",
                    body=body, script=script)


def legend_html(layers: MapLayers) -> str:
    """A legend for beside the map (not over the data): drone colours and symbols."""
    items = [f'<li><span class="swatch" style="background:{TRACK_COLOURS[i % 10]}"></span>'
             f"drone {html.escape(str(k))}</li>" for i, k in enumerate(layers.tracks_deg)]
    items += ['<li><span class="swatch" style="border:3px solid #d00000;border-radius:50%">'
              "</span>cluster found</li>",
              '<li><span class="swatch" style="background:#00a000"></span>base station and '
              f"its R_d = {layers.coverage_radius_m:g} m circle</li>",
              '<li><span class="swatch" style="background:white;border:2px solid black">'
              "</span>launch</li>",
              '<li><span class="swatch" style="background:#1f77b4;opacity:0.5"></span>thick: '
              "a search arc</li>"]
    if layers.no_fly_deg:
        items.append('<li><span class="swatch" style="background:#b00000"></span>'
                     "no-fly zone</li>")
    return '<ul class="legend">' + "".join(items) + "</ul>"
