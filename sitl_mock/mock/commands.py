"""How a mock vehicle answers what its clients send: messages and MAV_CMD commands.

:meth:`Commands.handle` takes every message addressed to the vehicle (the router has already
forwarded what is for others): the mission protocol goes to the mission server, COMMAND_LONG and
COMMAND_INT to the table :data:`COMMANDS` (each handler returns a MAV_RESULT and the messages to
send after the COMMAND_ACK; an unknown command is answered MAV_RESULT_UNSUPPORTED), and
MISSION_SET_CURRENT, SET_MODE, REQUEST_DATA_STREAM, PARAM_*, TIMESYNC and the position / velocity
setpoints (SET_POSITION_TARGET_GLOBAL_INT, _LOCAL_NED) each to their own branch. A COMMAND_INT's
x / y are degrees (param5 / param6) in the global frames, raw numbers otherwise.
"""

from __future__ import annotations

import logging
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import common as mav

from sitl_mock.mock.flavours import MAV_AUTOPILOT_PX4
from sitl_mock.mock.link import Link, Source
from sitl_mock.mock.mission_server import GLOBAL_FRAMES, home_item

if TYPE_CHECKING:
    from sitl_mock.mock.vehicle import MockVehicle

log = logging.getLogger(__name__)

FORCE_DISARM_MAGIC = 21196.0
MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME = 9  # newer than this pymavlink
VELOCITY_TARGET_TIMEOUT_S = 3.0  # ArduPilot GUIDED velocity command timeout
MAX_SETPOINT_SPEED_M_S = 100.0  # faster velocity setpoints are ignored, not flown


@dataclass
class Cmd:
    command: int
    p: list[float]  # p[0..6] = param1..param7 (param5/6 in degrees for COMMAND_INT)
    frame: int | None  # COMMAND_INT frame, None for COMMAND_LONG


MAX_ALT_M = 100_000.0
"""Altitudes beyond this (AMSL or relative) are refused: MAVLink sends them in mm as int32,
which overflows at 2,147 km and would break every later GLOBAL_POSITION_INT."""


def valid_alt(alt: float) -> bool:
    return math.isfinite(alt) and -MAX_ALT_M <= alt <= MAX_ALT_M


def valid_latlon(lat: float, lon: float) -> bool:
    return (math.isfinite(lat) and math.isfinite(lon) and -90 <= lat <= 90
            and -180 <= lon <= 180)


