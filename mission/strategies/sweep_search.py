"""Sweep and search (seed section 3.2): sweep the own sub-area, search each new cluster met.

States:

- ``sweep``: fly the uploaded zigzag in AUTO (:class:`FollowMission`). Every USERS sample is
  compared with the one taken T_s before; an increase above eps_th is an encounter (eq. 11).
  An encounter whose cluster is already detected is ignored (see :func:`explained_by`), and
  so is one on the way to the first waypoint (the transit from the launch point).
- ``arc``: remember the breakpoint (position and path index), then fly the search path of Fig. 7
  (:func:`mission.search_arc.search_arc`: out to the right side of the coverage disk, along its
  front half boundary, back from the left side to the breakpoint) as GUIDED targets a little
  ahead along the path, recording n_d at every sample. At the end the best spot (the middle of
  the samples within eps_th of the maximum, :func:`plateau_middle`) is reported (the control
  center labels the cluster detected and broadcasts it).
  With ``arc="side"``, where one side of the lane is already known
  (:func:`mission.search_arc.open_side`), the drone flies the side search instead
  (:func:`mission.search_arc.side_search_arc`: on along the lane R_d, the quarter circle on the
  other side), and its breakpoint is on the lane R_d - :data:`LOOKAHEAD_M` ahead. Its report
  waits for the lane: back on it, the drone sweeps on while the count still rises (up to
  :data:`CLIMB_R` R_d, or the lane's end), then reports the better of the arc's spot and the
  lane's peak, so a cluster ahead on the known side is reported once, whole, instead of
  searched again from the breakpoint.
  A search is not cut short when another drone reports a nearby spot meanwhile: that spot may
  be another cluster (tried: it lost clusters on Table 2 seeds); two reports of one cluster are
  merged by the deployment's minimum separation.
  An encounter whose cluster may be the one another drone is searching right now
  (:func:`may_share_cluster`) is deferred: the drone sweeps on, and once that search is
  reported, the encounter is skipped if the report explains it, else searched from where it
  was met (flown back to). Two drones searching one cluster on their shared border at once fly
  arcs around one centre, in each other's way (real ArduCopter and PX4, 4 drones: 28 and 22 m
  against d_safe 30 m).
- ``return``: GUIDED back to the breakpoint, then ``sweep`` again with
  :class:`FollowMission` from the breakpoint's path index (speed v_0 is the mission's own).
- ``done``: the last waypoint is reached; the best sample of the whole sweep is offered once
  as a deployment candidate if it lies away from every detected cluster (for drones that no
  cluster needs), then hover.

Resume (a restarted control center, or an agent taken over from a companion computer): the
strategy's state died with its process while the drone flew on unattended, in AUTO along its
mission or in GUIDED to its last target. What the drone did meanwhile is read from the vehicle
(its MISSION_CURRENT is the observation's ``path_index``, its position the observation's); the
saved state only says what the drone was doing and what it had sensed:

- sweeping (:meth:`SweepSearch.resume_sweep`): the sweep goes on from where the vehicle is, on
  the lane its MISSION_CURRENT names. Only the stretch flown unattended, from the last point
  sensed (saved) to where the vehicle is now, is flown again, so a cluster met unseen there is
  not lost: back along the path to that point, then the mission from its waypoint. Never
  further back than that point (never to a lane's first waypoint from an older index), never
  back at all when the vehicle has not passed it;
- in a search arc (:meth:`SweepSearch.resume_search`): the search is flown again, from the
  encounter that started it (whose report was never made), then back to its breakpoint;
- returning from an arc (:meth:`SweepSearch.resume_via`): back to the breakpoint, then sweep;
- deploying (:meth:`~mission.strategies.base.StrategyBase.deploy`): on to its spot.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from shapely.geometry.base import BaseGeometry

from mission.config import ARCS, AvoidanceConfig
from mission.deployment import Spot
from mission.nofly import NoFly
from mission.search_arc import SearchArc, open_side, search_arc, side_search_arc
from mission.strategies.base import StrategyBase
from mission.strategies.observation import (
    Command,
    FollowMission,
    GoTo,
    Hold,
    Observation,
    SearchInFlight,
    Vec,
)

LOOKAHEAD_M = 30.0
"""GUIDED targets on the arc lie this far ahead of the drone's progress along the path."""
MAX_LANE_ANGLE_DEG = 10.0
"""A search that starts or ends on the lane ahead (the side search, the short return) is
flown only when the drone met the cluster flying along its lane, this close to its heading."""
CLIMB_R = 0.6
"""After a side search the lane's count is followed this many R_d past the breakpoint at most:
the cluster met at E has its centre within R_d + R_c <= 1.5 R_d of E (eq. 7, 11), so its peak
on the lane lies within 0.5 R_d + LOOKAHEAD_M of the breakpoint; beyond, a rise is another
cluster's, which a longer climb would merge into this one's report."""
RETURN_ACCEPTANCE_M = 1.0
RETURN_SPEED_M_S = 0.5
"""The sweep resumes only this close to the breakpoint and this slow (stopped on it), so the
lane is flown where it was left: lanes 2 R_d apart leave no slack for an offset."""


