"""What differs between ArduPilot Copter and PX4 as the mock imitates them.

Each flavour is a frozen value: custom-mode encoding, mission-protocol habits (home at item 0,
legacy MISSION_REQUEST, atomic upload, partial writes), default streams, and boot quirks. The
vehicle asks the flavour, never tests its name.

Modes are named by behaviour (:data:`BEHAVIOURS`): ``HOLD``, ``MISSION``, ``GUIDED``, ``RTL``,
``LAND``, ``TAKEOFF``; each flavour maps its own custom modes onto them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1

BEHAVIOURS = ("HOLD", "MISSION", "GUIDED", "RTL", "LAND", "TAKEOFF")

# PX4 main modes and AUTO sub-modes (px4_custom_mode.h)
PX4_MANUAL, PX4_ALTCTL, PX4_POSCTL, PX4_AUTO = 1, 2, 3, 4
PX4_ACRO, PX4_OFFBOARD, PX4_STABILIZED = 5, 6, 7
PX4_AUTO_READY, PX4_AUTO_TAKEOFF, PX4_AUTO_LOITER, PX4_AUTO_MISSION = 1, 2, 3, 4
PX4_AUTO_RTL, PX4_AUTO_LAND = 5, 6


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4's custom_mode: main mode in byte 2, sub mode in byte 3."""
    return (main << 16) | (sub << 24)


@dataclass(frozen=True, kw_only=True)
class Flavour:
    name: str
    autopilot: int
    modes: dict[str, int]  # mode name -> custom_mode
    behaviour_of: dict[str, str]  # mode name -> behaviour
    mode_for: dict[str, str]  # behaviour -> the mode name the vehicle enters for it
    legacy_mission_request: bool  # asks for items with MISSION_REQUEST, not _INT
    atomic_upload: bool  # a failed upload leaves the stored mission as it was
    home_at_item0: bool  # mission seq 0 is home; uploads of item 0 are ignored
    partial_write: bool  # MISSION_WRITE_PARTIAL_LIST supported
    streams_by_default: bool  # telemetry flows before anyone asks
    arm_settle_s: float  # arming TEMPORARILY_REJECTED until this vehicle time ("EKF")
    boot_no_space_s: float  # a MISSION_COUNT before this time gets NO_SPACE, once
    mission_capacity: int
    takeoff_param7_amsl: bool  # NAV_TAKEOFF param7 is AMSL (PX4) or relative (ArduPilot)
    takeoff_needs_guided: bool
    arm_refused_in: frozenset[str] = field(default_factory=frozenset)
    offboard_needs_setpoints: bool = False
    # a new mission keeps the current index (ArduCopter in AUTO: "Auto mission changed,
    # restarted command", measured on SITL: it then flies to the new list's item there)
    upload_keeps_current: bool = False
    params: dict[str, float] = field(default_factory=dict)

    def custom_mode(self, mode: str) -> int:
        return self.modes[mode]

    def mode_name(self, custom_mode: int) -> str | None:
        for name, value in self.modes.items():
            if value == custom_mode:
                return name
        return None

    def decode_set_mode(self, base_mode: float, custom: float, sub: float) -> str | None:
        """The mode a DO_SET_MODE (176) asks for, or None if it names no mode of this flavour."""
        if not int(base_mode) & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        if self.autopilot == MAV_AUTOPILOT_PX4:
            main, s = int(custom), int(sub)
            value = px4_custom_mode(main, s if main == PX4_AUTO else 0)
            name = self.mode_name(value)
            if name is None and main == PX4_AUTO and s == 0:
                name = "AUTO.LOITER"
            return name
        return self.mode_name(int(custom))

    def mode_of_custom(self, custom_mode: int) -> str | None:
        """The mode a SET_MODE message's custom_mode names."""
        if self.autopilot == MAV_AUTOPILOT_PX4:
            main = (custom_mode >> 16) & 0xFF
            sub = (custom_mode >> 24) & 0xFF
            return self.decode_set_mode(1, main, sub)
        return self.mode_name(custom_mode)


