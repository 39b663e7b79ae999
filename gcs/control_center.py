"""The ground control center: plan, upload, launch, supervise, take over, deploy, record.

For every drone (concurrently; a failing drone never stops the others):

1. upload its sweep mission (:func:`gcs.exports.drone_mission_items`, so what flies is what
   ``plan`` exports) and confirm it by download, take off, AUTO;
2. start its onboard agent (:class:`gcs.agent.Agent`), which runs the sweep-and-search strategy
   on the vehicle's clock and reports to the shared :class:`gcs.agent.FleetBus` (the 'detected'
   registry, broadcast to every agent at once).

Then supervise: a drone whose heartbeat stops (or whose battery runs low, or that never got
airborne) is lost; its neighbour (:func:`mission.takeover.choose_successor`) takes over the
unswept remainder of its sub-area (seed section 3.2: move the dividing line): the successor's
mission is re-uploaded as its remaining waypoints followed by the remainder's zigzag
(:func:`mission.takeover.takeover_path`). A drone given up for its silence that answers again
(a stalled autopilot, link or simulator) is adopted again (:meth:`ControlCenter._readopt`): its
heartbeat, mode, position and mission progress read afresh, the takeover of its strip undone
or kept, whichever flies less (:func:`mission.takeover.undo_on_return`); while no drone flies,
the run waits a while for one to come back. When every drone still flying has finished its sweep,
the deployment is chosen by union coverage (:func:`mission.coverage.union_deployment`: the user
density fitted to every USERS sample the in-process agents took and to every reported spot,
then the n spots that serve the most estimated users together; a remote agent's samples stay
aboard, so only its reported spots inform the fit), assigned with minimum total travel and
the drones flown there, each in the altitude layer that keeps the transits apart
(:func:`mission.deployment_flight.plan_deployment_flight`).

Everything is recorded as it happens: the state for a resume (:mod:`gcs.run_state`) on every
change, ``result.json`` (the timeline of DESIGN.md, every 10 s of mission time) and, through
the links, ``flight.tlog``, all through one :class:`gcs.run_outputs.RunOutputs`: an output
folder that fails (disk full, read-only) never stops the flight; what waits is written when it
can, and the result says what could not be. Mission time is vehicle time since each drone's
launch.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import json
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from gcs.agent import Agent, DroneTrack, FleetBus, cancel_and_wait, path_index_of_seq
from gcs.exports import drone_mission_items, launch_deg
from gcs.mission_client import same_mission
from gcs.run_outputs import RunOutputs
from gcs.run_state import (
    DroneRecord,
    RunState,
    SpotRecord,
    StateStore,
    TakeoverRecord,
)
from gcs.separation_monitor import SeparationMonitor
from gcs.user_count_watch import UserCountWatch
from gcs.vehicle import Vehicle
from mission.balance import BALANCE_RECHECK_S, Handover, SweepProgress, plan_handover
from mission.config import ScenarioConfig
from mission.coverage import (
    UnionDeployment,
    counted_or_union,
    disjoint_sampled_spots,
    union_deployment,
)
from mission.deployment import best_placement, choose_deployment, served_users
from mission.deployment_flight import plan_deployment_flight
from mission.errors import CommandRejected, LinkError, SweepSearchError
from mission.launch import launch_slots, with_climb_out
from mission.mission_items import MissionItem, sweep_mission
from mission.plan import FleetPlan
from mission.recovery import ReturnSlot, landing_turns, recovery_slots
from mission.separation import SeparationOrder
from mission.spot_refinement import deployment_refinements
from mission.strategies import SweepSearch
from mission.takeover import choose_successor, takeover_path, undo_on_return, unswept_remainder
from mission.verification import second_round

log = logging.getLogger(__name__)

Vec = tuple[float, float]
TIMELINE_PERIOD_S = 10.0
SUPERVISE_PERIOD_S = 0.05  # wall seconds between supervisor passes
LOW_BATTERY_PCT = 15.0
LAUNCH_TURN_TIMEOUT_S = 120.0
"""Vehicle seconds a drone waits for the one launched before it to climb (then goes anyway)."""
LAUNCH_POLL_S = 0.5
FAILSAFE_MODES = frozenset({"RTL", "LAND", "SMART_RTL"})
"""Modes the control center never commands while a drone sweeps, searches or hovers at its
spot: a drone found in one was sent there by its autopilot (a failsafe) and is given up."""
LOST_WALL_GRACE_S = 1.0
"""A heartbeat must also be missing this many wall seconds (an event-loop stall at a high
simulator speedup is not a lost drone)."""
DISARMED_GRACE_S = 2.0
"""Wall seconds of disarmed heartbeats before a drone under way is given up."""
SUPERVISOR_STALL_S = 0.5
"""Wall seconds between two supervisor passes beyond which this process itself stalled (a
starved CPU, a long computation): the heartbeats queued meanwhile get LOST_WALL_GRACE_S
to be read before any drone is declared lost."""
RETURN_SETTLE_WALL_S = 1.0
"""Wall seconds a drone given up for its silence must be heard again at its own clock's pace
before it is adopted again: right after a stall its queued messages arrive in a burst (the mock
fleet, SIGCONTed, flies the stalled time in one go), an old picture read fast."""
RETURN_BURST_FACTOR = 1.5
"""Vehicle seconds per wall second, over the nominal rate, that mark such a burst."""
RETURN_WAIT_S = 120.0
RETURN_WAIT_WALL_S = 30.0
"""With no drone flying, one given up for its silence is waited for this long, of its clock
and of the wall (a fleet stalled at a high speedup), before the run ends 'no drone left'."""
AGENT_SILENT_HEARTBEATS = 3
"""Heartbeat periods (wall) a remote agent may be silent before the ground runs it."""
TAKEOFF_CHECK_S = 30.0
"""Vehicle seconds for a drone to climb TAKEOFF_CLIMB_M after the take-off command."""
TAKEOFF_CLIMB_M = 3.0
"""Not 1 m: loaded, PX4 SIH's estimator showed 1.13 m armed on the ground, 3 s before its
preflight checks disarmed it."""
TAKEOFF_ATTEMPTS = 3
RESULT_FILE = "result.json"
RESUME_SAVE_M = 60.0
"""A sweeping drone's position is saved every this many metres (5 s at 12 m/s): after a
restart it flies again what it swept unattended since, plus at most this."""
LAUNCH_ZONE_FACTOR = 1.5
"""No collision avoidance within this many (d_safe + margin) of a drone's launch point."""


@dataclass(frozen=True, kw_only=True)
class DroneStatus:
    """A snapshot for the live view and the report."""

    drone: int
    sysid: int | None
    phase: str
    path_index: int
    path_len: int
    swept_pct: float
    battery_pct: float | None
    error: str | None


def swept_fraction(path_m: Sequence[Vec], index: int, position_m: Vec | None) -> float:
    """Share of a path's length flown: the legs before waypoint ``index`` and the drone's
    progress (projected) along the leg to it."""
    if len(path_m) < 2:
        return 1.0 if index >= len(path_m) else 0.0
    legs = [math.dist(a, b) for a, b in zip(path_m, path_m[1:], strict=False)]
    total = sum(legs)
    if index >= len(path_m) or total <= 0:
        return 1.0
    if index <= 0:
        return 0.0
    done = sum(legs[:index - 1])
    if position_m is not None:
        (ax, ay), (bx, by) = path_m[index - 1], path_m[index]
        leg = legs[index - 1]
        if leg > 0:
            t = ((position_m[0] - ax) * (bx - ax) + (position_m[1] - ay) * (by - ay)) / leg
            done += min(max(t, 0.0), leg)
    return done / total


