"""The onboard agent runtime: one per drone, drives a strategy from a vehicle's telemetry.

The agent runs the same strategy objects as the fast simulator (:mod:`mission.strategies`),
timed by the vehicle's clock (``time_boot_ms``, seed section 3.2: one sample every T_s):

- it builds an :class:`~mission.strategies.Observation` for every USERS sample (the count the
  payload measured at vehicle time t, with the position reported for that same t), or after
  4 T_s of vehicle time without one (lost samples: ``users`` is None);
- ``path_index`` comes from MISSION_CURRENT mapped through the uploaded mission items
  (:func:`path_index_of_seq`); once the mission is complete it is ``len(path)``;
- it executes the decision's command on the autopilot (:class:`CommandExecutor`):
  :class:`~mission.strategies.FollowMission` -> MISSION_SET_CURRENT to the waypoint's item and
  AUTO, :class:`~mission.strategies.GoTo` -> a GUIDED target (ArduPilot: GUIDED and
  SET_POSITION_TARGET_GLOBAL_INT; PX4: DO_REPOSITION), :class:`~mission.strategies.Hold` -> a
  target where the drone is;
- reports and candidates go to the :class:`FleetBus` (the control center's registry), which
  labels them detected and shares them with every agent at once, with every drone's track for
  collision avoidance (seed section 3.3).

The agent runs in the control center's process by default (an asyncio task per drone); the bus
is the only thing it shares, so it can run on a companion computer with a bus over MAVLink.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from gcs.autopilot import Flavour
from gcs.commands_client import command
from gcs.vehicle import Vehicle
from mission.avoidance import Track
from mission.deployment import Spot
from mission.errors import SweepSearchError
from mission.frame import LocalFrame
from mission.mission_items import DO_CHANGE_SPEED, NAV_WAYPOINT, MissionItem, nav_index_of_waypoint
from mission.strategies import Command, Decision, FollowMission, Hold, Land, Observation
from mission.strategies.base import StrategyBase
from mission.strategies.observation import SearchInFlight
from mission.strategies.sweep_search import explained_by

log = logging.getLogger(__name__)

Vec = tuple[float, float]
MISSION_STATE_COMPLETE = 5  # MAVLink MISSION_STATE_COMPLETE
MISSING_SAMPLE_FACTOR = 4.0
"""Without a USERS sample for this many T_s of vehicle time, step anyway (users=None): the
strategy still flies its arc when the payload is silent. The samples arrive a little after the
position of the same instant (they travel through the payload), so this is not 1.5 T_s."""
POSITION_HISTORY = 64
SPEED_TOLERANCE_M_S = 0.3
TRACK_STALE_S = 2.0
"""A neighbour's track not updated for this many wall seconds is ignored (drones' clocks are
their own, so the age is taken on the bus's monotonic clock)."""
MODE_CONFIRM_S = 3.0
"""Vehicle seconds a commanded AUTO may take to show in the heartbeat before it is re-sent."""
GOTO_REPEAT_S = 2.0
"""An unchanged PX4 reposition target is sent again after this many vehicle seconds."""
GOTO_MOVE_M = 1.0
"""A GoTo target moved less than this is not sent again (PX4: one acknowledged command)."""
RESUME_CURRENT_WAIT_S = 5.0
"""Vehicle seconds a resumed agent waits for a MISSION_CURRENT of its own before it takes the
vehicle's last one (a lossy link), so its first step knows the item the vehicle flies."""


def path_index_of_seq(items: Sequence[MissionItem], seq: int) -> int:
    """The path waypoint a mission's current item ``seq`` flies to (caller's numbering).

    Items before the first waypoint (take-off, speed) map to 0; a waypoint to its index among
    the NAV_WAYPOINT items; anything past the last waypoint to ``len(path)``.
    """
    n = 0
    for k, item in enumerate(items):
        if k >= seq and item.command == NAV_WAYPOINT:
            return n
        if item.command == NAV_WAYPOINT:
            n += 1
    return n


