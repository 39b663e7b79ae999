"""What differs between ArduPilot (Copter) and PX4, decided from HEARTBEAT.autopilot.

- mission numbering: ArduPilot keeps home at item 0 (the codec adds and strips it);
- flight modes: ArduCopter's ``custom_mode`` numbers; PX4's main/sub modes packed as
  ``main << 16 | sub << 24``; both set with MAV_CMD_DO_SET_MODE (param1 =
  MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = custom mode / PX4 main mode, param3 = PX4 sub
  mode);
- take-off: ArduPilot GUIDED -> arm (it refuses until its EKF is ready: retried with backoff)
  -> NAV_TAKEOFF (param7 = altitude above home); PX4 arm -> NAV_TAKEOFF (param7 = AMSL
  altitude), or straight into the mission;
- "GUIDED" targets: ArduPilot GUIDED with SET_POSITION_TARGET_GLOBAL_INT; PX4 has no GUIDED,
  so it is AUTO.LOITER (Hold) and a target goes as DO_REPOSITION (what QGroundControl does);
  PX4 takes a COMMAND_INT DO_REPOSITION only in MAV_FRAME_GLOBAL_INT, i.e. with an AMSL
  altitude (every other frame, GLOBAL_RELATIVE_ALT_INT included, is answered
  MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME; measured on PX4 SITL, as MAVSDK's goto sends it);
- telemetry: ArduPilot sends almost nothing until asked (REQUEST_DATA_STREAM, plus
  SET_MESSAGE_INTERVAL where supported); PX4 takes SET_MESSAGE_INTERVAL, and its onboard
  (API) link streams some 360 messages a second unasked (ATTITUDE at 100 Hz, HIGHRES_IMU,
  ODOMETRY, ...), times the simulator's speed factor: the ones we never read are turned off
  (:data:`PX4_UNUSED_STREAM_IDS`), or three sped-up drones swamp the control center.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.commands_client import CommandSpec, command
from mission.errors import InvalidInput, LinkError

Message = Any

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_DO_REPOSITION = 192
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_MISSION_START = 300
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_DO_REPOSITION_FLAGS_CHANGE_MODE = 1
MAV_BATTERY_CHARGE_STATE_CRITICAL = 3
MAV_BATTERY_CHARGE_STATE_EMERGENCY = 4
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
# SET_POSITION_TARGET type_mask: ignore velocity, acceleration, yaw, yaw rate (position only)
POSITION_ONLY_TYPE_MASK = 0b0000_1101_1111_1000

MODES = ("AUTO", "GUIDED", "LOITER", "RTL", "LAND")

ARDUCOPTER_MODES: dict[str, int] = {
    "STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6,
    "CIRCLE": 7, "LAND": 9, "DRIFT": 11, "SPORT": 13, "POSHOLD": 16, "BRAKE": 17,
    "SMART_RTL": 21,
}

# PX4 main modes and AUTO sub modes (px4_custom_mode.h)
PX4_MAIN_MANUAL, PX4_MAIN_ALTCTL, PX4_MAIN_POSCTL, PX4_MAIN_AUTO = 1, 2, 3, 4
PX4_MAIN_ACRO, PX4_MAIN_OFFBOARD, PX4_MAIN_STABILIZED = 5, 6, 7
PX4_AUTO_READY, PX4_AUTO_TAKEOFF, PX4_AUTO_LOITER, PX4_AUTO_MISSION = 1, 2, 3, 4
PX4_AUTO_RTL, PX4_AUTO_LAND = 5, 6
PX4_MODES: dict[str, tuple[int, int]] = {
    "AUTO": (PX4_MAIN_AUTO, PX4_AUTO_MISSION),
    "GUIDED": (PX4_MAIN_AUTO, PX4_AUTO_LOITER),  # Hold; targets via DO_REPOSITION
    "LOITER": (PX4_MAIN_AUTO, PX4_AUTO_LOITER),
    "RTL": (PX4_MAIN_AUTO, PX4_AUTO_RTL),
    "LAND": (PX4_MAIN_AUTO, PX4_AUTO_LAND),
    "TAKEOFF": (PX4_MAIN_AUTO, PX4_AUTO_TAKEOFF),
    "READY": (PX4_MAIN_AUTO, PX4_AUTO_READY),
    "OFFBOARD": (PX4_MAIN_OFFBOARD, 0),
    "POSCTL": (PX4_MAIN_POSCTL, 0),
    "ALTCTL": (PX4_MAIN_ALTCTL, 0),
    "MANUAL": (PX4_MAIN_MANUAL, 0),
    "STABILIZED": (PX4_MAIN_STABILIZED, 0),
    "ACRO": (PX4_MAIN_ACRO, 0),
}

# what a vehicle must ask for: GLOBAL_POSITION_INT, MISSION_CURRENT, SYS_STATUS, BATTERY_STATUS,
# HOME_POSITION, EXTENDED_SYS_STATE (landed state)
STREAM_MESSAGE_IDS = (33, 42, 1, 147, 242, 245)
# ArduPilot's legacy groups: EXTENDED_STATUS (SYS_STATUS, MISSION_CURRENT), POSITION
# (GLOBAL_POSITION_INT), EXTRA1 (ATTITUDE), EXTRA2 (VFR_HUD)
ARDUPILOT_DATA_STREAMS = (2, 6, 10, 11)
# PX4's onboard-mode streams (mavlink_main.cpp, MAVLINK_MODE_ONBOARD) at 5 Hz or more that the
# control center never reads: TIMESYNC, HIGHRES_IMU, LOCAL_POSITION_NED, ATTITUDE, ALTITUDE,
# DISTANCE_SENSOR, ESC_INFO, ESC_STATUS, MOUNT_ORIENTATION, OBSTACLE_DISTANCE, ODOMETRY,
# ATTITUDE_QUATERNION, ATTITUDE_TARGET, GPS_RAW_INT, NAV_CONTROLLER_OUTPUT, OPTICAL_FLOW_RAD,
# POSITION_TARGET_GLOBAL_INT, POSITION_TARGET_LOCAL_NED, RAW_RPM, RC_CHANNELS,
# SERVO_OUTPUT_RAW, VFR_HUD, WIND_COV, ORBIT_EXECUTION_STATUS, TRAJECTORY_REPRESENTATION_
# WAYPOINTS, DEBUG, DEBUG_FLOAT_ARRAY, DEBUG_VECT, NAMED_VALUE_FLOAT (PX4's own, not forwarded)
PX4_UNUSED_STREAM_IDS = (111, 105, 32, 30, 141, 132, 290, 291, 265, 330, 331, 31, 83, 24, 62,
                         106, 87, 85, 339, 65, 36, 74, 231, 360, 332, 254, 350, 250, 251)
STREAM_OFF_INTERVAL_US = -1.0  # SET_MESSAGE_INTERVAL: -1 disables the stream


class Flavour(enum.Enum):
    ARDUPILOT = "ardupilot"
    PX4 = "px4"


def flavour_from_heartbeat(msg: Message) -> Flavour:
    """ArduPilot or PX4 from HEARTBEAT.autopilot; anything else is flown as PX4 (the spec)."""
    return Flavour.ARDUPILOT if msg.autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA else Flavour.PX4


def flavour_from_name(name: str) -> Flavour:
    try:
        return Flavour(name.lower())
    except ValueError:
        raise InvalidInput("--autopilot", f"unknown autopilot {name!r}",
                           "use ardupilot or px4") from None


@dataclass(frozen=True, kw_only=True)
class TakeoffStep:
    """One step of a take-off: ``kind`` is "mode", "arm", "command" or "mission"."""

    kind: str
    mode: str | None = None
    spec: CommandSpec | None = None


class Autopilot:
    """The encodings of one flavour; pure (no I/O)."""

    def __init__(self, flavour: Flavour) -> None:
        self.flavour = flavour

    @property
    def home_at_zero(self) -> bool:
        """ArduPilot reports and expects home as mission item 0."""
        return self.flavour is Flavour.ARDUPILOT

    def mission_seq_offset(self) -> int:
        return 1 if self.home_at_zero else 0

    # ---- modes
    def custom_mode(self, mode: str) -> int:
        """HEARTBEAT.custom_mode value of a mode name."""
        name = mode.upper()
        if self.flavour is Flavour.ARDUPILOT:
            if name not in ARDUCOPTER_MODES:
                raise self._unknown(mode)
            return ARDUCOPTER_MODES[name]
        if name not in PX4_MODES:
            raise self._unknown(mode)
        main, sub = PX4_MODES[name]
        return (main << 16) | (sub << 24)

    def mode_name(self, custom_mode: int) -> str:
        """Mode name from HEARTBEAT.custom_mode (PX4 Hold reads as "LOITER")."""
        if self.flavour is Flavour.ARDUPILOT:
            for name, number in ARDUCOPTER_MODES.items():
                if number == custom_mode:
                    return name
            return f"MODE_{custom_mode}"
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        for name, (m, s) in PX4_MODES.items():
            if name == "GUIDED":
                continue
            if m == main and (s == sub or m != PX4_MAIN_AUTO):
                return name
        return f"PX4_{main}_{sub}"

    def is_mode(self, custom_mode: int, mode: str) -> bool:
        """Whether the heartbeat's mode is the requested one (PX4 GUIDED is Hold)."""
        return self.mode_name(custom_mode) == self.mode_name(self.custom_mode(mode))

    def set_mode_command(self, mode: str) -> CommandSpec:
        """MAV_CMD_DO_SET_MODE with the custom-mode encoding of this flavour."""
        name = mode.upper()
        if self.flavour is Flavour.ARDUPILOT:
            return command(MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                           self.custom_mode(name))
        if name not in PX4_MODES:
            raise self._unknown(mode)
        main, sub = PX4_MODES[name]
        return command(MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def _unknown(self, mode: str) -> InvalidInput:
        return InvalidInput("mode", f"{mode!r} is not a {self.flavour.value} mode",
                            f"use one of {', '.join(MODES)}")

    # ---- commands
    @staticmethod
    def arm_command(arm: bool = True) -> CommandSpec:
        return command(MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0)

    def takeoff_command(self, alt_rel_m: float, *, ground_amsl_m: float | None = None,
                        lat_deg: float = math.nan, lon_deg: float = math.nan) -> CommandSpec:
        """NAV_TAKEOFF: ArduPilot wants altitude above home, PX4 the AMSL altitude."""
        if self.flavour is Flavour.ARDUPILOT:
            return command(MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, alt_rel_m)
        alt = alt_rel_m + ground_amsl_m if ground_amsl_m is not None else math.nan
        return command(MAV_CMD_NAV_TAKEOFF, -1, 0, 0, math.nan, lat_deg, lon_deg, alt)

    def takeoff_steps(self, alt_rel_m: float, *, ground_amsl_m: float | None = None,
                      into_mission: bool = False) -> list[TakeoffStep]:
        """The take-off sequence of this flavour, to be executed in order."""
        if self.flavour is Flavour.ARDUPILOT:
            return [TakeoffStep(kind="mode", mode="GUIDED"), TakeoffStep(kind="arm"),
                    TakeoffStep(kind="command", spec=self.takeoff_command(alt_rel_m))]
        if into_mission:
            return [TakeoffStep(kind="arm"), TakeoffStep(kind="mission")]
        return [TakeoffStep(kind="arm"),
                TakeoffStep(kind="command",
                            spec=self.takeoff_command(alt_rel_m, ground_amsl_m=ground_amsl_m))]

    @staticmethod
    def mission_start_command(first_seq: int = 0, last_seq: int = 0) -> CommandSpec:
        return command(MAV_CMD_MISSION_START, first_seq, last_seq)

    def goto_uses_reposition(self) -> bool:
        return self.flavour is Flavour.PX4

    @property
    def mode_change_resets_speed(self) -> bool:
        """ArduCopter starts AUTO and GUIDED at WPNAV_SPEED whatever DO_CHANGE_SPEED said
        before (measured on SITL; its waypoint controller is set up anew on each mode entry)."""
        return self.flavour is Flavour.ARDUPILOT

    @property
    def download_resumes(self) -> bool:
        """Whether a stalled mission download may go on from the item it stopped at.

        Not on PX4: a new MISSION_REQUEST_LIST restarts its transfer at item 0, and a request
        for any other item is refused ("WPM: REJ. CMD: Req. WP was unexpected",
        MAV_MISSION_ERROR), so it downloads from the start again.
        """
        return self.flavour is not Flavour.PX4

    @property
    def mission_speed_item_applies(self) -> bool:
        """Whether the mission's DO_CHANGE_SPEED item sets the speed the mission is flown at.

        Not on PX4 (measured on SITL): after the take-off item it flew the whole sweep at
        MPC_XY_CRUISE (5 m/s by default); a DO_CHANGE_SPEED command sent in flight (or
        DO_REPOSITION's speed) is applied and kept across Hold and Mission.
        """
        return self.flavour is not Flavour.PX4

    @property
    def battery_failsafe_states(self) -> frozenset[int]:
        """BATTERY_STATUS charge states at which the autopilot's own battery failsafe acts.

        PX4 (COM_LOW_BAT_ACT) acts at critical, but first holds for COM_FAIL_ACT_T (5 s) and
        takes any mode command meanwhile as the user taking over, which cancels its RTL
        (measured on SITL: the agent's repositions in that Hold kept the drone sweeping on a
        critical pack). ArduPilot switches to its failsafe mode at once (seen as RTL/LAND).
        """
        if self.flavour is Flavour.PX4:
            return frozenset({MAV_BATTERY_CHARGE_STATE_CRITICAL,
                              MAV_BATTERY_CHARGE_STATE_EMERGENCY})
        return frozenset()

    def reposition_command(self, lat_deg: float, lon_deg: float, alt_rel_m: float, *,
                           speed_m_s: float = -1.0,
                           home_amsl_m: float | None = None) -> CommandSpec:
        """DO_REPOSITION as COMMAND_INT, switching to hold/guided; param1 the ground speed.

        PX4 accepts it only in GLOBAL_INT (AMSL altitude: ``alt_rel_m`` + ``home_amsl_m``, the
        home's AMSL altitude, required); ArduPilot in GLOBAL_RELATIVE_ALT_INT.
        """
        if self.flavour is Flavour.PX4:
            if home_amsl_m is None:
                raise LinkError("DO_REPOSITION", "PX4 wants its altitude AMSL and the home "
                                "altitude is not known yet",
                                "wait for the vehicle's position telemetry")
            return command(MAV_CMD_DO_REPOSITION, speed_m_s,
                           MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, math.nan, lat_deg, lon_deg,
                           alt_rel_m + home_amsl_m, use_int=True, frame=FRAME_GLOBAL_INT)
        return command(MAV_CMD_DO_REPOSITION, speed_m_s, MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0,
                       math.nan, lat_deg, lon_deg, alt_rel_m, use_int=True,
                       frame=FRAME_GLOBAL_RELATIVE_ALT_INT)

    @staticmethod
    def position_target(lat_deg: float, lon_deg: float, alt_rel_m: float, *, target_system: int,
                        target_component: int, time_boot_ms: int = 0) -> Message:
        """SET_POSITION_TARGET_GLOBAL_INT, position only, relative altitude."""
        return mavlink.MAVLink_set_position_target_global_int_message(
            time_boot_ms, target_system, target_component, FRAME_GLOBAL_RELATIVE_ALT_INT,
            POSITION_ONLY_TYPE_MASK, round(lat_deg * 1e7), round(lon_deg * 1e7), alt_rel_m,
            0, 0, 0, 0, 0, 0, 0, 0)

    # ---- streams
    @staticmethod
    def message_interval_commands(rate_hz: float,
                                  message_ids: Sequence[int] = STREAM_MESSAGE_IDS
                                  ) -> list[CommandSpec]:
        interval_us = 1e6 / rate_hz
        return [command(MAV_CMD_SET_MESSAGE_INTERVAL, mid, interval_us) for mid in message_ids]

    @property
    def unused_stream_ids(self) -> frozenset[int]:
        """Message ids streamed unasked that nobody here reads (PX4 only)."""
        return frozenset(PX4_UNUSED_STREAM_IDS if self.flavour is Flavour.PX4 else ())

    @staticmethod
    def stream_off_command(message_id: int) -> CommandSpec:
        """SET_MESSAGE_INTERVAL -1: stop streaming ``message_id``."""
        return command(MAV_CMD_SET_MESSAGE_INTERVAL, message_id, STREAM_OFF_INTERVAL_US)

    def unused_stream_commands(self) -> list[CommandSpec]:
        """SET_MESSAGE_INTERVAL -1 for PX4's high-rate streams nobody here reads (PX4 only)."""
        if self.flavour is not Flavour.PX4:
            return []
        return [self.stream_off_command(mid) for mid in PX4_UNUSED_STREAM_IDS]

    def data_stream_requests(self, rate_hz: float, *, target_system: int,
                             target_component: int) -> list[Message]:
        """REQUEST_DATA_STREAM messages (ArduPilot only; they are not acknowledged)."""
        if self.flavour is not Flavour.ARDUPILOT:
            return []
        rate = max(1, round(rate_hz))
        return [mavlink.MAVLink_request_data_stream_message(target_system, target_component,
                                                            stream, rate, 1)
                for stream in ARDUPILOT_DATA_STREAMS]


def arm_backoff_s(attempt: int, *, base_s: float, cap_factor: float = 4.0) -> float:
    """Wait before arming attempt ``attempt + 1``: base, 2x base, 4x base, then capped."""
    return base_s * min(2.0 ** attempt, cap_factor)


ARM_RETRY_RESULTS = frozenset({1, 2, 4})  # TEMPORARILY_REJECTED, DENIED, FAILED (pre-arm)