class ControlCenter:
    """One run over already-connected vehicles (``None`` for a drone that could not be reached).

    ``vehicles[k]`` flies ``plan.drones[k]``. ``users`` (when known: demo, mock) scores the
    served users; otherwise the reported counts are used. ``state`` resumes a saved run.
    ``notify`` gets one line per notable event (a drone failing, a takeover, a cluster).
    """

    def __init__(self, *, config: ScenarioConfig, plan: FleetPlan,
                 vehicles: Sequence[Vehicle | None], out: Path, users: Any = None,
                 errors: Sequence[str | None] | None = None, state: RunState | None = None,
                 notify: Callable[[str], None] | None = None,
                 time_limit_s: float | None = None, remote_agents: Sequence[int] = (),
                 agents_link: Any = None, outputs: RunOutputs | None = None) -> None:
        self.config = config
        self.plan = plan
        self.frame = plan.area.frame
        self.vehicles = list(vehicles)
        self.n = len(plan.drones)
        if len(self.vehicles) != self.n:
            raise ValueError("one vehicle (or None) per planned drone")
        self.out = Path(out)
        # every write of the run goes through it: a failing folder never stops the flight
        self.outputs = outputs if outputs is not None else RunOutputs(self.out)
        self.users = users
        self.notify = notify or (lambda text: log.info("%s", text))
        self.time_limit_s = config.time_limit_s if time_limit_s is None else time_limit_s
        self.radius_m = plan.coverage_radius_m
        self.alt_m = plan.altitude_m
        self.speed_m_s = config.fleet.speed_m_s
        av = config.avoidance
        self.neighbour_range_m = av.d_safe_m + av.margin_m + 2.0 * self.speed_m_s * av.horizon_s
        self.launch_zone_m = LAUNCH_ZONE_FACTOR * (av.d_safe_m + av.margin_m)
        self.launch = launch_slots([d.launch_m for d in plan.drones], alt_m=self.alt_m,
                                   d_safe_m=av.d_safe_m,
                                   vertical_separation_m=av.vertical_separation_m,
                                   paths_m=[d.path_m for d in plan.drones],
                                   clearance_m=av.d_safe_m + av.margin_m)
        self._climbed = [asyncio.Event() for _ in plan.drones]
        self.separation = SeparationMonitor(
            d_safe_m=av.d_safe_m, vertical_separation_m=av.vertical_separation_m,
            home_zone_m=2.0 * config.fleet.acceptance_radius_m, notify=self.notify,
            clearance_m=av.d_safe_m + av.margin_m, alt_m=self.alt_m, act=self._hold)
        resumed = state is not None
        if state is None:
            state = RunState(scenario=config.name, drones=tuple(
                DroneRecord(drone=k, path_deg=tuple(map(tuple, plan.path_deg(k))))
                for k in range(self.n)))
        else:
            state = replace(state, restarts=state.restarts + 1, finished=False)
        self.resumed = resumed
        self.store = StateStore(self.out, state, outputs=self.outputs)
        self.bus = FleetBus(dedupe_m=self.radius_m,
                            detected=[s.to_spot(self.frame) for s in state.detected],
                            candidates=[s.to_spot(self.frame) for s in state.candidates])
        self.bus.on_change = self._registry_changed
        self.agents: dict[int, Agent] = {}  # the flying drones' agents
        self._all_agents: dict[int, Agent] = {}  # every agent started (for the statistics)
        self._agent_tasks: dict[int, asyncio.Task[None]] = {}
        self._lost: set[int] = set()
        self._pending: list[int] = []  # failed drones whose remainder awaits a successor
        self._takeover_busy: set[int] = set()
        self._handing: set[int] = set()  # failed drones whose remainder is being uploaded
        self._next_balance_s: dict[int, float] = {}  # balanced sweeps: when to look again
        self._first_lane: dict[int, int] = {}  # a helper's path: its first handed waypoint
        self.handovers: list[dict[str, Any]] = list(state.extra.get("handovers", []))
        # drone given up for its silence -> (its last heartbeat, wall time): it may come back
        self._silent: dict[int, tuple[float, float]] = {}
        self._back: dict[int, tuple[float, int]] = {}  # heard again -> (wall, time_boot_ms)
        self._cuts: dict[int, int] = {}  # successor -> drone whose strip it is to drop
        self._waiting_said = False
        self.returns: list[dict[str, Any]] = list(state.extra.get("returns", ()))
        self._last_hb_wall: dict[int, tuple[float | None, float]] = {}
        self._last_check_wall: float | None = None
        self._disarmed_wall: dict[int, float] = {}  # drone -> when it was first seen disarmed
        # remote drone -> (bridge's last-heard stamp, vehicle time, wall time it changed)
        self._agent_heard: dict[int, tuple[float | None, float, float]] = {}
        self.agent_failovers: list[dict[str, Any]] = []  # remote agents run from the ground
        self._timeline: list[dict[str, Any]] = list(state.timeline)
        self._next_timeline_s = (
            TIMELINE_PERIOD_S * (math.floor(self._timeline[-1]["t"] / TIMELINE_PERIOD_S) + 1)
            if self._timeline else 0.0)
        self._deployment: tuple[Vec, ...] = ()
        self._deployment_version = -1
        self._served = 0
        self._deploy_targets: dict[int, Vec] = {}
        self._union: UnionDeployment | None = None  # the deployment chosen at the sweep's end
        self.deploying = state.deploying
        self.return_after_s = config.fleet.return_after_s
        self._deployed_at_s: float | None = None
        self.recovery: dict[int, ReturnSlot] = {}  # drone -> its way home, once returning
        self._landed: set[int] = {r.drone for r in state.drones if r.phase == "landed"}
        self._given_up_flying: dict[int, int] = {}  # drone -> its last position's time_boot_ms
        self.user_counts = UserCountWatch(gap_s=config.search.users_gap_warn_s,
                                          notify=self.notify)
        self.sweep_done_s = state.sweep_done_s
        self.ended_s = 0.0
        self.outcome = "running"
        self._tasks: list[asyncio.Task[Any]] = []
        # A restart: drones given up before it stay given up, and only those whose remainder
        # was never handed over wait for a successor (a second takeover would fly it twice).
        taken_over = {t.failed for t in state.takeovers if not t.undone}
        for rec in state.drones:
            if rec.phase in ("lost", "failed"):
                self._lost.add(rec.drone)
                if rec.drone not in taken_over and not state.deploying:
                    self._pending.append(rec.drone)
        for k, err in enumerate(errors or [None] * self.n):
            if err is not None:
                self._fail(k, err)
        self._oracle: int | None = None
        # failed drone -> the remainder handed over (local metres), kept across a restart
        self._inherited: dict[int, Any] = {t.failed: self._polygon_m(t.remainder_deg)
                                           for t in state.takeovers
                                           if t.remainder_deg and not t.undone}
        # Drones whose agent runs on its companion computer (gcs.remote_agent), reached
        # through ``agents_link``: mirrored by a proxy, their reports fed into the bus.
        self.remote_agents = frozenset(remote_agents)
        self.agents_link = agents_link
        self.bridge: Any = None

    # ------------------------------------------------------------------ state
    @property
    def state(self) -> RunState:
        return self.store.state

    def _save(self, **changes: Any) -> None:
        self.store.update(replace(self.store.state, **changes))

    def _drone(self, k: int, **changes: Any) -> None:
        rec = replace(self.state.drone(k), **changes)
        self.store.update(self.state.with_drone(rec))

    def _registry_changed(self) -> None:
        self._save(detected=tuple(SpotRecord.from_spot(s, self.frame) for s in self.bus.detected),
                   candidates=tuple(SpotRecord.from_spot(s, self.frame)
                                    for s in self.bus.candidates))
        self.notify(f"clusters detected: {len(self.bus.detected)}")

    def _fail(self, k: int, why: str, *, lost: bool = False) -> None:
        if k in self._lost:
            return
        self._lost.add(k)
        self.notify(f"drone {k + 1}: {why}")
        rec = self.state.drone(k)
        self._drone(k, phase="lost" if lost else "failed", error=why)
        if rec.phase not in ("deploying", "deployed") and not self.deploying:
            self._pending.append(k)

    # ------------------------------------------------------------------ mission time
    def mission_time_s(self) -> float:
        """Vehicle seconds since launch: the latest of every flying drone's clock."""
        best = 0.0
        for k, agent in self.agents.items():
            launch = self.state.drone(k).launch_boot_s
            if agent.last_t_s is not None and launch is not None:
                best = max(best, agent.last_t_s - launch)
        return best

    def statuses(self) -> list[DroneStatus]:
        out = []
        for k in range(self.n):
            rec = self.state.drone(k)
            agent = self.agents.get(k)
            v = self.vehicles[k]
            n_path = len(rec.path_deg)
            idx = agent.path_index if agent is not None else rec.path_index
            phase = rec.phase if k in self._lost or agent is None else agent.phase
            bat = v.telemetry.battery.remaining_pct if v is not None and v.telemetry.battery \
                else None
            if agent is not None:
                swept = swept_fraction(agent.path_m, idx, agent.position_m)
            else:
                swept = min(idx, n_path) / max(n_path, 1)
            out.append(DroneStatus(drone=k, sysid=v.sysid if v is not None else rec.sysid,
                                   phase=phase, path_index=idx, path_len=n_path,
                                   swept_pct=100.0 * swept, battery_pct=bat, error=rec.error))
        return out

    @property
    def served(self) -> int:
        return self._served

    # ------------------------------------------------------------------ missions
    def _items_for(self, rec: DroneRecord) -> list[MissionItem]:
        if rec.with_takeoff and rec.path_deg == tuple(map(tuple, self.plan.path_deg(rec.drone))):
            items = drone_mission_items(self.plan, rec.drone)
        else:
            launch = launch_deg(self.plan, rec.drone) if rec.with_takeoff else None
            items = sweep_mission(rec.path_deg, alt_m=self.alt_m, speed_m_s=self.speed_m_s,
                                  launch_deg=launch)
        if rec.with_takeoff:
            items = with_climb_out(items, self.launch[rec.drone].climb_out_alt_m)
        return items

    def _path_m(self, rec: DroneRecord) -> list[Vec]:
        return [tuple(map(float, self.frame.point_to_local(lat, lon))) for lat, lon in
                rec.path_deg]  # type: ignore[misc]

    def _strategy(self, k: int, path_m: Sequence[Vec], *,
                  handed_over: bool = False) -> SweepSearch:
        """Drone ``k``'s strategy on ``path_m``. A mission a handover changed (``handed_over``,
        or one recorded before a restart) ends clear of its end, where the other drone's lanes
        begin (:meth:`SweepSearch.handed_over`)."""
        s = self.config.search
        strategy = SweepSearch(drone=k, path_m=path_m, coverage_radius_m=self.radius_m,
                               threshold_users=s.threshold_users,
                               sample_period_s=s.sample_period_s, speed_m_s=self.speed_m_s,
                               avoidance=self.config.avoidance,
                               acceptance_m=self.config.fleet.acceptance_radius_m,
                               no_fly=self.plan.area.nofly, arc=s.arc,
                               outline_m=self.plan.area.outline_m)
        if handed_over or any(k + 1 in (h["donor"], h["helper"]) for h in self.handovers):
            strategy.handed_over()
        return strategy

    async def _prepare(self, k: int) -> None:
        """Upload (confirmed), take off, AUTO, start the agent; a failure loses the drone."""
        v = self.vehicles[k]
        if v is None or k in self._lost or k in self._landed:
            return  # a drone the recovery set down before a restart stays down
        rec = self.state.drone(k)
        # A drone in flight keeps its saved phase until its agent runs again: killed once
        # more meanwhile, the next restart still knows it was sweeping (or searching).
        self._drone(k, sysid=v.sysid, **({} if rec.launched else {"phase": "preparing"}))
        items = self._items_for(rec)
        try:
            await v.request_streams()
            if rec.launched and v.telemetry.mode in FAILSAFE_MODES:
                # while no control center watched, its autopilot's failsafe took over
                self._fail(k, f"found in {v.telemetry.mode} (the autopilot's failsafe); "
                              "the others go on", lost=True)
                return
            if rec.launched:  # resume: the vehicle flies; check it still holds our mission
                # the next one from its launch site waits for its climb (flown long ago)
                self._tasks.append(asyncio.create_task(self._mark_climbed(k, v)))
                got = await v.download_mission()
                if not same_mission(items, got):
                    log.warning("drone %d: mission on the vehicle differs; uploading again", k + 1)
                    await v.upload_mission(items)
            else:
                await v.upload_mission(items)
                pos = v.telemetry.position
                boot = (v.telemetry.time_boot_ms or 0) / 1000.0
                self._drone(k, launch_boot_s=boot)
                await self._wait_turn(k, v)
                await self._take_off(k, v)
                self._tasks.append(asyncio.create_task(self._mark_climbed(k, v)))
                # lat = lon = 0: no fix yet (ArduPilot reports its position so before one)
                where = (pos.lat_deg, pos.lon_deg) if pos and (pos.lat_deg or pos.lon_deg) \
                    else None
                self._drone(k, launched=True, position_deg=where, launch_deg=where)
        except SweepSearchError as exc:
            self._fail(k, f"{exc}; the others go on")
            return
        self._start_agent(k, items, resume=self.resumed and rec.launched,
                          remote=k in self.remote_agents and self.bridge is not None,
                          saved=rec)
        self.notify(f"drone {k + 1} (sysid {v.sysid}): "
                    + ("resumed" if rec.launched and self.resumed else "airborne, sweeping"))

    def _start_agent(self, k: int, items: Sequence[MissionItem], *, resume: bool,
                     remote: bool, saved: DroneRecord | None = None) -> None:
        """Start drone ``k``'s agent (or the proxy of its remote one) on the flying vehicle.

        ``resume``: the drone flew without this agent; it goes on as the saved record
        (``saved``, as read before this start, else the current one) says it was, by the rule
        of :mod:`mission.strategies.sweep_search` (Resume): the vehicle's MISSION_CURRENT and
        position say where it is, the record what it was doing and the last point it sensed.
        A search in flight is flown again from its encounter; a drone returning to its
        breakpoint returns to it; a sweep goes on where the vehicle is, after flying again
        only what it swept unattended; a drone deploying flies on to its spot.
        """
        v = self.vehicles[k]
        assert v is not None
        rec = saved if saved is not None else self.state.drone(k)
        path_m = self._path_m(rec)
        strategy = self._strategy(k, path_m)
        strategy.adopt_found([s for s in self.bus.detected if s.drone == k])
        if resume and rec.deploy_deg is None:
            if rec.breakpoint_deg is not None and rec.breakpoint_index is not None:
                bx, by = self.frame.point_to_local(*rec.breakpoint_deg)
                bp = (float(bx), float(by))
                if rec.phase == "arc" and rec.search_deg is not None and (
                        rec.search_heading_rad is not None):
                    ex, ey = self.frame.point_to_local(*rec.search_deg)
                    strategy.resume_search((float(ex), float(ey)), rec.search_heading_rad, bp,
                                           rec.breakpoint_index)
                else:
                    strategy.resume_via(bp, rec.breakpoint_index)
            elif rec.position_deg is not None and rec.path_index < len(path_m):
                px, py = self.frame.point_to_local(*rec.position_deg)
                strategy.resume_sweep((float(px), float(py)), rec.path_index)
        if rec.deploy_deg is not None:
            dx, dy = self.frame.point_to_local(*rec.deploy_deg)
            strategy.deploy((float(dx), float(dy)), rec.deploy_alt_m)
            self._deploy_targets[k] = (float(dx), float(dy))
        if remote:
            from gcs.remote_agent import RemoteAgentProxy

            agent: Any = RemoteAgentProxy(drone=k, items=items, path_m=path_m)
            if rec.deploy_deg is not None:
                agent.strategy.deploy(self._deploy_targets[k], rec.deploy_alt_m)
            self.bridge.add_proxy(agent)
        else:
            agent = Agent(drone=k, vehicle=v, strategy=strategy, frame=self.frame, items=items,
                          path_m=path_m, alt_m=self.alt_m, cruise_speed_m_s=self.speed_m_s,
                          sample_period_s=self.config.search.sample_period_s, bus=self.bus,
                          neighbour_range_m=self.neighbour_range_m,
                          launch_zone_m=self.launch_zone_m,
                          vertical_separation_m=self.config.avoidance.vertical_separation_m,
                          resume=resume)
        launch = self.state.drone(k).launch_deg
        if launch is not None:
            lx, ly = self.frame.point_to_local(*launch)
            agent.launch_m = (float(lx), float(ly))
        agent.on_step = self._on_step
        self.agents[k] = agent
        self._all_agents[k] = agent
        self._agent_tasks[k] = asyncio.create_task(agent.run(), name=f"agent drone {k + 1}")
        self._drone(k, phase=agent.phase)

    async def _wait_turn(self, k: int, v: Vehicle) -> None:
        """Hold drone ``k`` on the ground until the drone launched before it from the same
        site has climbed the vertical separation (:mod:`mission.launch`)."""
        before = self.launch[k].after
        waited_s = 0.0
        while before is not None and not self._climbed[before].is_set():
            if before in self._lost or waited_s > LAUNCH_TURN_TIMEOUT_S:
                break  # that drone will not climb: go anyway
            await v.sleep(LAUNCH_POLL_S)
            waited_s += LAUNCH_POLL_S

    async def _mark_climbed(self, k: int, v: Vehicle) -> None:
        sep = self.config.avoidance.vertical_separation_m
        with contextlib.suppress(SweepSearchError):
            await v.wait_until(lambda t: t.position is not None and t.position.alt_rel_m >= sep,
                               timeout_s=LAUNCH_TURN_TIMEOUT_S, what="the climb-out")
        self._climbed[k].set()

    async def _take_off(self, k: int, v: Vehicle) -> None:
        """Arm, take off into the mission, and see it climb; again if it did not.

        An autopilot disarms by itself when it is armed but not flying for a few seconds
        (PX4 COM_DISARM_PRFLT, ArduPilot DISARM_DELAY): with the mode command lost a few times
        on a bad link, the arming can lapse before AUTO arrives.
        """
        def climbing(t: Any) -> bool:
            return bool(t.armed and t.position is not None
                        and t.position.alt_rel_m > TAKEOFF_CLIMB_M)

        for attempt in range(1, TAKEOFF_ATTEMPTS + 1):
            try:
                await v.takeoff(self.launch[k].climb_out_alt_m, into_mission=True)
                if not climbing(v.telemetry):
                    # from the first item; once airborne the take-off item is passed at once
                    # (its MISSION_CURRENT may never be seen) and the mission is under way
                    await v.set_current(0)
                await v.start_mission()
            except CommandRejected:
                # a take-off sent again while the first one's climb was still unseen: refused
                # in the air (ArduPilot FAILED), and nothing more is needed
                if climbing(v.telemetry):
                    return
                raise
            except LinkError as exc:
                # e.g. MISSION_CURRENT never showing item 0 on a lossy link, the vehicle
                # having passed it already (the drone was given up at 20 % loss, mock PX4):
                # whether it climbs decides, and the agent's first step sets AUTO if needed
                if attempt == TAKEOFF_ATTEMPTS:
                    raise
                log.info("drone %d: take-off: %s; waiting for the climb", k + 1, exc)
            try:
                await v.wait_until(climbing, timeout_s=TAKEOFF_CHECK_S,
                                   what="the climb after take-off")
                return
            except LinkError:
                if attempt == TAKEOFF_ATTEMPTS:
                    raise
                self.notify(f"drone {k + 1}: not climbing after take-off "
                            f"(attempt {attempt}); trying again")

    def _on_step(self, agent: Agent, decision: Any) -> None:
        """Save what a resume needs: on every change of phase, waypoint or search, and every
        :data:`RESUME_SAVE_M` of a sweep (the last point sensed: a restart flies again only
        what the drone swept unattended after it)."""
        k = agent.drone
        rec = self.state.drone(k)
        strategy = agent.strategy
        bp = getattr(strategy, "breakpoint", None)
        bp_deg = None
        bp_index = None
        if bp is not None and strategy.phase in ("arc", "return"):
            bp_deg = tuple(map(float, self.frame.point_to_geodetic(*bp[0])))
            bp_index = bp[1]
        arc = getattr(strategy, "arc", None)
        search_deg = None
        heading = None
        if arc is not None and strategy.phase == "arc":
            search_deg = tuple(map(float, self.frame.point_to_geodetic(*arc.encounter_m)))
            heading = round(float(arc.heading_rad), 6)
        phase = strategy.phase
        pos = agent.position_m
        moved = phase == "sweep" and pos is not None and (
            rec.position_deg is None or math.dist(pos, self.frame.point_to_local(
                *rec.position_deg)) >= RESUME_SAVE_M)
        if moved or (rec.phase, rec.path_index, rec.breakpoint_index, rec.search_deg) != (
                phase, agent.path_index, bp_index, search_deg):
            pos_deg = tuple(map(float, self.frame.point_to_geodetic(*pos))) if pos else None
            self._drone(k, phase=phase, path_index=agent.path_index, breakpoint_deg=bp_deg,
                        breakpoint_index=bp_index, position_deg=pos_deg,
                        search_deg=search_deg, search_heading_rad=heading)
        spot = getattr(strategy, "deployed_spot_m", None)
        if phase in ("deploying", "deployed") and spot is not None and (
                k in self._deploy_targets and spot != self._deploy_targets[k]):
            # the best point the refinement has found so far: a run resumed mid-climb or after
            # it sends the drone there, not back to the first spot
            self._deploy_targets[k] = spot
            self._drone(k, deploy_deg=tuple(map(float, self.frame.point_to_geodetic(*spot))))

    # ------------------------------------------------------------------ supervision
    def _check_lost(self) -> None:
        loop = asyncio.get_running_loop()
        now = loop.time()
        if self._last_check_wall is not None and now - self._last_check_wall > (
                SUPERVISOR_STALL_S):
            # we did not run for a while, nor read what the vehicles sent: start their
            # wall grace again (measured on SITL: a 6 s stall at 4x lost every drone at once)
            self._last_hb_wall = {k: (hb, now) for k, (hb, _) in self._last_hb_wall.items()}
        self._last_check_wall = now
        for k, v in enumerate(self.vehicles):
            if v is None or k in self._lost or k not in self.agents:
                continue
            hb = v.telemetry.last_heartbeat_s
            wall = loop.time()
            seen = self._last_hb_wall.get(k)
            if seen is None or seen[0] != hb:
                self._last_hb_wall[k] = seen = (hb, wall)
            silent_wall = wall - seen[1]
            if v.link.error is not None:
                self._lose(k, f"link failed ({v.link.error})")
            elif v.is_lost and silent_wall > LOST_WALL_GRACE_S:
                self._lose(k, f"stopped answering (no heartbeat for "
                              f"{v.config.link_lost_after_s:g} s)", silent=True)
            elif k in self.recovery and self.agents[k].phase == "landing":
                if not v.telemetry.armed and k not in self._landed:  # down: disarmed itself
                    self._landed.add(k)
                    self._drone(k, phase="landed")
                    self.notify(f"drone {k + 1} landed")
            elif self._disarmed_for_s(k, v, wall) > DISARMED_GRACE_S:
                # on the ground after all: PX4's preflight disarm, or ArduPilot's after a
                # take-off that never climbed (its strip goes to a neighbour)
                said = v.telemetry.status_text
                self._lose(k, "disarmed by the autopilot while its sweep was under way"
                              + (f" (it said {said!r})" if said else ""))
            elif v.telemetry.mode in FAILSAFE_MODES:
                # the autopilot's own failsafe (battery, geofence, RC/GCS loss): never fought
                said = v.telemetry.status_text
                self._lose(k, f"the autopilot switched to {v.telemetry.mode} by itself"
                              + (f" (it said {said!r})" if said else ""))
            else:
                bat = v.telemetry.battery
                failsafe = v.autopilot.battery_failsafe_states if v.autopilot else frozenset()
                if bat is not None and bat.charge_state in failsafe and not self.deploying:
                    # its failsafe returns it (PX4 after a Hold our commands would cancel)
                    self._lose(k, f"battery critical ({bat.remaining_pct} %), the "
                                  "autopilot's failsafe level: RTL")
                    self._tasks.append(asyncio.create_task(self._rtl(v)))
                elif bat is not None and bat.remaining_pct is not None and (
                        bat.remaining_pct < LOW_BATTERY_PCT) and not self.deploying:
                    self._lose(k, f"battery at {bat.remaining_pct:.0f} %: returning to launch")
                    self._tasks.append(asyncio.create_task(self._rtl(v)))

    def _disarmed_for_s(self, k: int, v: Vehicle, wall_s: float) -> float:
        """How long (wall seconds) the heartbeats have said disarmed, 0 while armed."""
        if v.telemetry.armed:
            self._disarmed_wall.pop(k, None)
            return 0.0
        return wall_s - self._disarmed_wall.setdefault(k, wall_s)

    def _watch_separation(self, t_s: float) -> None:
        self._track_given_up()
        homes = {k: getattr(a, "launch_m", None) or self.plan.drones[k].launch_m
                 for k, a in self.agents.items()}
        homes.update({k: self._home_m(k) for k in self._given_up_flying})
        phases = {k: a.phase for k, a in self.agents.items()}
        phases.update(dict.fromkeys(self._given_up_flying, "given up"))
        self.separation.update(t_s, self.bus.tracks, homes, phases)

    def _track_given_up(self) -> None:
        """A drone given up but still flying (its autopilot's RTL on a low battery, a failsafe)
        stays on the bus from its telemetry, so the others' PCA and the monitor keep it apart;
        off once it is down, disarmed or silent."""
        for k in self._lost:
            v = self.vehicles[k]
            t = None if v is None else v.telemetry
            pos = None if t is None else t.position
            flying = (v is not None and t is not None and pos is not None and t.armed
                      and not v.is_lost and v.link.error is None and pos.alt_rel_m > 1.0
                      and bool(pos.lat_deg or pos.lon_deg))
            if not flying:
                if self._given_up_flying.pop(k, None) is not None:
                    self.bus.tracks.pop(k, None)
                continue
            assert v is not None and t is not None and pos is not None
            if self._given_up_flying.get(k) == pos.time_boot_ms:
                continue
            self._given_up_flying[k] = pos.time_boot_ms
            x, y = self.frame.point_to_local(pos.lat_deg, pos.lon_deg)
            vel = (0.0, 0.0) if t.velocity is None else (t.velocity.east_m_s,
                                                          t.velocity.north_m_s)
            here = (float(x), float(y))
            self.bus.tracks[k] = DroneTrack(
                position_m=here, velocity_m_s=vel, t_s=pos.time_boot_ms / 1000.0,
                alt_m=pos.alt_rel_m, clock_rate=v.clock_rate,
                launching=math.dist(here, self._home_m(k)) < self.launch_zone_m)

    def _watch_user_counts(self) -> None:
        for k, agent in self.agents.items():
            launch = self.state.drone(k).launch_boot_s
            self.user_counts.update(k, t_s=agent.last_t_s,
                                    last_sample_t_s=getattr(agent, "users_t_s", None),
                                    first_t_s=getattr(agent, "first_t_s", None),
                                    launch_t_s=launch or 0.0)

    def _hold(self, k: int, order: SeparationOrder | None) -> None:
        """The separation monitor's hold (or its end) for drone ``k``'s agent."""
        agent = self.agents.get(k)
        if agent is None:
            return
        if order is None:
            agent.strategy.release()
        else:
            agent.strategy.hold(order.position_m, order.alt_m)

    def _check_remote_agents(self) -> None:
        """A remote agent silent while its drone flies: the control center runs it instead.

        Silent: no message from the agent (heartbeats included) for ``link_lost_after_s`` of
        the vehicle's time and :data:`AGENT_SILENT_HEARTBEATS` of its heartbeat periods. The
        drone would otherwise sweep on in AUTO without searching.
        """
        if self.bridge is None:
            return
        loop = asyncio.get_running_loop()
        for k, agent in list(self.agents.items()):
            v = self.vehicles[k]
            if not getattr(agent, "remote", False) or v is None or agent.phase == "deployed":
                continue  # a deployed drone's agent has ended its work
            heard = self.bridge.last_heard_s.get(k)
            seen = self._agent_heard.get(k)
            if seen is None or seen[0] != heard:
                self._agent_heard[k] = seen = (heard, v.now_s(), loop.time())
            silent_s = v.now_s() - seen[1]
            if silent_s > v.config.link_lost_after_s and loop.time() - seen[2] > (
                    AGENT_SILENT_HEARTBEATS * self.config.mavlink.heartbeat_period_s):
                self._ground_agent(k, f"its onboard agent is silent ({silent_s:.0f} s); the "
                                   "control center runs it from the ground", reason="silent")

    def _ground_agent(self, k: int, why: str, *, reason: str) -> None:
        """Run drone ``k``'s agent here instead of on its companion computer (told to stop)."""
        proxy = self.agents.pop(k)
        proxy.stop()
        self.bridge.ground(k)
        self.remote_agents = self.remote_agents - {k}
        self.agent_failovers.append({"drone": k + 1, "t": round(self.mission_time_s(), 3),
                                     "reason": reason})
        self._start_agent(k, proxy.items, resume=True, remote=False)
        self.notify(f"drone {k + 1}: {why}")

    async def _rtl(self, v: Vehicle) -> None:
        with contextlib.suppress(SweepSearchError):
            await v.set_mode("RTL")

    def _lose(self, k: int, why: str, *, silent: bool = False) -> None:
        """Give drone ``k`` up (its strip awaits a successor); ``silent``: it only stopped
        answering, and is adopted again should it answer (:meth:`_check_returned`)."""
        v = self.vehicles[k]
        if silent and v is not None:
            last = v.telemetry.last_heartbeat_s
            self._silent[k] = (v.now_s() if last is None else last,
                               asyncio.get_running_loop().time())
        agent = self.agents.pop(k, None)
        self.bus.tracks.pop(k, None)  # no avoiding a drone that is gone
        if agent is not None:
            agent.stop()
            self._drone(k, path_index=agent.path_index,
                        position_deg=tuple(map(float, self.frame.point_to_geodetic(
                            *agent.position_m))) if agent.position_m else None)
        self._fail(k, why, lost=True)

    # ------------------------------------------------------------------ coming back
    def _check_returned(self) -> None:
        """A drone given up for its silence that answers again is adopted again
        (:meth:`_readopt`), once its messages come at its clock's pace: the first ones after a
        stall are what it queued meanwhile, read in a burst, an old picture."""
        wall = asyncio.get_running_loop().time()
        for k in list(self._silent):
            v = self.vehicles[k]
            boot_ms = None if v is None else v.telemetry.time_boot_ms
            if v is None or k in self._handing or v.link.error is not None or v.is_lost or (
                    boot_ms is None):
                self._back.pop(k, None)
                continue
            seen = self._back.get(k)
            if seen is None or boot_ms < seen[1]:  # first heard again, or rebooted
                self._back[k] = (wall, boot_ms)
                continue
            if wall - seen[0] < RETURN_SETTLE_WALL_S:
                continue
            pace = (boot_ms - seen[1]) / 1000.0 / (wall - seen[0])
            if pace > RETURN_BURST_FACTOR * v.nominal_clock_rate:
                self._back[k] = (wall, boot_ms)  # still reading what it queued
                continue
            self._back.pop(k)
            self._readopt(k)

    def _readopt(self, k: int) -> None:
        """Drone ``k`` answers again after a silence: back into the run, or given up loudly.

        Its mode, arming, position and mission progress are read afresh. In a failsafe mode
        (RTL, LAND), disarmed or on the ground, it stays given up. Otherwise, if its strip was
        handed to a successor, whichever flies less (:func:`mission.takeover.undo_on_return`):
        the successor drops the extension and this drone sweeps on from where its sweep was
        last seen, or the successor goes on and this drone hovers for the final deployment. A
        strip not yet handed over is its own again. Once the deployment is chosen it flies to
        its spot if it had one, else it hovers.
        """
        v = self.vehicles[k]
        assert v is not None
        last_hb_s, lost_wall = self._silent.pop(k)
        silent_s = v.now_s() - last_hb_s
        t = v.telemetry
        pos = t.position
        rec = self.state.drone(k)
        items = self._items_for(rec)
        path_m = self._path_m(rec)
        index = rec.path_index if t.mission_current is None else min(
            path_index_of_seq(items, t.mission_current), len(path_m))
        head = (f"drone {k + 1} is back after {silent_s:.0f} s of silence "
                f"({asyncio.get_running_loop().time() - lost_wall:.0f} s wall), in {t.mode}, "
                f"{'armed' if t.armed else 'disarmed'}, at waypoint {index} of {len(path_m)}")
        launch_s = rec.launch_boot_s or 0.0
        t_s = (t.time_boot_ms or 0) / 1000.0 - launch_s  # mission time, on its own clock
        back: dict[str, Any] = {"drone": k + 1, "t": round(t_s, 3),
                                "silent_s": round(silent_s, 1), "mode": t.mode,
                                "path_index": index}
        flying = t.armed and pos is not None and pos.alt_rel_m > 1.0 and bool(
            pos.lat_deg or pos.lon_deg)
        if t.mode in FAILSAFE_MODES or not flying or pos is None:
            why = ("its autopilot's failsafe" if t.mode in FAILSAFE_MODES
                   else "disarmed" if not t.armed else "on the ground")
            self._returned(k, back, "stays given up", f"{head} ({why}): it stays given up")
            return
        x, y = self.frame.point_to_local(pos.lat_deg, pos.lon_deg)
        here = (float(x), float(y))
        resume_m = here
        if rec.position_deg is not None:
            rx, ry = self.frame.point_to_local(*rec.position_deg)
            resume_m = (float(rx), float(ry))
        resume_index = min(rec.path_index, index)
        sweep = not self.deploying
        action = "resumes its sweep" if sweep else "held for the deployment"
        if k in self._pending:
            self._pending.remove(k)
        handed = [i for i, tk in enumerate(self.state.takeovers)
                  if tk.failed == k and not tk.undone]
        if handed and sweep:
            i = handed[-1]
            tk = self.state.takeovers[i]
            succ = self.agents.get(tk.successor)
            later = any(o.successor == tk.successor and not o.undone
                        for o in self.state.takeovers[i + 1:])
            if succ is None:  # the successor is gone too: this drone flies its own strip
                undo = True
            else:
                undo = not later and undo_on_return(
                    returned_path_m=path_m, resume_index=resume_index, resume_m=resume_m,
                    returned_position_m=here, successor_path_m=succ.path_m,
                    successor_index=succ.path_index, extension_start=tk.successor_path_len)
            if undo:
                takeovers = list(self.state.takeovers)
                takeovers[i] = replace(tk, undone=True)
                self._save(takeovers=tuple(takeovers))
                if succ is not None:
                    self._cuts[tk.successor] = k
                action = "takeover undone"
            else:
                sweep = False
                action = "takeover kept"
        self._lost.discard(k)
        self._given_up_flying.pop(k, None)
        self._disarmed_wall.pop(k, None)
        self._last_hb_wall.pop(k, None)
        # In AUTO its mission progress is the truth, but what it flew unseen is swept again
        # (no user count of it reached anyone): from the position saved when it was lost.
        self._drone(k, phase="sweep", error=None, path_index=resume_index,
                    position_deg=rec.position_deg or (pos.lat_deg, pos.lon_deg))
        if self.bridge is not None and k in self.remote_agents:
            self.bridge.ground(k)  # its proxy went with the loss: the agent runs here now
            self.remote_agents = self.remote_agents - {k}
        self._start_agent(k, items, resume=sweep, remote=False)
        if not sweep and rec.deploy_deg is None:
            strategy = self.agents[k].strategy
            if isinstance(strategy, SweepSearch):
                strategy.finish()
        if action == "takeover undone":
            said = (f"drone {tk.successor + 1} drops its strip; it sweeps on from where it was "
                    "last seen (flying less)")
        elif action == "takeover kept":
            said = (f"its strip stays with drone {tk.successor + 1} (flying less); it hovers "
                    "for the final deployment")
        elif action == "resumes its sweep":
            said = "it sweeps on from where it was last seen"
        else:
            said = "the deployment is under way: it " + (
                "flies to its spot" if rec.deploy_deg else "hovers where it is")
        self._waiting_said = False
        self._returned(k, back, action, f"{head}: {said}")

    def _returned(self, k: int, back: dict[str, Any], action: str, line: str) -> None:
        self.returns.append({**back, "action": action})
        self._save(extra={**self.state.extra, "returns": list(self.returns)})
        self.notify(line)

    def _process_cuts(self) -> None:
        """Successors to drop a strip whose drone came back, once back on their own path."""
        for succ, failed in list(self._cuts.items()):
            agent = self.agents.get(succ)
            if agent is None:
                del self._cuts[succ]
                continue
            if succ in self._takeover_busy or agent.phase not in ("sweep", "done"):
                continue
            del self._cuts[succ]
            self._takeover_busy.add(succ)
            self._tasks.append(asyncio.create_task(self._drop_takeover(succ, failed)))

    async def _drop_takeover(self, succ: int, failed: int) -> None:
        """Drone ``succ``'s mission without ``failed``'s extension (the last one appended)."""
        agent = self.agents.get(succ)
        try:
            tk = next((t for t in reversed(self.state.takeovers)
                       if t.failed == failed and t.successor == succ), None)
            if agent is None or tk is None:
                return
            rec = self.state.drone(succ)
            n_before = tk.successor_path_len
            start_index = min(agent.path_index, len(agent.path_m))
            if start_index >= n_before:
                self.notify(f"drone {succ + 1} had begun drone {failed + 1}'s strip meanwhile: "
                            "both fly it")
                return
            new_rec = replace(rec, path_deg=rec.path_deg[:n_before],
                              inherited=tuple(i for i in rec.inherited if i != failed))
            path_m = self._path_m(new_rec)
            strategy = self._strategy(succ, path_m)
            if isinstance(agent.strategy, SweepSearch):
                strategy.continue_from(agent.strategy)
            await agent.replace_mission(self._items_for(new_rec), path_m, strategy,
                                        start_index=start_index)
            self._inherited.pop(failed, None)
            self._drone(succ, path_deg=new_rec.path_deg, path_index=start_index,
                        inherited=new_rec.inherited, breakpoint_deg=None, breakpoint_index=None)
            self.notify(f"drone {succ + 1} drops drone {failed + 1}'s strip "
                        f"({len(rec.path_deg) - n_before} waypoints): drone {failed + 1} is back")
        except SweepSearchError as exc:
            self.notify(f"drone {succ + 1}: dropping drone {failed + 1}'s strip failed ({exc}); "
                        "retrying")
            self._cuts[succ] = failed
        finally:
            self._takeover_busy.discard(succ)

    def _process_balance(self, t_s: float) -> None:
        """Balanced sweeps (:mod:`mission.balance`, as the simulator does): a drone whose
        path is flown takes over the rest of a slower drone's path beyond a cut."""
        if self._pending or self._takeover_busy:
            return
        local = {k: a for k, a in self.agents.items()
                 if not getattr(a, "remote", False) and a.position_m is not None}
        for h, agent in local.items():
            if agent.phase != "done" or t_s < self._next_balance_s.get(h, 0.0):
                continue
            self._next_balance_s[h] = t_s + BALANCE_RECHECK_S
            others = [self._progress(k, a) for k, a in local.items()
                      if k != h and a.phase == "sweep"]
            handover = plan_handover(self._progress(h, agent), others,
                                     speed_m_s=self.speed_m_s, no_fly=self.plan.area.nofly)
            log.debug("balance: drone %d done at %.0f s at %s, sweeping %s: %s", h + 1, t_s,
                     tuple(round(v) for v in agent.position_m),
                     [(o.drone + 1, o.next_index, len(o.path_m),
                       tuple(round(v) for v in o.position_m)) for o in others],
                     "no handover" if handover is None else
                     f"drone {handover.donor + 1} {handover.donor_finish_s:.0f} -> "
                     f"{handover.balanced_finish_s:.0f} s")
            if handover is None:
                continue
            self._takeover_busy |= {handover.donor, h}
            self._tasks.append(asyncio.create_task(self._handover(handover)))
            return

    def _progress(self, k: int, agent: Any) -> SweepProgress:
        assert agent.position_m is not None
        return SweepProgress(drone=k, path_m=tuple(agent.path_m),
                             next_index=min(agent.path_index, len(agent.path_m)),
                             position_m=agent.position_m,
                             first_lane_index=self._first_lane.get(
                                 k, len(self.plan.drones[k].route_m)))

    async def _handover(self, handover: Handover) -> None:
        """Cut the donor's mission at the handover's cut, then upload the rest to the helper."""
        d, h = handover.donor, handover.helper
        try:
            donor, helper = self.agents.get(d), self.agents.get(h)
            if donor is None or helper is None or donor.phase != "sweep":
                return
            start = min(donor.path_index, len(donor.path_m))
            if start >= len(handover.donor_path_m):  # it flew past the cut meanwhile
                return
            for k, agent, path_m, start_index in (
                    (d, donor, handover.donor_path_m, start),
                    (h, helper, handover.helper_path_m, 0)):
                rec = self.state.drone(k)
                path_deg = tuple(tuple(map(float, self.frame.point_to_geodetic(x, y)))
                                 for x, y in path_m)
                new_rec = replace(rec, path_deg=path_deg, with_takeoff=False
                                  if k == h else rec.with_takeoff)
                strategy = self._strategy(k, self._path_m(new_rec), handed_over=True)
                if isinstance(agent.strategy, SweepSearch):
                    strategy.continue_from(agent.strategy, old_path_flown=k == h)
                await agent.replace_mission(self._items_for(new_rec), self._path_m(new_rec),
                                            strategy, start_index=start_index)
                self._drone(k, path_deg=path_deg, path_index=start_index,
                            with_takeoff=new_rec.with_takeoff)
            self._first_lane[h] = handover.lanes_from
            t = self.mission_time_s()
            self.handovers.append({"t": round(t, 1), "donor": d + 1, "helper": h + 1,
                                   "donor_finish_s": round(handover.donor_finish_s, 1),
                                   "balanced_finish_s": round(handover.balanced_finish_s, 1)})
            self._save(extra={**self.state.extra, "handovers": list(self.handovers)})
            self.notify(f"drone {h + 1} takes over the end of drone {d + 1}'s path: its sweep "
                        f"ends in ~{handover.balanced_finish_s:.0f} s instead of "
                        f"~{handover.donor_finish_s:.0f} s")
        except SweepSearchError as exc:
            self.notify(f"drone {h + 1}: handover from drone {d + 1} failed ({exc})")
        finally:
            self._takeover_busy -= {d, h}

    def _awaiting_return(self) -> bool:
        """No drone flies: whether one given up for its silence may still come back (waited for
        :data:`RETURN_WAIT_S` of its clock or :data:`RETURN_WAIT_WALL_S` of the wall)."""
        wall = asyncio.get_running_loop().time()
        waiting = []
        for k, (last_hb_s, lost_wall) in list(self._silent.items()):
            v = self.vehicles[k]
            if v is not None and (v.now_s() - last_hb_s < RETURN_WAIT_S
                                  or wall - lost_wall < RETURN_WAIT_WALL_S
                                  or k in self._back):
                waiting.append(k)
        if waiting and not self._waiting_said:
            self._waiting_said = True
            self.notify("no drone answers: waiting for " + ", ".join(
                f"drone {k + 1}" for k in waiting) + " to come back")
        elif not waiting:
            for k in list(self._silent):
                del self._silent[k]
                self.notify(f"drone {k + 1}: silent for good, given up")
        return bool(waiting)

    def _alive(self) -> list[int]:
        return sorted(self.agents)

    async def _process_takeovers(self) -> None:
        for failed in list(self._pending):
            if failed in self._takeover_busy or failed in self._back:
                continue  # answering again (a stall of the fleet, of the link): it may come back
            alive = [a for a in self._alive() if a not in self._takeover_busy]
            if not alive:
                if not self.agents and failed not in self._silent and all(
                        self.vehicles[k] is None or k in self._lost for k in range(self.n)):
                    self._pending.remove(failed)
                continue
            remainder = self._remainder(failed)
            if remainder is None or remainder.is_empty:
                self._pending.remove(failed)
                self.notify(f"drone {failed + 1}: its sub-area was already swept")
                continue
            successor = choose_successor(failed, alive, self.plan, remainder_m=remainder)
            agent = self.agents[successor]
            if agent.phase not in ("sweep", "done"):
                continue  # wait until its search is over; then move the dividing line
            if getattr(agent, "remote", False):
                # The bus hands no new mission to a remote agent: this drone's agent runs
                # here from now on, and takes the remainder over once it is back on its path.
                self._ground_agent(successor, f"to take over drone {failed + 1}'s strip, the "
                                   "control center runs its agent from the ground",
                                   reason="takeover")
                continue
            self._pending.remove(failed)
            self._takeover_busy.add(successor)
            self._handing.add(failed)
            self._tasks.append(asyncio.create_task(
                self._takeover(failed, successor, remainder)))

    def _remainder(self, failed: int) -> Any:
        """The failed drone's unswept part of its own sub-area, and any it had inherited."""
        from shapely.ops import unary_union

        rec = self.state.drone(failed)
        own = self.plan.drones[failed]
        n_own = len(own.path_m)
        pos = rec.position_deg
        pos_m = self.frame.point_to_local(*pos) if pos else own.launch_m
        pieces = []
        if not rec.launched:
            pieces.append(own.sub_area.polygon_m)
        else:
            idx = min(rec.path_index, n_own)
            if rec.breakpoint_index is not None:
                idx = min(idx, rec.breakpoint_index)
            r = unswept_remainder(own, idx - 1, (float(pos_m[0]), float(pos_m[1])),
                                  self.radius_m,
                                  reached_tolerance_m=self.config.fleet.acceptance_radius_m)
            if r is not None:
                pieces.append(r)
        for other in rec.inherited:  # taken over earlier: swept again whole (conservative)
            r = self._inherited_polygon(other)
            if r is not None:
                pieces.append(r)
        if not pieces:
            return None
        merged = unary_union(pieces)
        if not self.plan.area.is_convex:  # swept by a boustrophedon path: any shape will do
            return merged.intersection(self.plan.area.polygon_m)
        return merged.convex_hull if merged.geom_type != "Polygon" else merged

    def _inherited_polygon(self, other: int) -> Any:
        return self._inherited.get(other)

    def _polygon_m(self, outline_deg: Sequence[tuple[float, float]]) -> Any:
        from shapely.geometry import Polygon

        lats, lons = zip(*outline_deg, strict=True)
        return Polygon(np.column_stack(self.frame.to_local(lats, lons)))

    def _outline_deg(self, polygon_m: Any) -> tuple[tuple[float, float], ...]:
        xs, ys = polygon_m.exterior.xy
        lats, lons = self.frame.to_geodetic(xs[:-1], ys[:-1])
        return tuple((round(float(a), 8), round(float(b), 8))
                     for a, b in zip(lats, lons, strict=True))

    async def _takeover(self, failed: int, successor: int, remainder: Any) -> None:
        agent = self.agents.get(successor)
        try:
            if agent is None or failed not in self._lost:  # lost, or the failed one is back
                if failed in self._lost:
                    self._pending.append(failed)
                return
            rest = list(agent.path_m[min(agent.path_index, len(agent.path_m)):])
            here = agent.position_m or agent.path_m[-1]
            start = rest[-1] if rest else here
            ext = takeover_path(remainder, self.plan.sweep_direction_rad,
                                self.plan.lane_spacing_m, self.radius_m, start,
                                no_fly=self.plan.area.nofly)
            # The mission on the vehicle with the remainder's zigzag appended: every item the
            # drone may be flying keeps its index and its target, so an autopilot that goes on
            # at its current index after the upload (ArduCopter and PX4 both do) stays on its
            # lane, and the start set with the upload is the item it already flies.
            rec = self.state.drone(successor)
            ext_deg = tuple(tuple(map(float, self.frame.point_to_geodetic(x, y)))
                            for x, y in ext)
            new_rec = replace(rec, path_deg=(*rec.path_deg, *ext_deg),
                              inherited=(*rec.inherited, failed), breakpoint_deg=None,
                              breakpoint_index=None)
            items = self._items_for(new_rec)
            path_m = self._path_m(new_rec)
            start_index = min(agent.path_index, len(agent.path_m))
            strategy = self._strategy(successor, path_m)
            if isinstance(agent.strategy, SweepSearch) and isinstance(strategy, SweepSearch):
                strategy.continue_from(agent.strategy)
            await agent.replace_mission(items, path_m, strategy, start_index=start_index)
            self._inherited = {**self._inherited, failed: remainder}
            self._drone(successor, path_deg=new_rec.path_deg, path_index=start_index,
                        inherited=new_rec.inherited, breakpoint_deg=None,
                        breakpoint_index=None)
            t = self.mission_time_s()
            self._save(takeovers=(*self.state.takeovers, TakeoverRecord(
                failed=failed, successor=successor, t_s=round(t, 3),
                remainder_m2=round(float(remainder.area), 1),
                remainder_deg=self._outline_deg(remainder if remainder.geom_type == "Polygon"
                                                else remainder.convex_hull),
                successor_path_len=len(rec.path_deg))))
            self.notify(f"drone {successor + 1} takes over drone {failed + 1}'s unswept "
                        f"{remainder.area / 1e6:.2f} km^2 ({len(ext)} waypoints added)")
        except SweepSearchError as exc:
            self.notify(f"drone {successor + 1}: takeover upload failed ({exc}); retrying")
            if failed in self._lost:
                self._pending.append(failed)
        finally:
            self._takeover_busy.discard(successor)
            self._handing.discard(failed)

    def _union_deployment(self, n: int) -> UnionDeployment:
        """n spots by union coverage on the density fitted to every sample and spot."""
        spots = [(s.position_m, s.users) for s in self.bus.all_spots()]
        # the agents may append samples meanwhile (this runs in a thread): a consistent prefix
        count = min(len(self.bus.samples_m), len(self.bus.sample_users))
        samples_m = np.asarray(self.bus.samples_m[:count], dtype=float).reshape(-1, 2)
        users = self.bus.sample_users[:count]
        dep, est = union_deployment(samples_m, users, n, self.radius_m,
                                    area=self.plan.area.polygon_m, spots=spots)
        log.info("union deployment: %d samples (drones %s) and %d spots, fit rms %.1f users, "
                 "%d spots serving ~%.0f users", est.samples - len(spots),
                 sorted(d + 1 for d in self.bus.sampled_drones), len(spots),
                 est.rms_residual, len(dep.positions_m), dep.estimated_served)
        ranked = choose_deployment(self.bus.all_spots(), n, min_separation_m=self.radius_m)
        chosen, value, how = counted_or_union(
            dep, [(s.position_m, s.users) for s in ranked],
            disjoint_sampled_spots(samples_m, users, n, self.radius_m), est, self.radius_m)
        if how != "union":
            log.info("the measured spots%s serve %d users, as many as the estimate promises: "
                     "deploying to them", " with union spots swapped in" if how == "mixed" else "",
                     round(value))
            return UnionDeployment(positions_m=chosen, estimated_served=value, gains=())
        return dep

    async def _deploy(self) -> None:
        # The fit takes a few CPU seconds on a starved machine: off the event loop, so the
        # links are read and the vehicles' heartbeats seen meanwhile.
        done_s = self.mission_time_s()
        self._union = await asyncio.to_thread(self._union_deployment, len(self._alive()))
        self._send_deployment()
        self.deploying = True
        self.sweep_done_s = done_s
        self._save(deploying=True, sweep_done_s=round(self.sweep_done_s, 3))
        self.notify(f"sweep done at {self.sweep_done_s:.0f} s: deploying "
                    f"{len(self._union.positions_m)} drone(s) to the best spots "
                    f"(~{self._union.estimated_served:.0f} users estimated)")
        self._deployment_version = -1  # the timeline shows this deployment from now on

    def _send_deployment(self) -> None:
        """Every live drone to its spot of ``self._union``: the flight in layers and, when
        configured, each spot's refinement."""
        assert self._union is not None
        alive = self._alive()  # a drone may have been lost during the fit
        positions = [self.agents[k].position_m or (0.0, 0.0) for k in alive]
        av = self.config.avoidance
        # A spot inside a no-fly zone is moved to the nearest allowed point (issue 11).
        targets = [self.plan.area.nofly.nearest_allowed(p) for p in self._union.positions_m]
        flight = plan_deployment_flight(positions, targets, alt_m=self.alt_m,
                                        clearance_m=av.d_safe_m + av.margin_m,
                                        vertical_separation_m=av.vertical_separation_m)
        self._union = replace(self._union, positions_m=flight.spots_m)
        refine = self.config.search.refine_deployment
        refinements = deployment_refinements(flight.orders, self.radius_m, self.plan.area) if (
            refine) else [None] * len(alive)
        if self.bridge is not None:  # a remote agent builds its own refinement from these
            spot_of = {k: o.spot_m for k, o in zip(alive, flight.orders, strict=True) if o}
            self.bridge.set_deployment([spot_of.get(k) for k in range(len(self.vehicles))],
                                       refine=refine)
        for k, order, refinement in zip(alive, flight.orders, refinements, strict=True):
            if order is not None:
                self.agents[k].strategy.deploy(order.spot_m, order.transit_alt_m, refinement)
                self._deploy_targets[k] = order.spot_m
                lat, lon = self.frame.point_to_geodetic(*order.spot_m)
                self._drone(k, deploy_deg=(float(lat), float(lon)),
                            deploy_alt_m=round(order.transit_alt_m, 2))
        layers = sorted({o.layer for o in flight.orders if o is not None})
        if layers != [0]:
            self.notify("deployment transits in altitude layers " + ", ".join(
                f"drone {k + 1} +{o.layer * av.vertical_separation_m:.0f} m"
                for k, o in zip(alive, flight.orders, strict=True) if o is not None and o.layer))

    def _verifies(self) -> bool:
        """Whether the deployment gets its second round (:mod:`mission.verification`): the
        drones refine their spots, and every one of them samples into this control center
        (a remote agent's samples and refinement stay aboard)."""
        search = self.config.search
        return (search.verify_deployment and search.refine_deployment
                and not self.remote_agents and not self.state.verified)

    def _second_round_spots(self) -> tuple[tuple[Vec, ...], float, float] | None:
        """The better spots the drones' own counts point to, or None to stay."""
        deployed = [(self._spot_of(k), getattr(self.agents[k].strategy, "deployed_users", None))
                    for k in self._deploy_targets if k in self.agents]
        n = len(deployed)
        ranked = choose_deployment(self.bus.all_spots(), n, min_separation_m=self.radius_m)
        count = min(len(self.bus.samples_m), len(self.bus.sample_users))
        samples_m = np.asarray(self.bus.samples_m[:count], dtype=float).reshape(-1, 2)
        return second_round(deployed, [(s.position_m, s.users) for s in ranked], samples_m,
                            self.bus.sample_users[:count], self.radius_m,
                            area=self.plan.area.polygon_m)

    async def _verify(self) -> None:
        """The deployment's second round, once every drone has refined its spot: the fleet
        is sent to better spots if the drones' counts point to some."""
        self._save(verified=True)
        moved = await asyncio.to_thread(self._second_round_spots)
        if moved is None or not self.deploying or self.recovery:
            return
        spots, offered, counted = moved
        self._union = UnionDeployment(positions_m=spots, estimated_served=offered, gains=())
        self._send_deployment()
        self.notify(f"second round: the drones' spots serve ~{counted:.0f} users as they counted "
                    f"them; moving to spots that serve ~{offered:.0f}")
        self._deployment_version = -1

    def _recover(self) -> None:
        """Fly every drone home in its layer to land in turn (:mod:`mission.recovery`)."""
        for k in [k for k in self._alive() if k in self.remote_agents and self.bridge]:
            self._ground_agent(k, "returning home: its agent runs in the control center",
                               reason="recovery")
        alive = self._alive()
        homes = [self._home_m(k) for k in alive]
        # the shared tracks: a remote agent's drone just grounded has no position here yet
        positions = [getattr(self.bus.tracks.get(k), "position_m", None)
                     or self.agents[k].position_m or home
                     for k, home in zip(alive, homes, strict=True)]
        av = self.config.avoidance
        slots = recovery_slots(positions, homes, alt_m=self.alt_m, d_safe_m=av.d_safe_m,
                               clearance_m=av.d_safe_m + av.margin_m,
                               vertical_separation_m=av.vertical_separation_m)
        for k, home, slot in zip(alive, homes, slots, strict=True):
            after = None if slot.land_after is None else alive[slot.land_after]
            self.recovery[k] = replace(slot, land_after=after)
            self.agents[k].strategy.return_home(home, slot.return_alt_m)
        self._save(recovering=True)
        self.notify("returning home to land, in layers: " + ", ".join(
            f"drone {k + 1} at {s.return_alt_m:.0f} m" for k, s in sorted(self.recovery.items())))

    def _home_m(self, k: int) -> Vec:
        """Where drone ``k`` lands: its autopilot's home (HOME_POSITION, where its own RTL
        goes), else where it took off, else its planned launch point."""
        v = self.vehicles[k]
        if v is not None and v.home_deg is not None and any(v.home_deg[:2]):
            x, y = self.frame.point_to_local(v.home_deg[0], v.home_deg[1])
            return (float(x), float(y))
        home = getattr(self.agents.get(k), "launch_m", None) or self.plan.drones[k].launch_m
        return (float(home[0]), float(home[1])) if home is not None else (0.0, 0.0)

    def _land_in_turn(self) -> None:
        # one lost on the way home counts as down: the next does not wait for it
        for k in landing_turns({k: a.phase for k, a in self.agents.items()},
                               {k: tr.alt_m for k, tr in self.bus.tracks.items()},
                               self.recovery, self._landed | self._lost,
                               vertical_separation_m=self.config.avoidance.vertical_separation_m):
            self.agents[k].strategy.land()
            self._drone(k, phase="landing")
            self.notify(f"drone {k + 1} over its home: landing")

    def _all_deployed(self) -> bool:
        return all(self.agents[k].phase == "deployed" for k in self._deploy_targets
                   if k in self.agents)

    # ------------------------------------------------------------------ timeline / results
    def _deployment_now(self) -> tuple[Vec, ...]:
        if self._union is not None:  # chosen at the sweep's end, as the drones refine it
            if not self._deploy_targets:
                return self._union.positions_m
            return tuple(self._spot_of(k) for k in self._deploy_targets)
        n = len(self._alive()) or self.n
        chosen = choose_deployment(self.bus.all_spots(), n, min_separation_m=self.radius_m)
        return tuple(c.position_m for c in chosen)

    def _spot_of(self, k: int) -> Vec:
        """Where deploying drone ``k`` will hover: the best point its refinement found so far
        (an in-process agent's), else the spot it was sent to."""
        agent = self.agents.get(k)
        spot = getattr(agent.strategy, "deployed_spot_m", None) if agent is not None else None
        return self._deploy_targets[k] if spot is None else spot

    def _measured_served(self, deployment: Sequence[Vec]) -> int | None:
        """The users the deployment serves as its drones counted them, when every drone has
        refined its spot and no two disks overlap (so no user is counted twice)."""
        counts = [getattr(self.agents[k].strategy, "deployed_users", None)
                  if k in self.agents else None for k in self._deploy_targets]
        apart = all(math.dist(a, b) >= 2 * self.radius_m
                    for a, b in itertools.combinations(deployment, 2))
        if not counts or any(c is None for c in counts) or not apart:
            return None
        return int(sum(c for c in counts if c is not None))

    def _score(self, deployment: Sequence[Vec]) -> int:
        if not deployment:
            return 0
        if self.users is not None:
            return served_users(self.users.users_m, np.asarray(deployment).reshape(-1, 2),
                                self.radius_m)
        if self._union is not None:
            measured = self._measured_served(deployment)
            if measured is not None:
                return measured
            if deployment == self._union.positions_m:
                return int(round(self._union.estimated_served))
        chosen = choose_deployment(self.bus.all_spots(), len(deployment),
                                   min_separation_m=self.radius_m)
        return int(sum(c.users for c in chosen))

    def _timeline_point(self, t_s: float) -> None:
        if self._deployment_version != self.bus.version or self._union is not None:
            new = self._deployment_now()
            if new != self._deployment:
                self._deployment = new
                self._served = self._score(new)
            self._deployment_version = self.bus.version
        lat_lon = [[round(float(a), 7), round(float(b), 7)] for a, b in
                   (self.frame.point_to_geodetic(x, y) for x, y in self._deployment)]
        self._timeline.append({"t": round(t_s, 3), "deployment": lat_lon,
                               "served": int(self._served)})
        state = replace(self.state, timeline=tuple(self._timeline))
        for k, agent in self.agents.items():  # where each sweep is, for a resume
            if agent.phase == "sweep" and agent.position_m is not None:
                lat, lon = self.frame.point_to_geodetic(*agent.position_m)
                state = state.with_drone(replace(state.drone(k), path_index=agent.path_index,
                                                 position_deg=(float(lat), float(lon))))
        self.store.update(state)
        self.write_result()

    def result_dict(self) -> dict[str, Any]:
        f = self.frame

        def ll(p: Vec) -> list[float]:
            lat, lon = f.point_to_geodetic(*p)
            return [round(float(lat), 7), round(float(lon), 7)]

        final = [ll(p) for p in self._deployment]
        out: dict[str, Any] = {
            "schema": 1,
            "source": "closed-loop",
            "algorithm": "sweep-search",
            "drones": self.n,
            "coverage_radius_m": self.radius_m,
            "sample_period_s": self.config.search.sample_period_s,
            "time_limit_s": self.time_limit_s,
            "timeline": self._timeline,
            "final_deployment": final,
            "served": int(self._timeline[-1]["served"]) if self._timeline else 0,
            "served_from": "users file" if self.users is not None else "reported counts",
            "estimated_served": (None if self._union is None
                                 else round(self._union.estimated_served, 1)),
            "sweep_done_s": None if self.sweep_done_s is None else round(self.sweep_done_s, 3),
            "ended_s": round(self.ended_s, 3),
            "outcome": self.outcome,
            "detected": [{"lat": ll(s.position_m)[0], "lon": ll(s.position_m)[1],
                          "users": s.users, "drone": s.drone + 1, "t": round(s.t_s, 3)}
                         for s in self.bus.detected],
            "spots": [{"lat": ll(s.position_m)[0], "lon": ll(s.position_m)[1],
                       "users": s.users, "drone": s.drone + 1, "t": round(s.t_s, 3)}
                      for s in self.bus.all_spots()],
            "takeovers": [{"failed": t.failed + 1, "successor": t.successor + 1, "t": t.t_s,
                           "remainder_m2": t.remainder_m2, "undone": t.undone}
                          for t in self.state.takeovers],
            "returns": self.returns,
            "handovers": self.handovers,
            "failed": [{"drone": r.drone + 1, "error": r.error} for r in self.state.drones
                       if r.phase in ("failed", "lost")],
            "restarts": self.state.restarts,
            "agent_failovers": self.agent_failovers,
            "rejected_frames": self.rejected_frames(),
            "outputs": self.outputs.summary(),
            "separation": self.separation.summary(),
            "user_counts": {**self.user_counts.summary(), "samples": sum(
                a.samples for a in self._all_agents.values())},
            "agents": {str(k + 1): {"steps": a.steps, "users_samples": a.samples,
                                    "steps_without_users": a.missing,
                                    "command_failures": a.executor.failures,
                                    "sample_lag_mean_s": round(
                                        a.lag_ms_sum / max(a.samples, 1) / 1000.0, 3),
                                    "sample_lag_max_s": round(a.lag_ms_max / 1000.0, 3)}
                       for k, a in sorted(self._all_agents.items())},
        }
        if self.users is not None:
            out["users"] = int(self.users.size)
            if self._oracle is not None:
                out["full_knowledge_served"] = self._oracle
        return out

    def rejected_frames(self) -> dict[str, int]:
        """Frames dropped by the links (broken, or from a second source for a system id; with
        signing, unsigned, wrongly signed or replayed) and USERS from a component that is not
        the payload's, over every link of this run."""
        links = {id(v.link): v.link for v in self.vehicles if v is not None}
        if self.agents_link is not None:
            links[id(self.agents_link)] = self.agents_link
        out = {"bad_frame": 0, "other_source": 0}
        if any(getattr(link, "signing_key", None) is not None for link in links.values()):
            out.update(unsigned=0, bad_signature=0, replayed=0)
        for link in links.values():
            for reason, n in getattr(link, "rejected", {}).items():
                out[reason] = out.get(reason, 0) + n
        out["users_component"] = sum(v.users_rejected for v in self.vehicles if v is not None)
        return out

    def write_result(self) -> None:
        self.outputs.write_text(RESULT_FILE, json.dumps(self.result_dict(), indent=1) + "\n")

    # ------------------------------------------------------------------ the run
    async def run(self) -> dict[str, Any]:
        """Fly the whole mission; returns the ``result.json`` content."""
        self.out.mkdir(parents=True, exist_ok=True)
        self.store.update(self.state)
        if self.state.deploying:
            self.deploying = True
        if self.remote_agents and self.agents_link is not None:
            from gcs.remote_agent import BusBridge

            self.bridge = BusBridge(self.agents_link, self.bus, {
                v.sysid: k for k, v in enumerate(self.vehicles)
                if v is not None and k in self.remote_agents}).start()
        await asyncio.gather(*(self._prepare(k) for k in range(self.n)))
        try:
            while True:
                await asyncio.sleep(SUPERVISE_PERIOD_S)
                t = self.mission_time_s()
                self._watch_separation(t)
                self._watch_user_counts()
                self._check_lost()
                self._check_returned()
                self._check_remote_agents()
                self.outputs.poll()
                if self._pending:
                    await self._process_takeovers()
                if self._cuts:
                    self._process_cuts()
                if self.config.search.balance and not self.deploying:
                    self._process_balance(t)
                if not self.agents and not self._takeover_busy:
                    if self._awaiting_return():
                        continue  # nothing to supervise meanwhile: no agent, no clock
                    self.outcome = "no drone left"
                    self.notify("no drone is flying any more")
                    break
                busy = self._pending or self._takeover_busy
                if not self.deploying and not busy and all(
                        a.phase == "done" for a in self.agents.values()):
                    await self._deploy()
                while t >= self._next_timeline_s - 1e-9 and self.agents:
                    # Stamped with the period's nominal time (the supervisor sees it a
                    # moment late at a high simulator speedup), so points are 10 s apart.
                    self._timeline_point(self._next_timeline_s)
                    self._next_timeline_s += TIMELINE_PERIOD_S
                if self.deploying and not self.recovery and self._all_deployed():
                    if self._verifies():
                        await self._verify()
                        continue  # the timeline first: the fit took a while on the clock
                    if self.return_after_s is None:
                        self.outcome = "deployed"
                        break
                    if self._deployed_at_s is None:
                        self._deployed_at_s = t
                        self.notify(f"deployed: returning home in {self.return_after_s:g} s")
                    if t - self._deployed_at_s >= self.return_after_s or self.state.recovering:
                        self._recover()
                if self.recovery:
                    self._land_in_turn()
                    if all(k in self._landed or k in self._lost for k in self.recovery):
                        self.outcome = "landed"
                        break
                if t >= self.time_limit_s:
                    self.outcome = "time limit"
                    self.notify(f"time limit {self.time_limit_s:g} s reached")
                    break
        finally:
            await self._stop_agents()
            if self.bridge is not None:
                await self.bridge.close()
        self.ended_s = self.mission_time_s() or self.ended_s
        local = [a for a in self._all_agents.values() if not getattr(a, "remote", False)]
        if local and self.outcome in ("deployed", "landed") and not any(
                a.samples for a in self._all_agents.values()):
            # flown blind from start to end: nothing it reports can be trusted
            self.outcome = "no user counts"
            comp = self.config.mavlink.users_component
            self.notify("no user-count sample arrived during the whole run: check the payload "
                        f"(NAMED_VALUE_INT USERS from component {comp})")
        self._deployment_version = -1
        self._timeline_point(self.ended_s)
        if self.users is not None:
            placement = best_placement(self.users.users_m, self.n, self.radius_m)
            self._oracle = served_users(self.users.users_m, placement, self.radius_m)
        self._save(finished=True)
        self.write_result()
        return self.result_dict()

    async def _stop_agents(self) -> None:
        for agent in self._all_agents.values():
            agent.stop()
        await cancel_and_wait([*self._agent_tasks.values(), *self._tasks])
