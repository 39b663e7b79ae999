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
sweep and search, once every drone has finished its sweep, ranks the spots
(:func:`mission.deployment.choose_deployment`), assigns drones to them
(:func:`mission.deployment.assign_drones`) and sends them there. The timeline records, every
``timeline_period_s`` (10 s), the deployment found so far (the best <= N spots known then) and the
users it serves in the true user field (:func:`mission.deployment.served_users`).

Deterministic given the user field and the seed.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from mission.area import OperatingArea
from mission.avoidance import Track
from mission.channel import radius_and_altitude
from mission.config import ScenarioConfig
from mission.deployment import Spot, assign_drones, choose_deployment, served_users
from mission.errors import InvalidConfig
from mission.plan import FleetPlan, plan_fleet
from mission.strategies import (
    ALGORITHMS,
    AttractiveSearch,
    FollowMission,
    GoTo,
    Hold,
    Observation,
    RandomSearch,
    SweepSearch,
)
from mission.strategies.base import StrategyBase
from sitl_mock.kinematics import (
    KinematicLimits,
    KinematicState,
    cruise_step,
    step_to_position,
)
from sitl_mock.user_field import UserField

log = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
Vec = tuple[float, float]

DT_S = 0.1
TIMELINE_PERIOD_S = 10.0
LAUNCH_SPACING_M = 50.0
"""Drones start this far apart on a line from the launch point toward the area's centre."""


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
    min_separation_m: float  # closest two drones came (linear between samples)
    encounters: int
    skipped_encounters: int
    plan: FleetPlan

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

    __slots__ = ("state", "path", "mode", "index", "target", "speed", "last_cmd")

    def __init__(self, state: KinematicState, path: tuple[Vec, ...], speed: float) -> None:
        self.state = state
        self.path = path
        self.mode = "hold"
        self.index = 0
        self.target: Vec = state.position_m
        self.speed = speed
        self.last_cmd: object = None

    def apply(self, cmd: object, cruise_m_s: float) -> None:
        if cmd == self.last_cmd:
            return
        self.last_cmd = cmd
        if isinstance(cmd, FollowMission):
            if self.mode != "auto":  # entering AUTO at a waypoint; in AUTO, just continue
                self.mode = "auto"
                self.index = cmd.from_index
            self.speed = cruise_m_s
        elif isinstance(cmd, GoTo):
            self.mode = "guided"
            self.target = cmd.position_m
            self.speed = cmd.speed_m_s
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
                target = self.path[self.index]
                fast = cruise_step(self.state, target, alt_m, duration_s, dt_s, limits,
                                   self.speed)
                if fast is not None:
                    self.state = fast
                    return
                steps = max(1, round(duration_s / dt_s))
                h = duration_s / steps
                s = self.state
                acc2 = acceptance_m * acceptance_m
                for _ in range(steps):
                    s = step_to_position(s, target, alt_m, h, limits, self.speed)
                    if (s.x_m - target[0]) ** 2 + (s.y_m - target[1]) ** 2 <= acc2:
                        self.index += 1
                        if self.index >= len(self.path):
                            break
                        target = self.path[self.index]
                self.state = s
                return
        target = self.target
        fast = cruise_step(self.state, target, alt_m, duration_s, dt_s, limits, self.speed)
        if fast is not None:
            self.state = fast
            return
        steps = max(1, round(duration_s / dt_s))
        h = duration_s / steps
        s = self.state
        for _ in range(steps):
            s = step_to_position(s, target, alt_m, h, limits, self.speed)
        self.state = s


def _launch_points(plan: FleetPlan) -> list[Vec]:
    lx, ly = plan.drones[0].launch_m
    c = plan.area.polygon_m.centroid
    ux, uy = c.x - lx, c.y - ly
    norm = math.hypot(ux, uy) or 1.0
    ux, uy = ux / norm, uy / norm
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
                            **common) for d in plan.drones]
    vertices = [(float(x), float(y)) for x, y in plan.area.polygon_m.exterior.coords[:-1]]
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
                      speed_m_s=config.fleet.speed_m_s)