def path_progress_m(path_m: Sequence[Vec], index: int, position_m: Vec) -> float:
    """Length of ``path_m`` flown at ``position_m`` while flying to waypoint ``index``: the
    legs before that waypoint's leg and the position's projection on it (clamped to it).
    0 on the way to the first waypoint, the whole length past the last."""
    if index <= 0 or len(path_m) < 2:
        return 0.0
    legs = [math.dist(a, b) for a, b in zip(path_m, path_m[1:], strict=False)]
    if index >= len(path_m):
        return sum(legs)
    (ax, ay), (bx, by) = path_m[index - 1], path_m[index]
    leg = legs[index - 1]
    along = 0.0
    if leg > 0:
        along = ((position_m[0] - ax) * (bx - ax) + (position_m[1] - ay) * (by - ay)) / leg
    return sum(legs[:index - 1]) + min(max(along, 0.0), leg)


PARK_CLEARANCE_D_SAFE = 2.0
"""A drone done with a path a handover cut or gave it waits this many (d_safe + margin) back
along its own path from the end, where another drone's path starts: the helper's at a cut, an
earlier helper's at the end of a path handed on again. Hovering there, it kept that drone from
its first waypoint, or from a breakpoint beside the cut after a search, for good (sweeps that
never ended on 2 of 300 generated fields, 5.8 m apart, with fleet.split = "lanes")."""


def park_point(path_m: Sequence[Vec], back_m: float) -> Vec:
    """The point ``back_m`` before the end of ``path_m``, along it (its start if shorter)."""
    left = back_m
    for (ax, ay), (bx, by) in zip(path_m[::-1][1:], path_m[::-1], strict=False):
        leg = math.hypot(bx - ax, by - ay)
        if leg >= left and leg > 0.0:
            t = left / leg
            return (bx + t * (ax - bx), by + t * (ay - by))
        left -= leg
    return path_m[0]


CENTRE_FACTOR = 1.3
CLUSTER_TOLERANCE_M = 100.0
"""Allowed error of a cluster-centre estimate (:class:`ClusterSpot`) in the skip test."""


@dataclass(frozen=True, kw_only=True)
class ClusterSpot(Spot):
    """A searched spot with the estimated centre of its cluster.

    At the encounter the cluster has just entered the front of the coverage circle, so its
    centre lies about R_d + R_c from the encounter point E, a little less since eq. 11 fires
    once more than eps_th users came in, in the direction where the arc found the most users.
    With R_c <= R_d / 2 (eq. 7) the estimate is E + :data:`CENTRE_FACTOR` R_d u(best - E)
    (Table 2 seeds: within ~100 m). The skip test then needs only R_d / 2 around it, instead of
    R_d around the spot.
    """

    cluster_m: Vec


def estimate_cluster_m(encounter_m: Vec, best_m: Vec, radius_m: float) -> Vec:
    """The cluster centre estimate of :class:`ClusterSpot`."""
    dx, dy = best_m[0] - encounter_m[0], best_m[1] - encounter_m[1]
    d = math.hypot(dx, dy)
    if d < 1e-9:
        return best_m
    k = CENTRE_FACTOR * radius_m / d
    return (encounter_m[0] + k * dx, encounter_m[1] + k * dy)


