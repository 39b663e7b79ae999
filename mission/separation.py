"""Separation between drones: lost now, or predicted to be lost soon.

Two drones are separated when they are at least d_safe apart horizontally or at least the
vertical separation apart in altitude (an unknown altitude counts as the same). Near its home a
drone is not judged (a fleet set down metres apart starts closer than d_safe; the launch
procedure, :mod:`mission.launch`, stacks its climbs). A predicted loss is a closest approach
(:func:`mission.avoidance.closest_approach`, constant velocities) within the horizon that
passes closer than d_safe.

Frame: local metres, x east and y north; altitudes in metres above home.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from mission.avoidance import Track, closest_approach

ALTITUDE_HOLD_M = 1.0
"""How far a real autopilot's altitude wanders from its target: altitude layers are planned this
much more than the vertical separation apart, so two drones in adjacent layers are judged
apart. Layers exactly 15 m apart were measured 14.99 m apart on ArduCopter SITL (two drones
homebound over a shared launch point)."""


def layer_alt_m(alt_m: float, layer: int, vertical_separation_m: float) -> float:
    """The altitude above home of altitude layer ``layer`` (0: ``alt_m``)."""
    return alt_m + layer * (vertical_separation_m + ALTITUDE_HOLD_M)


Vec = tuple[float, float]


@dataclass(frozen=True, kw_only=True)
class DroneState:
    """One drone as the separation check sees it."""

    drone: int
    position_m: Vec
    velocity_m_s: Vec
    alt_m: float | None
    near_home: bool  # within the launch zone of its home: not judged
    phase: str = ""


@dataclass(frozen=True, kw_only=True)
class PairSeparation:
    """Two drones' separation now and at their predicted closest approach."""

    drones: tuple[int, int]
    phases: tuple[str, str]
    horizontal_m: float
    vertical_m: float | None
    tau_s: float  # time to the closest approach (inf: none ahead)
    pass_m: float  # horizontal distance at it
    lost: bool
    predicted: bool  # not lost now, but will be within the horizon


def pair_separations(states: Sequence[DroneState], *, d_safe_m: float,
                     vertical_separation_m: float, horizon_s: float) -> list[PairSeparation]:
    """Every pair of drones away from home that is not vertically separated."""
    out = []
    for i, a in enumerate(states):
        for b in states[i + 1:]:
            if a.near_home or b.near_home:
                continue
            vertical = (None if a.alt_m is None or b.alt_m is None
                        else abs(a.alt_m - b.alt_m))
            if vertical is not None and vertical >= vertical_separation_m:
                continue
            horizontal = math.dist(a.position_m, b.position_m)
            app = closest_approach(Track(position_m=a.position_m, velocity_m_s=a.velocity_m_s),
                                   Track(position_m=b.position_m, velocity_m_s=b.velocity_m_s))
            ahead = 0.0 < app.tau_s <= horizon_s
            lost = horizontal < d_safe_m
            out.append(PairSeparation(
                drones=(a.drone, b.drone), phases=(a.phase, b.phase), horizontal_m=horizontal,
                vertical_m=vertical, tau_s=app.tau_s if ahead else math.inf,
                pass_m=app.pass_distance_m if ahead else horizontal, lost=lost,
                predicted=not lost and ahead and app.pass_distance_m < d_safe_m))
    return out


@dataclass(frozen=True, kw_only=True)
class SeparationOrder:
    """A hold with a climb: ``drone`` climbs to ``alt_m`` above home (a vertical separation
    above ``other``) until the two are clear of each other; ``position_m`` is where it was
    told, where it stops if it cannot fly on at that altitude."""

    drone: int
    other: int
    position_m: Vec
    alt_m: float


ACT_WITHIN_S = 10.0
"""A loss predicted this soon gets a hold: time to climb a vertical separation (15 m at the
autopilots' 2.5-3 m/s) with a step's lag to spare. Predicted further ahead, constant-velocity
predictions over a lane end's turn are mostly wrong, and PCA acts within its own horizon."""

STATIONARY_PHASES = frozenset({"deployed", "done", "given up"})
"""Phases in which the other drone of a pair is the one to move: hovering on its spot or at
its path's end, or given up and flown by its autopilot's failsafe (an RTL nobody commands)."""


def separation_orders(states: Sequence[DroneState], orders: Mapping[int, SeparationOrder], *,
                      d_safe_m: float, clearance_m: float, vertical_separation_m: float,
                      act_within_s: float, alt_m: float) -> dict[int, SeparationOrder]:
    """The holds in force after this look at the fleet (issue 13's monitor acting).

    A pair that has lost separation, or is predicted to within ``act_within_s`` (time enough
    to climb a vertical separation), and where neither drone is already holding clear of the
    other, gets one: the drone that moves (not one hovering on its spot), the higher-numbered
    of two that do, climbs a vertical separation above the other (its height unknown: above
    ``alt_m``, the mission's), flying on, or stopped where it is if it flies a mission in AUTO
    (:meth:`mission.strategies.base.StrategyBase.hold`). PCA acts first and mostly alone (it acts
    from d_safe plus half the margin, a predicted loss is below d_safe); this is for what
    it cannot predict, such as a turn at a lane's end onto a drone beside it. A hold ends once
    the two are ``clearance_m`` apart and not closing.
    """
    by_drone = {s.drone: s for s in states}
    out: dict[int, SeparationOrder] = {}
    for k, order in orders.items():
        me, other = by_drone.get(k), by_drone.get(order.other)
        if me is None or other is None:
            continue  # landed, lost or no longer judged: nothing to keep clear of
        app = closest_approach(Track(position_m=me.position_m, velocity_m_s=me.velocity_m_s),
                               Track(position_m=other.position_m,
                                     velocity_m_s=other.velocity_m_s))
        apart = math.dist(me.position_m, other.position_m) >= clearance_m
        if apart and (app.tau_s <= 0.0 or app.pass_distance_m >= clearance_m):
            continue
        out[k] = order
    for p in pair_separations(states, d_safe_m=d_safe_m,
                              vertical_separation_m=vertical_separation_m,
                              horizon_s=act_within_s):
        if not (p.lost or p.predicted):
            continue
        a, b = p.drones
        if out.get(a) is not None and out[a].other == b or (
                out.get(b) is not None and out[b].other == a):
            continue
        movers = [d for d in (b, a) if by_drone[d].phase not in STATIONARY_PHASES
                  and d not in out] or [d for d in (b, a) if d not in out]
        if not movers:
            continue
        k = movers[0]
        other = by_drone[a if k == b else b]
        base = alt_m if other.alt_m is None else other.alt_m
        out[k] = SeparationOrder(drone=k, other=other.drone, position_m=by_drone[k].position_m,
                                 alt_m=layer_alt_m(max(base, alt_m), 1, vertical_separation_m))
    return out


def changed_orders(old: Mapping[int, SeparationOrder], new: Mapping[int, SeparationOrder]
                   ) -> tuple[list[int], list[SeparationOrder]]:
    """What to tell the drones going from ``old`` holds to ``new``: the drones released and
    the orders given or changed, in drone order."""
    released = sorted(old.keys() - new.keys())
    given = [order for k, order in sorted(new.items()) if old.get(k) != order]
    return released, given