def _min_separation(tracks: FloatArray) -> float:
    """Smallest distance between any two drones, positions linear between samples."""
    m, n, _ = tracks.shape
    if n < 2 or m == 0:
        return math.inf
    i, j = np.triu_indices(n, 1)
    d = tracks[:, i, :] - tracks[:, j, :]  # (M, P, 2)
    best = float(np.sqrt((d * d).sum(axis=2)).min())
    if m > 1:
        d0, d1 = d[:-1], d[1:]
        e = d1 - d0
        ee = (e * e).sum(axis=2)
        s = np.clip(-(d0 * e).sum(axis=2) / np.where(ee > 0, ee, 1.0), 0.0, 1.0)
        closest = d0 + e * s[..., None]
        best = min(best, float(np.sqrt((closest * closest).sum(axis=2)).min()))
    return best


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
) -> SimulationResult:
    """Run one scenario to ``time_limit_s`` (default ``config.time_limit_s``).

    Sweep and search ends early once every drone has reached its deployment spot; the timeline
    is then continued to the time limit with the final deployment (nothing changes any more).
    """
    seed = config.seed if seed is None else seed
    limit = config.time_limit_s if time_limit_s is None else time_limit_s
    if not limit > 0 or not math.isfinite(limit):
        raise InvalidConfig("--time-limit", f"must be > 0, got {limit}", "give seconds > 0")
    plan = fleet_plan(config, area) if plan is None else plan
    strategies = make_strategies(algorithm, config, plan, seed)
    n = len(plan.drones)
    radius = plan.coverage_radius_m
    t_s_period = config.search.sample_period_s
    f = config.fleet
    limits = KinematicLimits(speed_m_s=f.speed_m_s, accel_m_s2=f.max_accel_m_s2)
    alt = plan.altitude_m
    acceptance = f.acceptance_radius_m
    vehicles = [
        _Vehicle(KinematicState(x_m=x, y_m=y, alt_m=alt), d.path_m, f.speed_m_s)
        for (x, y), d in zip(_launch_points(plan), plan.drones, strict=True)
    ]
    av = config.avoidance
    avoid_range = av.d_safe_m + av.margin_m + 2.0 * f.speed_m_s * av.horizon_s
    ranges = [max(avoid_range, getattr(s, "neighbour_range_m", 0.0)) for s in strategies]
    sweep = algorithm == "sweep-search"
    min_sep = radius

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

    steps = int(math.floor(limit / t_s_period + 1e-9))
    track_t: list[float] = []
    track_xy: list[list[float]] = []
    track_v: list[list[float]] = []
    t = 0.0
    for k in range(steps + 1):
        t = k * t_s_period
        states = [v.state for v in vehicles]
        pos = [s.position_m for s in states]
        counts = users.count_within(np.asarray(pos), radius).tolist()
        track_t.append(t)
        track_xy.append([c for p in pos for c in p])
        track_v.append([s.ground_speed_m_s for s in states])

        # Decisions.
        for i, (strategy, veh, st) in enumerate(zip(strategies, vehicles, states, strict=True)):
            neighbours: tuple[Track, ...] = ()
            px, py = pos[i]
            r2 = ranges[i] * ranges[i]
            near = [j for j in range(n) if j != i
                    and (pos[j][0] - px) ** 2 + (pos[j][1] - py) ** 2 < r2]
            if near:
                neighbours = tuple(Track(position_m=pos[j], velocity_m_s=states[j].velocity_m_s)
                                   for j in near)
            obs = Observation(t_s=t, position_m=pos[i], velocity_m_s=st.velocity_m_s,
                              users=counts[i], path_index=veh.index, detected=detected,
                              neighbours=neighbours)
            decision = strategy.step(obs)
            if decision.reports:
                detected = detected + decision.reports
                spots_version += 1
            if decision.candidates:
                candidates.extend(decision.candidates)
                spots_version += 1
            veh.apply(decision.command, f.speed_m_s)

        # Control center: end of sweep -> rank, assign, deploy.
        if sweep and sweep_done_s is None and all(s.phase == "done" for s in strategies):
            sweep_done_s = t
            chosen = choose_deployment([*detected, *candidates], n, min_separation_m=min_sep)
            targets = [c.position_m for c in chosen]
            for i, target_index in enumerate(assign_drones(pos, targets)):
                if target_index >= 0:
                    strategies[i].deploy(targets[target_index])
            log.debug("sweep done at %.1f s: deploying to %d spots", t, len(targets))

        # Timeline.
        if t >= next_timeline - 1e-9 or (sweep_done_s == t):
            if deployment_version != spots_version:
                chosen = choose_deployment([*detected, *candidates], n, min_separation_m=min_sep)
                new = tuple(c.position_m for c in chosen)
                if new != deployment:
                    deployment = new
                    served = served_users(users.users_m, np.asarray(deployment).reshape(-1, 2),
                                          radius)
                deployment_version = spots_version
            timeline.append(TimelinePoint(t_s=t, deployment_m=deployment, served=served))
            if t >= next_timeline - 1e-9:
                next_timeline += timeline_period_s

        if sweep_done_s is not None and all(
            s.phase in ("deployed", "done") for s in strategies
        ):
            deployed_all = True
            break
        if k == steps:
            break
        for veh in vehicles:
            veh.advance(t_s_period, dt_s, limits, alt, acceptance)

    ended = t
    if deployed_all:  # nothing changes any more: carry the timeline to the limit
        while next_timeline <= limit + 1e-9:
            timeline.append(TimelinePoint(t_s=next_timeline, deployment_m=deployment,
                                          served=served))
            next_timeline += timeline_period_s

    tracks = np.asarray(track_xy, dtype=float).reshape(len(track_t), n, 2)
    speeds = np.asarray(track_v, dtype=float).reshape(len(track_t), n)
    found = _clusters_found(users, deployment, radius)
    return SimulationResult(
        algorithm=algorithm, seed=seed, drones=n, coverage_radius_m=radius,
        sample_period_s=t_s_period, time_limit_s=limit, timeline=tuple(timeline),
        spots=(*detected, *candidates), clusters_found=found, sweep_done_s=sweep_done_s,
        ended_s=ended, final_deployment_m=deployment, tracks_t_s=np.asarray(track_t),
        tracks_m=tracks, speeds_m_s=speeds, max_speed_m_s=float(speeds.max()),
        min_separation_m=_min_separation(tracks),
        encounters=sum(getattr(s, "encounters", 0) for s in strategies),
        skipped_encounters=sum(getattr(s, "skipped", 0) for s in strategies),
        plan=plan,
    )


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