def plateau_middle(samples: Sequence[tuple[int, Vec]], tolerance_users: float) -> tuple[int, Vec]:
    """The best spot of an arc: the middle of the run of samples around the maximum n_d.

    Samples within ``tolerance_users`` (eps_th) of the most users, contiguous with the first
    maximum, all cover the cluster; the middle one covers it with the most margin on both sides
    (seed section 3.2 keeps "the best n_d"; on the flat top of a cluster the first maximum sits
    on its edge, where DESIGN.md erratum 6 leaves no slack).
    """
    counts = [n for n, _ in samples]
    top = max(counts)
    i = counts.index(top)
    lo = i
    while lo > 0 and counts[lo - 1] >= top - tolerance_users:
        lo -= 1
    hi = i
    while hi + 1 < len(counts) and counts[hi + 1] >= top - tolerance_users:
        hi += 1
    return samples[(lo + hi) // 2]


def _to_front_half_circle(point: Vec, encounter_m: Vec, heading_rad: float,
                          radius_m: float) -> float:
    """Distance from ``point`` to the front half of the coverage circle (Fig. 6)."""
    vx = point[0] - encounter_m[0]
    vy = point[1] - encounter_m[1]
    hx, hy = math.cos(heading_rad), math.sin(heading_rad)
    if vx * hx + vy * hy >= 0.0:
        return abs(math.hypot(vx, vy) - radius_m)
    rx, ry = hy * radius_m, -hx * radius_m
    return min(math.hypot(vx - rx, vy - ry), math.hypot(vx + rx, vy + ry))


def cluster_explains(cluster_m: Vec, encounter_m: Vec, heading_rad: float,
                     radius_m: float) -> bool:
    """Could a cluster centred near ``cluster_m`` be entering the coverage circle here?

    Its users lie within R_d / 2 of its centre (eq. 7), known to :data:`CLUSTER_TOLERANCE_M`.
    """
    return _to_front_half_circle(cluster_m, encounter_m, heading_rad, radius_m) <= (
        0.5 * radius_m + CLUSTER_TOLERANCE_M)


def _front_half_circle(encounter_m: Vec, heading_rad: float, radius_m: float,
                       points: int = 33) -> list[Vec]:
    return [(encounter_m[0] + radius_m * math.cos(heading_rad + a),
             encounter_m[1] + radius_m * math.sin(heading_rad + a))
            for a in (-0.5 * math.pi + math.pi * k / (points - 1) for k in range(points))]


def may_share_cluster(search: SearchInFlight, encounter_m: Vec, heading_rad: float,
                      radius_m: float) -> bool:
    """Could the cluster met at ``encounter_m`` be the one ``search`` is looking for?

    At an encounter the cluster's users come in across the front half of the coverage circle
    (Fig. 6), so its centre lies within R_c <= R_d / 2 (eq. 7) of that half circle. One
    cluster can explain both encounters iff the two half circles come within R_d of each
    other (sampled every 1/32 of the half circle, up to ~5 % of R_d short).
    """
    mine = _front_half_circle(encounter_m, heading_rad, radius_m)
    theirs = _front_half_circle(search.encounter_m, search.heading_rad, radius_m)
    reach2 = radius_m * radius_m
    return any((ax - bx) ** 2 + (ay - by) ** 2 <= reach2 for ax, ay in mine for bx, by in theirs)


def explained_by(spot: Vec, encounter_m: Vec, heading_rad: float, radius_m: float) -> bool:
    """Could the cluster of a detected ``spot`` be what the drone is entering at an encounter?

    The spot covers its whole cluster, so the cluster lies within R_d of the spot (eq. 7). At an
    encounter the users come in across the front half of the coverage circle (radius R_d around
    the drone, Fig. 6). The detected cluster explains the increase iff the disk of radius R_d
    around the spot reaches that half circle: ahead of the drone, the spot within 2 R_d; behind,
    within R_d of an end of the half circle. A cluster seen from an adjacent strip (or again from
    the next lane) is thus never searched twice, while clusters elsewhere still are.
    """
    vx = spot[0] - encounter_m[0]
    vy = spot[1] - encounter_m[1]
    hx, hy = math.cos(heading_rad), math.sin(heading_rad)
    if vx * hx + vy * hy >= 0.0:
        return math.hypot(vx, vy) <= 2.0 * radius_m
    # Behind: distance to the two ends of the front half circle, at +-90 deg.
    rx, ry = hy * radius_m, -hx * radius_m
    return min(math.hypot(vx - rx, vy - ry), math.hypot(vx + rx, vy + ry)) <= radius_m


class SweepSearch(StrategyBase):
    """The proposed algorithm; one instance per drone, fed one observation per sample."""

    def __init__(
        self,
        *,
        drone: int,
        path_m: Sequence[Vec],
        coverage_radius_m: float,
        threshold_users: float,
        sample_period_s: float,
        speed_m_s: float,
        avoidance: AvoidanceConfig,
        arc_step_m: float | None = None,
        acceptance_m: float = 5.0,
        no_fly: NoFly | None = None,
        arc: str = "half",
        outline_m: BaseGeometry | None = None,
    ) -> None:
        """``arc``: the search at an encounter (:data:`mission.config.ARCS`); ``outline_m``:
        the operating area's outline, beyond which a side search has nobody to look for."""
        super().__init__(drone=drone, speed_m_s=speed_m_s, avoidance=avoidance,
                         acceptance_m=acceptance_m, no_fly=no_fly)
        if arc not in ARCS:
            raise ValueError(f"arc must be one of {ARCS}, got {arc!r}")
        self.arc_shape = arc
        self.outline_m = outline_m
        self.path_m = tuple((float(x), float(y)) for x, y in path_m)
        self._flown_before: tuple[tuple[Vec, ...], ...] = ()  # paths swept before this one
        self.radius_m = coverage_radius_m
        self.threshold_users = threshold_users
        self.sample_period_s = sample_period_s
        self.arc_step_m = speed_m_s * sample_period_s if arc_step_m is None else arc_step_m
        self._state = "sweep"
        self._prev_users: int | None = None
        self._prev_t_s = -math.inf
        self._own: list[ClusterSpot] = []  # spots this drone found, known before the broadcast
        self._breakpoint: tuple[Vec, int] | None = None
        self._arc: SearchArc | None = None
        self._arc_points: list[Vec] = []
        self._arc_length_m = 0.0  # of the arc as flown (round the no-fly zones)
        self._arc_progress_m = 0.0
        self._best: tuple[int, Vec, float] | None = None  # users, position, t on the arc
        self._sweep_best: tuple[int, Vec, float] | None = None
        self._arc_samples: list[tuple[int, Vec]] = []
        # A side search's report, held while the lane's count still rises past its breakpoint:
        # (users, position) of the arc's spot, then of the lane's peak (None before the lane).
        self._pending: tuple[int, Vec] | None = None
        self._climb: tuple[int, Vec] | None = None
        self._candidates: tuple[Spot, ...] = ()
        self._skip_budget: float | None = None  # users the skipped clusters can explain
        self._skip_peak = 0
        self._transit_jump_users: int | None = None  # a jump seen on the way to the path
        self._rejoin: Vec | None = None  # where to rejoin the leg after a detour
        # Encounters left to other drones' searches: (where, heading, users there).
        self._deferred: list[tuple[Vec, float, int]] = []
        self._approach_m: Vec | None = None  # a deferred search's encounter, to fly to first
        self._resume_from: tuple[Vec, int] | None = None  # last point sensed before a restart
        # the path was cut or given by a handover: its end is where another drone starts
        self._balanced = False
        self._park_m: Vec | None = None  # where it waits, done with such a path
        self.encounters = 0
        self.skipped = 0
        self.deferred = 0

    def take_candidates(self) -> tuple[Spot, ...]:
        out, self._candidates = self._candidates, ()
        return out

    @property
    def search_phase(self) -> str:
        """The state; a side search is ``arc`` until it is reported (a restart flies it again)."""
        return "arc" if self._pending is not None else self._state

    @property
    def breakpoint(self) -> tuple[Vec, int] | None:
        """(position, path index) where the sweep was left for the current search."""
        return self._breakpoint

    @property
    def arc(self) -> SearchArc | None:
        return self._arc

    @property
    def search_in_flight(self) -> SearchInFlight | None:
        """The search this drone is flying now, for the other drones to defer to."""
        if self.search_phase != "arc" or self._arc is None:
            return None
        return SearchInFlight(drone=self.drone, encounter_m=self._arc.encounter_m,
                              heading_rad=self._arc.heading_rad)

    def resume_via(self, breakpoint_m: Vec, path_index: int) -> None:
        """Continue a sweep that was left off the path: back to ``breakpoint_m`` first, then
        the path from ``path_index`` (a restarted control center resumes its drones so)."""
        self._breakpoint = (breakpoint_m, path_index)
        self._state = "return"

    def finish(self) -> None:
        """The sweep is over without flying the rest of the path (another drone flies it): the
        drone hovers where it is until the control center deploys it."""
        self._state = "done"

    def cut_path(self, path_m: Sequence[Vec]) -> None:
        """Balanced sweeps (:mod:`mission.balance`): the rest of the path beyond its new last
        waypoint (the cut) is another drone's now; the waypoints before are unchanged. Done,
        the drone waits clear of its path's end (:func:`park_point`)."""
        self.path_m = tuple((float(x), float(y)) for x, y in path_m)
        self.handed_over()

    def handed_over(self) -> None:
        """This strategy's path is one a handover cut or gave (the control center starts a
        new strategy on the new mission): done, the drone waits clear of its end, as after
        :meth:`cut_path` or :meth:`sweep_more`."""
        self._balanced = True

    def sweep_more(self, path_m: Sequence[Vec]) -> None:
        """Balanced sweeps: a drone whose path is flown sweeps ``path_m`` (the way to another
        drone's last lanes, then those lanes), from its first waypoint, as its own."""
        self._flown_before = (*self._flown_before, self.path_m)
        self.path_m = tuple((float(x), float(y)) for x, y in path_m)
        self._state = "sweep"
        self.handed_over()
        self._park_m = None
        self._prev_users = None
        self._transit_jump_users = None

    def resume_sweep(self, sensed_m: Vec, path_index: int) -> None:
        """Continue a sweep after a restart (the rule in the module's docstring).

        ``sensed_m`` and ``path_index`` are the last point the previous agent sensed on the
        sweep and the waypoint it was flying to. At the first observation the vehicle's own
        progress decides: past that point along the path, the drone flies back to it and
        sweeps on from ``path_index``; not past it (or still on its way to the first
        waypoint, where nothing is searched), it sweeps on from where it is.
        """
        self._resume_from = ((float(sensed_m[0]), float(sensed_m[1])), int(path_index))
        self._state = "sweep"

    def resume_search(self, encounter_m: Vec, heading_rad: float, breakpoint_m: Vec,
                      path_index: int) -> None:
        """Fly again a search that a restart cut short: to its encounter, the whole arc, and
        back to its breakpoint (``breakpoint_m``, ``path_index``), sweeping on from there."""
        self._breakpoint = ((float(breakpoint_m[0]), float(breakpoint_m[1])), int(path_index))
        encounter = (float(encounter_m[0]), float(encounter_m[1]))
        self._arc = search_arc(encounter, heading_rad, self.radius_m, self.arc_step_m)
        self.set_arc_points(self._arc)
        self._arc_progress_m = 0.0
        self._best = (0, encounter, 0.0)
        self._arc_samples = []
        self._approach_m = encounter
        self._state = "arc"

    def _resumed(self, obs: Observation) -> tuple[Command, tuple[Spot, ...]] | None:
        """The first step after :meth:`resume_sweep`: back to the last point sensed when the
        vehicle has flown past it unattended, else None (sweep on from here)."""
        assert self._resume_from is not None
        sensed, index = self._resume_from
        self._resume_from = None
        if index <= 0 or obs.path_index <= 0 or obs.path_index < index:
            return None
        flown_m = path_progress_m(self.path_m, obs.path_index, obs.position_m)
        if path_progress_m(self.path_m, index, sensed) >= flown_m - RETURN_ACCEPTANCE_M:
            return None
        self._breakpoint = (sensed, index)
        self._state = "return"
        return self._return(obs)

    def adopt_found(self, found: Sequence[Spot]) -> None:
        """Spots this drone reported before a restart count as its own again."""
        # After a restart the registry's records may be plain Spots (no cluster estimate); the
        # skip test then falls back to the spot itself.
        self._own = list(found)  # type: ignore[arg-type]

    def continue_from(self, old: SweepSearch, *, old_path_flown: bool = False) -> None:
        """Carry what ``old`` (this drone, on its previous path) found over to this strategy,
        and the paths it swept before; ``old_path_flown``: its whole path too (a helper given
        more lanes once done, as :meth:`sweep_more`), for the side searches' known sides."""
        self._own = list(old._own)
        self._sweep_best = old._sweep_best
        self._flown_before = (*old._flown_before, old.path_m) if old_path_flown else (
            old._flown_before)

    def quiet(self, t_s: Sequence[float], positions_m: Sequence[Vec], users: Sequence[int],
              velocity_m_s: Vec, path_index: int, detected: tuple[Spot, ...] = ()) -> int:
        """Sweep samples up to (not including) the next encounter that is searched."""
        if (self._state != "sweep" or not self._can_be_quiet() or path_index >= len(self.path_m)
                or self._transit_jump_users is not None or self._deferred
                or self._pending is not None):
            return 0
        heading = math.atan2(velocity_m_s[1], velocity_m_s[0])
        consumed = 0
        for t, pos, n in zip(t_s, positions_m, users, strict=False):
            kind, budget = self._classify(t, pos, n, heading, detected)
            if kind == "encounter":  # searched, or kept for the path's start: a full step
                break
            self._commit(t, pos, n, kind, budget)
            consumed += 1
        return consumed

    def _classify(self, t_s: float, position_m: Vec, users: int, heading_rad: float,
                  detected: tuple[Spot, ...]) -> tuple[str, float]:
        """``"encounter"``, ``"skip"`` or ``"sweep"`` for one sample (no state change).

        Encounter: more than eps_th users more than T_s ago (eq. 11) and not explained by the
        clusters already detected (:meth:`_budget`), or, after a skip, more users than those
        clusters can hold (another cluster is coming in next to a detected one), or than those
        of them still in view hold (the drone left them behind, but not the users).
        """
        if self._skip_budget is not None and users > min(
                self._skip_budget, self._in_view_budget(position_m, detected)):
            return "encounter", 0.0
        prev = self._prev_users
        if (prev is None or t_s - self._prev_t_s > 1.5 * self.sample_period_s
                or users - prev <= self.threshold_users):
            return "sweep", 0.0
        budget = self._budget(position_m, heading_rad, detected)
        if budget is None or users > budget:
            return "encounter", 0.0
        return "skip", budget

    def _commit(self, t_s: float, position_m: Vec, users: int, kind: str, budget: float) -> None:
        if self._sweep_best is None or users > self._sweep_best[0]:
            self._sweep_best = (users, position_m, t_s)
        self._prev_users, self._prev_t_s = users, t_s
        if kind == "skip":
            self.skipped += 1
            self._skip_budget = budget if self._skip_budget is None else max(
                budget, self._skip_budget)
            self._skip_peak = max(self._skip_peak, users)
        elif self._skip_budget is not None:
            self._skip_peak = max(self._skip_peak, users)
            if users < self._skip_peak - self.threshold_users:  # left the detected cluster
                self._skip_budget = None
                self._skip_peak = 0

    def _budget(self, position_m: Vec, heading_rad: float,
                detected: tuple[Spot, ...]) -> float | None:
        """Users the detected clusters entering here can hold, or None if none can be entering.

        Geometry: a spot with a cluster estimate (:class:`ClusterSpot`, as this strategy
        reports) can explain the rise if that cluster can be entering the front half circle; a
        plain spot if its R_d disk can. Count: those clusters hold at most the users their
        spots serve, plus 2 eps_th of background.
        """
        r = self.radius_m
        can = 0
        for spot in self._known(detected):
            if isinstance(spot, ClusterSpot):
                hit = cluster_explains(spot.cluster_m, position_m, heading_rad, r)
            else:
                hit = explained_by(spot.position_m, position_m, heading_rad, r)
            if hit:
                can += spot.users
        return can + 2.0 * self.threshold_users if can > 0 else None

    def _known(self, detected: tuple[Spot, ...]) -> list[Spot]:
        """The registry's clusters and this drone's own reports not yet broadcast back."""
        return [*detected, *(o for o in self._own if o not in detected)]

    def _near_known(self, position_m: Vec, detected: tuple[Spot, ...]) -> bool:
        """Whether a known cluster's spot lies within 2 R_d (its cluster can be in view)."""
        return any(math.dist(position_m, spot.position_m) <= 2.0 * self.radius_m
                   for spot in self._known(detected))

    def _in_view_budget(self, position_m: Vec, detected: tuple[Spot, ...]) -> float:
        """Users the detected clusters that can be in view from here hold, plus 2 eps_th.

        In view: a cluster estimate within 1.5 R_d (+ its tolerance), a plain spot within
        2 R_d (it covers its cluster, so the cluster lies within R_d of it).
        """
        r = self.radius_m
        can = 0
        for spot in self._known(detected):
            if isinstance(spot, ClusterSpot):
                near = math.dist(position_m, spot.cluster_m) <= 1.5 * r + CLUSTER_TOLERANCE_M
            else:
                near = math.dist(position_m, spot.position_m) <= 2.0 * r
            if near:
                can += spot.users
        return can + 2.0 * self.threshold_users

    def decide(self, obs: Observation) -> tuple[Command, tuple[Spot, ...]]:
        if self._state == "sweep":
            return self._sweep(obs)
        if self._pending is not None and self._state != "return":  # finished meanwhile
            return Hold(), self._report_pending(obs.t_s)
        if self._state == "arc":
            return self._fly_arc(obs)
        if self._state == "return":
            return self._return(obs)
        if self._park_m is not None:
            if math.dist(obs.position_m, self._park_m) > self.acceptance_m:
                return GoTo(position_m=self._park_m, speed_m_s=self.speed_m_s), ()
            self._park_m = None
        return Hold(), ()

    # --- states ---------------------------------------------------------------------------------

    def _heading(self, obs: Observation) -> float:
        vx, vy = obs.velocity_m_s
        if math.hypot(vx, vy) > 0.5:
            return math.atan2(vy, vx)
        i = min(obs.path_index, len(self.path_m) - 1)
        tx, ty = self.path_m[i]
        return math.atan2(ty - obs.position_m[1], tx - obs.position_m[0])

    def _sweep(self, obs: Observation) -> tuple[Command, tuple[Spot, ...]]:
        if self._resume_from is not None:
            resumed = self._resumed(obs)
            if resumed is not None:
                return resumed
        if self._deferred and self._pending is None:
            searched = self._settle_deferred(obs)
            if searched is not None:
                return searched
            if self._deferred and obs.path_index >= len(self.path_m):
                return Hold(), ()  # the path is flown: wait for the searches deferred to
        if obs.path_index >= len(self.path_m):
            if self._pending is not None:
                return FollowMission(from_index=obs.path_index), self._report_pending(obs.t_s)
            self._state = "done"
            if self._sweep_best is not None:
                n, pos, _ = self._sweep_best
                # Offered only away from every detected cluster (there its spot is the answer).
                if not self._near_known(pos, obs.detected):
                    self._candidates = (Spot(position_m=pos, users=n, drone=self.drone,
                                             t_s=obs.t_s),)
            if self._balanced:
                self._park_m = park_point(self.path_m, PARK_CLEARANCE_D_SAFE
                                          * (self.avoidance.d_safe_m + self.avoidance.margin_m))
                return GoTo(position_m=self._park_m, speed_m_s=self.speed_m_s), ()
            return Hold(), ()
        rejoin = self._rejoin_point(obs) if self.detoured and not self.avoiding else None
        users = obs.users
        if users is not None and self._pending is not None:  # no encounter: this cluster's rise
            self._commit(obs.t_s, obs.position_m, users, "sweep", 0.0)
            reports = self._climbed(obs)
            if rejoin is not None:
                return GoTo(position_m=rejoin, speed_m_s=self.speed_m_s), reports
            return FollowMission(from_index=obs.path_index), reports
        if users is not None:
            heading = self._heading(obs)
            kind, budget = self._classify(obs.t_s, obs.position_m, users, heading, obs.detected)
            self._commit(obs.t_s, obs.position_m, users, kind, budget)
            if not self._may_search(obs.position_m, obs.path_index):
                if kind == "encounter":
                    self._transit_jump_users = users
            elif kind == "encounter" or self._transit_cluster_in_view(obs, users):
                if self._searched_by_other(obs, obs.position_m, heading):
                    if not any(math.dist(obs.position_m, d[0]) <= self.radius_m
                               for d in self._deferred):  # else: the same one, met again
                        self._deferred.append((obs.position_m, heading, users))
                        self.deferred += 1
                else:
                    self.detoured = False
                    return self._encounter(obs, heading)
        if rejoin is not None:
            return GoTo(position_m=rejoin, speed_m_s=self.speed_m_s), ()
        return FollowMission(from_index=obs.path_index), ()

    def _searched_by_other(self, obs: Observation, encounter_m: Vec, heading_rad: float) -> bool:
        return any(may_share_cluster(s, encounter_m, heading_rad, self.radius_m)
                   for s in obs.searching if s.drone != self.drone)

    def _settle_deferred(self, obs: Observation) -> tuple[Command, tuple[Spot, ...]] | None:
        """Once no search in flight may be of a deferred encounter's cluster: skip it if the
        clusters known now explain it (as :meth:`_classify` would have), else search it."""
        for k, (where, heading, users) in enumerate(self._deferred):
            if self._searched_by_other(obs, where, heading):
                continue
            del self._deferred[k]
            budget = self._budget(where, heading, obs.detected)
            if budget is not None and users <= budget:
                self.skipped += 1
                return None
            self.detoured = False
            return self._encounter(obs, heading, at_m=where, users=users)
        return None

    def _may_search(self, position_m: Vec, path_index: int) -> bool:
        """Whether an encounter here is this drone's to search.

        Not on the way to the first waypoint: that transit crosses the sub-areas of others,
        who sweep (and search) them; searching there made drones launched together search one
        cluster side by side, turning into each other. Within R_d of that waypoint the drone
        is at the start of its own sweep.
        """
        return path_index > 0 or (
            bool(self.path_m) and math.dist(position_m, self.path_m[0]) <= self.radius_m)

    def _transit_cluster_in_view(self, obs: Observation, users: int) -> bool:
        """A jump seen on the way that is still in view where the sweep starts (once).

        A cluster at the start of the drone's own sweep rises into view during the transit;
        from the path on no jump is left to notice it. Searched unless a detected cluster
        within 2 R_d can be what the drone sees.
        """
        jump, self._transit_jump_users = self._transit_jump_users, None
        if jump is None or users < jump:
            return False
        return not self._near_known(obs.position_m, obs.detected)

    def _rejoin_point(self, obs: Observation) -> Vec | None:
        """After a PCA detour: the point of the current leg to fly back to, None once there.

        An autopilot resumes AUTO by flying straight from where it is to the next waypoint;
        with lanes 2 R_d apart that line would leave a sliver unswept, so the drone first
        returns to the leg it left (and stops on it), then resumes.
        """
        i = obs.path_index
        if i <= 0 or i >= len(self.path_m):
            self.detoured = False
            return None
        (ax, ay), (bx, by) = self.path_m[i - 1], self.path_m[i]
        lx, ly = bx - ax, by - ay
        seg2 = lx * lx + ly * ly
        px, py = obs.position_m
        u = 0.0 if seg2 == 0.0 else min(1.0, max(0.0, ((px - ax) * lx + (py - ay) * ly) / seg2))
        point = (ax + u * lx, ay + u * ly)
        if (math.dist(point, obs.position_m) <= RETURN_ACCEPTANCE_M
                and math.hypot(*obs.velocity_m_s) <= RETURN_SPEED_M_S):
            self.detoured = False
            return None
        if self._rejoin is None or math.dist(self._rejoin, point) > 2.0 * RETURN_ACCEPTANCE_M:
            self._rejoin = point  # keep one target while flying to it
        return self._rejoin

    def _encounter(self, obs: Observation, heading: float, *, at_m: Vec | None = None,
                   users: int | None = None) -> tuple[Command, tuple[Spot, ...]]:
        """Leave the sweep here for the search of an encounter met here, or (a deferred one)
        at ``at_m`` with ``users`` there, flown to first."""
        self._skip_budget = None
        self._skip_peak = 0
        self._transit_jump_users = None
        self.encounters += 1
        self._breakpoint = (obs.position_m, obs.path_index)
        encounter_m = obs.position_m if at_m is None else at_m
        self._arc = None if at_m is not None else self._side_search(obs.position_m,
                                                                     obs.path_index, heading)
        if self._arc is None:
            self._arc = search_arc(encounter_m, heading, self.radius_m, self.arc_step_m)
        self.set_arc_points(self._arc)
        self._arc_progress_m = 0.0
        if at_m is None:
            self._best = (obs.users or 0, obs.position_m, obs.t_s)
        else:
            self._best = (users or 0, at_m, obs.t_s)
        self._approach_m = at_m
        self._arc_samples = []
        self._state = "arc"
        if self._approach_m is not None:
            return GoTo(position_m=self._approach_m, speed_m_s=self.speed_m_s), ()
        return self._arc_target(), ()

    def _side_search(self, encounter_m: Vec, path_index: int, heading: float
                     ) -> SearchArc | None:
        """The side search of an encounter met here on the lane to ``path_index``, its
        breakpoint moved to where it rejoins the lane; None for the half circle: the arc is
        ``half``, the drone is not flying along a lane, the lane ends within R_d, or neither
        side of it is known."""
        i, r = path_index, self.radius_m
        if self.arc_shape != "side" or not 0 < i < len(self.path_m):
            return None
        (ax, ay), (bx, by) = self.path_m[i - 1], self.path_m[i]
        lane = math.atan2(by - ay, bx - ax)
        off = math.remainder(lane - heading, 2.0 * math.pi)
        ex, ey = encounter_m
        if (abs(math.degrees(off)) > MAX_LANE_ANGLE_DEG
                or math.hypot(bx - ex, by - ey) < r + self.acceptance_m):
            return None
        flown = (*self._flown_before, (*self.path_m[:i], encounter_m))
        side = open_side(encounter_m, lane, r, flown, self.outline_m)
        if side is None:
            return None
        # Back onto the lane itself (not the drone's offset from it, which the mission's leg to
        # the next waypoint would carry on), where the GUIDED target, LOOKAHEAD_M ahead, turned
        # off it: lanes 2 R_d apart leave no slack.
        lx, ly = bx - ax, by - ay
        length = math.hypot(lx, ly)
        u = min(1.0, (((ex - ax) * lx + (ey - ay) * ly) / length + r - LOOKAHEAD_M) / length)
        self._breakpoint = ((ax + u * lx, ay + u * ly), i)
        return side_search_arc(encounter_m, lane, r, self.arc_step_m, side)

    def set_arc_points(self, arc: SearchArc) -> None:
        """The arc's samples (every arc_step_m of path) as plain tuples: the GUIDED targets;
        a run of them inside a no-fly zone is replaced by the way round it (issue 11)."""
        points = [(float(x), float(y)) for x, y in arc.samples_m]
        self._arc_points = self.no_fly.detour_samples(points, arc.step_m)
        # Progress is counted in samples, each step_m of path: a detour adds its samples.
        self._arc_length_m = arc.length_m + (len(self._arc_points) - len(points)) * arc.step_m

    def _arc_target(self) -> GoTo:
        assert self._arc is not None
        s = self._arc_progress_m + LOOKAHEAD_M
        pts = self._arc_points
        i = min(len(pts) - 1, int(s / self._arc.step_m + 0.5))
        return GoTo(position_m=pts[i], speed_m_s=self.speed_m_s)

    def _fly_arc(self, obs: Observation) -> tuple[Command, tuple[Spot, ...]]:
        assert self._arc is not None and self._best is not None
        if self._approach_m is not None:
            if math.dist(obs.position_m, self._approach_m) > LOOKAHEAD_M:
                return GoTo(position_m=self._approach_m, speed_m_s=self.speed_m_s), ()
            self._approach_m = None
        # Progress: the nearest path sample within a short window ahead of the last progress
        # (cutting a corner or lagging behind the target both keep it on the path).
        pts = self._arc_points
        step = self._arc.step_m
        i0 = int(self._arc_progress_m / step + 0.5)
        i1 = min(len(pts), i0 + int(2.0 * LOOKAHEAD_M / step) + 2)
        px, py = obs.position_m
        best_i = min(range(i0, i1), key=lambda i: (pts[i][0] - px) ** 2 + (pts[i][1] - py) ** 2)
        self._arc_progress_m = max(self._arc_progress_m, best_i * step)
        if obs.users is not None:
            self._arc_samples.append((obs.users, obs.position_m))
            if obs.users > self._best[0]:
                self._best = (obs.users, obs.position_m, obs.t_s)
        if self._arc_progress_m + LOOKAHEAD_M < self._arc_length_m:
            return self._arc_target(), ()
        # The arc is flown: report the best spot, then go back to the breakpoint.
        n, pos = self._arc_best(obs.detected) if self._arc_samples else self._best[:2]
        if self._arc.side:
            self._pending, self._climb = (n, pos), None
            self._state = "return"
            return self._return(obs)
        spot = ClusterSpot(position_m=pos, users=n, drone=self.drone, t_s=obs.t_s,
                           cluster_m=estimate_cluster_m(self._arc.encounter_m, pos, self.radius_m))
        self._own.append(spot)
        self._state = "return"
        cmd, _ = self._return(obs)
        return cmd, (spot,)

    def _arc_best(self, detected: tuple[Spot, ...]) -> tuple[int, Vec]:
        """The spot to report: :func:`plateau_middle` of the arc's samples, leaving out the
        samples whose disk reaches a cluster already detected when the rest still holds a
        cluster (at least half the arc's maximum). Two clusters closer than ~2 R_d otherwise
        give a maximum that straddles both, and the deployment then covers neither whole."""
        centres = [sp.cluster_m for sp in (*detected, *self._own) if isinstance(sp, ClusterSpot)]
        reach = 1.5 * self.radius_m + CLUSTER_TOLERANCE_M
        samples = self._arc_samples
        if centres:
            clean = [(n if all(math.dist(p, c) >= reach for c in centres) else -1, p)
                     for n, p in samples]
            if max(n for n, _ in clean) >= 0.5 * max(n for n, _ in samples):
                return plateau_middle(clean, self.threshold_users)
        return plateau_middle(samples, self.threshold_users)

    def _return(self, obs: Observation) -> tuple[Command, tuple[Spot, ...]]:
        assert self._breakpoint is not None
        pos, index = self._breakpoint
        if (math.dist(obs.position_m, pos) > RETURN_ACCEPTANCE_M
                or math.hypot(*obs.velocity_m_s) > RETURN_SPEED_M_S):
            return GoTo(position_m=pos, speed_m_s=self.speed_m_s), ()
        self._state = "sweep"
        self._prev_users = None  # compare only samples of the resumed sweep
        if self._pending is None:
            self._arc = None
        return FollowMission(from_index=index), ()

    def _climbed(self, obs: Observation) -> tuple[Spot, ...]:
        """One sample of the lane after a side search: the report once the count falls past
        its peak, the drone is :data:`CLIMB_R` R_d along the lane, or the lane ends; else
        nothing yet."""
        assert obs.users is not None and self._breakpoint is not None
        if self._climb is None or obs.users > self._climb[0]:
            self._climb = (obs.users, obs.position_m)
        start, index = self._breakpoint
        if (obs.users >= self._climb[0] - self.threshold_users and obs.path_index == index
                and math.dist(obs.position_m, start) <= CLIMB_R * self.radius_m):
            return ()
        return self._report_pending(obs.t_s)

    def _report_pending(self, t_s: float) -> tuple[Spot, ...]:
        """The side search's spot: the lane's peak where it beat the arc's by more than eps_th
        (the cluster then lies beside the lane there), else the arc's."""
        assert self._pending is not None and self._arc is not None
        n, pos = self._pending
        cluster = estimate_cluster_m(self._arc.encounter_m, pos, self.radius_m)
        if self._climb is not None and self._climb[0] > n + self.threshold_users:
            (n, pos), cluster = self._climb, self._climb[1]
        spot = ClusterSpot(position_m=pos, users=n, drone=self.drone, t_s=t_s,
                           cluster_m=cluster)
        self._own.append(spot)
        self._pending = self._climb = None  # the arc stays, naming the report's encounter
        self._prev_users = None  # the next jump is measured from here on
        return (spot,)
