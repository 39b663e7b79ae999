"""The flight to the deployment spots, separated by plan: spots apart, transits in layers.

PCA keeps drones apart where both fly a course it can predict; at the deployment a drone hovers
for ever on its spot and the others fly straight to theirs, so the control center separates that
phase by plan (issue 13): spots at least the clearance apart (:func:`spread_spots`), and each
drone's transit flown at an altitude layer (:func:`transit_layers`) chosen so that no two
transits that come within the clearance of each other share a layer, and a transit passing near
another drone's start or spot flies above that drone's layer, which climbs there from (or
settles there to) the sweep altitude. Layer 0 is the sweep altitude, layer k lies k vertical
separations above it; a drone settles to the sweep altitude on its spot.

The conditions hold whatever the timing (drones start their transits within a few seconds of
each other, at speeds that differ), since they are on the routes, not on predicted positions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from shapely.geometry import LineString, Point

from mission.deployment import assign_drones
from mission.separation import layer_alt_m

Vec = tuple[float, float]


@dataclass(frozen=True, kw_only=True, slots=True)
class DeploymentOrder:
    """Where one drone hovers, and the altitude above home it flies there at."""

    spot_m: Vec
    transit_alt_m: float
    layer: int


@dataclass(frozen=True, kw_only=True, slots=True)
class DeploymentFlight:
    spots_m: tuple[Vec, ...]  # the spots, spread apart, in the order given
    orders: tuple[DeploymentOrder | None, ...]  # per drone; None: no spot left for it


def plan_deployment_flight(positions_m: Sequence[Vec], spots_m: Sequence[Vec], *, alt_m: float,
                           clearance_m: float, vertical_separation_m: float) -> DeploymentFlight:
    """Spots spread to the clearance, assigned by minimum total travel, transits layered."""
    spots = spread_spots(spots_m, clearance_m)
    assigned = assign_drones(positions_m, spots) if spots else [-1] * len(positions_m)
    targets = [spots[t] if t >= 0 else None for t in assigned]
    layers = transit_layers(positions_m, targets, clearance_m=clearance_m)
    orders = tuple(None if target is None else DeploymentOrder(
        spot_m=target, transit_alt_m=layer_alt_m(alt_m, layer, vertical_separation_m),
        layer=layer)
        for target, layer in zip(targets, layers, strict=True))
    return DeploymentFlight(spots_m=tuple(spots), orders=orders)


def spread_spots(spots_m: Sequence[Vec], min_separation_m: float, *,
                 iterations: int = 50) -> list[Vec]:
    """The spots, each pair at least ``min_separation_m`` apart: a pair closer than that is
    pushed apart symmetrically along the line through them (a spot on another one along x).

    Disks of radius R_d >> d_safe this close serve almost the same users, so the move costs
    almost nothing; two drones hovering closer than d_safe would lose separation for ever.
    """
    out = [(float(x), float(y)) for x, y in spots_m]
    for _ in range(iterations):
        moved = False
        for i in range(len(out)):
            for j in range(i + 1, len(out)):
                (xi, yi), (xj, yj) = out[i], out[j]
                d = math.hypot(xj - xi, yj - yi)
                if d >= min_separation_m - 1e-9:
                    continue
                ux, uy = ((xj - xi) / d, (yj - yi) / d) if d > 1e-9 else (1.0, 0.0)
                push = (min_separation_m - d) / 2.0 + 1e-6
                out[i] = (xi - ux * push, yi - uy * push)
                out[j] = (xj + ux * push, yj + uy * push)
                moved = True
        if not moved:
            break
    return out


def transit_layers(starts_m: Sequence[Vec], spots_m: Sequence[Vec | None], *,
                   clearance_m: float) -> list[int]:
    """Altitude layer (0 = the sweep altitude) of each drone's straight transit from its start
    to its spot (``None``: no spot, it hovers where it is).

    Rules, with ``clearance_m`` the horizontal distance to keep (d_safe plus the PCA margin):
    a transit that comes within the clearance of another drone's start or spot flies in a layer
    above that drone's (which climbs out of, or settles into, the sweep altitude there), and two
    transits that come within the clearance of each other elsewhere fly in different layers.
    Layers are given greedily, the drones that others must pass above first; the count stays
    small because the spots are assigned by minimum total travel, whose straight routes do not
    cross (:func:`mission.deployment.assign_drones`).
    """
    n = len(starts_m)
    routes: list[LineString | Point] = []
    ends: list[list[Point]] = []
    for start, spot in zip(starts_m, spots_m, strict=True):
        moves = spot is not None and math.dist(start, spot) > 1e-6
        routes.append(LineString([start, spot]) if moves else Point(start))
        ends.append([Point(start)] + ([Point(spot)] if spot is not None else []))
    above: list[set[int]] = [set() for _ in range(n)]  # above[i]: drones i must fly above
    apart: list[set[int]] = [set() for _ in range(n)]  # apart[i]: drones not in i's layer
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            # j's route near i's start or spot: j passes i while i climbs there, settles or hovers
            if isinstance(routes[j], LineString) and any(
                    routes[j].distance(p) < clearance_m for p in ends[i]):
                above[j].add(i)
            if i < j and routes[i].distance(routes[j]) < clearance_m:
                apart[i].add(j)
                apart[j].add(i)
    layer = [0] * n
    # Longest chain of drones each must fly above: those lowest in it are given layers first.
    depth = [0] * n
    for _ in range(n):
        changed = False
        for j in range(n):
            d = max((depth[i] + 1 for i in above[j]), default=0)
            if d > depth[j] and d <= n:
                depth[j], changed = d, True
        if not changed:
            break
    done: set[int] = set()
    for j in sorted(range(n), key=lambda k: (depth[k], k)):
        low = max((layer[i] + 1 for i in above[j] if i in done), default=0)
        taken = {layer[i] for i in apart[j] if i in done}
        # a drone above j given its layer first (a cycle of passes): j stays below it
        high = min((layer[i] for i in range(n) if j in above[i] and i in done), default=None)
        k = low
        while k in taken:
            k += 1
        if high is not None and k >= high:
            k = low  # no layer satisfies both sides: keep the passes above, PCA guards the rest
        layer[j] = k
        done.add(j)
    return layer
