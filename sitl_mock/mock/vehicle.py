"""One mock autopilot: MAVLink 2 over any number of links, PX4 or ArduPilot Copter behaviour.

Clock-driven and socket-free: datagrams come in through :meth:`MockVehicle.on_datagram`, and
:meth:`MockVehicle.update` (called with the vehicle clock) flies the vehicle, runs the mission
protocol's timers, emits telemetry streams and flushes each link's fault queue. What it sends,
per MAVSDK's and QGroundControl's needs: HEARTBEAT (1 Hz, component 1), SYS_STATUS with GPS /
gyro / accel / mag / pre-arm bits, GLOBAL_POSITION_INT, GPS_RAW_INT, ATTITUDE, VFR_HUD,
EXTENDED_SYS_STATE, BATTERY_STATUS, SYSTEM_TIME, HOME_POSITION, MISSION_CURRENT (periodic and on
change), MISSION_ITEM_REACHED, AUTOPILOT_VERSION (MISSION_INT capability), STATUSTEXT,
PARAM_VALUE, COMMAND_ACK. Bad input (malformed frames, bad CRCs, unknown messages, unknown
commands) is ignored or answered as a real autopilot answers it, never raised.

Routing follows the MAVLink routing rules: a message for another system or component is
forwarded to the links where that address was heard; a broadcast is handled and forwarded to
every other link. That is how the user-field emulator's NAMED_VALUE_INT "USERS" on the payload
link reaches the ground station and API links.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mav

from mission.frame import LocalFrame
from sitl_mock.kinematics import KinematicLimits, KinematicState, step_to_position, step_velocity
from sitl_mock.mock.faults import NO_FAULTS, FaultInjector, GpsNoise, LinkFaults
from sitl_mock.mock.flavours import MAV_AUTOPILOT_PX4, Flavour
from sitl_mock.mock.mission_server import (
    GLOBAL_FRAMES,
    MissionServer,
    MissionTiming,
    StoredItem,
    home_item,
)
from sitl_mock.mock.transport import Addr, Transport

log = logging.getLogger(__name__)

COMPID = 1
FORCE_DISARM_MAGIC = 21196.0
AUTO_DISARM_S = 10.0  # PX4 COM_DISARM_PRFLT / ArduPilot DISARM_DELAY
VELOCITY_TARGET_TIMEOUT_S = 3.0  # ArduPilot GUIDED velocity command timeout
OFFBOARD_SETPOINT_TIMEOUT_S = 1.0  # PX4 COM_OF_LOSS_T (rounded up)
GRAVITY_M_S2 = 9.81

CAPABILITIES = (mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
SENSORS = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mav.MAV_SYS_STATUS_SENSOR_3D_MAG | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mav.MAV_SYS_STATUS_SENSOR_GPS | mav.MAV_SYS_STATUS_SENSOR_BATTERY
           | mav.MAV_SYS_STATUS_PREARM_CHECK)

# message id -> default interval (s) of the streams a PX4 sends unasked (vehicle time)
DEFAULT_STREAMS_S: dict[int, float] = {
    mav.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mav.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    mav.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    mav.MAVLINK_MSG_ID_ATTITUDE: 0.2,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.5,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.2,
    mav.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    mav.MAVLINK_MSG_ID_VFR_HUD: 0.5,
    mav.MAVLINK_MSG_ID_BATTERY_STATUS: 2.0,
    mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    mav.MAVLINK_MSG_ID_HOME_POSITION: 2.0,
}
ON_REQUEST = (mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION, mav.MAVLINK_MSG_ID_HEARTBEAT)
# REQUEST_DATA_STREAM groups (ArduPilot's SRx_ streams)
DATA_STREAMS: dict[int, tuple[int, ...]] = {
    mav.MAV_DATA_STREAM_EXTENDED_STATUS: (mav.MAVLINK_MSG_ID_SYS_STATUS,
                                          mav.MAVLINK_MSG_ID_GPS_RAW_INT,
                                          mav.MAVLINK_MSG_ID_MISSION_CURRENT),
    mav.MAV_DATA_STREAM_POSITION: (mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                                   mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    mav.MAV_DATA_STREAM_EXTRA1: (mav.MAVLINK_MSG_ID_ATTITUDE,),
    mav.MAV_DATA_STREAM_EXTRA2: (mav.MAVLINK_MSG_ID_VFR_HUD,),
    mav.MAV_DATA_STREAM_EXTRA3: (mav.MAVLINK_MSG_ID_SYSTEM_TIME, mav.MAVLINK_MSG_ID_BATTERY_STATUS,
                                 mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
                                 mav.MAVLINK_MSG_ID_HOME_POSITION),
}
DATA_STREAMS[mav.MAV_DATA_STREAM_ALL] = tuple(itertools.chain(*DATA_STREAMS.values()))

LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4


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
    gps_noise_m: float = 0.0
    seed: int = 0
    physics_dt_s: float = 0.05


class _Stream:
    __slots__ = ("interval_s", "next_s")

    def __init__(self, interval_s: float, next_s: float) -> None:
        self.interval_s = interval_s
        self.next_s = next_s


class Link:
    """One MAVLink link of a vehicle: a transport, its codec, its peers, faults and streams."""

    def __init__(self, name: str, transport: Transport, *, sysid: int,
                 default_dests: Iterable[Addr] = (), faults: LinkFaults = NO_FAULTS,
                 seed: int | str = 0, boot_s: float = 0.0) -> None:
        self.name = name
        self.boot_s = boot_s  # fault windows are in time since the vehicle's boot
        self.transport = transport
        self.mav = mav.MAVLink(None, srcSystem=sysid, srcComponent=COMPID)
        self.mav.robust_parsing = True
        self.default_dests = list(default_dests)
        self.peers: list[Addr] = []
        self.seen: set[tuple[int, int]] = set()
        self.out_faults = FaultInjector(faults, seed=f"{seed}:{name}:out")
        self.in_faults = FaultInjector(faults, seed=f"{seed}:{name}:in")
        self._out: list[tuple[float, int, bytes]] = []
        self._in: list[tuple[float, int, bytes, Addr]] = []
        self._n = itertools.count()
        self.streams: dict[int, _Stream] = {}
        self.bad_frames = 0
        self.sent = 0

    def dests(self) -> list[Addr]:
        out = list(self.default_dests)
        out.extend(p for p in self.peers if p not in out)
        return out

    def note_peer(self, addr: Addr) -> None:
        if addr not in self.peers:
            self.peers.append(addr)
            del self.peers[:-8]

    def encode(self, msg: Any) -> bytes:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return bytes(buf)

    def send_raw(self, data: bytes, now_s: float) -> None:
        for t in self.out_faults.schedule(now_s - self.boot_s):
            t += self.boot_s
            if t <= now_s:
                self._deliver_out(data)
            else:
                heapq.heappush(self._out, (t, next(self._n), data))

    def _deliver_out(self, data: bytes) -> None:
        for addr in self.dests():
            self.transport.send(data, addr)
            self.sent += 1

    def receive(self, data: bytes, addr: Addr, now_s: float) -> list[tuple[bytes, Addr]]:
        """Datagrams to process now (the rest wait in the fault queue)."""
        out = []
        for t in self.in_faults.schedule(now_s - self.boot_s):
            t += self.boot_s
            if t <= now_s:
                out.append((data, addr))
            else:
                heapq.heappush(self._in, (t, next(self._n), data, addr))
        return out

    def due_in(self, now_s: float) -> list[tuple[bytes, Addr]]:
        out = []
        while self._in and self._in[0][0] <= now_s:
            _, _, data, addr = heapq.heappop(self._in)
            out.append((data, addr))
        return out

    def flush(self, now_s: float) -> None:
        while self._out and self._out[0][0] <= now_s:
            _, _, data = heapq.heappop(self._out)
            self._deliver_out(data)

    def parse(self, data: bytes) -> list[Any]:
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:  # pymavlink raises on some malformed frames even when robust
            self.bad_frames += 1
            msgs = []
        if self.mav.buf_len() > 0:  # a truncated frame: UDP never continues it in the next
            self.bad_frames += 1  # datagram, so do not let it swallow the next one
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
            self.mav.expected_length = mav.HEADER_LEN_V1 + 2
        good = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.bad_frames += 1
            else:
                good.append(m)
        return good


@dataclass
class _Cmd:
    command: int
    p: list[float]  # p[0..6] = param1..param7 (param5/6 in degrees for COMMAND_INT)
    frame: int | None  # COMMAND_INT frame, None for COMMAND_LONG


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
        self.mission = MissionServer(sysid=self.sysid, flavour=self.flavour, timing=config.timing,
                                     home=home_item(*self.home_deg, self.home_amsl_m),
                                     boot_s=clock_now_s())
        self.links: list[Link] = []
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
        self.flight_s = 0.0
        self.dead = False
        self.silent = False
        self.last_t_s = clock_now_s()
        self.boot_s = self.last_t_s
        self.unix_epoch_s = 1.7e9
        self.mission_done = False
        self._wp_hold_until: float | None = None
        self._climb_first = False
        self._jumps: dict[int, int] = {}
        self._mission_version = self.mission.version
        self._last_current = -1
        self._next_hb_s = self.last_t_s
        self.gps_noise = GpsNoise(config.gps_noise_m, seed=f"{config.seed}:gps:{self.sysid}")
        self._noise_m = (0.0, 0.0)
        self._geo_cache: tuple[float, float, float] | None = None
        self.statustexts: list[str] = []

    # ------------------------------------------------------------------ links
    def add_link(self, name: str, transport: Transport, *, default_dests: Iterable[Addr] = (),
                 faults: LinkFaults = NO_FAULTS) -> Link:
        link = Link(name, transport, sysid=self.sysid, default_dests=default_dests, faults=faults,
                    seed=f"{self.cfg.seed}:{self.sysid}", boot_s=self.boot_s)
        now = self.now_s()
        if self.flavour.streams_by_default:
            for msg_id, interval in DEFAULT_STREAMS_S.items():
                link.streams[msg_id] = _Stream(interval, now + interval)
        transport.set_receiver(lambda data, addr: self.on_datagram(link, data, addr))
        self.links.append(link)
        return link

    @property
    def t_boot_s(self) -> float:
        return self.now_s() - self.boot_s

    def time_boot_ms(self) -> int:
        return int(max(0.0, self.last_t_s - self.boot_s) * 1000) & 0xFFFFFFFF

    def on_datagram(self, link: Link, data: bytes, addr: Addr) -> None:
        now = self.now_s()
        for d, a in link.receive(data, addr, now):
            self._process(link, d, a, now)

    def _process(self, link: Link, data: bytes, addr: Addr, now_s: float) -> None:
        if self.silent:
            return
        link.note_peer(addr)
        for msg in link.parse(data):
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            link.seen.add(src)
            try:
                self._route(link, msg, src, now_s)
            except Exception:  # never let one message take the vehicle down
                log.exception("sysid %d: failed on %s", self.sysid, msg.get_type())

    def _route(self, link: Link, msg: Any, src: tuple[int, int], now_s: float) -> None:
        tsys = getattr(msg, "target_system", 0)
        tcomp = getattr(msg, "target_component", 0)
        raw = None
        if tsys not in (0, self.sysid) or (tsys == self.sysid and tcomp not in (0, COMPID)):
            raw = bytes(msg.get_msgbuf())
            for other in self.links:
                if other is not link and any(
                        s == tsys and (tcomp == 0 or c == tcomp) for s, c in other.seen):
                    other.send_raw(raw, now_s)
            return
        if src[0] != self.sysid or src[1] != COMPID:
            raw = bytes(msg.get_msgbuf())
            for other in self.links:
                if other is not link:
                    other.send_raw(raw, now_s)
        if self.dead:
            return
        self._handle(link, msg, src, now_s)

    # ------------------------------------------------------------------ sending
    def send(self, msg: Any, now_s: float | None = None, *, link: Link | None = None) -> None:
        """Send to one link, to the links where the message's target was heard, or to all."""
        if self.silent:
            return
        now = self.last_t_s if now_s is None else now_s
        if link is not None:
            link.send_raw(link.encode(msg), now)
            return
        tsys = getattr(msg, "target_system", 0)
        tcomp = getattr(msg, "target_component", 0)
        links = self.links
        if tsys:
            links = [k for k in self.links
                     if any(s == tsys and (tcomp == 0 or c == tcomp) for s, c in k.seen)] \
                or self.links
        for k in links:
            k.send_raw(k.encode(msg), now)

    def statustext(self, text: str, severity: int = mav.MAV_SEVERITY_INFO) -> None:
        self.statustexts.append(text)
        del self.statustexts[:-50]
        self.send(mav.MAVLink_statustext_message(severity, text.encode()[:50]))

    # ------------------------------------------------------------------ the loop
    def update(self, now_s: float | None = None) -> None:
        """Advance to ``now_s``: inbound queues, then physics, mission timers and telemetry in
        steps of ``physics_dt_s`` (each message stamped with the step's vehicle time, so
        rates and time_boot_ms stay honest however late the caller is), then outbound queues."""
        now = self.now_s() if now_s is None else now_s
        for link in self.links:
            for d, a in link.due_in(now):
                self._process(link, d, a, now)
        t = self.last_t_s
        step = self.cfg.physics_dt_s
        while t < now - 1e-12:
            h = min(step, now - t)
            t += h
            self._step(h, t)
            self.last_t_s = t
            if not self.dead:
                for msg in self.mission.tick(t):
                    self.send(msg, t)
                self._after_mission_change(t)
            self._emit(t)
        for link in self.links:
            link.flush(now)

    def _emit(self, now: float) -> None:
        if self.silent:
            return
        self._geo_cache = None
        if not self.dead and now >= self._next_hb_s:
            self._next_hb_s += 1.0
            if self._next_hb_s <= now:
                self._next_hb_s = now + 1.0
            hb = self._heartbeat()
            for link in self.links:
                link.send_raw(link.encode(hb), now)
        for link in self.links:
            for msg_id, st in link.streams.items():
                burst = 0
                while now >= st.next_s and burst < 5:  # intervals shorter than a step: catch up
                    burst += 1
                    st.next_s += st.interval_s
                    msg = self._message(msg_id, now)
                    if msg is not None:
                        link.send_raw(link.encode(msg), now)
                if st.next_s <= now:  # hopelessly behind: skip, do not burst forever
                    st.next_s = now + st.interval_s

    # ------------------------------------------------------------------ handling
    def _handle(self, link: Link, msg: Any, src: tuple[int, int], now: float) -> None:
        kind = msg.get_type()
        if kind.startswith("MISSION_") and kind not in ("MISSION_SET_CURRENT",):
            for out in self.mission.handle(msg, src, now):
                self.send(out, now, link=link)
            self._after_mission_change(now)
            return
        if kind == "COMMAND_LONG":
            cmd = _Cmd(msg.command, [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5,
                                     msg.param6, msg.param7], None)
            self._command(link, cmd, src, now)
        elif kind == "COMMAND_INT":
            p5, p6 = float(msg.x), float(msg.y)
            if msg.frame in GLOBAL_FRAMES:
                p5, p6 = msg.x / 1e7, msg.y / 1e7
            cmd = _Cmd(msg.command, [msg.param1, msg.param2, msg.param3, msg.param4, p5, p6,
                                     msg.z], msg.frame)
            self._command(link, cmd, src, now)
        elif kind == "MISSION_SET_CURRENT":
            if msg.target_system == self.sysid:
                if self._set_current(int(msg.seq), now):
                    pass
                else:
                    self.statustext(f"Mission: no item {msg.seq}", mav.MAV_SEVERITY_WARNING)
                    self._send_current(now, link=link)
        elif kind == "SET_MODE":
            if msg.target_system == self.sysid:
                name = self.flavour.mode_of_custom(int(msg.custom_mode))
                if name is not None:
                    self.set_mode(name, now)
        elif kind == "REQUEST_DATA_STREAM":
            ids = DATA_STREAMS.get(int(msg.req_stream_id), ())
            for msg_id in ids:
                if msg.start_stop and msg.req_message_rate > 0:
                    iv = 1.0 / msg.req_message_rate
                    link.streams[msg_id] = _Stream(iv, now + iv)
                else:
                    link.streams.pop(msg_id, None)
        elif kind == "PARAM_REQUEST_LIST":
            for i, (name, value) in enumerate(self.params.items()):
                self.send(self._param_value(name, value, i), now, link=link)
        elif kind == "PARAM_REQUEST_READ":
            names = list(self.params)
            if msg.param_index >= 0:
                if msg.param_index < len(names):
                    name = names[msg.param_index]
                    self.send(self._param_value(name, self.params[name], msg.param_index), now,
                              link=link)
            elif msg.param_id in self.params:
                self.send(self._param_value(msg.param_id, self.params[msg.param_id],
                                            names.index(msg.param_id)), now, link=link)
        elif kind == "PARAM_SET":
            if msg.param_id in self.params and math.isfinite(msg.param_value):
                self.params[msg.param_id] = float(msg.param_value)
                self._apply_params()
                names = list(self.params)
                self.send(self._param_value(msg.param_id, self.params[msg.param_id],
                                            names.index(msg.param_id)), now)
        elif kind == "TIMESYNC":
            if msg.tc1 == 0:
                self.send(mav.MAVLink_timesync_message(int(now * 1e9), msg.ts1), now, link=link)
        elif kind in ("SET_POSITION_TARGET_GLOBAL_INT", "SET_POSITION_TARGET_LOCAL_NED"):
            if msg.target_system == self.sysid:
                self._setpoint(msg, now)

    def _param_value(self, name: str, value: float, index: int) -> Any:
        return mav.MAVLink_param_value_message(name.encode(), value, mav.MAV_PARAM_TYPE_REAL32,
                                               len(self.params), index)

    def _apply_params(self) -> None:
        p = self.params
        if "WPNAV_SPEED" in p:
            self.cruise_m_s = max(0.5, p["WPNAV_SPEED"] / 100.0)
        if "MPC_XY_CRUISE" in p:
            self.cruise_m_s = max(0.5, p["MPC_XY_CRUISE"])

    def _ack(self, link: Link, cmd: _Cmd, result: int, src: tuple[int, int], now: float) -> None:
        self.send(mav.MAVLink_command_ack_message(cmd.command, result, 0, 0, src[0], src[1]), now,
                  link=link)

    def _command(self, link: Link, cmd: _Cmd, src: tuple[int, int], now: float) -> None:
        handler = _COMMANDS.get(cmd.command)
        if handler is None:
            self._ack(link, cmd, mav.MAV_RESULT_UNSUPPORTED, src, now)
            return
        result, after = handler(self, cmd, link, now)
        self._ack(link, cmd, result, src, now)
        for msg in after:
            self.send(msg, now, link=link)

    # ------------------------------------------------------------------ commands
    def _cmd_arm(self, cmd: _Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        if cmd.p[0] >= 0.5:
            if self.armed:
                return mav.MAV_RESULT_ACCEPTED, []
            if now - self.boot_s < self.flavour.arm_settle_s:
                self.statustext("PreArm: EKF attitude is bad", mav.MAV_SEVERITY_CRITICAL)
                return mav.MAV_RESULT_TEMPORARILY_REJECTED, []
            if self.mode in self.flavour.arm_refused_in:
                self.statustext("Arm: Mode not armable", mav.MAV_SEVERITY_CRITICAL)
                return mav.MAV_RESULT_FAILED, []
            self.armed = True
            self.armed_at_s = now
            self.landed_since_s = now
            self.statustext("Armed")
            if self.behaviour == "MISSION":
                self._start_mission(now)
            return mav.MAV_RESULT_ACCEPTED, []
        if not self.armed:
            return mav.MAV_RESULT_ACCEPTED, []
        if self.in_air and cmd.p[1] != FORCE_DISARM_MAGIC:
            return mav.MAV_RESULT_FAILED, []
        self._disarm(now)
        return mav.MAV_RESULT_ACCEPTED, []

    def _cmd_takeoff(self, cmd: _Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        px4 = self.flavour.autopilot == MAV_AUTOPILOT_PX4
        if not self.armed:
            return (mav.MAV_RESULT_DENIED if px4 else mav.MAV_RESULT_FAILED), []
        if self.flavour.takeoff_needs_guided and self.mode != "GUIDED":
            return mav.MAV_RESULT_FAILED, []
        if not px4 and self.in_air:
            return mav.MAV_RESULT_FAILED, []
        alt = cmd.p[6]
        minimum = self.params.get("MIS_TAKEOFF_ALT", 2.5)
        if self.flavour.takeoff_param7_amsl:
            alt = max(alt - self.home_amsl_m, minimum) if math.isfinite(alt) else minimum
        elif not math.isfinite(alt) or alt <= 0:
            alt = max(self.params.get("PILOT_TKOFF_ALT", 0.0) / 100.0, 2.5)
        self._begin_takeoff(alt, now)
        return mav.MAV_RESULT_ACCEPTED, []

    def _begin_takeoff(self, alt_m: float, now: float) -> None:
        self.takeoff_alt_m = alt_m
        self.target = (self.state.x_m, self.state.y_m, alt_m)
        self.behaviour = "TAKEOFF"
        if self.flavour.autopilot == MAV_AUTOPILOT_PX4:
            self.mode = "AUTO.TAKEOFF"
        self.statustext(f"Takeoff to {alt_m:.1f} m")

    def _cmd_set_mode(self, cmd: _Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        name = self.flavour.decode_set_mode(cmd.p[0], cmd.p[1], cmd.p[2])
        if name is None:
            return mav.MAV_RESULT_DENIED, []
        return self.set_mode(name, now), []

    def set_mode(self, name: str, now: float) -> int:
        """Change mode as the flavour's autopilot would; returns the MAV_RESULT."""
        behaviour = self.flavour.behaviour_of[name]
        if behaviour == "MISSION" and not self.mission.has_mission:
            self.statustext("Mission: no mission uploaded", mav.MAV_SEVERITY_WARNING)
            return mav.MAV_RESULT_FAILED
        if behaviour == "GUIDED" and self.flavour.offboard_needs_setpoints and (
                now - self.last_setpoint_s > OFFBOARD_SETPOINT_TIMEOUT_S):
            return mav.MAV_RESULT_DENIED
        if name == self.mode and behaviour == self.behaviour:
            return mav.MAV_RESULT_ACCEPTED
        self.mode = name
        if behaviour == "MISSION":
            self.behaviour = "MISSION"
            self._start_mission(now)
        elif behaviour == "TAKEOFF":
            if self.armed:
                self._begin_takeoff(self.params.get("MIS_TAKEOFF_ALT", 2.5), now)
            else:
                self.behaviour = "HOLD"
        elif behaviour == "HOLD" or behaviour == "GUIDED":
            self.behaviour = behaviour
            self._hold_here()
            self.velocity_target = None
        elif behaviour == "RTL":
            self.behaviour = "RTL"
            self._rtl_stage = "climb"
        elif behaviour == "LAND":
            self.behaviour = "LAND"
            self.target = (self.state.x_m, self.state.y_m, 0.0)
        return mav.MAV_RESULT_ACCEPTED

    def _hold_here(self) -> None:
        self.target = (self.state.x_m, self.state.y_m, self.state.alt_m) if self.in_air else None

    def _cmd_mission_start(self, cmd: _Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        if not self.mission.has_mission:
            return mav.MAV_RESULT_FAILED, []
        first = int(cmd.p[0]) if math.isfinite(cmd.p[0]) else 0
        if first > 0 and not self.mission.set_current(first):
            return mav.MAV_RESULT_DENIED, []
        if first == 0 and self.mission_done:
            self.mission.set_current(self.mission.first_seq)
        mode = self.flavour.mode_for["MISSION"]
        self.mode = ""  # force a (re)start
        return self.set_mode(mode, now), []

    def _cmd_set_current(self, cmd: _Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        seq = int(cmd.p[0]) if math.isfinite(cmd.p[0]) else -1
        if not self._set_current(seq, now):
            return mav.MAV_RESULT_DENIED, []
        return mav.MAV_RESULT_ACCEPTED, []

    def _set_current(self, seq: int, now: float) -> bool:
        if not self.mission.set_current(seq):
            return False
        self.mission_done = False
        self._load_item(now)
        self._send_current(now)
        return True

    def _cmd_rtl(self, cmd: _Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        return self.set_mode(self.flavour.mode_for["RTL"], now), []

    def _cmd_land(self, cmd: _Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        result = self.set_mode(self.flavour.mode_for["LAND"], now)
        lat, lon = cmd.p[4], cmd.p[5]
        if result == mav.MAV_RESULT_ACCEPTED and _valid_latlon(lat, lon) and (lat or lon):
            x, y = self.frame.point_to_local(lat, lon)
            self.target = (x, y, 0.0)
        return result, []

    def _cmd_reposition(self, cmd: _Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        lat, lon, alt = cmd.p[4], cmd.p[5], cmd.p[6]
        if not self.in_air:
            return mav.MAV_RESULT_DENIED, []
        if (math.isfinite(lat) and not -90 <= lat <= 90) or (
                math.isfinite(lon) and not -180 <= lon <= 180):
            return mav.MAV_RESULT_DENIED, []
        px4 = self.flavour.autopilot == MAV_AUTOPILOT_PX4
        if not px4 and self.mode != "GUIDED":
            if not int(cmd.p[1]) & mav.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
                return mav.MAV_RESULT_DENIED, []
        self.set_mode(self.flavour.mode_for["HOLD" if px4 else "GUIDED"], now)
        x, y = self.state.x_m, self.state.y_m
        if _valid_latlon(lat, lon):
            x, y = self.frame.point_to_local(lat, lon)
        z = self.state.alt_m
        if math.isfinite(alt):
            relative = cmd.frame in (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                     mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
            z = alt if relative else alt - self.home_amsl_m
        self.target = (x, y, max(z, 0.5))
        if math.isfinite(cmd.p[0]) and cmd.p[0] > 0:
            self.speed_m_s = cmd.p[0]
        return mav.MAV_RESULT_ACCEPTED, []

    def _cmd_change_speed(self, cmd: _Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        speed = cmd.p[1]
        if math.isfinite(speed) and speed > 0:
            self.speed_m_s = speed
        elif speed == -1:
            self.speed_m_s = self.cruise_m_s
        else:
            return mav.MAV_RESULT_DENIED, []
        return mav.MAV_RESULT_ACCEPTED, []

    def _cmd_request_message(self, cmd: _Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        msg_id = int(cmd.p[0]) if math.isfinite(cmd.p[0]) else -1
        if msg_id not in DEFAULT_STREAMS_S and msg_id not in ON_REQUEST:
            return mav.MAV_RESULT_UNSUPPORTED, []
        msg = self._message(msg_id, now)
        return mav.MAV_RESULT_ACCEPTED, [msg] if msg is not None else []

    def _cmd_capabilities(self, cmd: _Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        return mav.MAV_RESULT_ACCEPTED, [self._autopilot_version()]

    def _cmd_get_home(self, cmd: _Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        return mav.MAV_RESULT_ACCEPTED, [self._home_position()]

    def _cmd_set_interval(self, cmd: _Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        msg_id = int(cmd.p[0]) if math.isfinite(cmd.p[0]) else -1
        if msg_id not in DEFAULT_STREAMS_S and msg_id != mav.MAVLINK_MSG_ID_HEARTBEAT:
            return mav.MAV_RESULT_UNSUPPORTED, []
        if msg_id == mav.MAVLINK_MSG_ID_HEARTBEAT:
            return mav.MAV_RESULT_ACCEPTED, []
        interval_us = cmd.p[1]
        if interval_us == -1:
            link.streams.pop(msg_id, None)
        elif interval_us == 0:
            iv = DEFAULT_STREAMS_S[msg_id]
            link.streams[msg_id] = _Stream(iv, now + iv)
        elif math.isfinite(interval_us) and interval_us > 0:
            iv = max(interval_us / 1e6, 0.001)
            link.streams[msg_id] = _Stream(iv, now + iv)
        else:
            return mav.MAV_RESULT_DENIED, []
        return mav.MAV_RESULT_ACCEPTED, []

    def _cmd_get_interval(self, cmd: _Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        msg_id = int(cmd.p[0]) if math.isfinite(cmd.p[0]) else -1
        st = link.streams.get(msg_id)
        us = -1 if st is None else int(st.interval_s * 1e6)
        return mav.MAV_RESULT_ACCEPTED, [mav.MAVLink_message_interval_message(msg_id, us)]

    def _cmd_set_home(self, cmd: _Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        if cmd.p[0] >= 0.5:
            lat, lon, alt = *self._geo(), self.home_amsl_m + self.state.alt_m
        else:
            lat, lon, alt = cmd.p[4], cmd.p[5], cmd.p[6]
            if not _valid_latlon(lat, lon) or not math.isfinite(alt):
                return mav.MAV_RESULT_DENIED, []
        self.home_deg = (lat, lon)
        self.home_amsl_m = alt
        self.home_xy_m = self.frame.point_to_local(lat, lon)
        self.mission.set_home(home_item(lat, lon, alt))
        return mav.MAV_RESULT_ACCEPTED, [self._home_position()]

    def _cmd_pause(self, cmd: _Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        if cmd.p[0] >= 0.5:
            return self.set_mode(self.flavour.mode_for["MISSION"], now), []
        return self.set_mode(self.flavour.mode_for["HOLD"], now), []

    # ------------------------------------------------------------------ setpoints
    def _setpoint(self, msg: Any, now: float) -> None:
        self.last_setpoint_s = now
        if self.behaviour != "GUIDED":
            return
        mask = int(msg.type_mask)
        pos_ok = not mask & 0b111
        vel_ok = not mask & 0b111000
        if msg.get_type() == "SET_POSITION_TARGET_GLOBAL_INT":
            if pos_ok:
                lat, lon = msg.lat_int / 1e7, msg.lon_int / 1e7
                if not _valid_latlon(lat, lon):
                    return
                x, y = self.frame.point_to_local(lat, lon)
                rel = msg.coordinate_frame in (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                               mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                               mav.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                                               mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)
                z = msg.alt if rel else msg.alt - self.home_amsl_m
                if math.isfinite(z):
                    self.target = (x, y, max(z, 0.5))
                    self.velocity_target = None
                return
        elif pos_ok and all(math.isfinite(v) for v in (msg.x, msg.y, msg.z)):
            self.target = (self.home_xy_m[0] + msg.y, self.home_xy_m[1] + msg.x, max(-msg.z, 0.5))
            self.velocity_target = None
            return
        if vel_ok and all(math.isfinite(v) for v in (msg.vx, msg.vy, msg.vz)):
            self.velocity_target = (msg.vx, msg.vy, msg.vz, now + VELOCITY_TARGET_TIMEOUT_S)

    # ------------------------------------------------------------------ mission execution
    def _after_mission_change(self, now: float) -> None:
        if self.mission.version != self._mission_version:
            self._mission_version = self.mission.version
            self.mission_done = False
            self._jumps.clear()
            if self.behaviour == "MISSION":
                if self.mission.has_mission:
                    self._load_item(now)
                else:
                    self.set_mode(self.flavour.mode_for["HOLD"], now)
            self._send_current(now)

    def _start_mission(self, now: float) -> None:
        if self.mission.current_seq < self.mission.first_seq:
            self.mission.set_current(self.mission.first_seq)
        self.mission_done = False
        self._load_item(now)
        self._send_current(now)

    def _load_item(self, now: float) -> None:
        """Point the vehicle at the current mission item (only while flying the mission)."""
        self._wp_hold_until = None
        if self.behaviour != "MISSION" or not self.armed:
            return
        items = self.mission.items
        seq = self.mission.current_seq
        while seq < len(items) and not self.mission_done:
            it = items[seq]
            if it.command == mav.MAV_CMD_DO_CHANGE_SPEED:
                if math.isfinite(it.param2) and it.param2 > 0:
                    self.speed_m_s = it.param2
                elif it.param2 == -1:
                    self.speed_m_s = self.cruise_m_s
                seq = self._advance(seq, now, reached=False)
                continue
            if it.command == mav.MAV_CMD_DO_JUMP:
                left = self._jumps.setdefault(seq, int(it.param2))
                target = int(it.param1)
                if left != 0 and self.mission.first_seq <= target < len(items):
                    self._jumps[seq] = left - 1
                    self.mission.current_seq = target
                    seq = target
                    self._send_current(now)
                    continue
                seq = self._advance(seq, now, reached=False)
                continue
            if it.command == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                self.behaviour = "RTL"
                self._rtl_stage = "climb"
                return
            if it.command not in _NAV_WITH_TARGET:
                seq = self._advance(seq, now, reached=False)
                continue
            self.target = self._item_target(it)
            self._climb_first = not self.in_air
            return
        self._finish_mission(now)

    def _item_target(self, it: StoredItem) -> tuple[float, float, float]:
        x, y = self.state.x_m, self.state.y_m
        if it.frame in GLOBAL_FRAMES and (it.x or it.y):
            x, y = self.frame.point_to_local(it.lat_deg, it.lon_deg)
        relative = it.frame not in (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT)
        alt = it.z if relative else it.z - self.home_amsl_m
        if it.command == mav.MAV_CMD_NAV_LAND:
            alt = 0.0
        elif it.command == mav.MAV_CMD_NAV_TAKEOFF:
            x, y = self.state.x_m, self.state.y_m
            alt = max(alt, 1.0)
        else:
            alt = max(alt, 1.0)
        return (x, y, alt)

    def _advance(self, seq: int, now: float, *, reached: bool) -> int:
        if reached:
            self.send(mav.MAVLink_mission_item_reached_message(seq), now)
        seq += 1
        if seq >= len(self.mission.items):
            self.mission_done = True
            return seq
        self.mission.current_seq = seq
        self._send_current(now)
        return seq

    def _finish_mission(self, now: float) -> None:
        self.mission_done = True
        self._hold_here()
        self._send_current(now)
        self.statustext("Mission finished")

    def _mission_progress(self, now: float) -> None:
        if self.mission_done or self.target is None:
            return
        items = self.mission.items
        seq = self.mission.current_seq
        if seq >= len(items):
            return
        it = items[seq]
        x, y, z = self.target
        if self._climb_first:
            if self.state.alt_m >= min(z, 2.5) - 0.3:
                self._climb_first = False
            return
        if it.command == mav.MAV_CMD_NAV_TAKEOFF:
            done = self.state.alt_m >= z - 0.3
        elif it.command == mav.MAV_CMD_NAV_LAND:
            done = not self.in_air
        else:
            radius = it.param2 if it.command == mav.MAV_CMD_NAV_WAYPOINT and it.param2 > 0 \
                else self.cfg.acceptance_radius_m
            done = math.hypot(x - self.state.x_m, y - self.state.y_m) <= radius and abs(
                z - self.state.alt_m) <= max(1.0, radius)
            if done and it.command == mav.MAV_CMD_NAV_WAYPOINT and it.param1 > 0:
                if self._wp_hold_until is None:
                    self._wp_hold_until = now + it.param1
                done = now >= self._wp_hold_until
        if done:
            self._advance(seq, now, reached=True)
            if not self.mission_done:
                self._load_item(now)
            else:
                self._finish_mission(now)

    # ------------------------------------------------------------------ flight
    def _step(self, h: float, t: float) -> None:
        die = self.cfg.die_at_s
        if die is not None and not self.dead and t - self.boot_s >= die:
            self.dead = True
            log.info("sysid %d: died at %.1f s (fault injection)", self.sysid, t - self.boot_s)
        s = self.state
        if self.dead:
            if s.alt_m > 0:
                vz = s.vz_m_s - GRAVITY_M_S2 * h
                alt = max(0.0, s.alt_m + vz * h)
                self.state = KinematicState(x_m=s.x_m + s.vx_m_s * h, y_m=s.y_m + s.vy_m_s * h,
                                            alt_m=alt, vx_m_s=s.vx_m_s, vy_m_s=s.vy_m_s,
                                            vz_m_s=vz if alt > 0 else 0.0)
            else:
                self.silent = True
            self.armed = False
            return
        if self.armed:
            self.flight_s += h if self.in_air else 0.05 * h
        if not self.armed:
            return
        b = self.behaviour
        if b == "RTL":
            self._rtl(h, t)
        elif b == "GUIDED" and self.velocity_target is not None:
            vn, ve, vd, until = self.velocity_target
            if t > until:
                self.velocity_target = None
                self._hold_here()
            else:
                self.state = step_velocity(s, (ve, vn), h, self.limits, -vd)
                if self.state.alt_m < 0:
                    self.state = KinematicState(x_m=self.state.x_m, y_m=self.state.y_m)
        elif self.target is not None:
            x, y, z = self.target
            if b == "MISSION" and self._climb_first:
                self.state = step_to_position(s, (s.x_m, s.y_m), z, h, self.limits, 0.0)
            elif b == "LAND":
                self.state = step_to_position(s, (x, y), 0.0 if math.hypot(
                    x - s.x_m, y - s.y_m) < 1.0 else s.alt_m, h, self.limits, self.speed_m_s)
            else:
                self.state = step_to_position(s, (x, y), z, h, self.limits, self.speed_m_s)
        if b == "GUIDED" and self.flavour.offboard_needs_setpoints and (
                t - self.last_setpoint_s > OFFBOARD_SETPOINT_TIMEOUT_S) and self.in_air:
            self.statustext("Offboard: setpoints lost, holding", mav.MAV_SEVERITY_WARNING)
            self.set_mode(self.flavour.mode_for["HOLD"], t)
        self._landed_logic(t)
        if b == "TAKEOFF" and self.state.alt_m >= self.takeoff_alt_m - 0.1:
            if self.flavour.autopilot == MAV_AUTOPILOT_PX4:
                self.mode = "AUTO.LOITER"
                self.behaviour = "HOLD"
            else:
                self.behaviour = "GUIDED"
            self.target = (self.state.x_m, self.state.y_m, self.takeoff_alt_m)
        elif b == "MISSION":
            self._mission_progress(t)

    def _rtl(self, h: float, t: float) -> None:
        s = self.state
        hx, hy = self.home_xy_m
        stage = getattr(self, "_rtl_stage", "climb")
        far = math.hypot(hx - s.x_m, hy - s.y_m) > self.cfg.acceptance_radius_m
        if stage == "climb":
            want = max(s.alt_m, self.cfg.rtl_alt_m) if far else s.alt_m
            self.state = step_to_position(s, (s.x_m, s.y_m), want, h, self.limits, 0.0)
            if abs(self.state.alt_m - want) < 0.2:
                self._rtl_stage = "return"
        elif stage == "return":
            self.state = step_to_position(s, (hx, hy), s.alt_m, h, self.limits, self.speed_m_s)
            if not far:
                self._rtl_stage = "land"
        else:
            self.state = step_to_position(s, (hx, hy), 0.0, h, self.limits, self.speed_m_s)
        self._landed_logic(t)

    def _landed_logic(self, t: float) -> None:
        s = self.state
        if s.alt_m > 0.3:
            if not self.in_air:
                self.in_air = True
            return
        if self.in_air and s.vz_m_s <= 0.0 and self.behaviour in ("LAND", "RTL", "MISSION"):
            if s.alt_m <= 0.05:
                self.in_air = False
                self.landed_since_s = t
                self.state = KinematicState(x_m=s.x_m, y_m=s.y_m)
                self.statustext("Landed")
        if not self.in_air and self.behaviour not in ("TAKEOFF",) and not (
                self.behaviour == "MISSION" and self._climb_first) and (
                t - max(self.landed_since_s, self.armed_at_s) >= AUTO_DISARM_S
                or self.behaviour in ("LAND", "RTL") and t - self.landed_since_s >= 2.0):
            self._disarm(t)

    def _disarm(self, now: float) -> None:
        self.armed = False
        self.statustext("Disarmed")
        if self.behaviour in ("LAND", "RTL"):
            self.mode = self.flavour.mode_for["HOLD"] if self.flavour.autopilot == \
                MAV_AUTOPILOT_PX4 else "LAND" if self.behaviour == "LAND" else "RTL"

    # ------------------------------------------------------------------ messages
    def _geo(self) -> tuple[float, float]:
        if self._geo_cache is None:
            if self.cfg.gps_noise_m > 0:
                self._noise_m = self.gps_noise.offset_m()
            lat, lon = self.frame.point_to_geodetic(self.state.x_m + self._noise_m[0],
                                                    self.state.y_m + self._noise_m[1])
            self._geo_cache = (lat, lon, self.state.alt_m)
        return self._geo_cache[0], self._geo_cache[1]

    def _heartbeat(self) -> Any:
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED \
            | mav.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.behaviour == "MISSION":
            base |= mav.MAV_MODE_FLAG_AUTO_ENABLED
        if self.armed:
            base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        status = mav.MAV_STATE_ACTIVE if self.armed else mav.MAV_STATE_STANDBY
        if self.battery_remaining() < 0.1:
            status = mav.MAV_STATE_CRITICAL
        return mav.MAVLink_heartbeat_message(mav.MAV_TYPE_QUADROTOR, self.flavour.autopilot, base,
                                             self.flavour.custom_mode(self.mode), status, 3)

    def battery_remaining(self) -> float:
        return max(0.0, 1.0 - self.flight_s / self.cfg.battery_capacity_s)

    def _autopilot_version(self) -> Any:
        version = (1 << 24) | (14 << 16) | (0 << 8) | 255 if self.flavour.autopilot == \
            MAV_AUTOPILOT_PX4 else (4 << 24) | (5 << 16) | (0 << 8) | 255
        return mav.MAVLink_autopilot_version_message(
            CAPABILITIES, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0x1234, 0x5678,
            0x5359_0000 + self.sysid)

    def _home_position(self) -> Any:
        hx, hy = self.home_xy_m
        return mav.MAVLink_home_position_message(
            round(self.home_deg[0] * 1e7), round(self.home_deg[1] * 1e7),
            round(self.home_amsl_m * 1000), hx, hy, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
            int((self.last_t_s - self.boot_s) * 1e6))

    def _send_current(self, now: float, *, link: Link | None = None) -> None:
        self.send(self._mission_current(), now, link=link)

    def _mission_current(self) -> Any:
        n = len(self.mission.items)
        if not self.mission.has_mission:
            state = mav.MISSION_STATE_NO_MISSION
        elif self.mission_done:
            state = mav.MISSION_STATE_COMPLETE
        elif self.behaviour == "MISSION" and self.armed:
            state = mav.MISSION_STATE_ACTIVE
        else:
            state = mav.MISSION_STATE_NOT_STARTED
        seq = min(self.mission.current_seq, max(n - 1, 0))
        if self.mission_done and n:
            seq = n if self.flavour.autopilot == MAV_AUTOPILOT_PX4 else n - 1
        return mav.MAVLink_mission_current_message(seq, n, state,
                                                   1 if self.behaviour == "MISSION" else 0)

    def _message(self, msg_id: int, now: float) -> Any:
        s = self.state
        ms = self.time_boot_ms()
        if msg_id == mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon = self._geo()
            hdg = int(math.degrees(math.atan2(s.vx_m_s, s.vy_m_s)) % 360 * 100) \
                if s.ground_speed_m_s > 0.2 else 65535
            return mav.MAVLink_global_position_int_message(
                ms, round(lat * 1e7), round(lon * 1e7), round((self.home_amsl_m + s.alt_m) * 1000),
                round(s.alt_m * 1000), _i16(s.vy_m_s * 100), _i16(s.vx_m_s * 100),
                _i16(-s.vz_m_s * 100), hdg)
        if msg_id == mav.MAVLINK_MSG_ID_SYS_STATUS:
            healthy = SENSORS if now - self.boot_s >= self.flavour.arm_settle_s \
                else SENSORS & ~mav.MAV_SYS_STATUS_PREARM_CHECK
            rem = self.battery_remaining()
            return mav.MAVLink_sys_status_message(SENSORS, SENSORS, healthy, 200,
                                                  round(self._voltage() * 1000),
                                                  1500 if self.in_air else 50, round(rem * 100),
                                                  0, 0, 0, 0, 0, 0)
        if msg_id == mav.MAVLINK_MSG_ID_GPS_RAW_INT:
            lat, lon = self._geo()
            cog = int(math.degrees(math.atan2(s.vx_m_s, s.vy_m_s)) % 360 * 100)
            return mav.MAVLink_gps_raw_int_message(
                ms * 1000, 3, round(lat * 1e7), round(lon * 1e7),
                round((self.home_amsl_m + s.alt_m) * 1000), 80, 120,
                round(s.ground_speed_m_s * 100), cog, 14)
        if msg_id == mav.MAVLINK_MSG_ID_ATTITUDE:
            yaw = math.atan2(s.vx_m_s, s.vy_m_s) if s.ground_speed_m_s > 0.2 else 0.0
            return mav.MAVLink_attitude_message(ms, 0.0, 0.0, yaw, 0.0, 0.0, 0.0)
        if msg_id == mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return mav.MAVLink_local_position_ned_message(ms, s.y_m, s.x_m, -s.alt_m, s.vy_m_s,
                                                          s.vx_m_s, -s.vz_m_s)
        if msg_id == mav.MAVLINK_MSG_ID_VFR_HUD:
            hdg = int(math.degrees(math.atan2(s.vx_m_s, s.vy_m_s)) % 360)
            return mav.MAVLink_vfr_hud_message(s.ground_speed_m_s, s.ground_speed_m_s, hdg,
                                               50 if self.in_air else 0,
                                               self.home_amsl_m + s.alt_m, s.vz_m_s)
        if msg_id == mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            if not self.in_air:
                landed = LANDED_TAKEOFF if self.armed and self.behaviour == "TAKEOFF" \
                    else LANDED_ON_GROUND
            elif self.behaviour == "LAND" or (self.behaviour == "RTL" and getattr(
                    self, "_rtl_stage", "") == "land"):
                landed = LANDED_LANDING
            else:
                landed = LANDED_IN_AIR
            return mav.MAVLink_extended_sys_state_message(mav.MAV_VTOL_STATE_UNDEFINED, landed)
        if msg_id == mav.MAVLINK_MSG_ID_BATTERY_STATUS:
            rem = self.battery_remaining()
            cells = [round(self._voltage() * 1000 / 3)] * 3 + [65535] * 7
            return mav.MAVLink_battery_status_message(
                0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LIPO, 32767, cells,
                1500 if self.in_air else 50, round(5200 * (1 - rem)), -1, round(rem * 100),
                int(rem * self.cfg.battery_capacity_s))
        if msg_id == mav.MAVLINK_MSG_ID_SYSTEM_TIME:
            unix_us = int((self.unix_epoch_s + (self.last_t_s - self.boot_s)) * 1e6)
            return mav.MAVLink_system_time_message(unix_us, ms)
        if msg_id == mav.MAVLINK_MSG_ID_HOME_POSITION:
            return self._home_position()
        if msg_id == mav.MAVLINK_MSG_ID_MISSION_CURRENT:
            return self._mission_current()
        if msg_id == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self._autopilot_version()
        if msg_id == mav.MAVLINK_MSG_ID_HEARTBEAT:
            return self._heartbeat()
        return None

    def _voltage(self) -> float:
        return 10.5 + 2.1 * self.battery_remaining()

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
        self._after_mission_change(now)
        self.armed = True
        self.armed_at_s = now
        self.set_mode(self.flavour.mode_for["MISSION"], now)

    # ------------------------------------------------------------------ introspection
    def position_deg(self) -> tuple[float, float, float]:
        """True (noise-free) latitude, longitude and altitude above home."""
        lat, lon = self.frame.point_to_geodetic(self.state.x_m, self.state.y_m)
        return lat, lon, self.state.alt_m


_NAV_WITH_TARGET = frozenset({
    mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_LOITER_UNLIM, mav.MAV_CMD_NAV_LOITER_TURNS,
    mav.MAV_CMD_NAV_LOITER_TIME, mav.MAV_CMD_NAV_LAND, mav.MAV_CMD_NAV_TAKEOFF,
    mav.MAV_CMD_NAV_LOITER_TO_ALT, mav.MAV_CMD_NAV_SPLINE_WAYPOINT,
})


def _valid_latlon(lat: float, lon: float) -> bool:
    return (math.isfinite(lat) and math.isfinite(lon) and -90 <= lat <= 90
            and -180 <= lon <= 180)


def _i16(v: float) -> int:
    return max(-32768, min(32767, round(v)))


_COMMANDS: dict[int, Callable[[MockVehicle, _Cmd, Link, float], tuple[int, list[Any]]]] = {
    mav.MAV_CMD_COMPONENT_ARM_DISARM: MockVehicle._cmd_arm,
    mav.MAV_CMD_NAV_TAKEOFF: MockVehicle._cmd_takeoff,
    mav.MAV_CMD_DO_SET_MODE: MockVehicle._cmd_set_mode,
    mav.MAV_CMD_MISSION_START: MockVehicle._cmd_mission_start,
    mav.MAV_CMD_DO_SET_MISSION_CURRENT: MockVehicle._cmd_set_current,
    mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: MockVehicle._cmd_rtl,
    mav.MAV_CMD_NAV_LAND: MockVehicle._cmd_land,
    mav.MAV_CMD_DO_REPOSITION: MockVehicle._cmd_reposition,
    mav.MAV_CMD_DO_CHANGE_SPEED: MockVehicle._cmd_change_speed,
    mav.MAV_CMD_REQUEST_MESSAGE: MockVehicle._cmd_request_message,
    mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: MockVehicle._cmd_capabilities,
    mav.MAV_CMD_GET_HOME_POSITION: MockVehicle._cmd_get_home,
    mav.MAV_CMD_SET_MESSAGE_INTERVAL: MockVehicle._cmd_set_interval,
    mav.MAV_CMD_GET_MESSAGE_INTERVAL: MockVehicle._cmd_get_interval,
    mav.MAV_CMD_DO_SET_HOME: MockVehicle._cmd_set_home,
    mav.MAV_CMD_DO_PAUSE_CONTINUE: MockVehicle._cmd_pause,
}
