"""The fast lock-step simulator: N point-mass drones, a user field, strategies and a control center.

Every T_s of simulated time each drone reads its user count (one k-d tree query for the whole
fleet), its strategy (the same objects the onboard agent runs) turns the observation into a
command, and the vehicle model executes it until the next sample:

- :class:`~mission.strategies.FollowMission`: AUTO along the sweep path (waypoint accepted within
  ``fleet.acceptance_radius_m``, the vehicle stops at each, as a multicopter does at a corner);
- :class:`~mission.strategies.GoTo`: a GUIDED position target at a speed;
- :class:`~mission.strategies.Hold`: hover where the command found it.

The kinematics (:mod:`sitl_mock.kinematics`) integrate at ``dt_s`` (0.1 s) but take a whole
sample period in one step while the motion is exactly uniform (cruise far from the target).

The control center keeps the 'detected' registry (broadcast to every drone at once), and for
sweep and search, once every drone has finished its sweep, chooses the deployment by union
coverage (:func:`mission.coverage.union_deployment`: the user density fitted to every sample
every drone took, then the N spots that serve the most estimated users together), assigns
drones to them and sends them there, each transit in its altitude layer
(:func:`mission.deployment_flight.plan_deployment_flight`; ``deployment="ranked"``: the spots
ranked by their own counts instead, :func:`mission.deployment.choose_deployment`, as the paper
does). The timeline records, every
``timeline_period_s`` (10 s), the deployment found so far and the users it serves in the true
user field (:func:`mission.deployment.served_users`): before the sweep ends the best <= N spots
reported then (ranked), or with ``found_so_far="union"`` the union-coverage choice on every
sample so far (:mod:`mission.deployment_so_far`); from the sweep's end the deployment chosen
there.

Deterministic given the user field and the seed.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from mission.area import OperatingArea
from mission.avoidance import Track
from mission.balance import BALANCE_RECHECK_S, Handover, SweepProgress, plan_handover
from mission.channel import radius_and_altitude
from mission.config import AvoidanceConfig, ScenarioConfig
from mission.coverage import counted_or_union, disjoint_sampled_spots, union_deployment
from mission.decomposition import parts_of
from mission.deployment import Spot, choose_deployment, served_users
from mission.deployment_flight import plan_deployment_flight
from mission.deployment_so_far import DeploymentSoFar
from mission.errors import InvalidConfig
from mission.launch import launch_slots
from mission.plan import FleetPlan, plan_fleet
from mission.recovery import ReturnSlot, landing_turns, recovery_slots
from mission.separation import (
    ACT_WITHIN_S,
    DroneState,
    SeparationOrder,
    changed_orders,
    separation_orders,
)
from mission.spot_refinement import deployment_refinements
from mission.strategies import (
    ALGORITHMS,
    AttractiveSearch,
    FollowMission,
    GoTo,
    Hold,
    Land,
    Observation,
    RandomSearch,
    SweepSearch,
)
from mission.strategies.base import StrategyBase
from mission.strategies.observation import SearchInFlight
from mission.strategies.variants import SWEEP_VARIANTS
from mission.verification import second_round
from sitl_mock.kinematics import (
    KinematicLimits,
    KinematicState,
    cruise_step,
    fly,
)
from sitl_mock.user_field import UserField

log = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
Vec = tuple[float, float]

DT_S = 0.1
TIMELINE_PERIOD_S = 10.0
LAUNCH_SPACING_M = 5.0
"""Drones start this far apart on a line from the launch point toward the area's centre: one
launch site, as the mock fleet's homes (:data:`sitl_mock.mock.fleet.HOME_SPACING_M`) and a
real fleet's, so the launch procedure's climb-out layers apply."""
LANDED_ALT_M = 0.05
"""A landing drone this low is down."""
DEPLOYMENTS = ("union", "ranked")
"""How the final deployment is chosen: union coverage on the estimated density, or the spots
ranked by their own counts (the paper)."""


@dataclass(frozen=True, kw_only=True)
class TimelinePoint:
    t_s: float
    deployment_m: tuple[Vec, ...]
    served: int


@dataclass(frozen=True, kw_only=True, eq=False)
class SimulationResult:
    algorithm: str
    seed: int
    drones: int
    coverage_radius_m: float
    sample_period_s: float
    time_limit_s: float
    timeline: tuple[TimelinePoint, ...]
    spots: tuple[Spot, ...]  # every report received by the control center, in order
    clusters_found: int  # true clusters with >= 99 % of their users served by the deployment
    sweep_done_s: float | None  # sweep and search: when the last drone finished its sweep
    ended_s: float  # simulated time at the end (time limit, or every drone deployed)
    final_deployment_m: tuple[Vec, ...]
    tracks_t_s: FloatArray  # (M,) sample times
    tracks_m: FloatArray  # (M, N, 2) positions at each sample
    speeds_m_s: FloatArray  # (M, N) ground speeds at each sample
    max_speed_m_s: float
    min_separation_m: float  # closest two drones came horizontally at < the vertical separation
    encounters: int
    skipped_encounters: int
    plan: FleetPlan
    deferred_encounters: int = 0  # left to another drone's search of the same cluster
    separation_holds: int = 0  # holds the control center gave (mission.separation)
    handovers: tuple[tuple[float, Handover], ...] = ()  # balanced sweeps: (when, what)
    tracks_alt_m: FloatArray | None = None  # (M, N) altitude at each sample
    sample_users: npt.NDArray[np.int64] | None = None  # (M, N) user count at each sample
    estimated_served: float | None = None  # the final deployment's users, on the estimate
    deployment_method: str = "ranked"  # how the final deployment was chosen: union | ranked
    second_round: bool = False  # the drones' counts sent the fleet to better spots
    phase_changes: tuple[tuple[tuple[float, str], ...], ...] = ()  # per drone: (t_s, new phase)

    def phase_at(self, drone: int, t_s: float) -> str:
        """The phase drone ``drone`` (0-based) was in at time ``t_s``."""
        phase = ""
        for t, p in self.phase_changes[drone] if drone < len(self.phase_changes) else ():
            if t > t_s + 1e-9:
                break
            phase = p
        return phase

    def closest_pair(self, away_m: float, vertical_separation_m: float
                     ) -> tuple[float, tuple[int, int], float] | None:
        """The closest two drones came at a sample, horizontally while less than
        ``vertical_separation_m`` apart in altitude, once both were ``away_m`` from where they
        started (issue 13's rule): (distance, drones 0-based, time); None if never."""
        tracks, alts = self.tracks_m, self.tracks_alt_m
        if alts is None or tracks.shape[1] < 2:
            return None
        away = np.linalg.norm(tracks - tracks[0], axis=2) > away_m
        best: tuple[float, tuple[int, int], float] | None = None
        for i, j in itertools.combinations(range(tracks.shape[1]), 2):
            both = away[:, i] & away[:, j] & (np.abs(alts[:, i] - alts[:, j])
                                              < vertical_separation_m)
            if not both.any():
                continue
            d = np.where(both, np.linalg.norm(tracks[:, i] - tracks[:, j], axis=1), np.inf)
            k = int(np.argmin(d))
            if best is None or d[k] < best[0]:
                best = (float(d[k]), (i, j), float(self.tracks_t_s[k]))
        return best

    def served_at(self, t_s: float) -> int:
        """Users served by the deployment known at time ``t_s`` (last timeline point <= t)."""
        served = 0
        for p in self.timeline:
            if p.t_s > t_s + 1e-9:
                break
            served = p.served
        return served


class _Vehicle:
    """The autopilot side of one drone: mode, mission progress and the point-mass state."""

    __slots__ = ("state", "path", "mode", "index", "target", "target_alt", "speed", "last_cmd",
                 "origin")

    def __init__(self, state: KinematicState, path: tuple[Vec, ...], speed: float) -> None:
        self.state = state
        self.path = path
        self.mode = "hold"
        self.index = 0
        self.target: Vec = state.position_m
        self.target_alt: float | None = None  # a GoTo's own altitude (a deployment layer)
        self.speed = speed
        self.last_cmd: object = None
        self.origin: Vec = state.position_m  # start of the AUTO leg being flown

    def apply(self, cmd: object, cruise_m_s: float) -> None:
        if cmd == self.last_cmd:
            return
        self.last_cmd = cmd
        if isinstance(cmd, FollowMission):
            if self.mode != "auto":  # entering AUTO at a waypoint; in AUTO, just continue
                self.mode = "auto"
                self.index = cmd.from_index
                self.origin = self.state.position_m  # the leg starts where the vehicle is
            self.speed = cruise_m_s
        elif isinstance(cmd, GoTo):
            self.mode = "guided"
            self.target = cmd.position_m
            self.target_alt = cmd.alt_m
            self.speed = cmd.speed_m_s
        elif isinstance(cmd, Land):
            if self.mode != "land":
                self.mode = "land"
                self.target = self.state.position_m
        elif isinstance(cmd, Hold):
            if self.mode != "hold":
                self.mode = "hold"
                self.target = self.state.position_m

    def advance(self, duration_s: float, dt_s: float, limits: KinematicLimits, alt_m: float,
                acceptance_m: float) -> None:
        if self.mode == "auto":
            if self.index >= len(self.path):
                self.mode = "hold"
                self.target = self.state.position_m
            else:
                fast = cruise_step(self.state, self.path[self.index], alt_m, duration_s, dt_s,
                                   limits, self.speed)
                if fast is not None:
                    self.state = fast
                else:
                    index = self.index
                    self.state, self.index = fly(self.state, self.path, self.index, alt_m,
                                                 duration_s, dt_s, limits, self.speed,
                                                 acceptance_m, self.origin)
                    if self.index != index:
                        self.origin = self.path[self.index - 1]
                return
        if self.mode == "guided" and self.target_alt is not None:
            alt_m = self.target_alt
        elif self.mode == "land":
            alt_m = 0.0
        fast = cruise_step(self.state, self.target, alt_m, duration_s, dt_s, limits, self.speed)
        if fast is not None:
            self.state = fast
        else:
            self.state, _ = fly(self.state, (self.target,), 0, alt_m, duration_s, dt_s, limits,
                                self.speed)


def _launch_points(plan: FleetPlan) -> list[Vec]:
    lx, ly = plan.drones[0].launch_m
    c = plan.area.polygon_m.centroid
    ux, uy = c.x - lx, c.y - ly
    norm = math.hypot(ux, uy)
    # Launched at the centre itself: line them up eastward (not all on one point).
    ux, uy = (ux / norm, uy / norm) if norm > 1e-6 else (1.0, 0.0)
    return [(lx + k * LAUNCH_SPACING_M * ux, ly + k * LAUNCH_SPACING_M * uy)
            for k in range(len(plan.drones))]


def make_strategies(algorithm: str, config: ScenarioConfig, plan: FleetPlan,
                    seed: int) -> list[StrategyBase]:
    """One strategy object per drone for ``algorithm`` (``sweep-search``, ``random``,
    ``attractive``)."""
    radius = plan.coverage_radius_m
    s = config.search
    common = {"speed_m_s": config.fleet.speed_m_s, "avoidance": config.avoidance,
              "acceptance_m": config.fleet.acceptance_radius_m}
    if algorithm == "sweep-search":
        return [SweepSearch(drone=d.drone, path_m=d.path_m, coverage_radius_m=radius,
                            threshold_users=s.threshold_users, sample_period_s=s.sample_period_s,
                            no_fly=plan.area.nofly, arc=s.arc, outline_m=plan.area.outline_m,
                            **common) for d in plan.drones]
    variant = SWEEP_VARIANTS.get(algorithm)  # past the paper (mission/strategies/variants.py)
    if variant is not None:
        return list(variant(config=config, plan=plan))
    # the outline the baselines bounce off: the area's largest part (issue 11: zones may cut
    # it through)
    vertices = [(float(x), float(y))
                for x, y in parts_of(plan.area.polygon_m)[0].exterior.coords[:-1]]
    cls = {"random": RandomSearch, "attractive": AttractiveSearch}.get(algorithm)
    if cls is None:
        raise InvalidConfig("--algorithm", f"unknown algorithm {algorithm!r}",
                            f"use one of {', '.join(ALGORITHMS)}")
    return [cls(drone=d.drone, area_vertices_m=vertices, coverage_radius_m=radius,
                threshold_users=s.threshold_users, seed=seed, **common) for d in plan.drones]


def fleet_plan(config: ScenarioConfig, area: OperatingArea) -> FleetPlan:
    radius_m, altitude_m = radius_and_altitude(config.radio, config.fleet.altitude_m)
    return plan_fleet(area, drones=config.fleet.drones, proportions=config.fleet.proportions,
                      launch_deg=config.fleet.launch_deg, coverage_radius_m=radius_m,
                      lane_spacing_m=config.search.lane_spacing_m, altitude_m=altitude_m,
                      speed_m_s=config.fleet.speed_m_s, split=config.fleet.split)


def _progress(drone: int, vehicle: _Vehicle, first_lane: int) -> SweepProgress:
    """Where a drone stands on its path, for :func:`mission.balance.plan_handover`."""
    return SweepProgress(drone=drone, path_m=tuple(vehicle.path), next_index=vehicle.index,
                         position_m=vehicle.state.position_m, first_lane_index=first_lane)


def deployment_from(reports: Sequence[Spot], candidates: Sequence[Spot], n: int,
                    radius_m: float) -> list[Spot]:
    """The best <= n spots known (:func:`mission.deployment.choose_deployment`), at least R_d
    apart so one cluster reported twice (two drones searched it at once) takes one drone.

    Tried and dropped: merging reports by their cluster estimates and keeping spots only R_d / 2
    apart lost more clusters on Table 2 seeds (estimates off by up to ~150 m) than it saved.
    """
    return choose_deployment([*reports, *candidates], n, min_separation_m=radius_m)


def _min_separation(tracks: FloatArray, alts: FloatArray, vertical_separation_m: float) -> float:
    """Smallest horizontal distance between two drones less than ``vertical_separation_m``
    apart in altitude (issue 13's rule), positions linear between samples (a stretch between
    two samples counts if they were that close in altitude at either end)."""
    m, n, _ = tracks.shape
    if n < 2 or m == 0:
        return math.inf
    i, j = np.triu_indices(n, 1)
    d = tracks[:, i, :] - tracks[:, j, :]  # (M, P, 2)
    level = np.abs(alts[:, i] - alts[:, j]) < vertical_separation_m  # (M, P)
    dist = np.sqrt((d * d).sum(axis=2))
    best = float(np.where(level, dist, np.inf).min())
    if m > 1:
        d0, d1 = d[:-1], d[1:]
        e = d1 - d0
        ee = (e * e).sum(axis=2)
        s = np.clip(-(d0 * e).sum(axis=2) / np.where(ee > 0, ee, 1.0), 0.0, 1.0)
        closest = d0 + e * s[..., None]
        between = np.sqrt((closest * closest).sum(axis=2))
        best = min(best, float(np.where(level[:-1] | level[1:], between, np.inf).min()))
    return best


def _uniform_samples(veh: _Vehicle, limits: KinematicLimits, period_s: float, dt_s: float,
                     cap: int) -> int:
    """How many whole sample periods the vehicle will fly in uniform cruise from now.

    Uniform: flying straight at its cruise speed toward its target, outside braking distance
    (as :func:`sitl_mock.kinematics.cruise_step` requires). In GUIDED mode the strategy's quiet
    contract keeps re-issuing targets further along the same line, so only the alignment counts.
    """
    s = veh.state
    cruise = min(veh.speed, limits.speed_m_s)
    if veh.mode == "auto":
        if veh.index >= len(veh.path):
            return 0
        target = veh.path[veh.index]
    elif veh.mode == "guided":
        target = veh.target
    else:
        return 0
    ex, ey = target[0] - s.x_m, target[1] - s.y_m
    dist = math.hypot(ex, ey)
    if dist <= 1e-6:
        return 0
    if abs(s.vx_m_s - ex / dist * cruise) > 1e-6 or abs(s.vy_m_s - ey / dist * cruise) > 1e-6:
        return 0
    if veh.mode == "guided":
        return cap
    brake_m = cruise * cruise / (2.0 * limits.accel_m_s2) + cruise * dt_s
    return max(0, min(cap, int((dist - brake_m - cruise * dt_s) / (cruise * period_s))))


QUIET_CAP = 240
"""Longest quiet stretch looked ahead at once, in samples (2 minutes at T_s = 0.5 s)."""
QUIET_MIN = 4
"""Shortest look-ahead; it doubles after each fully quiet stretch."""


def simulate(
    config: ScenarioConfig,
    area: OperatingArea,
    users: UserField,
    *,
    algorithm: str = "sweep-search",
    seed: int | None = None,
    time_limit_s: float | None = None,
    dt_s: float = DT_S,
    timeline_period_s: float = TIMELINE_PERIOD_S,
    plan: FleetPlan | None = None,
    quiet_stretches: bool = True,
    start_m: Sequence[Vec] | None = None,
    deployment_method: str = "union",
    found_so_far: str = "ranked",
    return_after_s: float | None = None,
) -> SimulationResult:
    """Run one scenario to ``time_limit_s`` (default ``config.time_limit_s``).

    Sweep and search ends early once every drone has reached its deployment spot; the timeline
    is then continued to the time limit with the final deployment (nothing changes any more).

    ``quiet_stretches``: while a drone cruises straight with nobody near, its next samples are
    counted in one k-d tree query and handed to its strategy's ``quiet`` (which consumes them
    exactly as ``step`` would, up to the first one that changes anything); the vehicle moves in
    closed form. False steps every sample (the reference the tests compare against).

    ``start_m``: where each drone starts (local metres, one per drone); default the launch
    point, drones :data:`LAUNCH_SPACING_M` apart toward the area's centre.

    ``deployment_method``: ``union`` (default) or ``ranked``, see :data:`DEPLOYMENTS`.

    ``found_so_far``: the timeline's deployment before the sweep's end: ``ranked`` (default,
    the paper's: the best spots reported so far) or ``union`` (what the control center would
    choose now from every sample so far, :class:`mission.deployment_so_far.DeploymentSoFar`;
    a few refits of the density per run, so ~2-5x the run's CPU).

    ``return_after_s`` (default the config's ``fleet.return_after_s``): once deployed, hover
    that long, then fly home in layers and land in turn (:mod:`mission.recovery`); the run
    ends when every drone is down. None: it ends once deployed.
    """
    if return_after_s is None:
        return_after_s = config.fleet.return_after_s
    if deployment_method not in DEPLOYMENTS:
        raise InvalidConfig("deployment", f"unknown method {deployment_method!r}",
                            f"use one of {', '.join(DEPLOYMENTS)}")
    if found_so_far not in DEPLOYMENTS:
        raise InvalidConfig("found_so_far", f"unknown method {found_so_far!r}",
                            f"use one of {', '.join(DEPLOYMENTS)}")
    seed = config.seed if seed is None else seed
    limit = config.time_limit_s if time_limit_s is None else time_limit_s
    if not limit > 0 or not math.isfinite(limit):
        raise InvalidConfig("--time-limit", f"must be > 0, got {limit}", "give seconds > 0")
    plan = fleet_plan(config, area) if plan is None else plan
    strategies = make_strategies(algorithm, config, plan, seed)
    n = len(plan.drones)
    radius = plan.coverage_radius_m
    period = config.search.sample_period_s
    f = config.fleet
    limits = KinematicLimits(speed_m_s=f.speed_m_s, accel_m_s2=f.max_accel_m_s2)
    alt = plan.altitude_m
    acceptance = f.acceptance_radius_m
    av = config.avoidance
    starts = list(_launch_points(plan) if start_m is None else start_m)
    # The control center's launch procedure (mission.launch): drones starting within d_safe
    # of each other transit to their first lanes in climb-out layers (the climb is not flown).
    layers = [slot.climb_out_alt_m for slot in launch_slots(
        starts, alt_m=alt, d_safe_m=av.d_safe_m, vertical_separation_m=av.vertical_separation_m,
        paths_m=[d.path_m for d in plan.drones], clearance_m=av.d_safe_m + av.margin_m)]
    vehicles = [
        _Vehicle(KinematicState(x_m=x, y_m=y, alt_m=layer), d.path_m, f.speed_m_s)
        for (x, y), d, layer in zip(starts, plan.drones, layers, strict=True)
    ]
    avoid_range = av.d_safe_m + av.margin_m + 2.0 * f.speed_m_s * av.horizon_s
    ranges = [max(avoid_range, getattr(s, "neighbour_range_m", 0.0)) for s in strategies]
    max_range = max(ranges)
    vsep = av.vertical_separation_m
    closing_per_sample_m = 2.0 * limits.speed_m_s * period
    sweep = algorithm == "sweep-search" or algorithm in SWEEP_VARIANTS
    tree = users.tree

    detected: tuple[Spot, ...] = ()
    candidates: list[Spot] = []
    spots_version = 0
    deployment: tuple[Vec, ...] = ()
    deployment_version = -1
    served = 0
    timeline: list[TimelinePoint] = []
    next_timeline = 0.0
    sweep_done_s: float | None = None
    deployed_all = False
    estimated: float | None = None
    # The deployment found so far, by union coverage on the samples so far (issue 10).
    so_far = DeploymentSoFar(drones=n, radius_m=radius, area=plan.area.polygon_m,
                             threshold_users=config.search.threshold_users) if (
        found_so_far == "union") else None
    fed = [0] * n  # samples handed to so_far, per drone
    balance = sweep and config.search.balance
    # the deployment's second round, once (mission.verification)
    verify = (sweep and deployment_method == "union" and config.search.verify_deployment
              and config.search.refine_deployment)
    second_round_flown = False
    next_balance = [0.0] * n  # when a drone whose path is flown looks for lanes to take
    first_lane = [len(d.route_m) for d in plan.drones]  # its path's first sweep waypoint
    handovers: list[tuple[float, Handover]] = []

    steps = int(math.floor(limit / period + 1e-9))
    # Per drone: x, y, speed at every sample so far; a quiet stretch fills them ahead.
    xs: list[list[float]] = [[] for _ in range(n)]
    ys: list[list[float]] = [[] for _ in range(n)]
    zs: list[list[float]] = [[] for _ in range(n)]  # altitude
    vs: list[list[float]] = [[] for _ in range(n)]
    cs: list[list[int]] = [[] for _ in range(n)]  # user count at each sample
    resume = [0] * n  # drone i is in a quiet stretch while k < resume[i]
    stretch_v: list[Vec] = [(0.0, 0.0)] * n
    look = [QUIET_MIN] * n
    retry_at = [0] * n
    vel: list[Vec] = [(0.0, 0.0)] * n
    others = [[j for j in range(n) if j != i] for i in range(n)]
    in_flight: dict[int, SearchInFlight] = {}  # drone -> the search it flies
    holds: dict[int, SeparationOrder] = {}  # the control center's separation holds
    held = 0  # holds given
    deployed_at: float | None = None
    recovery: list[ReturnSlot] = []
    phases: list[list[tuple[float, str]]] = [[] for _ in range(n)]
    home_zone = 2.0 * acceptance  # not judged this near home (gcs.separation_monitor)
    # No hold can be due while every pair is farther apart than two drones closing at full
    # speed cover in ACT_WITHIN_S beyond d_safe: the monitor is skipped then (a hot path).
    hold_reach2 = (av.d_safe_m + 2.0 * limits.speed_m_s * ACT_WITHIN_S) ** 2
    pairs = list(itertools.combinations(range(n), 2))
    cruise = f.speed_m_s
    t = 0.0
    k = 0
    while True:
        t = k * period
        active = [i for i in range(n) if k >= resume[i]]
        for i in active:
            st = vehicles[i].state
            xs[i].append(st.x_m)
            ys[i].append(st.y_m)
            zs[i].append(st.alt_m)
            vs[i].append(math.hypot(st.vx_m_s, st.vy_m_s))
            vel[i] = (st.vx_m_s, st.vy_m_s)
        if active:
            for i in range(n):
                if k < resume[i]:
                    vel[i] = stretch_v[i]
            px_all = [xs[i][k] for i in range(n)]
            py_all = [ys[i][k] for i in range(n)]
            pz_all = [zs[i][k] for i in range(n)]
            counts = tree.query_ball_point([(px_all[i], py_all[i]) for i in active], radius,
                                           return_length=True).tolist()
            for i, c in zip(active, counts, strict=True):
                cs[i].append(c)
        else:
            counts = []
        if active and n > 1 and (holds or any(
                (px_all[i] - px_all[j]) ** 2 + (py_all[i] - py_all[j]) ** 2 < hold_reach2
                for i, j in pairs)):
            held += _keep_apart(strategies, holds, [DroneState(
                drone=i, position_m=(px_all[i], py_all[i]), velocity_m_s=vel[i],
                alt_m=pz_all[i], near_home=math.dist((px_all[i], py_all[i]), starts[i])
                <= home_zone, phase=strategies[i].phase) for i in range(n)], av, alt)
        # Decisions of the drones not in a quiet stretch.
        for i, users_now in zip(active, counts, strict=True):
            strategy, veh = strategies[i], vehicles[i]
            px, py = px_all[i], py_all[i]
            r2 = ranges[i] * ranges[i]
            d2 = [(px_all[j] - px) ** 2 + (py_all[j] - py) ** 2 for j in others[i]]
            near = [j for j, dd in zip(others[i], d2, strict=True) if dd < r2]
            # as the agents see them (gcs.agent.FleetBus.neighbours): not those a vertical
            # separation above or below
            neighbours = tuple(Track(position_m=(px_all[j], py_all[j]), velocity_m_s=vel[j])
                               for j in near if abs(pz_all[j] - pz_all[i]) < vsep)
            searching = tuple(sf for j, sf in in_flight.items() if j != i)
            obs = Observation(t_s=t, position_m=(px, py), velocity_m_s=vel[i], users=users_now,
                              path_index=veh.index, detected=detected, neighbours=neighbours,
                              searching=searching)
            decision = strategy.step(obs)
            # at once: a drone stepped next in this sample defers to a search begun now
            sf = getattr(strategy, "search_in_flight", None)
            if sf is None:
                in_flight.pop(i, None)
            else:
                in_flight[i] = sf
            if decision.reports:
                detected = detected + decision.reports
                spots_version += 1
            if decision.candidates:
                candidates.extend(decision.candidates)
                spots_version += 1
            veh.apply(decision.command, cruise)
            if not phases[i] or phases[i][-1][1] != strategy.phase:
                phases[i].append((t, strategy.phase))
            if not quiet_stretches or near or k >= steps or k < retry_at[i]:
                continue
            # Look ahead: samples k+1..k+m flown uniformly, nobody able to come near.
            far = math.sqrt(min(d2)) if d2 else math.inf
            m_near = QUIET_CAP if far == math.inf else int(
                (far - max_range) / closing_per_sample_m) - 1
            m = min(m_near, look[i], steps - k)
            if m < 2:
                continue
            m = min(m, _uniform_samples(veh, limits, period, dt_s, QUIET_CAP) - 1,
                    int(min(strategy.quiet_horizon_s(t) / period, QUIET_CAP)))
            if m < 2:
                continue
            st = veh.state
            x0, y0, dx, dy = st.x_m, st.y_m, st.vx_m_s * period, st.vy_m_s * period
            ahead = [(x0 + dx * q, y0 + dy * q) for q in range(1, m + 2)]
            n_ahead = tree.query_ball_point(ahead[:m], radius, return_length=True).tolist()
            used = strategy.quiet([(k + q) * period for q in range(1, m + 1)], ahead[:m],
                                  n_ahead, (st.vx_m_s, st.vy_m_s), veh.index, detected)
            # Look further next time after a fully quiet stretch, less far after a short one.
            look[i] = min(QUIET_CAP, 2 * look[i]) if used == m else max(QUIET_MIN, used)
            if used <= 0:
                retry_at[i] = k + QUIET_MIN  # nothing quiet here: do not look again at once
                continue
            # Samples k+1..k+used are consumed; the vehicle is at sample k+used+1 next.
            stretch_v[i] = (st.vx_m_s, st.vy_m_s)
            resume[i] = k + used + 1
            xs[i].extend(p[0] for p in ahead[:used])
            ys[i].extend(p[1] for p in ahead[:used])
            zs[i].extend([st.alt_m] * used)
            vs[i].extend([math.hypot(st.vx_m_s, st.vy_m_s)] * used)
            cs[i].extend(n_ahead[:used])
            x, y = ahead[used]
            veh.state = KinematicState(x_m=x, y_m=y, alt_m=st.alt_m, vx_m_s=st.vx_m_s,
                                       vy_m_s=st.vy_m_s, vz_m_s=0.0)

        # Balanced sweeps (mission.balance): a drone whose path is flown takes over the end of
        # a sweeping drone's path, if that ends the sweep earlier (as the control center does:
        # only a drone that sweeps, not one in a search, is cut).
        if balance and sweep_done_s is None:
            for i in active:
                if strategies[i].phase != "done" or t < next_balance[i]:
                    continue
                next_balance[i] = t + BALANCE_RECHECK_S
                handover = plan_handover(
                    _progress(i, vehicles[i], first_lane[i]),
                    [_progress(j, vehicles[j], first_lane[j]) for j in range(n)
                     if j != i and strategies[j].phase == "sweep"],
                    speed_m_s=f.speed_m_s, no_fly=plan.area.nofly)
                if handover is None:
                    continue
                d = handover.donor
                strategies[d].cut_path(handover.donor_path_m)
                vehicles[d].path = strategies[d].path_m
                strategies[i].sweep_more(handover.helper_path_m)
                vehicles[i].path = strategies[i].path_m
                vehicles[i].index = 0
                first_lane[i] = handover.lanes_from
                next_balance[i] = 0.0
                handovers.append((t, handover))

        # Control center: end of sweep -> rank, assign, deploy.
        if sweep and active and sweep_done_s is None and all(
            s.phase == "done" for s in strategies
        ):
            sweep_done_s = t
            pos = [(xs[i][k], ys[i][k]) for i in range(n)]
            if deployment_method == "union":
                sample_m = np.column_stack([np.concatenate([xs[i][: k + 1] for i in range(n)]),
                                            np.concatenate([ys[i][: k + 1] for i in range(n)])])
                sample_users = np.concatenate([cs[i][: k + 1] for i in range(n)])
                union, est = union_deployment(sample_m, sample_users, n, radius,
                                              area=plan.area.polygon_m)
                ranked = deployment_from(detected, candidates, n, radius)
                chosen, estimated, _ = counted_or_union(
                    union, [(s.position_m, s.users) for s in ranked],
                    disjoint_sampled_spots(sample_m, sample_users, n, radius), est, radius)
                targets = list(chosen)
            else:
                targets = [c.position_m for c in deployment_from(detected, candidates, n, radius)]
                estimated = None
            _deploy(strategies, pos, targets, plan, config)
            log.debug("sweep done at %.1f s: deploying to %d spots", t, len(targets))

        # Timeline.
        if t >= next_timeline - 1e-9 or sweep_done_s == t:
            key = spots_version
            if so_far is not None and sweep_done_s is None:
                for i in range(n):
                    so_far.add(i, np.column_stack([xs[i][fed[i]: k + 1], ys[i][fed[i]: k + 1]]),
                               cs[i][fed[i]: k + 1])
                    fed[i] = k + 1
                key = -3  # re-chosen as the samples come in
            if deployment_version != key or key == -3 or sweep_done_s is not None:
                if sweep_done_s is not None:  # the drones' spots, as their refinements climb
                    new = tuple(p for p in (s.deployed_spot_m for s in strategies)
                                if p is not None)
                else:
                    ranked = deployment_from(detected, candidates, n, radius)
                    new = tuple(c.position_m for c in ranked) if so_far is None else (
                        so_far.current(t, [(c.position_m, c.users) for c in ranked]))
                if new != deployment:
                    deployment = new
                    served = served_users(users.users_m, np.asarray(deployment).reshape(-1, 2),
                                          radius)
                deployment_version = key
            timeline.append(TimelinePoint(t_s=t, deployment_m=deployment, served=served))
            if t >= next_timeline - 1e-9:
                next_timeline += timeline_period_s

        if recovery:
            landed = [strategies[i].phase == "landing" and zs[i][-1] <= LANDED_ALT_M
                      for i in range(n)]
            if all(landed):
                break
            for i in landing_turns({i: s.phase for i, s in enumerate(strategies)},
                                   dict(enumerate(pz_all)), dict(enumerate(recovery)),
                                   {i for i in range(n) if landed[i]},
                                   vertical_separation_m=vsep):
                strategies[i].land()
        elif sweep_done_s is not None and active and all(
            s.phase in ("deployed", "done") for s in strategies
        ):
            if verify:  # the deployment's second round, once (mission.verification)
                verify = False
                second_round_flown = _second_round(strategies, [*detected, *candidates], k,
                                                   xs, ys, cs, plan, config)
            if second_round_flown and any(s.phase == "deploying" for s in strategies):
                pass  # sent on to better spots just now
            elif return_after_s is None:
                deployed_all = True
                break
            else:
                deployed_at = t if deployed_at is None else deployed_at
                if t >= deployed_at + return_after_s:  # recovery (mission.recovery)
                    recovery = recovery_slots(
                        [(xs[i][k], ys[i][k]) for i in range(n)], starts, alt_m=alt,
                        d_safe_m=av.d_safe_m, clearance_m=av.d_safe_m + av.margin_m,
                        vertical_separation_m=vsep)
                    for i, slot in enumerate(recovery):
                        strategies[i].return_home(starts[i], slot.return_alt_m)
        if k == steps:
            break
        for i in active:
            if resume[i] <= k:
                # the climb-out layer until the first waypoint, then the sweep altitude
                target_alt = layers[i] if vehicles[i].index == 0 else alt
                vehicles[i].advance(period, dt_s, limits, target_alt, acceptance)
        # Every drone in a quiet stretch: nothing happens until one ends or a timeline point.
        k_next = min(min(resume), steps, math.ceil(next_timeline / period - 1e-9))
        k = max(k + 1, k_next)

    ended = t
    if deployed_all:  # nothing changes any more: carry the timeline to the limit
        while next_timeline <= limit + 1e-9:
            timeline.append(TimelinePoint(t_s=next_timeline, deployment_m=deployment,
                                          served=served))
            next_timeline += timeline_period_s

    tracks = np.stack([np.column_stack([xs[i][: k + 1], ys[i][: k + 1]]) for i in range(n)],
                      axis=1)
    alts = np.column_stack([zs[i][: k + 1] for i in range(n)])
    speeds = np.column_stack([vs[i][: k + 1] for i in range(n)])
    found = _clusters_found(users, deployment, radius)
    return SimulationResult(
        algorithm=algorithm, seed=seed, drones=n, coverage_radius_m=radius,
        sample_period_s=period, time_limit_s=limit, timeline=tuple(timeline),
        spots=(*detected, *candidates), clusters_found=found, sweep_done_s=sweep_done_s,
        ended_s=ended, final_deployment_m=deployment, tracks_t_s=period * np.arange(k + 1),
        tracks_m=tracks, speeds_m_s=speeds, max_speed_m_s=float(speeds.max()),
        tracks_alt_m=alts, min_separation_m=_min_separation(tracks, alts, vsep),
        encounters=sum(getattr(s, "encounters", 0) for s in strategies),
        skipped_encounters=sum(getattr(s, "skipped", 0) for s in strategies),
        deferred_encounters=sum(getattr(s, "deferred", 0) for s in strategies),
        separation_holds=held,
        handovers=tuple(handovers),
        plan=plan,
        sample_users=np.column_stack([np.asarray(cs[i][: k + 1], dtype=np.int64)
                                      for i in range(n)]),
        estimated_served=estimated,
        deployment_method=deployment_method if sweep else "ranked",
        second_round=second_round_flown,
        phase_changes=tuple(tuple(p) for p in phases),
    )


def _deploy(strategies: Sequence[StrategyBase], positions_m: Sequence[Vec],
            targets_m: Sequence[Vec], plan: FleetPlan, config: ScenarioConfig) -> None:
    """The control center's deployment orders: the flight in layers to ``targets_m`` and, when
    configured, each spot's refinement."""
    av = config.avoidance
    # A spot inside a no-fly zone is moved to the nearest allowed point (issue 11).
    targets = [plan.area.nofly.nearest_allowed(p) for p in targets_m]
    flight = plan_deployment_flight(positions_m, targets, alt_m=plan.altitude_m,
                                    clearance_m=av.d_safe_m + av.margin_m,
                                    vertical_separation_m=av.vertical_separation_m)
    refinements = deployment_refinements(flight.orders, plan.coverage_radius_m, plan.area) if (
        config.search.refine_deployment) else [None] * len(strategies)
    for i, order in enumerate(flight.orders):
        if order is not None:
            strategies[i].deploy(order.spot_m, order.transit_alt_m, refinements[i])


def _second_round(strategies: Sequence[StrategyBase], reports: Sequence[Spot], k: int,
                  xs: Sequence[Sequence[float]], ys: Sequence[Sequence[float]],
                  cs: Sequence[Sequence[int]], plan: FleetPlan, config: ScenarioConfig) -> bool:
    """The deployment's second round (:func:`mission.verification.second_round`) once every
    drone has refined its spot, on ``reports`` (the searches' spots) and every sample up to
    sample ``k``: True if the fleet was sent to better spots."""
    deployed = [(s.deployed_spot_m, s.deployed_users) for s in strategies
                if s.deployed_spot_m is not None]
    n, radius = len(deployed), plan.coverage_radius_m
    ranked = [(s.position_m, s.users) for s in deployment_from(reports, [], n, radius)]
    samples_m = np.column_stack([np.concatenate([x[: k + 1] for x in xs]),
                                 np.concatenate([y[: k + 1] for y in ys])])
    sample_users = np.concatenate([c[: k + 1] for c in cs])
    moved = second_round(deployed, ranked, samples_m, sample_users, radius,
                         area=plan.area.polygon_m)
    if moved is None:
        return False
    log.debug("second round: %.0f users counted, %.0f on offer", moved[2], moved[1])
    _deploy(strategies, [(x[k], y[k]) for x, y in zip(xs, ys, strict=True)], moved[0], plan,
            config)
    return True


def _keep_apart(strategies: Sequence[StrategyBase], holds: dict[int, SeparationOrder],
                states: list[DroneState], av: AvoidanceConfig, alt_m: float) -> int:
    """The control center's separation monitor acting (:func:`mission.separation
    .separation_orders`): holds given and released as the onboard agents take them; returns
    how many were given."""
    new = separation_orders(states, holds, d_safe_m=av.d_safe_m,
                            clearance_m=av.d_safe_m + av.margin_m,
                            vertical_separation_m=av.vertical_separation_m,
                            act_within_s=ACT_WITHIN_S, alt_m=alt_m)
    released, given = changed_orders(holds, new)
    for k in released:
        strategies[k].release()
    for order in given:
        strategies[order.drone].hold(order.position_m, order.alt_m)
    holds.clear()
    holds.update(new)
    return len(given)


def _clusters_found(users: UserField, deployment: tuple[Vec, ...], radius_m: float) -> int:
    """True clusters of which the deployment serves at least 99 % (DESIGN.md erratum 6)."""
    if len(users.clusters_m) == 0 or not deployment:
        return 0
    pts = users.users_m
    dep = np.asarray(deployment).reshape(-1, 2)
    found = 0
    for c in users.clusters_m:
        member = np.hypot(pts[:, 0] - c[0], pts[:, 1] - c[1]) <= users.cluster_radius_m
        members = pts[member]
        if len(members) == 0:
            continue
        d = np.hypot(members[:, None, 0] - dep[None, :, 0], members[:, None, 1] - dep[None, :, 1])
        if (d <= radius_m).any(axis=1).mean() >= 0.99:
            found += 1
    return found
