"""The run report: a map of tracks, clusters, sub-areas and the final deployment; served users
over time; a short ``report.md`` and ``report.html``, the page to open.

``report.html`` is one whole, valid page that needs no network: the summary as a list, the
interactive map (:mod:`gcs.report_map`: Leaflet through folium, inlined), the served-users plot
as an inlined PNG and the spot table as a ``<table>``. ``report-map.png`` and
``report-served.png`` are the same figures for print, in metres east/north of the area's centre
(named on the axis). ``sweepsearch run`` writes it from the tlog, ``sweepsearch simulate`` from
the simulation's tracks (:func:`simulation_tracks`).

Tracks come from the run's ``flight.tlog`` (every GLOBAL_POSITION_INT each drone sent), so the
report shows what flew, not what was planned. :func:`tracks_from_tlog` is also what the
end-to-end tests use to check sweep coverage and separation.
"""

from __future__ import annotations

import html
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from gcs.run_outputs import write_atomic
from gcs.tlog import read_tlog
from mission.plan import FleetPlan

if TYPE_CHECKING:
    from gcs.report_map import MapParts
    from mission.frame import LocalFrame
    from sitl_mock.simulator import SimulationResult

log = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
MAP_FILE = "report-map.png"
SERVED_FILE = "report-served.png"


def tracks_from_tlog(path: Path, *, min_alt_m: float | None = None
                     ) -> dict[int, FloatArray]:
    """Per system id, rows of (time_boot_s, lat_deg, lon_deg, alt_rel_m) from the tlog.

    Only autopilot messages (component 1) count; duplicates (the same time_boot_ms twice, e.g.
    a message heard on two links) and positions before a fix (0, 0) are dropped. ``min_alt_m``
    keeps only airborne samples.
    """
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    rows: dict[int, dict[int, tuple[float, float, float, float]]] = {}
    if not Path(path).exists():
        return {}
    for rec in read_tlog(path):
        try:
            msgs = mav.parse_buffer(rec.packet) or []
        except Exception:  # a corrupt record: skip it
            continue
        for m in msgs:
            if m.get_type() != "GLOBAL_POSITION_INT" or m.get_srcComponent() != 1:
                continue
            alt = m.relative_alt / 1000.0
            if min_alt_m is not None and alt < min_alt_m:
                continue
            if m.lat == 0 and m.lon == 0:
                continue  # no fix yet (ArduPilot reports 0, 0 for its first ~10 s)
            rows.setdefault(m.get_srcSystem(), {})[int(m.time_boot_ms)] = (
                m.time_boot_ms / 1000.0, m.lat / 1e7, m.lon / 1e7, alt)
    return {sysid: np.asarray(sorted(r.values()), dtype=float) for sysid, r in rows.items()}


def _local(plan: FleetPlan, lat_lon: Any) -> FloatArray:
    pts = np.asarray(lat_lon, dtype=float).reshape(-1, 2)
    if len(pts) == 0:
        return np.zeros((0, 2))
    x, y = plan.area.frame.to_local(pts[:, 0], pts[:, 1])
    return np.column_stack([x, y])


