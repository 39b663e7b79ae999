"""What every strategy shares: PCA collision avoidance on top of the nominal command, and the
control center's final deployment order.

Avoidance (seed section 3.3, corrected per DESIGN.md errata 1-5, in :mod:`mission.avoidance`):
when a neighbour's closest approach is predicted within the horizon and closer than d_safe, the
drone leaves its nominal command for a short GUIDED detour flown at the velocity V + d_VS / tau
(erratum 4), held until the closest approach has passed (at most the horizon, see
:meth:`StrategyBase._avoid`), then resumes. The detour is a :class:`GoTo` target a little
ahead along that velocity, so an autopilot flies it unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

from mission.avoidance import Track, avoidance_offsets, avoidance_velocity
from mission.config import AvoidanceConfig
from mission.deployment import Spot
from mission.nofly import EMPTY, NoFly
from mission.spot_refinement import SpotRefinement
from mission.strategies.observation import Command, Decision, GoTo, Land, Observation, Vec

TRIGGER_MARGIN_SHARE = 0.5
"""A conflict is a predicted pass closer than d_safe plus this share of the margin."""
OVER_HOME_SPEED_M_S = 0.5
"""A returning drone slower than this within the acceptance radius of home waits over it."""
DETOUR_LEAD_S = 5.0
"""The detour target lies this many seconds of flight ahead along the avoidance velocity."""
SETTLE_SAMPLES = 2
"""A spot's count is the second user count taken within the acceptance radius of it: the first
may have been counted while the drone was still closing in (the count lags the position)."""


class StrategyBase:
    """Deployment order and PCA detours around the nominal command of a concrete strategy."""

    def __init__(self, *, drone: int, speed_m_s: float, avoidance: AvoidanceConfig,
                 acceptance_m: float = 5.0, no_fly: NoFly | None = None) -> None:
        self.drone = drone
        # Every GUIDED course goes round these (:meth:`_around`); spots inside are moved out.
        self.no_fly = EMPTY if no_fly is None else no_fly
        self.speed_m_s = speed_m_s
        self.avoidance = avoidance
        self.acceptance_m = acceptance_m
        self._deploy_to: Vec | None = None
        self._deploy_alt_m: float | None = None
        self._deployed = False
        self._on_spot = False  # reached the spot once (it then flies at the mission altitude)
        self._refinement: SpotRefinement | None = None
        self._settle = 0  # user counts taken at the refinement's current target
        self._hold: tuple[Vec, float] | None = None  # the control center's separation hold
        self._home: tuple[Vec, float] | None = None  # recovery: home and the altitude to wait at
        self._landing = False
        self._over_home = False
        self._detour_v: Vec | None = None
        self._detour_until_s = -math.inf
        self.detoured = False  # set by every detour; a strategy clears it once back on course

    # --- to be provided by a strategy -----------------------------------------------------------

    @property
    def search_phase(self) -> str:
        raise NotImplementedError

    def decide(self, obs: Observation) -> tuple[Command, tuple[Spot, ...]]:
        """The nominal command (no avoidance) and the spots to report."""
        raise NotImplementedError

    def quiet(self, t_s: Sequence[float], positions_m: Sequence[Vec], users: Sequence[int],
              velocity_m_s: Vec, path_index: int, detected: tuple[Spot, ...] = ()) -> int:
        """Consume the leading samples of a stretch on which this drone would keep its course.

        The samples are what :meth:`step` would get next, one observation each, with the vehicle
        flying uniformly (same velocity, same mission waypoint) and no neighbour near. Returns
        how many of them (from the first) :meth:`step` would answer with the same course and no
        report (FollowMission unchanged, or a GoTo further along the same line) and leaves the
        strategy exactly as those steps would. The fast simulator uses it to skip quiet
        stretches; the onboard agent never needs it. The default consumes none.
        """
        return 0

    def quiet_horizon_s(self, t_s: float) -> float:
        """No stretch from ``t_s`` can be quiet for longer than this (e.g. a steering time)."""
        return math.inf

    def _can_be_quiet(self) -> bool:
        return (self._deploy_to is None and self._detour_v is None and not self.detoured
                and self._hold is None and self._home is None)

    def take_candidates(self) -> tuple[Spot, ...]:
        """Deployment candidates gathered since the last step (none by default)."""
        return ()

    # --- shared -----------------------------------------------------------------------------------

    @property
    def phase(self) -> str:
        if self._landing:
            return "landing"
        if self._home is not None:
            return "over home" if self._over_home else "homebound"
        if self._deploy_to is not None:
            return "deployed" if self._deployed else "deploying"
        return self.search_phase

    @property
    def avoiding(self) -> bool:
        return self._detour_v is not None

    def deploy(self, position_m: Vec, transit_alt_m: float | None = None,
               refinement: SpotRefinement | None = None) -> None:
        """Fly to the deployment spot, at ``transit_alt_m`` above home when given (its layer,
        :mod:`mission.deployment_flight`), and hover there at the mission's altitude; with a
        ``refinement`` (of this spot, :mod:`mission.spot_refinement`), climb the user count
        from there first and hover at the best point it found."""
        self._deploy_to = self.no_fly.nearest_allowed((float(position_m[0]),
                                                       float(position_m[1])))
        self._deploy_alt_m = transit_alt_m
        self._deployed = self._on_spot = False
        self._refinement = refinement
        self._settle = 0

    @property
    def deployed_spot_m(self) -> Vec | None:
        """Where this drone will hover once deployed: its spot, or the best point its
        refinement has found so far."""
        if self._refinement is not None:
            return self._refinement.best_m
        return self._deploy_to

    @property
    def deployed_users(self) -> int | None:
        """The users this drone counted at :attr:`deployed_spot_m`, once its refinement
        measured it (None without a refinement)."""
        return None if self._refinement is None else self._refinement.best_users

    def hold(self, position_m: Vec, alt_m: float) -> None:
        """Climb to ``alt_m`` above home until :meth:`release` (the control center keeping two
        drones apart, :func:`mission.separation.separation_orders`): a GUIDED course (a
        transit, an arc, the way to a spot) goes on at that altitude; a mission flown in AUTO,
        whose items set the altitude, stops at ``position_m`` meanwhile and goes on from there."""
        self._hold = ((float(position_m[0]), float(position_m[1])), float(alt_m))

    def release(self) -> None:
        self._hold = None

    def return_home(self, home_m: Vec, alt_m: float) -> None:
        """Recovery (:mod:`mission.recovery`): fly home at ``alt_m`` above it and wait there
        for :meth:`land`; whatever the strategy was doing ends."""
        self._home = ((float(home_m[0]), float(home_m[1])), float(alt_m))
        self._over_home = False

    def land(self) -> None:
        """Land where the drone is (its turn at its launch site has come)."""
        self._landing = True

    def step(self, obs: Observation) -> Decision:
        if self._landing:
            return Decision(command=Land())  # no detour: it goes straight down over its home
        if self._home is not None:
            (hx, hy), alt = self._home
            # there and stopped: it lands where it is, so not still coasting at 5 m off
            if math.dist(obs.position_m, (hx, hy)) <= self.acceptance_m and math.hypot(
                    *obs.velocity_m_s) <= OVER_HOME_SPEED_M_S:
                self._over_home = True
            command: Command = GoTo(position_m=(hx, hy), speed_m_s=self.speed_m_s, alt_m=alt)
            reports: tuple[Spot, ...] = ()
        elif self._deploy_to is not None:
            command = GoTo(position_m=self._deployment_target(obs), speed_m_s=self.speed_m_s,
                           alt_m=None if self._on_spot else self._deploy_alt_m)
            reports = ()
        else:
            command, reports = self.decide(obs)
        command = self._around(obs, command)
        if self._hold is not None:
            (hx, hy), alt = self._hold
            if isinstance(command, GoTo):
                command = replace(command, alt_m=max(alt, command.alt_m or alt))
            else:
                command = GoTo(position_m=(hx, hy), speed_m_s=self.speed_m_s, alt_m=alt)
        if obs.neighbours or self._detour_v is not None:
            command = self._avoid(obs, command)
        return Decision(command=command, reports=reports, candidates=self.take_candidates())

    def _deployment_target(self, obs: Observation) -> Vec:
        """Where the deployment flies next: the spot, then the refinement's probes, then the
        best of them; deployed once there."""
        assert self._deploy_to is not None
        ref = self._refinement
        target = self._deploy_to if ref is None or not self._on_spot else ref.target_m
        if math.dist(obs.position_m, target) > self.acceptance_m:
            return target
        self._on_spot = True
        if ref is None or ref.done:
            self._deployed = True
            return target
        if obs.users is not None:
            self._settle += 1
            if self._settle >= SETTLE_SAMPLES:
                self._settle = 0
                ref.measured(obs.users)
        return ref.target_m

    def _around(self, obs: Observation, command: Command) -> Command:
        """A GoTo whose straight leg would cross a no-fly zone flies to the first corner of
        the shortest path round it instead (issue 11); the next sample goes on from there."""
        if not isinstance(command, GoTo) or not self.no_fly.zones_m:
            return command
        if self.no_fly.clear(obs.position_m, command.position_m):
            return command
        via = self.no_fly.path(obs.position_m, self.no_fly.nearest_allowed(command.position_m))
        return replace(command, position_m=via[0]) if via else command

    def _avoid(self, obs: Observation, command: Command) -> Command:
        """Replace ``command`` by a detour while a conflict is predicted (eq. 17-23, errata)."""
        me = Track(position_m=obs.position_m, velocity_m_s=obs.velocity_m_s)
        cfg = self.avoidance
        worst = None
        near_m = cfg.d_safe_m + cfg.margin_m
        for other in obs.neighbours:
            # The horizon ignores far-future conflicts; a neighbour already within
            # d_safe + margin (e.g. converging slowly side by side) is acted on whenever.
            close = math.dist(obs.position_m, other.position_m) < near_m
            # Acted on from d_safe + margin / 2, aiming at d_safe + margin still: acted on only
            # below d_safe (eq. 17), a pass predicted at 30.5 m was left alone and a step's lag
            # took drones converging in transit to 29.5-29.9 m (simulator, 300 fields, 2-8
            # drones); from 35 m the closest was 34.9 m.
            av = avoidance_offsets(me, other, d_safe_m=cfg.d_safe_m + TRIGGER_MARGIN_SHARE
                                   * cfg.margin_m, margin_m=(1.0 - TRIGGER_MARGIN_SHARE)
                                   * cfg.margin_m,
                                   horizon_s=math.inf if close else cfg.horizon_s)
            if av is not None and (worst is None or av.tau_s < worst.tau_s):
                worst = av
        if worst is not None:
            # The offset is reached, and the detour held, by min(tau, horizon), not by tau.
            # Two drones flying alike (side by side from one launch point, or on one search arc)
            # have c ~ 0, so tau = -(d . c) / (c . c) is huge (thousands of seconds) while d_p,
            # and so the offsets, stay finite: V + d_VS / tau was then V itself, and holding it
            # until t + tau froze both drones on their current velocity (their mission ignored)
            # for most of the flight, kilometres out of the area: a mutual lock that never
            # resolved. Reaching the offset sooner than tau only passes wider (the commanded
            # velocities still add up to the d_safe + margin pass, eq. 18-20), a finite hold
            # expires, and a conflict still predicted then is simply acted on again. Kept as
            # the paper has it, and deliberately: both drones predict from the same shared
            # tracks (their current velocities) and split the offset, so each computing alone
            # gets its half of one plan, on opposite sides (tests/unit/mission/test_avoidance).
            # Tried and dropped: predicting from the drone's nominal (commanded) velocity, or
            # a right-of-way by drone index -- the neighbour cannot see my intent nor (a Track
            # has no identity) my index, so the two halves no longer add up; with drones
            # turning together in a tight group that came as close as 10 m.
            tau = min(worst.tau_s, cfg.horizon_s)
            if math.hypot(*worst.offset_a_m) > 1e-9:
                self._detour_v = avoidance_velocity(obs.velocity_m_s, worst.offset_a_m,
                                                    tau, self.speed_m_s)
            elif self._detour_v is None:  # my share is nil (I am the fast one): keep my velocity
                self._detour_v = obs.velocity_m_s
            self._detour_until_s = obs.t_s + tau
        elif obs.t_s >= self._detour_until_s:
            self._detour_v = None
        if self._detour_v is None:
            return command
        self.detoured = True
        vx, vy = self._detour_v
        speed = math.hypot(vx, vy)
        alt = command.alt_m if isinstance(command, GoTo) else None  # a detour keeps the layer
        if speed < 1e-6:
            return GoTo(position_m=obs.position_m, speed_m_s=self.speed_m_s, alt_m=alt)
        lead = DETOUR_LEAD_S * speed
        return GoTo(position_m=(obs.position_m[0] + vx / speed * lead,
                                obs.position_m[1] + vy / speed * lead), speed_m_s=speed,
                    alt_m=alt)
