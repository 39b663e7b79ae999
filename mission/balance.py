"""Balanced sweeps (issue 10): a drone that has flown its path takes over the end of the path
of the drone with the most left, so the fleet's sweep ends nearly together.

The sweep ends when its slowest drone does. Drones fall behind for reasons the split by
proportions cannot see: a long transit from a shared launch point, the search arcs of the
clusters in their strip, unequal proportions. When drone h has flown its path, every other
drone e still sweeping offers the rest of its sweep path beyond a cut, anywhere ahead of it
(every :data:`CUT_STEP_M`, mid-lane too): e's path now ends at the cut, and h flies from the
cut to e's old end, in e's direction. The waypoints are e's, so what the path covers within
R_d is unchanged; only who flies which part changes. Flown in e's direction, h reaches the cut
long before e does (at balance e's time to the cut is h's way there plus the whole rest), so
the two never meet there; flown from the far end, they would close head on along one lane and
meet at the cut at the balanced time.

The handover chosen brings the fleet's finish (the latest of every drone's) the earliest, then
the later of the two finishes (e's to the cut, h's way there plus the rest); it is made only if
it brings e's finish at least :data:`MIN_GAIN_S` earlier.

Times: path length at the cruise speed plus :data:`~mission.plan.DEFAULT_TURN_TIME_S` per
waypoint (a multicopter stops at each); searches not yet met cannot be foreseen.

Pure: no I/O. The simulator and the control center run the same function.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from mission.nofly import NoFly
from mission.plan import DEFAULT_TURN_TIME_S

Vec = tuple[float, float]

MIN_GAIN_S = 60.0
"""A handover must bring the donor's finish this much earlier (a minute of flight)."""
BALANCE_RECHECK_S = 60.0
"""A drone that found no path to take over looks again this much later (the others' searches
change what is left)."""
CUT_STEP_M = 50.0
"""Where the cut may fall along a donor's path."""


@dataclass(frozen=True, kw_only=True)
class SweepProgress:
    """Where one drone stands on its sweep path.

    ``path_m``: its waypoints (the sweep path; the route from the launch may precede it),
    ``next_index``: the waypoint it flies to now (where a search left the path, the one it
    resumes with), ``position_m``: where it is, ``first_lane_index``: the index in ``path_m``
    of the sweep's first waypoint (after the route from the launch).
    """

    drone: int
    path_m: tuple[Vec, ...]
    next_index: int
    position_m: Vec
    first_lane_index: int = 0


@dataclass(frozen=True, kw_only=True)
class Handover:
    """Drone ``donor`` flies ``donor_path_m`` now (its path up to the cut, the cut its last
    waypoint; the indices before it unchanged); drone ``helper`` flies ``helper_path_m``: the
    way there, then the rest of the donor's path, from whichever end is nearer."""

    donor: int
    helper: int
    donor_path_m: tuple[Vec, ...]
    helper_path_m: tuple[Vec, ...]
    lanes_from: int  # index in helper_path_m of the first handed waypoint
    donor_finish_s: float  # the donor's finish, as estimated, without and with the handover
    balanced_finish_s: float


def path_time_s(points: Sequence[Vec], speed_m_s: float,
                turn_time_s: float = DEFAULT_TURN_TIME_S) -> float:
    """Flight time along ``points``: length at ``speed_m_s`` and ``turn_time_s`` per waypoint
    after the first."""
    legs = sum(math.dist(a, b) for a, b in zip(points, points[1:], strict=False))
    return legs / speed_m_s + turn_time_s * max(len(points) - 1, 0)


def _remaining(p: SweepProgress) -> tuple[Vec, ...]:
    return (p.position_m, *p.path_m[p.next_index:])


def _cuts(points: Sequence[Vec], step_m: float) -> list[tuple[int, Vec]]:
    """Points every ``step_m`` along a polyline and at its waypoints, each with the index of
    the waypoint that ends its leg."""
    out: list[tuple[int, Vec]] = []
    for j in range(1, len(points)):
        a, b = points[j - 1], points[j]
        leg = math.dist(a, b)
        steps = max(int(leg // step_m), 1)
        for q in range(1, steps + 1):
            u = min(q * step_m / leg, 1.0) if leg > 0 else 1.0
            out.append((j, (a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1]))))
    return out


def plan_handover(helper: SweepProgress, others: Sequence[SweepProgress], *,
                  speed_m_s: float, no_fly: NoFly | None = None,
                  turn_time_s: float = DEFAULT_TURN_TIME_S, min_gain_s: float = MIN_GAIN_S,
                  cut_step_m: float = CUT_STEP_M) -> Handover | None:
    """The handover to ``helper`` (a drone whose path is flown) that ends the sweep earliest,
    or None when no drone's rest is worth it (see the module docstring).

    ``others``: the drones still sweeping. The cut may fall anywhere on a donor's path ahead
    of it (every ``cut_step_m``): mid-lane too, since a lane flown in two pieces by two drones
    covers what it covers flown by one.
    """
    nofly = NoFly(()) if no_fly is None else no_fly
    sweeping = [e for e in others
                if e.drone != helper.drone and e.next_index < len(e.path_m)]
    finishes = {e.drone: path_time_s(_remaining(e), speed_m_s, turn_time_s) for e in sweeping}
    best: Handover | None = None
    best_key = (math.inf, math.inf)
    h = helper.position_m
    for e in sweeping:
        finish = finishes[e.drone]
        rest = max((f for d, f in finishes.items() if d != e.drone), default=0.0)
        # Not on the way from the launch: the cut lies on the sweep (from its first leg on).
        ahead = (e.position_m, *e.path_m[e.next_index:])
        first = max(e.first_lane_index - e.next_index + 1, 1)
        for j, cut in _cuts(ahead, cut_step_m):
            if j < first:
                continue
            kept_pts = (*ahead[:j], cut)
            lanes = (cut, *ahead[j:])
            kept = path_time_s(kept_pts, speed_m_s, turn_time_s)
            # The way round the zones only for a cut that may win (a straight line is the
            # least it can cost).
            helper_s = path_time_s((h, *lanes), speed_m_s, turn_time_s)
            balanced = max(kept, helper_s)
            key = (max(balanced, rest), balanced)
            if finish - balanced < min_gain_s or key >= best_key:
                continue
            way = nofly.path(h, lanes[0])
            if way:
                helper_s = path_time_s((h, *way, *lanes), speed_m_s, turn_time_s)
                balanced = max(kept, helper_s)
                key = (max(balanced, rest), balanced)
                if finish - balanced < min_gain_s or key >= best_key:
                    continue
            best_key = key
            best = Handover(donor=e.drone, helper=helper.drone,
                            donor_path_m=(*e.path_m[:e.next_index + j - 1], cut),
                            helper_path_m=(*way, *lanes), lanes_from=len(way),
                            donor_finish_s=finish, balanced_finish_s=balanced)
    return best