ARDUPILOT = Flavour(
    name="ardupilot",
    autopilot=MAV_AUTOPILOT_ARDUPILOTMEGA,
    modes={"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6,
           "LAND": 9, "POSHOLD": 16, "BRAKE": 17},
    behaviour_of={"STABILIZE": "HOLD", "ALT_HOLD": "HOLD", "AUTO": "MISSION", "GUIDED": "GUIDED",
                  "LOITER": "HOLD", "RTL": "RTL", "LAND": "LAND", "POSHOLD": "HOLD",
                  "BRAKE": "HOLD"},
    mode_for={"HOLD": "LOITER", "MISSION": "AUTO", "GUIDED": "GUIDED", "RTL": "RTL",
              "LAND": "LAND", "TAKEOFF": "GUIDED"},
    legacy_mission_request=True,
    atomic_upload=False,
    home_at_item0=True,
    partial_write=True,
    streams_by_default=False,
    arm_settle_s=5.0,
    boot_no_space_s=3.0,
    mission_capacity=700,
    takeoff_param7_amsl=False,
    takeoff_needs_guided=True,
    arm_refused_in=frozenset({"AUTO", "RTL", "LAND", "BRAKE"}),
    upload_keeps_current=True,
    params={"SYSID_THISMAV": 1.0, "WPNAV_SPEED": 1000.0, "WPNAV_RADIUS": 200.0,
            "WPNAV_SPEED_UP": 250.0, "WPNAV_SPEED_DN": 150.0, "PILOT_TKOFF_ALT": 0.0,
            "BATT_CAPACITY": 5200.0, "FS_GCS_ENABLE": 0.0, "ARMING_CHECK": 1.0},
)

PX4 = Flavour(
    name="px4",
    autopilot=MAV_AUTOPILOT_PX4,
    modes={"MANUAL": px4_custom_mode(PX4_MANUAL), "ALTCTL": px4_custom_mode(PX4_ALTCTL),
           "POSCTL": px4_custom_mode(PX4_POSCTL), "STABILIZED": px4_custom_mode(PX4_STABILIZED),
           "OFFBOARD": px4_custom_mode(PX4_OFFBOARD),
           "AUTO.READY": px4_custom_mode(PX4_AUTO, PX4_AUTO_READY),
           "AUTO.TAKEOFF": px4_custom_mode(PX4_AUTO, PX4_AUTO_TAKEOFF),
           "AUTO.LOITER": px4_custom_mode(PX4_AUTO, PX4_AUTO_LOITER),
           "AUTO.MISSION": px4_custom_mode(PX4_AUTO, PX4_AUTO_MISSION),
           "AUTO.RTL": px4_custom_mode(PX4_AUTO, PX4_AUTO_RTL),
           "AUTO.LAND": px4_custom_mode(PX4_AUTO, PX4_AUTO_LAND)},
    behaviour_of={"MANUAL": "HOLD", "ALTCTL": "HOLD", "POSCTL": "HOLD", "STABILIZED": "HOLD",
                  "OFFBOARD": "GUIDED", "AUTO.READY": "HOLD", "AUTO.TAKEOFF": "TAKEOFF",
                  "AUTO.LOITER": "HOLD", "AUTO.MISSION": "MISSION", "AUTO.RTL": "RTL",
                  "AUTO.LAND": "LAND"},
    mode_for={"HOLD": "AUTO.LOITER", "MISSION": "AUTO.MISSION", "GUIDED": "OFFBOARD",
              "RTL": "AUTO.RTL", "LAND": "AUTO.LAND", "TAKEOFF": "AUTO.TAKEOFF"},
    legacy_mission_request=False,
    atomic_upload=True,
    home_at_item0=False,
    partial_write=False,
    streams_by_default=True,
    arm_settle_s=0.0,
    boot_no_space_s=0.0,
    mission_capacity=2000,
    takeoff_param7_amsl=True,
    takeoff_needs_guided=False,
    offboard_needs_setpoints=True,
    params={"MAV_SYS_ID": 1.0, "MIS_TAKEOFF_ALT": 2.5, "MPC_XY_CRUISE": 5.0,
            "MPC_XY_VEL_MAX": 12.0, "MPC_Z_VEL_MAX_UP": 3.0, "MPC_Z_VEL_MAX_DN": 1.5,
            "NAV_ACC_RAD": 2.0, "RTL_RETURN_ALT": 30.0, "COM_DISARM_LAND": 2.0},
)

FLAVOURS = {"ardupilot": ARDUPILOT, "px4": PX4}
