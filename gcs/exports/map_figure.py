"""``map.png``: the plan drawn like the seed's Fig. 5.

Sub-areas filled one colour per drone, a black arrow along each sub-area's sweep direction,
each drone's route (dashed) and zigzag, the launch point(s), axes in metres east/north of the
area's centre. Drawn with matplotlib's Agg canvas directly (no pyplot, no global state).
"""

from __future__ import annotations

import math
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from mission.decomposition import parts_of
from mission.plan import FleetPlan


def draw_plan(plan: FleetPlan, *, title: str = "") -> Figure:
    fig = Figure(figsize=(9, 7), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    colours = [f"C{i % 10}" for i in range(len(plan.drones))]
    for part in parts_of(plan.area.polygon_m):
        xs, ys = part.exterior.xy
        ax.plot(xs, ys, color="black", linewidth=1.5)
    for zone in plan.area.no_fly_m:
        zx, zy = zone.exterior.xy
        ax.fill(zx, zy, color="red", alpha=0.35, hatch="//", edgecolor="red", linewidth=1.0)
    for d, colour in zip(plan.drones, colours, strict=True):
        poly = d.sub_area.polygon_m
        for n, part in enumerate(parts_of(poly)):
            px, py = part.exterior.xy
            ax.fill(px, py, color=colour, alpha=0.25, linewidth=0.8, edgecolor=colour,
                    label=f"drone {d.drone + 1}: p = {d.sub_area.proportion:.2f}" if n == 0
                    else None)
        if d.zigzag_m:
            zx, zy = zip(*d.zigzag_m, strict=True)
            ax.plot(zx, zy, color=colour, linewidth=1.0)
        route = (d.launch_m, *d.route_m, *d.zigzag_m[:1])
        rx, ry = zip(*route, strict=True)
        ax.plot(rx, ry, color=colour, linewidth=1.0, linestyle="--")
        c = poly.centroid
        size = 0.25 * math.sqrt(max(poly.area, 1.0))
        ang = d.sub_area.direction.direction_rad
        ax.annotate("", xy=(c.x + size * math.cos(ang), c.y + size * math.sin(ang)),
                    xytext=(c.x - size * math.cos(ang), c.y - size * math.sin(ang)),
                    arrowprops={"arrowstyle": "-|>", "color": "black", "linewidth": 1.5})
        ax.annotate(f"S{d.drone + 1}", (c.x, c.y), textcoords="offset points", xytext=(6, 6),
                    fontsize=9)
    launches = {tuple(round(v, 1) for v in d.launch_m) for d in plan.drones}
    lx, ly = zip(*launches, strict=True) if launches else ((), ())
    ax.plot(lx, ly, marker="^", color="black", linestyle="none", markersize=9, label="launch")
    frame = plan.area.frame
    ax.set_title(title or (f"sweep plan: {len(plan.drones)} drones, lanes at "
                           f"{plan.sweep_direction_deg:.1f} deg, spacing "
                           f"{plan.lane_spacing_m:.0f} m"))
    ax.set_xlabel(f"x east of {frame.lat0_deg:.5f}, {frame.lon0_deg:.5f} (m)")
    ax.set_ylabel("y north (m)")
    ax.set_aspect("equal")
    ax.grid(True, linewidth=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)
    return fig


def save_map(plan: FleetPlan, path: Path, *, title: str = "") -> None:
    draw_plan(plan, title=title).savefig(path)
