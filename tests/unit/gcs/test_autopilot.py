"""ArduPilot vs PX4: mode numbers, DO_SET_MODE encodings, take-off sequences, streams."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from gcs.autopilot import (
    Autopilot,
    Flavour,
    arm_backoff_s,
    flavour_from_heartbeat,
    flavour_from_name,
)
from mission.errors import InvalidInput, LinkError

APM = Autopilot(Flavour.ARDUPILOT)
PX4 = Autopilot(Flavour.PX4)


def test_flavour_from_heartbeat_autopilot_field():
    assert flavour_from_heartbeat(SimpleNamespace(autopilot=3)) is Flavour.ARDUPILOT
    assert flavour_from_heartbeat(SimpleNamespace(autopilot=12)) is Flavour.PX4
    assert flavour_from_name("PX4") is Flavour.PX4
    with pytest.raises(InvalidInput, match="ardupilot or px4"):
        flavour_from_name("betaflight")


def test_only_ardupilot_keeps_home_at_item_zero():
    assert APM.home_at_zero and APM.mission_seq_offset() == 1
    assert not PX4.home_at_zero and PX4.mission_seq_offset() == 0


@pytest.mark.parametrize("mode, number", [("AUTO", 3), ("GUIDED", 4), ("LOITER", 5),
                                          ("RTL", 6), ("LAND", 9)])
def test_arducopter_mode_numbers_and_do_set_mode(mode, number):
    assert APM.custom_mode(mode) == number
    assert APM.mode_name(number) == mode
    spec = APM.set_mode_command(mode.lower())
    assert spec.command == 176 and spec.params[:3] == (1.0, float(number), 0.0)


@pytest.mark.parametrize("mode, main, sub", [("AUTO", 4, 4), ("LOITER", 4, 3), ("RTL", 4, 5),
                                             ("LAND", 4, 6), ("GUIDED", 4, 3)])
def test_px4_main_and_sub_modes(mode, main, sub):
    custom = PX4.custom_mode(mode)
    assert custom == (main << 16) | (sub << 24)
    assert PX4.is_mode(custom, mode)
    spec = PX4.set_mode_command(mode)
    assert spec.params[:3] == (1.0, float(main), float(sub))


def test_px4_heartbeat_modes_decode():
    assert PX4.mode_name(6 << 16) == "OFFBOARD"
    assert PX4.mode_name((4 << 16) | (4 << 24)) == "AUTO"
    assert PX4.mode_name(3 << 16) == "POSCTL"
    assert not PX4.is_mode(PX4.custom_mode("AUTO"), "LOITER")
    assert APM.mode_name(99) == "MODE_99"


def test_unknown_mode_names_the_choices():
    with pytest.raises(InvalidInput, match="AUTO, GUIDED, LOITER, RTL, LAND"):
        APM.set_mode_command("WARP")
    with pytest.raises(InvalidInput):
        PX4.custom_mode("WARP")


def test_ardupilot_takeoff_is_guided_arm_takeoff_rel_alt():
    steps = APM.takeoff_steps(40.0, ground_amsl_m=500.0)
    assert [s.kind for s in steps] == ["mode", "arm", "command"]
    assert steps[0].mode == "GUIDED"
    assert steps[2].spec.command == 22 and steps[2].spec.params[6] == 40.0


def test_px4_takeoff_is_arm_then_takeoff_at_amsl_or_mission():
    steps = PX4.takeoff_steps(40.0, ground_amsl_m=500.0)
    assert [s.kind for s in steps] == ["arm", "command"]
    assert steps[1].spec.params[6] == 540.0
    assert math.isnan(PX4.takeoff_command(40.0).params[6])  # unknown ground: PX4 default
    assert [s.kind for s in PX4.takeoff_steps(40.0, into_mission=True)] == ["arm", "mission"]


def test_goto_encodings():
    assert not APM.goto_uses_reposition() and PX4.goto_uses_reposition()
    msg = APM.position_target(-33.9, 151.2, 60.0, target_system=2, target_component=1)
    assert (msg.lat_int, msg.lon_int, msg.alt, msg.coordinate_frame) == \
        (-339000000, 1512000000, 60.0, 6)
    assert msg.type_mask & 0b111 == 0 and msg.type_mask & 0b111_111_000 == 0b111_111_000
    # Real PX4 answers a COMMAND_INT DO_REPOSITION in any frame but MAV_FRAME_GLOBAL_INT (5)
    # with MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME: the altitude goes AMSL (home + relative).
    spec = PX4.reposition_command(-33.9, 151.2, 60.0, speed_m_s=12.0, home_amsl_m=584.0)
    assert spec.use_int and spec.command == 192 and spec.params[1] == 1.0
    assert spec.frame == 5 and spec.params[6] == 644.0 and spec.params[0] == 12.0
    with pytest.raises(LinkError):
        PX4.reposition_command(-33.9, 151.2, 60.0)  # no home altitude yet: nothing to send
    assert APM.reposition_command(-33.9, 151.2, 60.0).frame == 6  # ArduPilot: relative, as before
    assert not PX4.mission_speed_item_applies and APM.mission_speed_item_applies


def test_stream_requests():
    reqs = APM.data_stream_requests(4.0, target_system=1, target_component=1)
    assert {r.req_stream_id for r in reqs} >= {2, 6} and all(r.start_stop == 1 for r in reqs)
    assert PX4.data_stream_requests(4.0, target_system=1, target_component=1) == []
    specs = PX4.message_interval_commands(5.0, [33])
    assert specs[0].command == 511 and specs[0].params[:2] == (33.0, 200_000.0)
    # PX4's onboard link streams ATTITUDE at 100 Hz and more unasked: those streams go off
    off = PX4.unused_stream_commands()
    assert {s.params[0] for s in off} >= {30.0, 105.0, 31.0, 331.0}
    assert APM.unused_stream_commands() == []
    assert all(s.command == 511 and s.params[1] == -1.0 for s in off)
    assert not {s.params[0] for s in off} & {33.0, 1.0, 147.0, 242.0, 245.0}


def test_arm_backoff_doubles_then_caps():
    assert [arm_backoff_s(k, base_s=1.0) for k in range(5)] == [1.0, 2.0, 4.0, 4.0, 4.0]


def test_px4_battery_failsafe_acts_at_critical_ardupilot_shows_its_mode():
    # MAV_BATTERY_CHARGE_STATE: 2 low, 3 critical, 4 emergency, 7 charging
    assert Autopilot(Flavour.PX4).battery_failsafe_states == {3, 4}
    assert Autopilot(Flavour.ARDUPILOT).battery_failsafe_states == frozenset()