class Commands:
    """The message and command handlers of one vehicle."""

    def __init__(self, vehicle: MockVehicle) -> None:
        self.v = vehicle
        self._warned: set[int] = set()  # commands whose bad parameters were logged

    # ------------------------------------------------------------------ messages
    def handle(self, link: Link, msg: Any, src: Source, now: float) -> None:
        v = self.v
        kind = msg.get_type()
        if kind.startswith("MISSION_") and kind not in ("MISSION_SET_CURRENT",):
            for out in v.mission.handle(msg, src, now):
                v.send(out, now, link=link)
            v.progress.after_change(now)
            return
        if kind == "COMMAND_LONG":
            cmd = Cmd(msg.command, [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5,
                                    msg.param6, msg.param7], None)
            self.command(link, cmd, src, now)
        elif kind == "COMMAND_INT":
            p5, p6 = float(msg.x), float(msg.y)
            if msg.frame in GLOBAL_FRAMES:
                p5, p6 = msg.x / 1e7, msg.y / 1e7
            cmd = Cmd(msg.command, [msg.param1, msg.param2, msg.param3, msg.param4, p5, p6,
                                    msg.z], msg.frame)
            self.command(link, cmd, src, now)
        elif kind == "MISSION_SET_CURRENT":
            if msg.target_system == v.sysid and not v.progress.set_current(int(msg.seq), now,
                                                                          link=link):
                v.statustext(f"Mission: no item {msg.seq}", mav.MAV_SEVERITY_WARNING)
                v.progress.send_current(now, link=link)
        elif kind == "SET_MODE":
            if msg.target_system == v.sysid:
                name = v.flavour.mode_of_custom(int(msg.custom_mode))
                if name is not None:
                    v.set_mode(name, now)
        elif kind == "REQUEST_DATA_STREAM":
            v.telemetry.request_data_stream(link, msg, now)
        elif kind == "PARAM_REQUEST_LIST":
            for i, (name, value) in enumerate(v.params.items()):
                v.send(self._param_value(name, value, i), now, link=link)
        elif kind == "PARAM_REQUEST_READ":
            names = list(v.params)
            if msg.param_index >= 0:
                if msg.param_index < len(names):
                    name = names[msg.param_index]
                    v.send(self._param_value(name, v.params[name], msg.param_index), now,
                           link=link)
            elif msg.param_id in v.params:
                v.send(self._param_value(msg.param_id, v.params[msg.param_id],
                                         names.index(msg.param_id)), now, link=link)
        elif kind == "PARAM_SET":
            if msg.param_id in v.params and math.isfinite(msg.param_value):
                v.params[msg.param_id] = float(msg.param_value)
                self._apply_params()
                names = list(v.params)
                v.send(self._param_value(msg.param_id, v.params[msg.param_id],
                                         names.index(msg.param_id)), now)
        elif kind == "SETUP_SIGNING":
            if msg.target_system in (0, v.sysid):  # ArduPilot takes it broadcast too
                key = bytes(msg.secret_key)
                off = not any(key) and msg.initial_timestamp == 0
                v.set_signing_key(None if off else key)  # no answer, as on ArduPilot
        elif kind == "TIMESYNC":
            if msg.tc1 == 0:
                v.send(mav.MAVLink_timesync_message(int(now * 1e9), msg.ts1), now, link=link)
        elif kind in ("SET_POSITION_TARGET_GLOBAL_INT", "SET_POSITION_TARGET_LOCAL_NED"):
            if msg.target_system == v.sysid:
                self._setpoint(msg, now)

    def _param_value(self, name: str, value: float, index: int) -> Any:
        return mav.MAVLink_param_value_message(name.encode(), value, mav.MAV_PARAM_TYPE_REAL32,
                                               len(self.v.params), index)

    def _apply_params(self) -> None:
        v = self.v
        p = v.params
        if "WPNAV_SPEED" in p:
            v.cruise_m_s = max(0.5, p["WPNAV_SPEED"] / 100.0)
        if "MPC_XY_CRUISE" in p:
            v.cruise_m_s = max(0.5, p["MPC_XY_CRUISE"])

    def _setpoint(self, msg: Any, now: float) -> None:
        v = self.v
        v.last_setpoint_s = now
        if v.behaviour != "GUIDED":
            return
        mask = int(msg.type_mask)
        pos_ok = not mask & 0b111
        vel_ok = not mask & 0b111000
        if msg.get_type() == "SET_POSITION_TARGET_GLOBAL_INT":
            if pos_ok:
                lat, lon = msg.lat_int / 1e7, msg.lon_int / 1e7
                if not valid_latlon(lat, lon):
                    return
                x, y = v.frame.point_to_local(lat, lon)
                rel = msg.coordinate_frame in (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                               mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                               mav.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                                               mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)
                z = msg.alt if rel else msg.alt - v.home_amsl_m
                if valid_alt(z):
                    v.target = (x, y, max(z, 0.5))
                    v.velocity_target = None
                return
        elif pos_ok and all(valid_alt(c) for c in (msg.x, msg.y, msg.z)):
            v.target = (v.home_xy_m[0] + msg.y, v.home_xy_m[1] + msg.x, max(-msg.z, 0.5))
            v.velocity_target = None
            return
        if vel_ok and all(math.isfinite(c) and abs(c) <= MAX_SETPOINT_SPEED_M_S
                          for c in (msg.vx, msg.vy, msg.vz)):
            v.velocity_target = (msg.vx, msg.vy, msg.vz, now + VELOCITY_TARGET_TIMEOUT_S)

    # ------------------------------------------------------------------ commands
    def command(self, link: Link, cmd: Cmd, src: Source, now: float) -> None:
        handler = COMMANDS.get(cmd.command)
        if cmd.frame is None and cmd.command == mav.MAV_CMD_DO_REPOSITION and (
                not self.v.flavour.reposition_command_long):
            handler = None  # ArduPilot: a position command only as COMMAND_INT
        if cmd.command == mav.MAV_CMD_DO_SET_MISSION_CURRENT and (
                not self.v.flavour.set_current_command):
            handler = None  # PX4 SITL answers it MAV_RESULT_UNSUPPORTED (measured)
        if handler is None:
            self._ack(link, cmd, mav.MAV_RESULT_UNSUPPORTED, src, now)
            return
        try:
            result, after = handler(self, cmd, link, now)
        except (ValueError, OverflowError, ArithmeticError, struct.error) as exc:
            # a number the handler cannot use (NaN or inf where a whole number is needed):
            # MAVLink's answer to a supported command with invalid parameters is DENIED
            if cmd.command not in self._warned:
                self._warned.add(cmd.command)
                log.warning("sysid %d: command %d denied, unusable parameters %s (%s)",
                            self.v.sysid, cmd.command, cmd.p, exc)
            result, after = mav.MAV_RESULT_DENIED, []
        self._ack(link, cmd, result, src, now)
        for msg in after:
            self.v.send(msg, now, link=link)

    def _ack(self, link: Link, cmd: Cmd, result: int, src: Source, now: float) -> None:
        self.v.send(mav.MAVLink_command_ack_message(cmd.command, result, 0, 0, src[0], src[1]),
                    now, link=link)

    def arm(self, cmd: Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        v = self.v
        if cmd.p[0] >= 0.5:
            if v.armed:
                return mav.MAV_RESULT_ACCEPTED, []
            if now - v.boot_s < v.ekf_settle_s:
                v.statustext(v.flavour.arm_not_ready_text, mav.MAV_SEVERITY_CRITICAL)
                return v.flavour.arm_not_ready_result, []
            if v.mode in v.flavour.arm_refused_in:
                v.statustext("Arm: Mode not armable", mav.MAV_SEVERITY_CRITICAL)
                return mav.MAV_RESULT_FAILED, []
            v.armed = True
            v.armed_at_s = now
            v.landed_since_s = now
            v.statustext("Armed")
            if v.behaviour == "MISSION":
                v.progress.start(now)
            return mav.MAV_RESULT_ACCEPTED, []
        if not v.armed:
            return mav.MAV_RESULT_ACCEPTED, []
        if v.in_air and cmd.p[1] != FORCE_DISARM_MAGIC:
            return mav.MAV_RESULT_FAILED, []
        v.disarm(now)
        return mav.MAV_RESULT_ACCEPTED, []

    def takeoff(self, cmd: Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        v = self.v
        px4 = v.flavour.autopilot == MAV_AUTOPILOT_PX4
        if not v.armed:
            return (mav.MAV_RESULT_DENIED if px4 else mav.MAV_RESULT_FAILED), []
        if v.flavour.takeoff_needs_guided and v.mode != "GUIDED":
            return mav.MAV_RESULT_FAILED, []
        if not px4 and v.in_air:
            return mav.MAV_RESULT_FAILED, []
        alt = cmd.p[6]
        if math.isfinite(alt) and not valid_alt(alt):
            return mav.MAV_RESULT_DENIED, []
        minimum = v.params.get("MIS_TAKEOFF_ALT", 2.5)
        if v.flavour.takeoff_param7_amsl:
            alt = max(alt - v.home_amsl_m, minimum) if math.isfinite(alt) else minimum
        elif not math.isfinite(alt) or alt <= 0:
            alt = max(v.params.get("PILOT_TKOFF_ALT", 0.0) / 100.0, 2.5)
        v.begin_takeoff(alt, now)
        return mav.MAV_RESULT_ACCEPTED, []

    def set_mode(self, cmd: Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        name = self.v.flavour.decode_set_mode(cmd.p[0], cmd.p[1], cmd.p[2])
        if name is None:
            return mav.MAV_RESULT_DENIED, []
        return self.v.set_mode(name, now), []

    def mission_start(self, cmd: Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        v = self.v
        if not v.mission.has_mission:
            return v.flavour.mission_start_empty_result, []
        first = int(cmd.p[0]) if math.isfinite(cmd.p[0]) else 0
        if first > 0 and not v.mission.set_current(first):
            return mav.MAV_RESULT_DENIED, []
        if first == 0 and v.progress.done:
            v.mission.set_current(v.mission.first_seq)
        mode = v.flavour.mode_for["MISSION"]
        v.mode = ""  # force a (re)start
        return v.set_mode(mode, now), []

    def set_current(self, cmd: Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        seq = int(cmd.p[0]) if math.isfinite(cmd.p[0]) else -1
        if not self.v.progress.set_current(seq, now, link=link):
            return mav.MAV_RESULT_DENIED, []
        return mav.MAV_RESULT_ACCEPTED, []

    def rtl(self, cmd: Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        return self.v.set_mode(self.v.flavour.mode_for["RTL"], now), []

    def land(self, cmd: Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        v = self.v
        result = v.set_mode(v.flavour.mode_for["LAND"], now)
        lat, lon = cmd.p[4], cmd.p[5]
        if result == mav.MAV_RESULT_ACCEPTED and valid_latlon(lat, lon) and (lat or lon):
            x, y = v.frame.point_to_local(lat, lon)
            v.target = (x, y, 0.0)
        return result, []

    def reposition(self, cmd: Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        v = self.v
        lat, lon, alt = cmd.p[4], cmd.p[5], cmd.p[6]
        frames = v.flavour.reposition_int_frames
        if cmd.frame is not None and frames is not None and cmd.frame not in frames:
            return MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME, []
        if not v.in_air:
            return mav.MAV_RESULT_DENIED, []
        if (math.isfinite(lat) and not -90 <= lat <= 90) or (
                math.isfinite(lon) and not -180 <= lon <= 180) or (
                math.isfinite(alt) and not valid_alt(alt)):
            return mav.MAV_RESULT_DENIED, []
        px4 = v.flavour.autopilot == MAV_AUTOPILOT_PX4
        if not px4 and v.mode != "GUIDED":
            if not int(cmd.p[1]) & mav.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
                return mav.MAV_RESULT_DENIED, []
        v.set_mode(v.flavour.mode_for["HOLD" if px4 else "GUIDED"], now)
        x, y = v.state.x_m, v.state.y_m
        if valid_latlon(lat, lon):
            x, y = v.frame.point_to_local(lat, lon)
        z = v.state.alt_m
        if math.isfinite(alt):
            relative = cmd.frame in (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                     mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
            z = alt if relative else alt - v.home_amsl_m
        v.target = (x, y, max(z, 0.5))
        if math.isfinite(cmd.p[0]) and cmd.p[0] > 0:
            v.speed_m_s = min(cmd.p[0], v.cfg.max_speed_m_s)
        return mav.MAV_RESULT_ACCEPTED, []

    def change_speed(self, cmd: Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        v = self.v
        speed = cmd.p[1]
        if math.isfinite(speed) and speed > 0:
            v.speed_m_s = min(speed, v.cfg.max_speed_m_s)  # as the autopilots clamp it
        elif speed == -1:
            v.speed_m_s = v.cruise_m_s
        else:
            return mav.MAV_RESULT_DENIED, []
        return mav.MAV_RESULT_ACCEPTED, []

    def request_message(self, cmd: Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        telemetry = self.v.telemetry
        msg_id = int(cmd.p[0]) if math.isfinite(cmd.p[0]) else -1
        if not telemetry.can_request(msg_id):
            return mav.MAV_RESULT_UNSUPPORTED, []
        msg = telemetry.message(msg_id, now)
        return mav.MAV_RESULT_ACCEPTED, [msg] if msg is not None else []

    def capabilities(self, cmd: Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        return mav.MAV_RESULT_ACCEPTED, [self.v.telemetry.autopilot_version()]

    def get_home(self, cmd: Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        return mav.MAV_RESULT_ACCEPTED, [self.v.telemetry.home_position()]

    def set_interval(self, cmd: Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        msg_id = int(cmd.p[0]) if math.isfinite(cmd.p[0]) else -1
        return self.v.telemetry.set_interval(link, msg_id, cmd.p[1], now), []

    def get_interval(self, cmd: Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        msg_id = int(cmd.p[0]) if math.isfinite(cmd.p[0]) else -1
        if not 0 <= msg_id <= 65535:  # not a message id
            return mav.MAV_RESULT_DENIED, []
        us = self.v.telemetry.interval_us(link, msg_id)
        return mav.MAV_RESULT_ACCEPTED, [mav.MAVLink_message_interval_message(msg_id, us)]

    def set_home(self, cmd: Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        v = self.v
        if cmd.p[0] >= 0.5:
            lat, lon, alt = *v.telemetry.geo(), v.home_amsl_m + v.state.alt_m
        else:
            lat, lon, alt = cmd.p[4], cmd.p[5], cmd.p[6]
            if not valid_latlon(lat, lon) or not valid_alt(alt):
                return mav.MAV_RESULT_DENIED, []
        v.home_deg = (lat, lon)
        v.home_amsl_m = alt
        v.home_xy_m = v.frame.point_to_local(lat, lon)
        v.mission.set_home(home_item(lat, lon, alt))
        return mav.MAV_RESULT_ACCEPTED, [v.telemetry.home_position()]

    def pause(self, cmd: Cmd, link: Link, now: float) -> tuple[int, list[Any]]:
        v = self.v
        if cmd.p[0] >= 0.5:
            return v.set_mode(v.flavour.mode_for["MISSION"], now), []
        return v.set_mode(v.flavour.mode_for["HOLD"], now), []


COMMANDS: dict[int, Callable[[Commands, Cmd, Link, float], tuple[int, list[Any]]]] = {
    mav.MAV_CMD_COMPONENT_ARM_DISARM: Commands.arm,
    mav.MAV_CMD_NAV_TAKEOFF: Commands.takeoff,
    mav.MAV_CMD_DO_SET_MODE: Commands.set_mode,
    mav.MAV_CMD_MISSION_START: Commands.mission_start,
    mav.MAV_CMD_DO_SET_MISSION_CURRENT: Commands.set_current,
    mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: Commands.rtl,
    mav.MAV_CMD_NAV_LAND: Commands.land,
    mav.MAV_CMD_DO_REPOSITION: Commands.reposition,
    mav.MAV_CMD_DO_CHANGE_SPEED: Commands.change_speed,
    mav.MAV_CMD_REQUEST_MESSAGE: Commands.request_message,
    mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: Commands.capabilities,
    mav.MAV_CMD_GET_HOME_POSITION: Commands.get_home,
    mav.MAV_CMD_SET_MESSAGE_INTERVAL: Commands.set_interval,
    mav.MAV_CMD_GET_MESSAGE_INTERVAL: Commands.get_interval,
    mav.MAV_CMD_DO_SET_HOME: Commands.set_home,
    mav.MAV_CMD_DO_PAUSE_CONTINUE: Commands.pause,
}
