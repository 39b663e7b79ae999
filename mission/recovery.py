"""Recovery: the fleet flies home in altitude layers and lands one drone at a time per site.

The launch procedure (:mod:`mission.launch`) run backwards. Drones whose homes lie within d_safe
of each other (one launch site) fly home each in its own layer, the one nearest home lowest
(it arrives first), and wait over their homes; there they land lowest first, each once the one
before it has come down a vertical separation from its layer (same descent rate: the gap never
shrinks below it, and none descends through a layer another one waits in). Transits between
sites: a site whose drones' way home passes over another site's homes waits above all of that
site's layers.

Frame: local metres; altitudes above home.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass

from mission.launch import launch_sites
from mission.separation import layer_alt_m

Vec = tuple[float, float]


@dataclass(frozen=True, kw_only=True)
class ReturnSlot:
    """One drone's way home: the altitude it flies and waits at, and after whom it lands."""

    return_alt_m: float
    land_after: int | None  # the drone (0-based) that lands before it; None: first at its site


def recovery_slots(positions_m: Sequence[Vec], homes_m: Sequence[Vec], *, alt_m: float,
                   d_safe_m: float, clearance_m: float,
                   vertical_separation_m: float) -> list[ReturnSlot]:
    """A slot per drone: ``positions_m`` where each is now, ``homes_m`` where it lands."""
    n = len(homes_m)
    sites = launch_sites(homes_m, d_safe_m=d_safe_m)
    rank = [0] * n  # place in its site's landing order
    land_after: list[int | None] = [None] * n
    for site in sites:
        order = sorted(site, key=lambda i: (math.dist(positions_m[i], homes_m[i]), i))
        for r, i in enumerate(order):
            rank[i] = r
            land_after[i] = order[r - 1] if r else None
    # A site whose drones fly home over another site's homes waits above all of that site's
    # layers (a cycle of such passes is broken in site order; PCA guards the rest).
    from shapely.geometry import LineString, Point

    homes = [Point(h) for h in homes_m]
    over = [{k for k, other in enumerate(sites) if k != s and any(
        LineString([positions_m[i], homes_m[i]]).distance(homes[j]) < clearance_m
        for i in site if math.dist(positions_m[i], homes_m[i]) > 1e-6 for j in other)}
        for s, site in enumerate(sites)]
    base = [0] * len(sites)
    for _ in range(len(sites)):
        new = [max((base[k] + len(sites[k]) for k in over[s] if s not in over[k] or k < s),
                   default=0) for s in range(len(sites))]
        if new == base:
            break
        base = new
    site_of = {i: s for s, site in enumerate(sites) for i in site}
    return [ReturnSlot(return_alt_m=layer_alt_m(alt_m, base[site_of[i]] + rank[i],
                                               vertical_separation_m),
                       land_after=land_after[i]) for i in range(n)]


def landing_turns(phases: Mapping[int, str], alts_m: Mapping[int, float | None],
                  slots: Mapping[int, ReturnSlot], landed: Collection[int], *,
                  vertical_separation_m: float) -> list[int]:
    """The drones whose turn to land has come: waiting over home (phase ``over home``), and
    the one landing before each down (in ``landed``, or not in ``slots``: lost on the way) or
    a vertical separation below the altitude it waited at (an unknown altitude counts as not
    yet). Every argument is keyed by drone."""
    out = []
    for i, slot in slots.items():
        if phases.get(i) != "over home":
            continue
        j = slot.land_after
        if j is None or j in landed or j not in slots:
            out.append(i)
            continue
        alt = alts_m.get(j)
        if phases.get(j) == "landing" and alt is not None and (
                alt <= slots[j].return_alt_m - vertical_separation_m):
            out.append(i)
    return out
