"""Random search, the first baseline of seed section 4.

Each drone flies straight at cruise speed from a random initial heading and changes direction
only when its coverage disk hits the area border (specular bounce off that edge) or another
drone's coverage disk (bounce off the line between them). It reports its best-known spots: the
peak of each excursion into more users (reported when the count falls more than eps_th below
it) and, every :data:`REPORT_PERIOD_S`, its current best if that improved.

Commands are GUIDED targets :data:`LEAD_M` ahead along the heading.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence

from mission.config import AvoidanceConfig
from mission.deployment import Spot
from mission.strategies.base import StrategyBase
from mission.strategies.observation import Command, GoTo, Observation, Vec

LEAD_M = 100.0
"""Heading-following targets lie this far ahead of the drone."""
REPORT_PERIOD_S = 10.0


class PeakReporter:
    """Turns a stream of (users, position) samples into the spots worth reporting.

    Peak detection with hysteresis eps_th: a peak is reported once the count has fallen more
    than eps_th below it, and the next peak counts only after the count rose more than eps_th
    above the valley in between. Every :data:`REPORT_PERIOD_S` a new personal best is reported
    too, so a drone sitting on a peak makes it known.
    """

    def __init__(self, *, drone: int, threshold_users: float) -> None:
        self.drone = drone
        self.threshold_users = threshold_users
        self.best: tuple[int, Vec, float] | None = None  # the peak being climbed
        self.overall: tuple[int, Vec, float] | None = None  # best ever (own best-known)
        self._climbing = True
        self._valley = 0
        self._personal_best = -1  # most users this drone ever reported
        self._next_report_s = REPORT_PERIOD_S

    def snapshot(self) -> tuple[object, ...]:
        return (self.best, self.overall, self._climbing, self._valley, self._personal_best,
                self._next_report_s)

    def restore(self, snap: tuple[object, ...]) -> None:
        (self.best, self.overall, self._climbing, self._valley, self._personal_best,
         self._next_report_s) = snap  # type: ignore[assignment]

    def _spot(self, best: tuple[int, Vec, float], t_s: float) -> Spot:
        self._personal_best = max(self._personal_best, best[0])
        return Spot(position_m=best[1], users=best[0], drone=self.drone, t_s=t_s)

    def sample(self, users: int | None, position_m: Vec, t_s: float) -> tuple[Spot, ...]:
        if users is None:
            return ()
        if self.overall is None or users > self.overall[0]:
            self.overall = (users, position_m, t_s)
        out: tuple[Spot, ...] = ()
        if self._climbing:
            if self.best is None or users > self.best[0]:
                self.best = (users, position_m, t_s)
            elif users < self.best[0] - self.threshold_users:  # left the peak
                out = (self._spot(self.best, t_s),)
                self._climbing = False
                self._valley = users
        else:
            if users < self._valley:
                self._valley = users
            elif users > self._valley + self.threshold_users:
                self._climbing = True
                self.best = (users, position_m, t_s)
        if not out and t_s >= self._next_report_s:
            self._next_report_s = t_s + REPORT_PERIOD_S
            if self.overall[0] > self._personal_best:
                out = (self._spot(self.overall, t_s),)
        return out


def _edges(vertices_m: Sequence[Vec]) -> list[tuple[Vec, Vec]]:
    """(point on edge, outward unit normal) of each edge of a counter-clockwise convex polygon."""
    pts = list(vertices_m)
    if len(pts) > 1 and pts[0] == pts[-1]:
        pts = pts[:-1]
    area2 = sum(a[0] * b[1] - b[0] * a[1] for a, b in zip(pts, pts[1:] + pts[:1], strict=True))
    if area2 < 0:
        pts.reverse()
    out = []
    for a, b in zip(pts, pts[1:] + pts[:1], strict=True):
        ex, ey = b[0] - a[0], b[1] - a[1]
        norm = math.hypot(ex, ey)
        if norm > 0:
            out.append((a, (ey / norm, -ex / norm)))
    return out


class HeadingWalker(StrategyBase):
    """A drone that follows a heading and bounces off the border and other drones' disks."""

    def __init__(self, *, drone: int, area_vertices_m: Sequence[Vec], coverage_radius_m: float,
                 threshold_users: float, speed_m_s: float, avoidance: AvoidanceConfig,
                 seed: int, acceptance_m: float = 5.0) -> None:
        super().__init__(drone=drone, speed_m_s=speed_m_s, avoidance=avoidance,
                         acceptance_m=acceptance_m)
        self.radius_m = coverage_radius_m
        self.edges = _edges(area_vertices_m)
        self.rng = random.Random(seed * 1_000_003 + drone)
        a = self.rng.uniform(0.0, 2.0 * math.pi)
        self.heading: Vec = (math.cos(a), math.sin(a))
        self.reporter = PeakReporter(drone=drone, threshold_users=threshold_users)
        self.last_users: int | None = None  # the latest USERS sample
        self.bounces = 0

    @property
    def neighbour_range_m(self) -> float:
        """Other drones this close matter (their coverage disks can touch this one's)."""
        return 2.0 * self.radius_m

    @property
    def search_phase(self) -> str:
        return "search"

    def _hits_border(self, position_m: Vec, d: Vec) -> bool:
        px, py = position_m
        for (ax, ay), (nx, ny) in self.edges:
            if (ax - px) * nx + (ay - py) * ny < self.radius_m and d[0] * nx + d[1] * ny > 0.0:
                return True
        return False

    def steers_at(self, t_s: float) -> bool:
        """Whether :meth:`steer` may change the heading at ``t_s`` (never, for random search)."""
        return False

    def quiet(self, t_s: Sequence[float], positions_m: Sequence[Vec], users: Sequence[int],
              velocity_m_s: Vec, path_index: int, detected: tuple[Spot, ...] = ()) -> int:
        """Samples up to the next bounce, steering time or report."""
        if not self._can_be_quiet():
            return 0
        consumed = 0
        for t, pos, n in zip(t_s, positions_m, users, strict=False):
            if self._hits_border(pos, self.heading) or self.steers_at(t):
                break
            snap = self.reporter.snapshot()
            if self.reporter.sample(n, pos, t):
                self.reporter.restore(snap)
                break
            self.last_users = n
            consumed += 1
        return consumed

    def _bounce(self, obs: Observation, d: Vec) -> Vec:
        px, py = obs.position_m
        dx, dy = d
        for (ax, ay), (nx, ny) in self.edges:
            inside_m = (ax - px) * nx + (ay - py) * ny  # distance to the edge's line
            if inside_m < self.radius_m and dx * nx + dy * ny > 0.0:
                dot = dx * nx + dy * ny
                dx, dy = dx - 2.0 * dot * nx, dy - 2.0 * dot * ny
                self.bounces += 1
        for other in obs.neighbours:
            ox = other.position_m[0] - px
            oy = other.position_m[1] - py
            dist = math.hypot(ox, oy)
            if 0.0 < dist < 2.0 * self.radius_m and dx * ox + dy * oy > 0.0:
                nx, ny = ox / dist, oy / dist
                dot = dx * nx + dy * ny
                dx, dy = dx - 2.0 * dot * nx, dy - 2.0 * dot * ny
                self.bounces += 1
        norm = math.hypot(dx, dy)
        return (dx / norm, dy / norm) if norm > 0 else d

    def steer(self, obs: Observation) -> Vec:
        """The wanted heading before bouncing (random search: keep it)."""
        return self.heading

    def decide(self, obs: Observation) -> tuple[Command, tuple[Spot, ...]]:
        if not self.avoiding:
            self.detoured = False  # a heading walker has no track to rejoin
        reports = self.reporter.sample(obs.users, obs.position_m, obs.t_s)
        if obs.users is not None:
            self.last_users = obs.users
        self.heading = self._bounce(obs, self.steer(obs))
        hx, hy = self.heading
        target = (obs.position_m[0] + hx * LEAD_M, obs.position_m[1] + hy * LEAD_M)
        return GoTo(position_m=target, speed_m_s=self.speed_m_s), reports


class RandomSearch(HeadingWalker):
    """Random initial heading, straight flight, bounces (seed section 4)."""