@dataclass
class DroneTrack:
    """What the bus knows of one drone: its latest position and velocity (local frame).

    ``launching`` is true while the drone is within the launch zone (see :class:`Agent`);
    ``alt_m`` is its height above home, when known; ``clock_rate`` its vehicle seconds per
    wall second (a sped-up simulator's), to age the track by; ``searching`` the search it is
    flying, if any (the others defer encounters of that cluster to it).
    """

    position_m: Vec
    velocity_m_s: Vec
    t_s: float
    launching: bool = False
    alt_m: float | None = None
    clock_rate: float = 1.0
    received_s: float = field(default_factory=time.monotonic)
    searching: SearchInFlight | None = None


class FleetBus:
    """The shared registry between the control center and the agents.

    ``detected`` is the control center's registry of detected spots (each cluster once).
    Reports are deduplicated: a report is of a cluster already detected when it lies within
    ``dedupe_m`` (R_d) of a detected spot, or when that spot explains the encounter that
    started the reporting drone's search (:func:`mission.strategies.sweep_search.explained_by`,
    the test the strategy itself applies before searching: a drone that met the cluster just
    before its neighbour's report arrived searches it too). Of two reports of one cluster
    the one with more users is kept (the earlier on a tie). ``tracks`` are every drone's
    latest state.
    ``on_change`` is called after every change of the registry (the control center saves state).
    """

    def __init__(self, *, dedupe_m: float, detected: Sequence[Spot] = (),
                 candidates: Sequence[Spot] = ()) -> None:
        self.dedupe_m = dedupe_m
        self.detected: tuple[Spot, ...] = tuple(detected)
        self.candidates: list[Spot] = list(candidates)
        self.reports: list[Spot] = []  # every report received, in order
        self.tracks: dict[int, DroneTrack] = {}
        self.version = 0
        self.on_change: Callable[[], None] | None = None
        # Every user-count sample of the in-process agents (where, how many), for the
        # deployment by union coverage (mission.coverage); a remote agent's stay aboard.
        self.samples_m: list[Vec] = []
        self.sample_users: list[int] = []
        self.sampled_drones: set[int] = set()

    def add_sample(self, drone: int, position_m: Vec, users: int) -> None:
        """One USERS sample: ``users`` within R_d of ``position_m`` (local metres)."""
        self.samples_m.append(position_m)
        self.sample_users.append(users)
        self.sampled_drones.add(drone)

    def report(self, drone: int, spots: Sequence[Spot], candidates: Sequence[Spot], *,
               encounter: tuple[Vec, float] | None = None) -> None:
        """Reports (and candidates) of one drone; ``encounter`` is (breakpoint, heading)."""
        changed = False
        for spot in spots:
            self.reports.append(spot)
            same = [k for k, d in enumerate(self.detected)
                    if math.dist(d.position_m, spot.position_m) < self.dedupe_m
                    or (encounter is not None and d.drone != drone and explained_by(
                        d.position_m, encounter[0], encounter[1], self.dedupe_m))]
            if not same:
                self.detected = (*self.detected, spot)
                log.info("drone %d: cluster detected at (%.0f, %.0f) m, %d users", drone + 1,
                         spot.position_m[0], spot.position_m[1], spot.users)
                changed = True
            else:
                k = same[0]
                if spot.users > self.detected[k].users:
                    lst = list(self.detected)
                    lst[k] = spot
                    self.detected = tuple(lst)
                    changed = True
                log.info("drone %d: report at (%.0f, %.0f) m is a cluster already detected",
                         drone + 1, spot.position_m[0], spot.position_m[1])
        if candidates:
            self.candidates.extend(candidates)
            changed = True
        if changed:
            self.version += 1
            if self.on_change is not None:
                self.on_change()

    def all_spots(self) -> list[Spot]:
        return [*self.detected, *self.candidates]

    def searching(self, drone: int) -> tuple[SearchInFlight, ...]:
        """The searches the other drones are flying (of tracks heard lately: a drone lost
        mid-search holds up nobody)."""
        now_s = time.monotonic()
        return tuple(tr.searching for other, tr in self.tracks.items()
                     if other != drone and tr.searching is not None
                     and now_s - tr.received_s <= TRACK_STALE_S)

    def neighbours(self, drone: int, position_m: Vec, range_m: float, *,
                   alt_m: float | None = None,
                   vertical_separation_m: float = math.inf) -> tuple[Track, ...]:
        """Tracks of the other drones within ``range_m``, except drones still launching and
        drones at least ``vertical_separation_m`` above or below ``alt_m`` (both heights known):
        those are separated already, and a horizontal detour would only pull one off its lane."""
        out = []
        now_s = time.monotonic()
        for other, tr in self.tracks.items():
            if now_s - tr.received_s > TRACK_STALE_S:
                continue  # not heard from for a while (e.g. a drone being declared lost)
            if alt_m is not None and tr.alt_m is not None and (
                    abs(alt_m - tr.alt_m) >= vertical_separation_m):
                continue
            # where it is now: the track is up to a step old (T_s, plus the link), and two
            # drones closing at 20 m/s cover 10 m of d_safe + margin in half a second
            age_s = max(0.0, now_s - tr.received_s) * tr.clock_rate
            pos = (tr.position_m[0] + tr.velocity_m_s[0] * age_s,
                   tr.position_m[1] + tr.velocity_m_s[1] * age_s)
            if other != drone and not tr.launching and math.dist(pos, position_m) < range_m:
                out.append(Track(position_m=pos, velocity_m_s=tr.velocity_m_s))
        return tuple(out)


