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
from collections.abc import Sequence
from dataclasses import dataclass

from mission.avoidance import Track, closest_approach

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
