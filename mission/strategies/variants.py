"""Sweep and search past the paper: the seed's method (section 3.2) with two changes, each
available on its own and together, so a campaign can measure them beside the method as written.

- ``sweep-search-short`` -- a shorter return after a search arc. The paper flies the arc of
  Fig. 7 back from the left side point to the breakpoint E and resumes the lane there. But the
  front half circle of radius R_d about E covers (within R_d) every point ahead of E up to 2 R_d
  from E, so the lane's band (|lateral| <= R_d) is already covered from E to sqrt(3) R_d ahead.
  The drone therefore leaves the arc at the left side point and rejoins the lane
  :data:`REJOIN_AHEAD_R` R_d ahead of E (or at the lane's next waypoint, if nearer), instead of
  flying R_d back to E and then the same stretch of lane again. Sweep coverage stays 100 %.
  The shortcut is taken only when the drone met the cluster flying along its lane
  (heading within :data:`MAX_LANE_ANGLE_DEG` of it).
- ``sweep-search-early`` -- a drone whose strip is done does not hover at the strip's end until
  the whole fleet has finished (seed section 3.2 end): it flies at once to serve the best spot
  the fleet has detected that no other finished drone serves yet (a :class:`ServeBoard` shared
  by the fleet, held by the control center on the real system). The control center's final
  ranking and assignment, once every strip is done, is unchanged.
- ``sweep-search-plus`` -- both.

The timeline of the deployment *found* is the same for ``early`` as for the paper's method; what
changes is where the drones are, i.e. the users served in fact while the others still sweep.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from mission.config import ScenarioConfig
from mission.deployment import Spot, choose_deployment
from mission.plan import FleetPlan
from mission.search_arc import SearchArc
from mission.strategies.observation import Command, GoTo, Hold, Observation, Vec
from mission.strategies.sweep_search import MAX_LANE_ANGLE_DEG, SweepSearch

REJOIN_AHEAD_R = 1.6
"""Rejoin the lane this many R_d ahead of the breakpoint: inside the sqrt(3) ~ 1.73 R_d that the
front half circle covers, with ~57 m to spare for the corners the GUIDED arc cuts."""


class SweepSearchShortReturn(SweepSearch):
    """Sweep and search that rejoins the lane ahead of the breakpoint after each arc.

    At an encounter the paper's arc is built as usual, then cut at the left side point (its
    last leg back to E dropped) and the breakpoint moved to the rejoin point; the paper's own
    arc flying and return then do the rest.
    """

    def _encounter(self, obs: Observation, *args: Any, **kwargs: Any
                   ) -> tuple[Command, tuple[Spot, ...]]:
        command, reports = super()._encounter(obs, *args, **kwargs)
        if (self._state == "arc" and self._arc is not None and not self._arc.side
                and self._breakpoint is not None):
            rejoin = self._short_return_point()
            if rejoin is not None:
                self._arc = front_half(self._arc)
                self.set_arc_points(self._arc)
                self._breakpoint = (rejoin, self._breakpoint[1])
        return command, reports

    def _short_return_point(self) -> Vec | None:
        """Where to rejoin the lane after the front half circle, or None to fly back to E."""
        assert self._arc is not None and self._breakpoint is not None
        (bx, by), index = self._breakpoint
        if index >= len(self.path_m):
            return None
        wx, wy = self.path_m[index]
        dist = math.hypot(wx - bx, wy - by)
        if dist <= self.acceptance_m:
            return None
        lane_rad = math.atan2(wy - by, wx - bx)
        off = math.remainder(lane_rad - self._arc.heading_rad, 2.0 * math.pi)
        if abs(math.degrees(off)) > MAX_LANE_ANGLE_DEG:
            return None
        ahead = min(REJOIN_AHEAD_R * self.radius_m, dist)
        return (bx + (wx - bx) / dist * ahead, by + (wy - by) / dist * ahead)


def front_half(arc: SearchArc) -> SearchArc:
    """The search arc without its last leg: from E out to the right side point and along the
    front half circle to the left side point (length R_d + pi R_d)."""
    end_m = (1.0 + math.pi) * arc.radius_m
    keep = arc.sample_distance_m <= end_m + 1e-9
    samples = arc.samples_m[keep]
    dist = arc.sample_distance_m[keep]
    if dist[-1] < end_m - 1e-9:  # end exactly on the left side point
        samples = np.vstack([samples, arc.point_at(end_m)[None, :]])
        dist = np.append(dist, end_m)
    return replace(arc, length_m=end_m, waypoints_m=arc.waypoints_m[:-1], samples_m=samples,
                   sample_distance_m=dist)


class ServeBoard:
    """Which detected spot each drone that finished early is serving (one board per fleet)."""

    def __init__(self, *, drones: int, min_separation_m: float) -> None:
        self.drones = drones
        self.min_separation_m = min_separation_m
        self.claims: dict[int, Vec] = {}

    def claim(self, drone: int, spots: Sequence[Spot]) -> Vec | None:
        """The best of ``spots`` (ranked as the final deployment ranks them) that no other drone
        serves; None if every one is taken. Replaces the drone's earlier claim."""
        self.claims.pop(drone, None)
        taken = list(self.claims.values())
        for spot in choose_deployment(spots, self.drones, min_separation_m=self.min_separation_m):
            if all(math.dist(spot.position_m, p) >= self.min_separation_m for p in taken):
                self.claims[drone] = spot.position_m
                return spot.position_m
        return None