class CommandExecutor:
    """Turns strategy commands into autopilot commands, latest command wins.

    Repeated identical commands are not sent again (as the simulator's vehicle ignores them),
    except ArduPilot position targets, which are unacknowledged and so re-sent every step.
    A failed command is logged and tried again on the next step.
    """

    def __init__(self, vehicle: Vehicle, frame: LocalFrame, *, alt_m: float,
                 cruise_speed_m_s: float) -> None:
        self.vehicle = vehicle
        self.frame = frame
        self.alt_m = alt_m
        self.cruise_speed_m_s = cruise_speed_m_s
        self.items: list[MissionItem] = []
        self.mode: str | None = None  # what we last commanded: "AUTO", "GUIDED"
        self.auto_index: int | None = None
        # None: unknown, so the first FollowMission sends DO_CHANGE_SPEED (PX4 flies the
        # mission at MPC_XY_CRUISE whatever its DO_CHANGE_SPEED item says)
        ap = vehicle.autopilot
        self.speed_m_s: float | None = (cruise_speed_m_s if ap is None
                                        or ap.mission_speed_item_applies else None)
        self.goto_target: Vec | None = None
        self.goto_alt_m: float | None = None
        self._auto_since_s = -math.inf
        self._goto_sent_s = -math.inf
        self.current_index: Callable[[], int] | None = None  # the vehicle's path index now
        self._want: Command | None = None
        self._stopped = False
        self._event = asyncio.Event()
        self.lock = asyncio.Lock()  # held while a command runs (and while a mission is replaced)
        self.failures = 0
        self.last_error: str | None = None
        # Resumed: the vehicle may already fly the mission in AUTO, at the item the first
        # FollowMission names; then nothing is sent (a MISSION_SET_CURRENT would restart the
        # leg it is on, ArduCopter's "restarted command").
        self.adopt_auto = False
        # told the item the vehicle was set to fly (a sweep flown again after its mission was
        # complete: the agent no longer takes it for complete)
        self.on_current_set: Callable[[int], None] | None = None

    def reset(self) -> None:
        """Forget what the vehicle is believed to do (after a new upload or a resume)."""
        self.mode = None
        self.auto_index = None
        self.goto_target = None

    def want(self, cmd: Command) -> None:
        self._want = cmd
        self._event.set()

    def forget(self) -> None:
        """Drop a command not yet sent (it was decided for a mission being replaced)."""
        self._want = None

    def stop(self) -> None:
        self._stopped = True
        self._event.set()

    async def run(self) -> None:
        while not self._stopped:
            await self._event.wait()
            self._event.clear()
            if self._stopped:
                break
            try:
                async with self.lock:
                    cmd = self._want
                    if cmd is None:
                        continue
                    await self.apply(cmd)
            except SweepSearchError as exc:
                self.failures += 1
                self.last_error = str(exc)
                log.warning("%s: %s", self.vehicle.name, exc)
                self.reset()

    def _in_auto(self) -> bool:
        """AUTO was commanded and the heartbeat agrees (or has not had time to)."""
        if self.mode != "AUTO":
            return False
        if self.vehicle.now_s() - self._auto_since_s < MODE_CONFIRM_S:
            return True  # the heartbeat and MISSION_CURRENT have not had time to show it
        if self.vehicle.telemetry.mode != "AUTO":
            return False
        # The vehicle only moves forward along the mission: behind the item we set, the
        # MISSION_SET_CURRENT was lost (or an old acknowledgement taken for its own).
        return not (self.current_index is not None and self.auto_index is not None
                    and self.current_index() < self.auto_index)

    async def apply(self, cmd: Command) -> None:
        v = self.vehicle
        adopt, self.adopt_auto = self.adopt_auto, False
        if isinstance(cmd, FollowMission):
            if self._in_auto():
                return  # in AUTO the vehicle continues by itself (as in the simulator)
            if adopt and v.telemetry.mode == "AUTO" and self.current_index is not None and (
                    self.current_index() == cmd.from_index):
                log.debug("%s: resumed in AUTO at path waypoint %d", v.name, cmd.from_index)
                await self._flying_auto(cmd.from_index)
                return
            seq = nav_index_of_waypoint(self.items, cmd.from_index) if cmd.from_index < sum(
                1 for it in self.items if it.command == NAV_WAYPOINT) else len(self.items) - 1
            log.debug("%s: AUTO from path waypoint %d (mission item %d)", v.name,
                      cmd.from_index, seq)
            await v.set_current(seq)
            if self.on_current_set is not None:
                self.on_current_set(seq)
            await self._set_mode("AUTO")
            await self._flying_auto(cmd.from_index)
            return
        if isinstance(cmd, Land):
            if self.mode != "LAND":
                await self._set_mode("LAND")
                self.mode = "LAND"
                self.goto_target = None
            return
        if isinstance(cmd, Hold):
            pos = v.telemetry.position
            if self.mode == "GUIDED" and self.goto_target is not None:
                return
            if pos is None:
                return
            target = self.frame.point_to_local(pos.lat_deg, pos.lon_deg)
            await self._goto((float(target[0]), float(target[1])), self.cruise_speed_m_s)
            return
        await self._goto(cmd.position_m, cmd.speed_m_s, cmd.alt_m)

    async def _set_mode(self, mode: str) -> None:
        await self.vehicle.set_mode(mode)
        ap = self.vehicle.autopilot
        if ap is not None and ap.mode_change_resets_speed:
            self.speed_m_s = None

    async def _flying_auto(self, from_index: int) -> None:
        """The vehicle flies its mission in AUTO from path waypoint ``from_index``."""
        await self._speed(self.cruise_speed_m_s)
        self.mode = "AUTO"
        self._auto_since_s = self.vehicle.now_s()
        self.auto_index = from_index
        self.goto_target = None

    async def _speed(self, speed_m_s: float) -> None:
        if self.speed_m_s is not None and abs(self.speed_m_s - speed_m_s) < SPEED_TOLERANCE_M_S:
            return
        await self.vehicle.command(command(DO_CHANGE_SPEED, 1, speed_m_s, -1))
        self.speed_m_s = speed_m_s

    async def _goto(self, target_m: Vec, speed_m_s: float, alt_m: float | None = None) -> None:
        v = self.vehicle
        lat, lon = self.frame.point_to_geodetic(target_m[0], target_m[1])
        ap = v.autopilot
        assert ap is not None
        alt = self.alt_m if alt_m is None else alt_m
        moved = self.goto_target is None or math.dist(target_m, self.goto_target) > GOTO_MOVE_M \
            or alt != self.goto_alt_m
        if v.flavour is Flavour.PX4:
            # Acknowledged, but an ACK names only the command, so a late ACK of an earlier
            # reposition can pass for this one: the same target is sent again now and then.
            fresh = v.now_s() - self._goto_sent_s < GOTO_REPEAT_S
            if not moved and fresh and self.mode == "GUIDED" and self.speed_m_s is not None \
                    and abs(self.speed_m_s - speed_m_s) < SPEED_TOLERANCE_M_S:
                return
            spec = ap.reposition_command(lat, lon, alt, speed_m_s=speed_m_s,
                                         home_amsl_m=v.home_amsl_m)
            held = v.telemetry.custom_mode is not None and ap.is_mode(v.telemetry.custom_mode,
                                                                       "GUIDED")
            if self.mode == "GUIDED" and held:
                # Already in Hold: a moving target (an arc's carrot) is a stream of updates,
                # not acknowledged one by one. Waiting for each ACK (late when PX4 is busy)
                # left PX4 at each target, stopped: arcs at 1-4 m/s instead of ~9 measured.
                v.send(spec.to_message(v.sysid, v.compid, 0))
            else:
                await v.command(spec)  # the switch into Hold: acknowledged
            self._goto_sent_s = v.now_s()
            self.speed_m_s = speed_m_s
        else:
            if self.mode != "GUIDED":
                await self._set_mode("GUIDED")
            await self._speed(speed_m_s)
            v.send(ap.position_target(lat, lon, alt,
                                      time_boot_ms=v.telemetry.time_boot_ms or 0,
                                      target_system=v.sysid, target_component=v.compid))
        self.mode = "GUIDED"
        self.auto_index = None
        self.goto_target = target_m
        self.goto_alt_m = alt


