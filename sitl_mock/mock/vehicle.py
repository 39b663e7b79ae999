"""One mock autopilot: MAVLink 2 over any number of links, PX4 or ArduPilot Copter behaviour.

Clock-driven and socket-free: datagrams come in through :meth:`MockVehicle.on_datagram`, and
:meth:`MockVehicle.update` (called with the vehicle clock) flies the vehicle, runs the mission
protocol's timers, emits telemetry streams and flushes each link's fault queue. Bad input
(malformed frames, bad CRCs, unknown messages, unknown commands) is ignored or answered as a
real autopilot answers it, never raised.

The vehicle holds its state (position, armed, mode and the behaviour it flies, targets, home)
and its mode changes; each of its other parts is its own module:

1. links and routing, :mod:`.link` (:class:`~.link.Router`): datagrams in through each link's
   fault queue, forwarded to other links by the MAVLink routing rules or handled here;
2. messages and commands, :mod:`.commands` (:class:`~.commands.Commands`): COMMAND_LONG /
   COMMAND_INT, setpoints, parameters, stream requests, and the mission protocol handed to
   :mod:`.mission_server`;
3. mission progress, :mod:`.mission_progress` (:class:`~.mission_progress.MissionProgress`):
   flying the stored mission item by item;
4. the flight model, :mod:`.flight` (:class:`~.flight.FlightModel`): physics, landed state,
   auto-disarm, battery;
5. telemetry, :mod:`.telemetry` (:class:`~.telemetry.Telemetry`): HEARTBEAT and the streams.

What differs between ArduPilot and PX4 is asked of the flavour (:mod:`.flavours`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mav

from mission.frame import LocalFrame
from sitl_mock.kinematics import KinematicLimits, KinematicState
from sitl_mock.mock.commands import Commands
from sitl_mock.mock.faults import NO_FAULTS, LinkFaults
from sitl_mock.mock.flavours import MAV_AUTOPILOT_PX4, Flavour
from sitl_mock.mock.flight import OFFBOARD_SETPOINT_TIMEOUT_S, FlightModel
from sitl_mock.mock.link import COMPID, Link, Router
from sitl_mock.mock.mission_progress import MissionProgress
from sitl_mock.mock.mission_server import MissionServer, MissionTiming, StoredItem, home_item
from sitl_mock.mock.telemetry import Telemetry
from sitl_mock.mock.transport import Addr, Transport

log = logging.getLogger(__name__)

__all__ = ["COMPID", "Link", "MockVehicle", "VehicleConfig"]


@dataclass(frozen=True, kw_only=True)
class VehicleConfig:
    sysid: int
    flavour: Flavour
    home_deg: tuple[float, float]
    home_amsl_m: float = 488.0
    cruise_speed_m_s: float = 10.0
    max_speed_m_s: float = 15.0
    accel_m_s2: float = 2.5
    climb_m_s: float = 3.0
    descent_m_s: float = 1.5
    acceptance_radius_m: float = 2.0
    battery_capacity_s: float = 4 * 3600.0
    rtl_alt_m: float = 30.0
    timing: MissionTiming = field(default_factory=MissionTiming)
    die_at_s: float | None = None  # motors stop at this vehicle time: no heartbeat, it falls
    disarm_at_s: float | None = None  # its failsafe disarms it then: it falls, heartbeats go on
    # (start, end) vehicle time of a stall: nothing in or out meanwhile, the mission flies on
    # (as a frozen autopilot link or companion looks from the ground); then it answers again
    stall_s: tuple[float, float] | None = None
    gps_noise_m: float = 0.0
    seed: int = 0
    physics_dt_s: float = 0.05
    # arming refused (as the flavour's autopilot refuses it) until this vehicle time after boot;
    # None: the flavour's measured default (ArduPilot 40 s, PX4 0 s)
    ekf_settle_s: float | None = None
    # MAVLink 2 signing key the vehicle was keyed with before boot (SETUP_SIGNING sets it too)
    signing_key: bytes | None = None


class MockVehicle:
    """One mock autopilot; see the module docstring."""

    def __init__(self, config: VehicleConfig, clock_now_s: Callable[[], float]) -> None:
        self.cfg = config
        self.sysid = config.sysid
        self.flavour = config.flavour
        self.now_s = clock_now_s
        self.frame = LocalFrame(config.home_deg[0], config.home_deg[1])
        self.home_xy_m = (0.0, 0.0)
        self.home_deg = config.home_deg
        self.home_amsl_m = config.home_amsl_m
        self.limits = KinematicLimits(speed_m_s=config.max_speed_m_s,
                                      accel_m_s2=config.accel_m_s2,
                                      climb_m_s=config.climb_m_s, descent_m_s=config.descent_m_s)
        self.state = KinematicState(x_m=0.0, y_m=0.0)
        self.params = dict(config.flavour.params)
        for key in ("SYSID_THISMAV", "MAV_SYS_ID"):
            if key in self.params:
                self.params[key] = float(self.sysid)
        self.cruise_m_s = config.cruise_speed_m_s
        self.speed_m_s = self.cruise_m_s
        self.ekf_settle_s = self.flavour.arm_settle_s if config.ekf_settle_s is None \
            else config.ekf_settle_s
        self.home_fix_s = min(self.flavour.home_fix_s, self.ekf_settle_s)
        self.home_known = self.home_fix_s <= 0
        self.mission = MissionServer(sysid=self.sysid, flavour=self.flavour, timing=config.timing,
                                     home=home_item(*self.home_deg, self.home_amsl_m)
                                     if self.home_known else home_item(0.0, 0.0, 0.0),
                                     boot_s=clock_now_s())
        self.armed = False
        self.mode = self.flavour.mode_for["HOLD"] if self.flavour.autopilot == MAV_AUTOPILOT_PX4 \
            else "STABILIZE"
        self.behaviour = "HOLD"
        self.target: tuple[float, float, float] | None = None  # x, y, alt_rel
        self.velocity_target: tuple[float, float, float, float] | None = None  # vn, ve, vd, until
        self.takeoff_alt_m = 2.5
        self.last_setpoint_s = -1e9
        self.armed_at_s = 0.0
        self.landed_since_s = 0.0
        self.in_air = False
        self.dead = False
        self.silent = False
        self.last_t_s = clock_now_s()
        self.boot_s = self.last_t_s
        self.unix_epoch_s = 1.7e9
        self.statustexts: list[str] = []
        self.router = Router(sysid=self.sysid, handle=self._handle,
                             is_silent=lambda: self.silent, is_dead=lambda: self.dead)
        self.commands = Commands(self)
        self.progress = MissionProgress(self)
        self.flight = FlightModel(self)
        self.telemetry = Telemetry(self)
        self.signing_key: bytes | None = None
        if config.signing_key is not None:
            self.set_signing_key(config.signing_key)

    # ------------------------------------------------------------------ links
    @property
    def links(self) -> list[Link]:
        return self.router.links

    def add_link(self, name: str, transport: Transport, *, default_dests: Iterable[Addr] = (),
                 faults: LinkFaults = NO_FAULTS) -> Link:
        link = Link(name, transport, sysid=self.sysid, default_dests=default_dests, faults=faults,
                    seed=f"{self.cfg.seed}:{self.sysid}", boot_s=self.boot_s)
        self.telemetry.start_default_streams(link, self.now_s())
        if self.signing_key is not None:
            link.set_signing_key(self.signing_key, link_id=len(self.links))
        transport.set_receiver(lambda data, addr: self.on_datagram(link, data, addr))
        self.router.add(link)
        return link

    def set_signing_key(self, key: bytes | None) -> None:
        """Sign on every link and take only signed frames, as ArduPilot does on all its
        channels once keyed; ``None`` (SETUP_SIGNING with a zero key) turns signing off."""
        self.signing_key = key
        for i, link in enumerate(self.links):
            link.set_signing_key(key, link_id=i)

    def on_datagram(self, link: Link, data: bytes, addr: Addr) -> None:
        self.router.on_datagram(link, data, addr, self.now_s())

    def _handle(self, link: Link, msg: Any, src: tuple[int, int], now_s: float) -> None:
        self.commands.handle(link, msg, src, now_s)

    def send(self, msg: Any, now_s: float | None = None, *, link: Link | None = None) -> None:
        """Send to one link, to the links where the message's target was heard, or to all."""
        self.router.send(msg, self.last_t_s if now_s is None else now_s, link=link)

    def statustext(self, text: str, severity: int = mav.MAV_SEVERITY_INFO) -> None:
        self.statustexts.append(text)
        del self.statustexts[:-50]
        self.send(mav.MAVLink_statustext_message(severity, text.encode()[:50]))

    # ------------------------------------------------------------------ time
    @property
    def t_boot_s(self) -> float:
        return self.now_s() - self.boot_s

    def time_boot_ms(self) -> int:
        return int(max(0.0, self.last_t_s - self.boot_s) * 1000) & 0xFFFFFFFF

    def update(self, now_s: float | None = None) -> None:
        """Advance to ``now_s``: inbound queues, then physics, mission timers and telemetry in
        steps of ``physics_dt_s`` (each message stamped with the step's vehicle time, so
        rates and time_boot_ms stay honest however late the caller is), then outbound queues."""
        now = self.now_s() if now_s is None else now_s
        self.router.pump_due(now)
        t = self.last_t_s
        step = self.cfg.physics_dt_s
        while t < now - 1e-12:
            h = min(step, now - t)
            t += h
            self.flight.step(h, t)
            self.last_t_s = t
            if not self.home_known and t - self.boot_s >= self.home_fix_s:
                self._home_fixed(t)
            if not self.dead:
                for msg in self.mission.tick(t):
                    self.send(msg, t)
                self.progress.after_change(t)
            self.telemetry.emit(t)
        self.router.flush(now)

    def _home_fixed(self, now: float) -> None:
        """GPS and EKF origin ready (ArduPilot): home becomes mission item 0, HOME_POSITION."""
        self.home_known = True
        self.mission.set_home(home_item(*self.home_deg, self.home_amsl_m))
        self.send(self.telemetry.home_position(), now)

    # ------------------------------------------------------------------ modes
    def set_mode(self, name: str, now: float) -> int:
        """Change mode as the flavour's autopilot would; returns the MAV_RESULT."""
        behaviour = self.flavour.behaviour_of[name]
        if behaviour == "MISSION" and not self.mission.has_mission and (
                not self.flavour.auto_without_mission):
            self.statustext("Mission: no mission uploaded", mav.MAV_SEVERITY_WARNING)
            return mav.MAV_RESULT_FAILED
        if behaviour == "GUIDED" and self.flavour.offboard_needs_setpoints and self.armed and (
                now - self.last_setpoint_s > OFFBOARD_SETPOINT_TIMEOUT_S):
            return mav.MAV_RESULT_DENIED
        if name == self.mode and behaviour == self.behaviour:
            return mav.MAV_RESULT_ACCEPTED
        self.mode = name
        if behaviour == "MISSION":
            self.behaviour = "MISSION"
            self.progress.start(now)
        elif behaviour == "TAKEOFF":
            if self.armed:
                self.begin_takeoff(self.params.get("MIS_TAKEOFF_ALT", 2.5), now)
            else:
                self.behaviour = "HOLD"
        elif behaviour == "HOLD" or behaviour == "GUIDED":
            self.behaviour = behaviour
            self.hold_here()
            self.velocity_target = None
        elif behaviour == "RTL":
            self.behaviour = "RTL"
            self.flight.rtl_stage = "climb"
        elif behaviour == "LAND":
            self.behaviour = "LAND"
            self.target = (self.state.x_m, self.state.y_m, 0.0)
        return mav.MAV_RESULT_ACCEPTED

    def begin_takeoff(self, alt_m: float, now: float) -> None:
        self.takeoff_alt_m = alt_m
        self.target = (self.state.x_m, self.state.y_m, alt_m)
        self.behaviour = "TAKEOFF"
        if self.flavour.autopilot == MAV_AUTOPILOT_PX4:
            self.mode = "AUTO.TAKEOFF"
        self.statustext(f"Takeoff to {alt_m:.1f} m")

    _begin_takeoff = begin_takeoff  # the name tests used before the split

    def hold_here(self) -> None:
        self.target = (self.state.x_m, self.state.y_m, self.state.alt_m) if self.in_air else None

    def disarm(self, now: float) -> None:
        self.armed = False
        self.statustext("Disarmed")
        if self.behaviour in ("LAND", "RTL"):
            self.mode = self.flavour.mode_for["HOLD"] if self.flavour.autopilot == \
                MAV_AUTOPILOT_PX4 else "LAND" if self.behaviour == "LAND" else "RTL"

    def battery_remaining(self) -> float:
        return self.flight.battery_remaining()

    @property
    def mission_done(self) -> bool:
        return self.progress.done

    # ------------------------------------------------------------------ without a client
    def fly_mission(self, path_deg: Iterable[tuple[float, float]], *, alt_m: float,
                    now_s: float | None = None) -> None:
        """Load waypoints, arm and start the mission without a client (tests, benchmarks)."""
        now = self.now_s() if now_s is None else now_s
        items = [home_item(*self.home_deg, self.home_amsl_m)] if self.flavour.home_at_item0 \
            else []
        for lat, lon in path_deg:
            items.append(StoredItem(seq=len(items), frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                    command=mav.MAV_CMD_NAV_WAYPOINT, current=0, autocontinue=1,
                                    param1=0.0, param2=0.0, param3=0.0, param4=math.nan,
                                    x=round(lat * 1e7), y=round(lon * 1e7), z=alt_m))
        self.mission.load(items)
        self.progress.after_change(now)
        self.armed = True
        self.armed_at_s = now
        self.set_mode(self.flavour.mode_for["MISSION"], now)

    def position_deg(self) -> tuple[float, float, float]:
        """True (noise-free) latitude, longitude and altitude above home."""
        lat, lon = self.frame.point_to_geodetic(self.state.x_m, self.state.y_m)
        return lat, lon, self.state.alt_m