class _ServeEarly:
    """Mixin: in state ``done``, fly to the best unserved detected spot instead of hovering."""

    board: ServeBoard
    _serve_to: Vec | None
    _serve_seen: int
    _state: str

    def __init__(self, *, board: ServeBoard, **kwargs: object) -> None:
        super().__init__(**kwargs)
        self.board = board
        self._serve_to = None
        self._serve_seen = -1

    def decide(self, obs: Observation) -> tuple[Command, tuple[Spot, ...]]:
        if self._state == "done":
            return self._done(obs)
        return super().decide(obs)  # type: ignore[misc]

    def _done(self, obs: Observation) -> tuple[Command, tuple[Spot, ...]]:
        spots = obs.detected
        if len(spots) != self._serve_seen:  # a new detection: choose again
            self._serve_seen = len(spots)
            self._serve_to = self.board.claim(self.drone, spots)  # type: ignore[attr-defined]
        if self._serve_to is None:
            return Hold(), ()
        return GoTo(position_m=self._serve_to, speed_m_s=self.speed_m_s), ()  # type: ignore[attr-defined]


class SweepSearchEarly(_ServeEarly, SweepSearch):
    """Sweep and search whose drones serve as soon as their own strip is done."""


class SweepSearchPlus(_ServeEarly, SweepSearchShortReturn):
    """Both changes: short returns after each arc, and serving as soon as the strip is done."""


def _factory(cls: type[SweepSearch], *, early: bool) -> Callable[..., list[SweepSearch]]:
    def make(*, config: ScenarioConfig, plan: FleetPlan) -> list[SweepSearch]:
        s = config.search
        common: dict[str, object] = {
            "speed_m_s": config.fleet.speed_m_s, "avoidance": config.avoidance,
            "acceptance_m": config.fleet.acceptance_radius_m,
            "coverage_radius_m": plan.coverage_radius_m, "threshold_users": s.threshold_users,
            "sample_period_s": s.sample_period_s, "no_fly": plan.area.nofly,
            "arc": s.arc, "outline_m": plan.area.outline_m,
        }
        if early:
            common["board"] = ServeBoard(drones=len(plan.drones),
                                         min_separation_m=plan.coverage_radius_m)
        return [cls(drone=d.drone, path_m=d.path_m, **common)  # type: ignore[arg-type]
                for d in plan.drones]
    return make


SWEEP_VARIANTS: dict[str, Callable[..., list[SweepSearch]]] = {
    "sweep-search-short": _factory(SweepSearchShortReturn, early=False),
    "sweep-search-early": _factory(SweepSearchEarly, early=True),
    "sweep-search-plus": _factory(SweepSearchPlus, early=True),
}
"""Algorithm name -> ``make(config=, plan=)`` giving one strategy per drone."""
