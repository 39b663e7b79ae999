"""What a mock vehicle tells its clients unasked or on request: HEARTBEAT and the streams.

HEARTBEAT goes out at 1 Hz on every link; every other message is a per-link stream
(:class:`~sitl_mock.mock.link.Stream`), started unasked where the flavour's autopilot does
(PX4's defaults, :data:`DEFAULT_STREAMS_S`), by REQUEST_DATA_STREAM (ArduPilot's SRx_ groups,
:data:`DATA_STREAMS`) or by MAV_CMD_SET_MESSAGE_INTERVAL. :meth:`Telemetry.message` builds each
message from the vehicle's state: SYS_STATUS (GPS / gyro / accel / mag / pre-arm bits),
GLOBAL_POSITION_INT, GPS_RAW_INT, ATTITUDE, LOCAL_POSITION_NED, VFR_HUD, EXTENDED_SYS_STATE,
BATTERY_STATUS, SYSTEM_TIME, HOME_POSITION, MISSION_CURRENT, AUTOPILOT_VERSION (MISSION_INT
capability).
"""

from __future__ import annotations

import itertools
import math
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import common as mav

from sitl_mock.mock.faults import GpsNoise
from sitl_mock.mock.flavours import MAV_AUTOPILOT_PX4
from sitl_mock.mock.link import Link, Stream

if TYPE_CHECKING:
    from sitl_mock.mock.vehicle import MockVehicle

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
MIN_STREAM_INTERVAL_S = 0.02
"""No stream faster than 50 Hz of vehicle time, whatever a client asks (1 us on eleven streams
multiplied the output 150-fold): this project's fastest request is 40 Hz, four positions per
T_s at the shortest T_s (0.1 s)."""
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
    mav.MAV_DATA_STREAM_EXTRA3: (mav.MAVLINK_MSG_ID_SYSTEM_TIME, mav.MAVLINK_MSG_ID_BATTERY_STATUS),
}  # ArduCopter sends neither EXTENDED_SYS_STATE nor HOME_POSITION in any of them (measured)
DATA_STREAMS[mav.MAV_DATA_STREAM_ALL] = tuple(itertools.chain(*DATA_STREAMS.values()))

LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4


def _i16(v: float) -> int:
    return max(-32768, min(32767, round(v)))