class Agent:
    """One drone's onboard agent: observation -> strategy -> command, every T_s of vehicle time.

    ``drone`` is 0-based. ``items`` is the uploaded mission (no home item), whose NAV_WAYPOINTs
    are the strategy's path. :meth:`run` returns when :meth:`stop` is called.

    ``resume``: the drone flies already (a restarted control center): the first step waits
    for the vehicle's own MISSION_CURRENT (up to :data:`RESUME_CURRENT_WAIT_S`), so the
    strategy sees the item it flies, never item 0 for want of one, and a vehicle flying its
    mission in AUTO at the item the strategy names is left to fly it.

    Collision avoidance is not applied within ``launch_zone_m`` of the drone's own launch
    point (to it, or to it by others): drones launched together from one point stand a few
    metres apart, closer than d_safe, and with no relative motion while they climb, PCA would
    hold them there for ever. They leave the zone on diverging routes to their sub-areas.
    """

    def __init__(self, *, drone: int, vehicle: Vehicle, strategy: StrategyBase,
                 frame: LocalFrame, items: Sequence[MissionItem], path_m: Sequence[Vec],
                 alt_m: float, cruise_speed_m_s: float, sample_period_s: float, bus: FleetBus,
                 neighbour_range_m: float, launch_zone_m: float = 0.0,
                 vertical_separation_m: float = math.inf, resume: bool = False) -> None:
        self.drone = drone
        self.resume = resume
        self.launch_zone_m = launch_zone_m
        self.vertical_separation_m = vertical_separation_m
        self._alt_m: float | None = None  # height above home, from GLOBAL_POSITION_INT
        self.launch_m: Vec | None = None
        self.vehicle = vehicle
        self.strategy = strategy
        self.frame = frame
        self.items = list(items)
        self.path_m = tuple(path_m)
        self.sample_period_s = sample_period_s
        self.bus = bus
        self.neighbour_range_m = neighbour_range_m
        self.executor = CommandExecutor(vehicle, frame, alt_m=alt_m,
                                        cruise_speed_m_s=cruise_speed_m_s)
        self.executor.items = self.items
        self.executor.current_index = self.current_path_index
        self.executor.adopt_auto = resume
        self.executor.on_current_set = self._current_set
        self._heard_current = not resume  # a MISSION_CURRENT seen by this agent
        self._first_position_ms: int | None = None
        self._positions: deque[tuple[int, Vec, Vec]] = deque(maxlen=POSITION_HISTORY)
        self._last_users_ms: int | None = None
        self._last_step_ms: int | None = None
        self._raw_current: int | None = None
        self._complete = False
        self._await_fresh_current = False
        self._start_seq = 0
        self._stop = asyncio.Event()
        self._wake = asyncio.Event()
        self._lock = asyncio.Lock()
        self.steps = 0
        self.samples = 0  # steps on a USERS sample
        self.missing = 0  # steps without one
        self.lag_ms_sum = 0  # sample's vehicle time behind the latest position, summed
        self.lag_ms_max = 0
        self.path_index = 0
        self.last_t_s: float | None = None
        self.first_t_s: float | None = None  # vehicle time of its first step
        self.users_t_s: float | None = None  # vehicle time of the last USERS sample it used
        self.position_m: Vec | None = None
        self.on_step: Callable[[Agent, Decision], None] | None = None

    # ------------------------------------------------------------------ telemetry
    def _offset(self) -> int:
        ap = self.vehicle.autopilot
        return ap.mission_seq_offset() if ap is not None else 0

    def _on_message(self, msg: object) -> None:
        kind = msg.get_type()  # type: ignore[attr-defined]
        if kind == "GLOBAL_POSITION_INT":
            if msg.get_srcComponent() != self.vehicle.compid:  # type: ignore[attr-defined]
                return
            x, y = self.frame.point_to_local(msg.lat / 1e7, msg.lon / 1e7)  # type: ignore[attr-defined]
            v = (msg.vy / 100.0, msg.vx / 100.0)  # type: ignore[attr-defined]  (east, north)
            self._alt_m = msg.relative_alt / 1000.0  # type: ignore[attr-defined]
            self._positions.append((int(msg.time_boot_ms),  # type: ignore[attr-defined]
                                    (float(x), float(y)), v))
            self._wake.set()
        elif kind == "NAMED_VALUE_INT":
            self._wake.set()
        elif kind == "MISSION_CURRENT":
            seq = int(msg.seq) - self._offset()  # type: ignore[attr-defined]
            state = getattr(msg, "mission_state", 0)
            if self._await_fresh_current:
                # the start itself may be the last item (a mission cut back to the waypoint
                # the drone flies to): there the old mission and the new one agree
                if state == MISSION_STATE_COMPLETE or (
                        seq >= len(self.items) - 1 and seq != self._start_seq) or (
                        seq < self._start_seq):
                    return  # from before the new upload, or before we set its start
                self._await_fresh_current = False
            self._raw_current = seq
            self._heard_current = True
            if state == MISSION_STATE_COMPLETE or seq >= len(self.items):
                self._complete = True
            elif state and self._complete and seq < len(self.items) - 1:
                self._complete = False
        elif kind == "MISSION_ITEM_REACHED":
            seq = int(msg.seq) - self._offset()  # type: ignore[attr-defined]
            if not self._await_fresh_current and seq == len(self.items) - 1:
                self._complete = True

    def _current_set(self, seq: int) -> None:
        """The vehicle confirmed flying item ``seq`` (MISSION_CURRENT): not complete."""
        self._complete = False
        self._raw_current = seq

    def _current_from_vehicle(self) -> bool:
        """Resumed and no MISSION_CURRENT heard yet: after :data:`RESUME_CURRENT_WAIT_S` of
        positions, the vehicle's latest (True), else keep waiting (False)."""
        last_ms = self._positions[-1][0]
        if self._first_position_ms is None:
            self._first_position_ms = last_ms
        if last_ms - self._first_position_ms < RESUME_CURRENT_WAIT_S * 1000.0:
            return False
        self._heard_current = True
        seq = self.vehicle.telemetry.mission_current
        if seq is not None:
            self._raw_current = seq
            log.warning("drone %d: no MISSION_CURRENT since the resume; going on from item %d",
                        self.drone + 1, seq)
        return True

    def current_path_index(self) -> int:
        if self._complete:
            return len(self.path_m)
        if self._raw_current is None:
            return 0
        return min(path_index_of_seq(self.items, self._raw_current), len(self.path_m))

    def _position_at(self, t_ms: int) -> tuple[Vec, Vec] | None:
        if not self._positions:
            return None
        best = min(self._positions, key=lambda p: abs(p[0] - t_ms))
        return best[1], best[2]

    # ------------------------------------------------------------------ loop
    def stop(self) -> None:
        self._stop.set()
        self._wake.set()

    async def run(self) -> None:
        """Step the strategy until :meth:`stop`; commands run in a side task."""
        link = self.vehicle.link
        link.add_listener(self._on_message, sysid=self.vehicle.sysid)
        exec_task = asyncio.create_task(self.executor.run(), name=f"exec drone {self.drone + 1}")
        try:
            while not self._stop.is_set():
                await self._wake.wait()
                self._wake.clear()
                if self._stop.is_set():
                    break
                async with self._lock:  # a mission being replaced: observe it afterwards
                    obs = self._observation()
                    if obs is not None:
                        self._step(obs)
        finally:
            link.remove_listener(self._on_message, sysid=self.vehicle.sysid)
            self.executor.stop()
            await cancel_and_wait([exec_task])

    def _observation(self) -> Observation | None:
        """The observation due now, or None (no new sample and none missing yet)."""
        if not self._positions:
            return None
        if not self._heard_current and not self._current_from_vehicle():
            return None
        period_ms = self.sample_period_s * 1000.0
        users = self.vehicle.telemetry.users
        users_count: int | None = None
        t_ms: int
        if users is not None and users.time_boot_ms != self._last_users_ms and (
                self._last_step_ms is None or users.time_boot_ms > self._last_step_ms
                or users.time_boot_ms < self._last_step_ms - 10_000):  # a reboot
            t_ms = users.time_boot_ms
            self._last_users_ms = users.time_boot_ms
            self.users_t_s = users.time_boot_ms / 1000.0
            users_count = users.users
            self.samples += 1
            lag_ms = max(0, self._positions[-1][0] - t_ms)  # how far behind the vehicle
            self.lag_ms_sum += lag_ms
            self.lag_ms_max = max(self.lag_ms_max, lag_ms)
        else:
            latest = self._positions[-1][0]
            if self._last_step_ms is not None and latest < self._last_step_ms + (
                    MISSING_SAMPLE_FACTOR * period_ms):
                return None
            t_ms = latest
            self.missing += 1
        at = self._position_at(t_ms)
        if at is None:
            return None
        pos, vel = at
        self._last_step_ms = t_ms
        t_s = t_ms / 1000.0
        self.path_index = self.current_path_index()
        self.position_m = pos
        self.last_t_s = t_s
        if self.first_t_s is None:
            self.first_t_s = t_s
        if self.launch_m is None:
            self.launch_m = self._positions[0][1]
        launching = math.dist(pos, self.launch_m) < self.launch_zone_m
        self.bus.tracks[self.drone] = DroneTrack(
            position_m=pos, velocity_m_s=vel, t_s=t_s, launching=launching, alt_m=self._alt_m,
            clock_rate=self.vehicle.clock_rate,
            searching=getattr(self.strategy, "search_in_flight", None))
        neighbours = () if launching else self.bus.neighbours(
            self.drone, pos, self.neighbour_range_m, alt_m=self._alt_m,
            vertical_separation_m=self.vertical_separation_m)
        return Observation(t_s=t_s, position_m=pos, velocity_m_s=vel, users=users_count,
                           path_index=self.path_index, detected=self.bus.detected,
                           neighbours=neighbours, searching=self.bus.searching(self.drone))

    def _step(self, obs: Observation) -> None:
        decision = self.strategy.step(obs)
        if obs.users is not None:
            self.bus.add_sample(self.drone, obs.position_m, obs.users)
        if isinstance(decision.command, FollowMission) and not self.executor._in_auto():
            log.debug("drone %d: step t=%.1f path_index=%d raw_current=%s phase=%s -> %s",
                      self.drone + 1, obs.t_s, obs.path_index, self._raw_current,
                      self.strategy.phase, decision.command)
        self.steps += 1
        own = self.bus.tracks.get(self.drone)
        searching = getattr(self.strategy, "search_in_flight", None)
        if own is not None and own.searching != searching:
            # at once, not with the next step's track: a neighbour meeting the same cluster
            # a moment later defers to this search
            self.bus.tracks[self.drone] = replace(own, searching=searching)
        if decision.reports or decision.candidates:
            self.bus.report(self.drone, decision.reports, decision.candidates,
                            encounter=self._encounter() if decision.reports else None)
        self.executor.want(decision.command)
        if self.on_step is not None:
            self.on_step(self, decision)

    def _encounter(self) -> tuple[Vec, float] | None:
        """(encounter, heading there) of the search just reported, when known."""
        arc = getattr(self.strategy, "arc", None)
        if arc is not None:
            return arc.encounter_m, arc.heading_rad
        bp = getattr(self.strategy, "breakpoint", None)
        if bp is None:
            return None
        pos, index = bp
        if index < len(self.path_m):
            tx, ty = self.path_m[index]
            if math.dist((tx, ty), pos) > 1e-6:
                return pos, math.atan2(ty - pos[1], tx - pos[0])
        return None

    @property
    def phase(self) -> str:
        return self.strategy.phase

    # ------------------------------------------------------------------ re-planning
    async def replace_mission(self, items: Sequence[MissionItem], path_m: Sequence[Vec],
                              strategy: StrategyBase, *, start_index: int = 0) -> None:
        """Upload a new mission (confirmed by download), then fly it with ``strategy`` from
        path waypoint ``start_index``.

        Used for a takeover: the new mission is the one flown with the failed neighbour's
        unswept remainder appended, flown on from the waypoint the drone is heading for. Spots
        this drone found stay known to the new strategy through the bus's registry.
        """
        async with self._lock, self.executor.lock:
            self.executor.forget()
            start_seq = nav_index_of_waypoint(list(items), start_index)
            # the start set with the upload: ArduCopter in AUTO would fly the new list's item
            # at its old index meanwhile (measured: 20 m off the lane)
            await self.vehicle.upload_mission(list(items), start_seq=start_seq)
            self.items = list(items)
            self.path_m = tuple(path_m)
            self.executor.items = self.items
            self.executor.reset()
            self._complete = False
            self._start_seq = start_seq
            self._raw_current = self._start_seq
            self._await_fresh_current = True
            self.strategy = strategy
            self.path_index = start_index


async def cancel_and_wait(tasks: Sequence[asyncio.Task[Any]], *,
                          timeout_s: float = 5.0) -> None:
    """Cancel tasks and wait for them, cancelling again while any is left.

    Python 3.11's ``asyncio.wait_for`` can swallow a cancellation that arrives just as its
    awaitable completes, so one ``cancel()`` is not always the end of a task.
    """
    pending = {t for t in tasks if not t.done()}
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while pending and loop.time() < deadline:
        for t in pending:
            t.cancel()
        _, pending = await asyncio.wait(pending, timeout=0.2)
    for t in pending:
        log.warning("task %s did not stop", t.get_name())
    for t in tasks:
        if t.done() and not t.cancelled() and t.exception() is not None:
            log.debug("task %s ended with %r", t.get_name(), t.exception())
