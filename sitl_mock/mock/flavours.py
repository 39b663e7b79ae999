"""What differs between ArduPilot Copter and PX4 as the mock imitates them.

Each flavour is a frozen value: custom-mode encoding, mission-protocol habits (home at item 0,
legacy MISSION_REQUEST, atomic upload, partial writes, what a download gives back), default
streams, boot quirks and which commands are taken in which form. The vehicle asks the flavour,
never tests its name. The values are measured: ``python -m sitl_mock.transcript`` runs one
scripted client session against ArduCopter SITL / PX4 SITL and against the mock, and
``tests/unit/sitl_mock/test_transcript.py`` holds the mock to the recorded sessions
(``tests/sitl/transcripts/*.json``).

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
    arm_settle_s: float  # arming refused until this vehicle time ("EKF"; VehicleConfig overrides)
    boot_no_space_s: float  # a MISSION_COUNT before this time gets NO_SPACE, once
    mission_capacity: int
    takeoff_param7_amsl: bool  # NAV_TAKEOFF param7 is AMSL (PX4) or relative (ArduPilot)
    takeoff_needs_guided: bool
    arm_refused_in: frozenset[str] = field(default_factory=frozenset)
    offboard_needs_setpoints: bool = False
    # a new mission keeps the current index (ArduCopter in AUTO: "Auto mission changed,
    # restarted command", measured on SITL: it then flies to the new list's item there)
    upload_keeps_current: bool = False
    # how arming is refused while the EKF settles: the MAV_RESULT and the STATUSTEXT
    arm_not_ready_result: int = 1  # MAV_RESULT_TEMPORARILY_REJECTED
    arm_not_ready_text: str = "PreArm: EKF attitude is bad"
    home_fix_s: float = 0.0  # home (mission item 0, HOME_POSITION) unknown until then
    rejects_nan_params: bool = False  # NaN only where the command allows it (ArduPilot)
    download_normalised: bool = False  # items come back in the autopilot's storage form
    mission_current_unasked: bool = True  # MISSION_CURRENT pushed on change, streams or not
    reached_do_items: bool = False  # MISSION_ITEM_REACHED for DO items too
    reposition_command_long: bool = True  # DO_REPOSITION accepted as COMMAND_LONG
    # COMMAND_INT frames DO_REPOSITION is accepted in (others: UNSUPPORTED_MAV_FRAME); None: all
    reposition_int_frames: frozenset[int] | None = None
    do_items_in_mission_frame: bool = False  # a DO item in a global frame: MAV_MISSION_UNSUPPORTED
    auto_without_mission: bool = False  # DO_SET_MODE AUTO.MISSION accepted with no mission
    waypoint_nan_param3_as_0: bool = False  # NAV_WAYPOINT's NaN param3 comes back as 0
    set_current_command: bool = True  # MAV_CMD_DO_SET_MISSION_CURRENT supported
    hold_mode_after_mission: bool = False  # the last item reached: the HOLD mode (PX4 Hold)
    # ArduPilot's mission protocol, measured with the pymavlink probe on ArduCopter SITL:
    # an item out of sequence (or a duplicate) is answered MISSION_ACK INVALID_SEQUENCE, the
    # last item re-sent after the ACK MISSION_ACK ERROR, a legacy MISSION_REQUEST a float
    # MISSION_ITEM, and a cleared mission has no items at all (not even home)
    strict_item_sequence: bool = False
    legacy_request_float_item: bool = False
    clear_removes_home: bool = False
    mission_start_empty_result: int = 4  # MISSION_START without a mission: MAV_RESULT_FAILED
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
    arm_settle_s=40.0,  # measured on ArduCopter SITL: 42.8 s ("Need Position Estimate")
    boot_no_space_s=3.0,
    mission_capacity=700,
    takeoff_param7_amsl=False,
    takeoff_needs_guided=True,
    arm_refused_in=frozenset({"AUTO", "RTL", "LAND", "BRAKE"}),
    upload_keeps_current=True,
    arm_not_ready_result=4,  # MAV_RESULT_FAILED
    arm_not_ready_text="Arm: Need Position Estimate",
    home_fix_s=15.0,
    rejects_nan_params=True,
    download_normalised=True,
    mission_current_unasked=False,
    reached_do_items=True,
    reposition_command_long=False,
    strict_item_sequence=True,
    legacy_request_float_item=True,
    clear_removes_home=True,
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
    # measured on PX4 SITL (tests/sitl/transcripts/px4.json)
    reposition_int_frames=frozenset({5}),  # MAV_FRAME_GLOBAL_INT only, altitude AMSL
    do_items_in_mission_frame=True,
    reached_do_items=True,
    waypoint_nan_param3_as_0=True,
    set_current_command=False,
    hold_mode_after_mission=True,  # "Mission finished, loitering": AUTO.LOITER
    auto_without_mission=True,
    mission_start_empty_result=2,  # MAV_RESULT_DENIED
    params={"MAV_SYS_ID": 1.0, "MIS_TAKEOFF_ALT": 2.5, "MPC_XY_CRUISE": 5.0,
            "MPC_XY_VEL_MAX": 12.0, "MPC_Z_VEL_MAX_UP": 3.0, "MPC_Z_VEL_MAX_DN": 1.5,
            "NAV_ACC_RAD": 2.0, "RTL_RETURN_ALT": 30.0, "COM_DISARM_LAND": 2.0},
)

FLAVOURS = {"ardupilot": ARDUPILOT, "px4": PX4}
