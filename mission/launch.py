"""Launch procedure for drones that share a launch site: staggered climbs into altitude layers.

Drones whose homes lie within d_safe of each other (a fleet set down a few metres apart) would
climb side by side and fly out together, closer than d_safe with no vertical separation. Within
each such site the drones leave one at a time in drone order, each climbing to its own
*climb-out layer*: the first to leave flies highest, every later one a vertical separation
lower, the last at the sweep altitude. A drone starts its climb once the one before it has
climbed the vertical separation, so during every climb the drone above stays at least that far
above (same climb rate, lower target), and none climbs through a layer another one flies in.
Each keeps its layer to the start of its first lane, where the drones are lanes apart, and
settles to the sweep altitude along it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

from mission.mission_items import NAV_TAKEOFF, NAV_WAYPOINT, MissionItem

Vec = tuple[float, float]


@dataclass(frozen=True, kw_only=True)
class LaunchSlot:
    """One drone's place in the launch: after whom it climbs, and to which altitude."""

    after: int | None  # the drone (0-based) that must have climbed first; None: at once
    climb_out_alt_m: float  # altitude of the take-off and of the transit to the first lane


def launch_slots(homes_m: Sequence[Vec], *, alt_m: float, d_safe_m: float,
                 vertical_separation_m: float) -> list[LaunchSlot]:
    """A slot per drone (homes in the local metric frame, in drone order)."""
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
    slots: list[LaunchSlot | None] = [None] * n
    for group in members.values():
        for rank, i in enumerate(group):
            layer = len(group) - 1 - rank
            slots[i] = LaunchSlot(after=group[rank - 1] if rank else None,
                                  climb_out_alt_m=alt_m + layer * vertical_separation_m)
    return [s for s in slots if s is not None]


def with_climb_out(items: Sequence[MissionItem], climb_out_alt_m: float) -> list[MissionItem]:
    """The mission with its take-off and its first waypoint (in a convex area the start of the
    first lane) at the climb-out altitude; the sweep altitude is reached along the next leg."""
    out = list(items)
    for kind in (NAV_TAKEOFF, NAV_WAYPOINT):
        i = next((i for i, it in enumerate(out) if it.command == kind), None)
        if i is not None:
            out[i] = replace(out[i], alt_m=climb_out_alt_m)
    return out