def save_map(out: Path, plan: FleetPlan, result: dict[str, Any],
             tracks: dict[int, FloatArray], users: Any = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    fig, ax = plt.subplots(figsize=(9, 6))
    from mission.decomposition import parts_of

    for n, part in enumerate(parts_of(plan.area.polygon_m)):
        x, y = part.exterior.xy
        ax.plot(x, y, color="black", lw=1.5, label="area" if n == 0 else None)
    for zone in plan.area.no_fly_m:
        zx, zy = zone.exterior.xy
        ax.fill(zx, zy, color="red", alpha=0.3, label=None)
    for d in plan.drones:
        sx, sy = parts_of(d.sub_area.polygon_m)[0].exterior.xy
        ax.fill(sx, sy, alpha=0.08)
    if users is not None and users.size:
        u = users.users_m
        ax.scatter(u[:, 0], u[:, 1], s=0.3, color="grey", alpha=0.4, label="users")
    for sysid, tr in sorted(tracks.items()):
        xy = _local(plan, tr[:, 1:3])
        ax.plot(xy[:, 0], xy[:, 1], lw=0.8, label=f"drone sysid {sysid}")
    det = _local(plan, [[s["lat"], s["lon"]] for s in result.get("detected", [])])
    if len(det):
        ax.scatter(det[:, 0], det[:, 1], marker="x", s=60, color="red", label="detected")
    dep = _local(plan, result.get("final_deployment", []))
    for p in dep:
        ax.add_patch(Circle((p[0], p[1]), plan.coverage_radius_m, fill=False, color="green",
                            lw=1.2))
    if len(dep):
        ax.scatter(dep[:, 0], dep[:, 1], marker="^", s=60, color="green", label="deployment")
    frame = plan.area.frame
    ax.set_aspect("equal")
    ax.grid(True, linewidth=0.3)
    ax.set_xlabel(f"x east of {frame.lat0_deg:.5f}, {frame.lon0_deg:.5f} (m)")
    ax.set_ylabel("y north (m)")
    ax.set_title("sweep-search run: tracks, clusters, sub-areas, deployment")
    # beside the axes, never over the data
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    path = out / MAP_FILE
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def save_served(out: Path, result: dict[str, Any]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = [p["t"] for p in result.get("timeline", [])]
    s = [p["served"] for p in result.get("timeline", [])]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.step(t, s, where="post", label="served by the deployment found so far")
    if "full_knowledge_served" in result:
        ax.axhline(result["full_knowledge_served"], color="grey", ls="--",
                   label="full-knowledge placement")
    ax.set_xlabel("mission time (s)")
    ax.set_ylabel("users served")
    ax.legend(fontsize=8)
    path = out / SERVED_FILE
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _detected(result: dict[str, Any]) -> list[dict[str, Any]]:
    """The clusters found: a closed-loop run's ``detected``, a simulation's ``spots``."""
    return list(result.get("detected", result.get("spots", [])))


def summary_items(result: dict[str, Any]) -> list[str]:
    """The report's summary, one item a line, ``**`` around what stands out."""
    lines = []
    done = result.get("sweep_done_s")
    outcome = result.get("outcome") or f"simulated ({result.get('algorithm', '?')})"
    lines.append(f"outcome: **{outcome}** at t = {result['ended_s']:.0f} s "
                 f"(sweep done at {'-' if done is None else f'{done:.0f}'} s)")
    lines.append(f"drones: {result['drones']}, R_d = {result['coverage_radius_m']:g} m")
    lines.append(f"clusters detected: {len(_detected(result))}")
    served_from = result.get("served_from", "the simulated users")
    served = f"users served at the end: {result['served']} ({served_from})"
    if "full_knowledge_served" in result:
        served += f"; full-knowledge placement: {result['full_knowledge_served']}"
    lines.append(served)
    for f in result.get("failed", []):
        lines.append(f"drone {f['drone']} failed: {f['error']}")
    for t in result.get("takeovers", []):
        lines.append(f"drone {t['successor']} took over drone {t['failed']} at "
                     f"{t['t']:.0f} s ({t['remainder_m2'] / 1e6:.2f} km^2 unswept)")
    if result.get("restarts"):
        lines.append(f"control center restarts: {result['restarts']}")
    rejected = result.get("rejected_frames") or {}
    if any(rejected.values()):  # a forger, a noisy link or a misconfigured router
        lines.append(f"frames rejected: {rejected.get('bad_frame', 0)} broken, "
                     f"{rejected.get('other_source', 0)} from a second source of a system id, "
                     f"{rejected.get('users_component', 0)} USERS from another component"
                     + ("" if "unsigned" not in rejected else
                        f"; signing: {rejected['unsigned']} unsigned, "
                        f"{rejected['bad_signature']} wrongly signed, "
                        f"{rejected['replayed']} replayed"))
    sep = result.get("separation")
    if sep:
        closest = sep.get("closest")
        where = "no pair below the vertical separation away from home" if closest is None else (
            f"closest drones {closest['drones'][0]} and {closest['drones'][1]}, "
            f"{closest['horizontal_m']:.0f} m apart at t = {closest['t']:.0f} s "
            f"({', '.join(closest['phases'])})")
        lines.append(f"separation (d_safe {sep['d_safe_m']:g} m): {sep['losses']} lost, "
                     f"{sep['warnings']} predicted, {sep.get('holds', 0)} hold(s) given; "
                     f"{where}")
    counts = result.get("user_counts")
    if counts and (counts["gaps"] or not counts.get("samples", 1)):
        gaps = "; ".join(f"drone {g['drone']} from {g['from_t']:.0f} s"
                         + ("" if g["to_t"] is None else f" to {g['to_t']:.0f} s")
                         for g in counts["gaps"])
        lines.append(f"**user counts missing** (none for over {counts['gap_warn_s']:g} s): "
                     + (gaps or "no sample in the whole run"))
    return lines


SPOT_COLUMNS = ("#", "lat", "lon", "users", "drone", "t (s)")


def spot_rows(result: dict[str, Any]) -> list[tuple[str, ...]]:
    """The spot table's rows, as text, one per cluster found."""
    return [(str(i), f"{s['lat']:.6f}", f"{s['lon']:.6f}", str(s["users"]), str(s["drone"]),
             f"{s['t']:.0f}") for i, s in enumerate(_detected(result), 1)]


def report_markdown(result: dict[str, Any]) -> str:
    lines = ["# sweep-search run", ""]
    lines += [f"- {item}" for item in summary_items(result)]
    lines += ["", "| " + " | ".join(SPOT_COLUMNS) + " |",
              "|" + "---|" * len(SPOT_COLUMNS)]
    lines += ["| " + " | ".join(row) + " |" for row in spot_rows(result)]
    lines += ["", f"![map]({MAP_FILE})", "", f"![served]({SERVED_FILE})", ""]
    return "\n".join(lines)


PAGE_CSS = """
body{font-family:sans-serif;margin:1em 2em;color:#222}
table.spots{border-collapse:collapse;margin:0.5em 0}
table.spots th,table.spots td{border:1px solid #bbb;padding:2px 8px;text-align:right}
table.spots th{background:#eee}
.map-row{display:flex;gap:1em;align-items:flex-start}
.map-box{position:relative;flex:1 1 auto;height:560px;min-width:300px;border:1px solid #999}
.map-box .folium-map{width:100% !important;height:100% !important}
ul.legend{list-style:none;padding:0;margin:0;font-size:0.9em;flex:0 0 14em}
ul.legend .swatch{display:inline-block;width:1em;height:1em;margin-right:0.4em;
vertical-align:middle}
img.plot{max-width:100%}
"""


def _inline_markup(text: str) -> str:
    """Escape ``text`` and turn ``**x**`` into ``<strong>x</strong>``."""
    parts = html.escape(text).split("**")
    return "".join(f"<strong>{p}</strong>" if i % 2 else p for i, p in enumerate(parts))


def _data_uri(path: Path) -> str:
    import base64

    return "data:image/png;base64," + base64.b64encode(Path(path).read_bytes()).decode("ascii")


def report_html(result: dict[str, Any], *, map_parts: MapParts | None = None,
                legend: str = "", served_png: Path | None = None) -> str:
    """``report.html``: a whole, valid page; the map and the plot inlined (no file to fetch).

    ``map_parts`` is the interactive map (:func:`gcs.report_map.map_parts`), ``served_png``
    the served-users plot, embedded as a data: URI so the page can be opened or sent alone.
    """
    head = map_parts.head if map_parts is not None else ""
    body = ["<h1>sweep-search run</h1>", '<ul class="summary">']
    body += [f"<li>{_inline_markup(item)}</li>" for item in summary_items(result)]
    body.append("</ul>")
    if map_parts is not None:
        body += ["<h2>Map</h2>",
                 "<p>Switch layers in the map's control; the OpenStreetMap basemap needs the "
                 "network and is off until ticked.</p>",
                 f'<div class="map-row"><div class="map-box">{map_parts.body}</div>'
                 f"{legend}</div>"]
    if served_png is not None and Path(served_png).exists():
        body += ["<h2>Users served over time</h2>",
                 f'<p><img class="plot" src="{_data_uri(served_png)}" '
                 'alt="users served by the deployment found so far, over mission time"></p>']
    body += ["<h2>Clusters found</h2>", '<table class="spots">', "<thead><tr>"
             + "".join(f'<th scope="col">{html.escape(c)}</th>' for c in SPOT_COLUMNS)
             + "</tr></thead>", "<tbody>"]
    body += ["<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>"
             for row in spot_rows(result)]
    body += ["</tbody>", "</table>",
             f'<p>Static figures: <a href="{MAP_FILE}">map</a>, '
             f'<a href="{SERVED_FILE}">served users</a>; the same in '
             '<a href="report.md">report.md</a>.</p>']
    script = f"<script>\n{map_parts.script}\n</script>" if map_parts is not None else ""
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            f"<title>sweep-search run</title>\n<style>{PAGE_CSS}</style>\n{head}\n</head>\n"
            "<body>\n" + "\n".join(body) + f"\n{script}\n</body>\n</html>\n")


def write_report(out: Path, *, plan: FleetPlan, result: dict[str, Any], users: Any = None,
                 tlog_name: str = "flight.tlog",
                 tracks: dict[int, FloatArray] | None = None,
                 phases: dict[int, Sequence[tuple[float, str]]] | None = None) -> list[Path]:
    """Write the map, the served plot, report.md and report.html into ``out``.

    ``tracks`` (rows t_s, lat_deg, lon_deg, alt_rel_m per drone) default to the tlog's;
    ``phases`` (per drone, (t_s, new phase)) mark the search arcs on the map.
    """
    from gcs.report_map import folium_map, legend_html, map_layers
    from gcs.report_map import map_parts as render_map

    out = Path(out)
    if tracks is None:
        tracks = tracks_from_tlog(out / tlog_name)
    served_png = save_served(out, result)
    written = [save_map(out, plan, result, tracks, users), served_png]
    md = report_markdown(result)
    write_atomic(out / "report.md", md)  # a full disk leaves no half report
    layers = map_layers(plan, result, tracks, phases=phases)
    page = report_html(result, map_parts=render_map(folium_map(layers)),
                       legend=legend_html(layers), served_png=served_png)
    write_atomic(out / "report.html", page)
    written += [out / "report.md", out / "report.html"]
    return written


def simulation_tracks(result: SimulationResult, frame: LocalFrame
                      ) -> tuple[dict[int, FloatArray], dict[int, Sequence[tuple[float, str]]]]:
    """A simulation's tracks as :func:`tracks_from_tlog` gives them (drones 1-based), and its
    phase changes under the same keys."""
    t = result.tracks_t_s
    tracks: dict[int, FloatArray] = {}
    for i in range(result.tracks_m.shape[1]):
        lat, lon = frame.to_geodetic(result.tracks_m[:, i, 0], result.tracks_m[:, i, 1])
        alt = (result.tracks_alt_m[:, i] if result.tracks_alt_m is not None
               else np.zeros_like(t))
        tracks[i + 1] = np.column_stack([t, lat, lon, alt]).astype(float)
    phases: dict[int, Sequence[tuple[float, str]]] = {
        i + 1: tuple(p) for i, p in enumerate(result.phase_changes)}
    return tracks, phases