class Telemetry:
    """HEARTBEAT, the per-link streams and every message the vehicle reports its state in."""

    def __init__(self, vehicle: MockVehicle) -> None:
        self.v = vehicle
        cfg = vehicle.cfg
        self._next_hb_s = vehicle.last_t_s
        self.gps_noise = GpsNoise(cfg.gps_noise_m, seed=f"{cfg.seed}:gps:{vehicle.sysid}")
        self._noise_m = (0.0, 0.0)
        self._geo_cache: tuple[float, float, float] | None = None

    # ------------------------------------------------------------------ streams
    def start_default_streams(self, link: Link, now_s: float) -> None:
        if self.v.flavour.streams_by_default:
            for msg_id, interval in DEFAULT_STREAMS_S.items():
                link.streams[msg_id] = Stream(interval, now_s + interval)

    def request_data_stream(self, link: Link, msg: Any, now_s: float) -> None:
        """REQUEST_DATA_STREAM: start or stop one of ArduPilot's stream groups on ``link``."""
        for msg_id in DATA_STREAMS.get(int(msg.req_stream_id), ()):
            if msg.start_stop and msg.req_message_rate > 0:
                iv = max(1.0 / msg.req_message_rate, MIN_STREAM_INTERVAL_S)
                link.streams[msg_id] = Stream(iv, now_s + iv)
            else:
                link.streams.pop(msg_id, None)

    def set_interval(self, link: Link, msg_id: int, interval_us: float, now_s: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL on ``link``; returns the MAV_RESULT."""
        if msg_id not in DEFAULT_STREAMS_S and msg_id != mav.MAVLINK_MSG_ID_HEARTBEAT:
            return mav.MAV_RESULT_UNSUPPORTED
        if msg_id == mav.MAVLINK_MSG_ID_HEARTBEAT:
            return mav.MAV_RESULT_ACCEPTED
        if interval_us == -1:
            link.streams.pop(msg_id, None)
        elif interval_us == 0:
            iv = DEFAULT_STREAMS_S[msg_id]
            link.streams[msg_id] = Stream(iv, now_s + iv)
        elif math.isfinite(interval_us) and interval_us > 0:
            iv = max(interval_us / 1e6, MIN_STREAM_INTERVAL_S)
            link.streams[msg_id] = Stream(iv, now_s + iv)
        else:
            return mav.MAV_RESULT_DENIED
        return mav.MAV_RESULT_ACCEPTED

    @staticmethod
    def interval_us(link: Link, msg_id: int) -> int:
        st = link.streams.get(msg_id)
        return -1 if st is None else int(st.interval_s * 1e6)

    @staticmethod
    def can_request(msg_id: int) -> bool:
        return msg_id in DEFAULT_STREAMS_S or msg_id in ON_REQUEST

    def emit(self, now: float) -> None:
        """HEARTBEAT when due, then every stream due at ``now`` on every link."""
        v = self.v
        if v.silent:
            return
        self._geo_cache = None
        if not v.dead and now >= self._next_hb_s:
            self._next_hb_s += 1.0
            if self._next_hb_s <= now:
                self._next_hb_s = now + 1.0
            v.router.broadcast(self.heartbeat(), now)
        for link in v.links:
            for msg_id, st in link.streams.items():
                burst = 0
                while now >= st.next_s and burst < 5:  # intervals shorter than a step: catch up
                    burst += 1
                    st.next_s += st.interval_s
                    msg = self.message(msg_id, now)
                    if msg is not None:
                        link.send(msg, now)
                if st.next_s <= now:  # hopelessly behind: skip, do not burst forever
                    st.next_s = now + st.interval_s

    # ------------------------------------------------------------------ messages
    def geo(self) -> tuple[float, float]:
        """Latitude and longitude as the GPS reports them (noisy when configured)."""
        v = self.v
        if self._geo_cache is None:
            if v.cfg.gps_noise_m > 0:
                self._noise_m = self.gps_noise.offset_m()
            lat, lon = v.frame.point_to_geodetic(v.state.x_m + self._noise_m[0],
                                                 v.state.y_m + self._noise_m[1])
            self._geo_cache = (lat, lon, v.state.alt_m)
        return self._geo_cache[0], self._geo_cache[1]

    def heartbeat(self) -> Any:
        v = self.v
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED \
            | mav.MAV_MODE_FLAG_GUIDED_ENABLED
        if v.behaviour == "MISSION":
            base |= mav.MAV_MODE_FLAG_AUTO_ENABLED
        if v.armed:
            base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        status = mav.MAV_STATE_ACTIVE if v.armed else mav.MAV_STATE_STANDBY
        if v.battery_remaining() < 0.1:
            status = mav.MAV_STATE_CRITICAL
        return mav.MAVLink_heartbeat_message(mav.MAV_TYPE_QUADROTOR, v.flavour.autopilot, base,
                                             v.flavour.custom_mode(v.mode), status, 3)

    def autopilot_version(self) -> Any:
        v = self.v
        version = (1 << 24) | (14 << 16) | (0 << 8) | 255 if v.flavour.autopilot == \
            MAV_AUTOPILOT_PX4 else (4 << 24) | (5 << 16) | (0 << 8) | 255
        return mav.MAVLink_autopilot_version_message(
            CAPABILITIES, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0x1234, 0x5678,
            0x5359_0000 + v.sysid)

    def home_position(self) -> Any:
        v = self.v
        hx, hy = v.home_xy_m
        return mav.MAVLink_home_position_message(
            round(v.home_deg[0] * 1e7), round(v.home_deg[1] * 1e7),
            round(v.home_amsl_m * 1000), hx, hy, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
            int((v.last_t_s - v.boot_s) * 1e6))

    def mission_current(self) -> Any:
        v = self.v
        mission, done = v.mission, v.progress.done
        n = len(mission.items)
        if not mission.has_mission:
            state = mav.MISSION_STATE_NO_MISSION
        elif done:
            state = mav.MISSION_STATE_COMPLETE
        elif v.behaviour == "MISSION" and v.armed:
            state = mav.MISSION_STATE_ACTIVE
        else:
            state = mav.MISSION_STATE_NOT_STARTED
        seq = min(mission.current_seq, max(n - 1, 0))
        if done and n:
            seq = n if v.flavour.autopilot == MAV_AUTOPILOT_PX4 else n - 1
        return mav.MAVLink_mission_current_message(seq, n, state,
                                                   1 if v.behaviour == "MISSION" else 0)

    def voltage(self) -> float:
        return 10.5 + 2.1 * self.v.battery_remaining()

    def message(self, msg_id: int, now: float) -> Any:
        """The message ``msg_id`` as of now, or None for one this vehicle never sends."""
        v = self.v
        s = v.state
        ms = v.time_boot_ms()
        if msg_id == mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            # ArduPilot before its EKF origin (home) is set: lat = lon = 0 (measured on SITL:
            # the first ~10 s of boot)
            lat, lon = self.geo() if v.home_known else (0.0, 0.0)
            hdg = int(math.degrees(math.atan2(s.vx_m_s, s.vy_m_s)) % 360 * 100) \
                if s.ground_speed_m_s > 0.2 else 65535
            return mav.MAVLink_global_position_int_message(
                ms, round(lat * 1e7), round(lon * 1e7), round((v.home_amsl_m + s.alt_m) * 1000),
                round(s.alt_m * 1000), _i16(s.vy_m_s * 100), _i16(s.vx_m_s * 100),
                _i16(-s.vz_m_s * 100), hdg)
        if msg_id == mav.MAVLINK_MSG_ID_SYS_STATUS:
            healthy = SENSORS if now - v.boot_s >= v.ekf_settle_s \
                else SENSORS & ~mav.MAV_SYS_STATUS_PREARM_CHECK
            rem = v.battery_remaining()
            return mav.MAVLink_sys_status_message(SENSORS, SENSORS, healthy, 200,
                                                  round(self.voltage() * 1000),
                                                  1500 if v.in_air else 50, round(rem * 100),
                                                  0, 0, 0, 0, 0, 0)
        if msg_id == mav.MAVLINK_MSG_ID_GPS_RAW_INT:
            lat, lon = self.geo()
            cog = int(math.degrees(math.atan2(s.vx_m_s, s.vy_m_s)) % 360 * 100)
            return mav.MAVLink_gps_raw_int_message(
                ms * 1000, 3, round(lat * 1e7), round(lon * 1e7),
                round((v.home_amsl_m + s.alt_m) * 1000), 80, 120,
                round(s.ground_speed_m_s * 100), cog, 14)
        if msg_id == mav.MAVLINK_MSG_ID_ATTITUDE:
            yaw = math.atan2(s.vx_m_s, s.vy_m_s) if s.ground_speed_m_s > 0.2 else 0.0
            return mav.MAVLink_attitude_message(ms, 0.0, 0.0, yaw, 0.0, 0.0, 0.0)
        if msg_id == mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            if now - v.boot_s < v.ekf_settle_s:
                return None  # ArduPilot: not before the EKF has its position
            return mav.MAVLink_local_position_ned_message(ms, s.y_m, s.x_m, -s.alt_m, s.vy_m_s,
                                                          s.vx_m_s, -s.vz_m_s)
        if msg_id == mav.MAVLINK_MSG_ID_VFR_HUD:
            hdg = int(math.degrees(math.atan2(s.vx_m_s, s.vy_m_s)) % 360)
            return mav.MAVLink_vfr_hud_message(s.ground_speed_m_s, s.ground_speed_m_s, hdg,
                                               50 if v.in_air else 0,
                                               v.home_amsl_m + s.alt_m, s.vz_m_s)
        if msg_id == mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            if not v.in_air:
                landed = LANDED_TAKEOFF if v.armed and v.behaviour == "TAKEOFF" \
                    else LANDED_ON_GROUND
            elif v.behaviour == "LAND" or (v.behaviour == "RTL" and v.flight.rtl_stage == "land"):
                landed = LANDED_LANDING
            else:
                landed = LANDED_IN_AIR
            return mav.MAVLink_extended_sys_state_message(mav.MAV_VTOL_STATE_UNDEFINED, landed)
        if msg_id == mav.MAVLINK_MSG_ID_BATTERY_STATUS:
            rem = v.battery_remaining()
            cells = [round(self.voltage() * 1000 / 3)] * 3 + [65535] * 7
            return mav.MAVLink_battery_status_message(
                0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LIPO, 32767, cells,
                1500 if v.in_air else 50, round(5200 * (1 - rem)), -1, round(rem * 100),
                int(rem * v.cfg.battery_capacity_s))
        if msg_id == mav.MAVLINK_MSG_ID_SYSTEM_TIME:
            unix_us = int((v.unix_epoch_s + (v.last_t_s - v.boot_s)) * 1e6)
            return mav.MAVLink_system_time_message(unix_us, ms)
        if msg_id == mav.MAVLINK_MSG_ID_HOME_POSITION:
            return self.home_position()
        if msg_id == mav.MAVLINK_MSG_ID_MISSION_CURRENT:
            return self.mission_current()
        if msg_id == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self.autopilot_version()
        if msg_id == mav.MAVLINK_MSG_ID_HEARTBEAT:
            return self.heartbeat()
        return None
