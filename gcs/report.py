"""The run report: a map of tracks, clusters, sub-areas and the final deployment; served users
over time; a short ``report.md`` and ``report.html``.

Tracks come from the run's ``flight.tlog`` (every GLOBAL_POSITION_INT each drone sent), so the
report shows what flew, not what was planned. :func:`tracks_from_tlog` is also what the
end-to-end tests use to check sweep coverage and separation.
"""

from __future__ import annotations

import html
import logging
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from gcs.run_outputs import write_atomic
from gcs.tlog import read_tlog
from mission.plan import FleetPlan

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
    x, y = plan.area.polygon_m.exterior.xy
    ax.plot(x, y, color="black", lw=1.5, label="area")
    for d in plan.drones:
        sx, sy = d.sub_area.polygon_m.exterior.xy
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
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title("sweep-search run: tracks, clusters, sub-areas, deployment")
    ax.legend(fontsize=7, loc="upper right")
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


def report_markdown(result: dict[str, Any]) -> str:
    lines = ["# sweep-search run", ""]
    done = result["sweep_done_s"]
    lines.append(f"- outcome: **{result['outcome']}** at t = {result['ended_s']:.0f} s "
                 f"(sweep done at {'-' if done is None else f'{done:.0f}'} s)")
    lines.append(f"- drones: {result['drones']}, R_d = {result['coverage_radius_m']:g} m")
    lines.append(f"- clusters detected: {len(result['detected'])}")
    served = f"- users served at the end: {result['served']} ({result['served_from']})"
    if "full_knowledge_served" in result:
        served += f"; full-knowledge placement: {result['full_knowledge_served']}"
    lines.append(served)
    for f in result.get("failed", []):
        lines.append(f"- drone {f['drone']} failed: {f['error']}")
    for t in result.get("takeovers", []):
        lines.append(f"- drone {t['successor']} took over drone {t['failed']} at "
                     f"{t['t']:.0f} s ({t['remainder_m2'] / 1e6:.2f} km^2 unswept)")
    if result.get("restarts"):
        lines.append(f"- control center restarts: {result['restarts']}")
    rejected = result.get("rejected_frames") or {}
    if any(rejected.values()):  # a forger, a noisy link or a misconfigured router
        lines.append(f"- frames rejected: {rejected.get('bad_frame', 0)} broken, "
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
        lines.append(f"- separation (d_safe {sep['d_safe_m']:g} m): {sep['losses']} lost, "
                     f"{sep['warnings']} predicted, {sep.get('holds', 0)} hold(s) given; "
                     f"{where}")
    counts = result.get("user_counts")
    if counts and (counts["gaps"] or not counts.get("samples", 1)):
        gaps = "; ".join(f"drone {g['drone']} from {g['from_t']:.0f} s"
                         + ("" if g["to_t"] is None else f" to {g['to_t']:.0f} s")
                         for g in counts["gaps"])
        lines.append(f"- **user counts missing** (none for over {counts['gap_warn_s']:g} s): "
                     + (gaps or "no sample in the whole run"))
    lines += ["", "| # | lat | lon | users | drone | t (s) |", "|---|---|---|---|---|---|"]
    for i, s in enumerate(result["detected"], 1):
        lines.append(f"| {i} | {s['lat']:.6f} | {s['lon']:.6f} | {s['users']} | {s['drone']} | "
                     f"{s['t']:.0f} |")
    lines += ["", f"![map]({MAP_FILE})", "", f"![served]({SERVED_FILE})", ""]
    return "\n".join(lines)


def report_html(markdown: str) -> str:
    body = []
    for line in markdown.splitlines():
        if line.startswith("# "):
            body.append(f"<h1>{html.escape(line[2:])}</h1>")
        elif line.startswith("- "):
            body.append(f"<li>{html.escape(line[2:]).replace('**', '')}</li>")
        elif line.startswith("!["):
            src = line[line.index("(") + 1:-1]
            body.append(f'<p><img src="{html.escape(src)}" style="max-width:100%"></p>')
        elif line.startswith("|") and not line.startswith("|---"):
            cells = "".join(f"<td>{html.escape(c.strip())}</td>"
                            for c in line.strip("|").split("|"))
            body.append(f"<tr>{cells}</tr>")
    return ("<!doctype html><meta charset='utf-8'><title>sweep-search run</title>"
            "<body style='font-family:sans-serif'>" + "\n".join(body) + "</body>\n")


def write_report(out: Path, *, plan: FleetPlan, result: dict[str, Any], users: Any = None,
                 tlog_name: str = "flight.tlog") -> list[Path]:
    """Write the map, the served plot, report.md and report.html into ``out``."""
    out = Path(out)
    tracks = tracks_from_tlog(out / tlog_name)
    written = [save_map(out, plan, result, tracks, users), save_served(out, result)]
    md = report_markdown(result)
    write_atomic(out / "report.md", md)  # a full disk leaves no half report
    write_atomic(out / "report.html", report_html(md))
    written += [out / "report.md", out / "report.html"]
    return written
