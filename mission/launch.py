"""Launch procedure for drones that share a launch site: staggered climbs into altitude layers.

Drones whose homes lie within d_safe of each other (a fleet set down a few metres apart) would
climb side by side and fly out together, closer than d_safe with no vertical separation. Within
each such site the drones leave one at a time, each climbing to its own *climb-out layer*: the
first to leave flies highest, every later one a vertical separation lower, the last at the
sweep altitude. A drone starts its climb once the one before it has climbed the vertical
separation, so during every climb the drone above stays at least that far above (same climb
rate, lower target), and none climbs through a layer another one flies in. Each keeps its layer
to the start of its first lane and settles to the sweep altitude along that lane's first leg.

The order of leaving: a drone whose transit passes within the clearance of another's first leg
(where that one comes down to the sweep altitude) leaves before it, so passes above it; the
rest leave in drone order. In drone order alone, a drone settling at the start of a near strip
came down onto a lower one passing beneath it to a farther strip (9.3 m apart in the
simulator, 5 drones set down 5 m apart).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

from mission.mission_items import NAV_TAKEOFF, NAV_WAYPOINT, MissionItem
from mission.separation import layer_alt_m

Vec = tuple[float, float]


@dataclass(frozen=True, kw_only=True)
class LaunchSlot:
    """One drone's place in the launch: after whom it climbs, and to which altitude."""

    after: int | None  # the drone (0-based) that must have climbed first; None: at once
    climb_out_alt_m: float  # altitude of the take-off and of the transit to the first lane


def launch_sites(homes_m: Sequence[Vec], *, d_safe_m: float) -> list[list[int]]:
    """The drones grouped by launch site: homes linked by chains closer than d_safe."""
    n = len(homes_m)
    site = list(range(n))  # union-find over "homes closer than d_safe"

    def root(i: int) -> int:
        while site[i] != i:
            site[i] = site[site[i]]
            i = site[i]
        return i

    for i in range(n):
        for j in range(i + 1, n):
            if math.dist(homes_m[i], homes_m[j]) < d_safe_m:
                site[root(j)] = root(i)
    members: dict[int, list[int]] = {}
    for i in range(n):
        members.setdefault(root(i), []).append(i)
    return list(members.values())


def launch_slots(homes_m: Sequence[Vec], *, alt_m: float, d_safe_m: float,
                 vertical_separation_m: float, paths_m: Sequence[Sequence[Vec]] | None = None,
                 clearance_m: float | None = None) -> list[LaunchSlot]:
    """A slot per drone (homes in the local metric frame, in drone order); ``paths_m``: each
    drone's sweep path (its first two waypoints are used), which orders the leaving (see the
    module's text); ``clearance_m`` (default d_safe) the distance a transit keeps from a first
    leg to count as clear of it."""
    n = len(homes_m)
    slots: list[LaunchSlot | None] = [None] * n
    for members_of_site in launch_sites(homes_m, d_safe_m=d_safe_m):
        group = _leaving_order(members_of_site, homes_m, paths_m,
                               d_safe_m if clearance_m is None else clearance_m)
        for rank, i in enumerate(group):
            layer = len(group) - 1 - rank
            slots[i] = LaunchSlot(after=group[rank - 1] if rank else None,
                                  climb_out_alt_m=layer_alt_m(alt_m, layer, vertical_separation_m))
    return [s for s in slots if s is not None]


def _leaving_order(group: list[int], homes_m: Sequence[Vec],
                   paths_m: Sequence[Sequence[Vec]] | None, clearance_m: float) -> list[int]:
    """The site's drones in the order they leave: one passing near another's first leg first
    (a cycle of such passes is broken in drone order)."""
    if paths_m is None or len(group) < 2:
        return group
    # shapely costs a few tenths of a second to import: only for a shared site
    from shapely.geometry import LineString, Point

    def shape(points: Sequence[Vec]) -> LineString | Point:
        return LineString(points) if len(points) > 1 else Point(points[0])

    transit = {i: shape([homes_m[i], *paths_m[i][:1]]) for i in group}
    settle = {i: shape(list(paths_m[i][:2]) or [homes_m[i]]) for i in group}
    before = {i: {j for j in group if j != i and transit[j].distance(settle[i]) < clearance_m}
              for i in group}  # before[i]: who passes i's first leg, so leaves before i
    order: list[int] = []
    left = list(group)
    while left:
        ready = [i for i in left if not (before[i] & set(left))] or left
        order.append(ready[0])
        left.remove(ready[0])
    return order


def with_climb_out(items: Sequence[MissionItem], climb_out_alt_m: float) -> list[MissionItem]:
    """The mission with its take-off and its first waypoint (in a convex area the start of the
    first lane) at the climb-out altitude; the sweep altitude is reached along the next leg."""
    out = list(items)
    for kind in (NAV_TAKEOFF, NAV_WAYPOINT):
        i = next((i for i, it in enumerate(out) if it.command == kind), None)
        if i is not None:
            out[i] = replace(out[i], alt_m=climb_out_alt_m)
    return out
