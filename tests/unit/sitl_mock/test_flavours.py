"""Flavour encodings and the vehicle's flavour-specific behaviour, on a fake clock in memory."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from sitl_mock.mock.clock import FakeClock
from sitl_mock.mock.flavours import ARDUPILOT, PX4, px4_custom_mode
from sitl_mock.mock.transport import memory_pair
from sitl_mock.mock.vehicle import MockVehicle, VehicleConfig

HOME = (47.3977, 8.5456)


class Client:
    """A test GCS on the other end of an in-memory link."""

    def __init__(self, flavour, t0=0.0):
        self.clock = FakeClock(t0)
        self.v = MockVehicle(VehicleConfig(sysid=1, flavour=flavour, home_deg=HOME),
                             self.clock.now_s)
        self.mine, theirs = memory_pair("gcs", "vehicle")
        self.v.add_link("api", theirs, default_dests=[self.mine.local_addr])
        self.mav = mav.MAVLink(None, srcSystem=250, srcComponent=190)
        self.got = []

    def send(self, msg):
        self.mine.send(bytes(msg.pack(self.mav)), ("vehicle", 0))
        self.mav.seq = (self.mav.seq + 1) % 256

    def run(self, secs, dt=0.05):
        end = self.clock.t_s + secs
        while self.clock.t_s < end - 1e-9:
            self.clock.advance(dt)
            self.v.links[0].transport.pump()
            self.v.update()
            for data, _ in self.mine.recv_all():
                self.got.extend(m for m in (self.mav.parse_buffer(data) or [])
                                if m.get_type() != "BAD_DATA")

    def cmd(self, command, *p):
        p = list(p) + [0.0] * (7 - len(p))
        self.got.clear()
        self.send(mav.MAVLink_command_long_message(1, 1, command, 0, *p))
        self.run(0.1)
        acks = [m for m in self.got if m.get_type() == "COMMAND_ACK" and m.command == command]
        assert acks, f"no COMMAND_ACK for {command}"
        return acks[-1].result

    def of(self, kind):
        return [m for m in self.got if m.get_type() == kind]


def test_px4_custom_mode_puts_main_mode_in_byte_2_and_sub_mode_in_byte_3():
    assert px4_custom_mode(4, 4) == 0x04040000
    assert PX4.modes["AUTO.MISSION"] == 4 << 16 | 4 << 24
    assert PX4.modes["OFFBOARD"] == 6 << 16
    assert PX4.decode_set_mode(1, 4, 4) == "AUTO.MISSION"
    assert PX4.decode_set_mode(1, 4, 3) == "AUTO.LOITER"
    assert PX4.decode_set_mode(1, 3, 0) == "POSCTL"
    assert PX4.decode_set_mode(0, 4, 4) is None  # custom-mode flag missing
    assert PX4.mode_of_custom(PX4.modes["AUTO.RTL"]) == "AUTO.RTL"


def test_ardupilot_copter_mode_numbers():
    assert {k: ARDUPILOT.modes[k] for k in ("STABILIZE", "AUTO", "GUIDED", "LOITER", "RTL",
                                            "LAND")} == {"STABILIZE": 0, "AUTO": 3, "GUIDED": 4,
                                                         "LOITER": 5, "RTL": 6, "LAND": 9}
    assert ARDUPILOT.decode_set_mode(1, 4, 0) == "GUIDED"
    assert ARDUPILOT.decode_set_mode(1, 42, 0) is None


def test_px4_streams_by_default_ardupilot_only_when_asked():
    px4 = Client(PX4)
    px4.run(2.0)
    assert len(px4.of("GLOBAL_POSITION_INT")) >= 8 and px4.of("SYS_STATUS")
    apm = Client(ARDUPILOT)
    apm.run(2.0)
    assert apm.of("HEARTBEAT") and not apm.of("GLOBAL_POSITION_INT")
    assert apm.cmd(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 100_000) == mav.MAV_RESULT_ACCEPTED
    apm.got.clear()
    apm.run(1.0)
    assert 9 <= len(apm.of("GLOBAL_POSITION_INT")) <= 11  # 10 Hz of vehicle time
    apm.send(mav.MAVLink_request_data_stream_message(1, 1, mav.MAV_DATA_STREAM_EXTRA1, 4, 1))
    apm.got.clear()
    apm.run(1.0)
    assert 3 <= len(apm.of("ATTITUDE")) <= 5


def test_ardupilot_refuses_arming_while_the_ekf_settles():
    c = Client(ARDUPILOT)
    c.run(1.0)
    # real ArduCopter SITL: MAV_RESULT_FAILED, "Arm: Need Position Estimate", for ~40 s
    assert c.cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_FAILED
    assert "Arm: Need Position Estimate" in c.v.statustexts
    c.run(ARDUPILOT.arm_settle_s)
    assert c.cmd(mav.MAV_CMD_DO_SET_MODE, 1, 4) == mav.MAV_RESULT_ACCEPTED  # GUIDED
    assert c.cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED


@pytest.mark.parametrize("flavour,result", [(PX4, mav.MAV_RESULT_DENIED),
                                            (ARDUPILOT, mav.MAV_RESULT_FAILED)])
def test_takeoff_while_disarmed_is_refused(flavour, result):
    c = Client(flavour)
    c.run(0.5)
    assert c.cmd(mav.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6, 10.0) == result


@pytest.mark.parametrize("flavour,auto,mode_result,start_result", [
    (PX4, (1, 4, 4), mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_DENIED),  # as PX4 SITL answers
    (ARDUPILOT, (1, 3, 0), mav.MAV_RESULT_FAILED, mav.MAV_RESULT_FAILED)])
def test_auto_without_a_mission(flavour, auto, mode_result, start_result):
    c = Client(flavour)
    c.run(0.5)
    assert c.cmd(mav.MAV_CMD_DO_SET_MODE, *auto) == mode_result
    assert c.cmd(mav.MAV_CMD_MISSION_START, 0, 0) == start_result


def test_unknown_command_is_unsupported_and_request_message_answers():
    c = Client(PX4)
    c.run(0.2)
    assert c.cmd(31010) == mav.MAV_RESULT_UNSUPPORTED
    assert c.cmd(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == \
        mav.MAV_RESULT_ACCEPTED
    av = c.of("AUTOPILOT_VERSION")
    assert av and av[0].capabilities & mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert av[0].capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2


def test_px4_takeoff_with_nan_params_climbs_to_mis_takeoff_alt_then_holds():
    c = Client(PX4)
    c.run(0.5)
    assert c.cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    assert c.cmd(mav.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == mav.MAV_RESULT_ACCEPTED
    c.run(6.0)
    assert c.v.state.alt_m == pytest.approx(PX4.params["MIS_TAKEOFF_ALT"], abs=0.05)
    assert c.v.mode == "AUTO.LOITER"
    hb = c.of("HEARTBEAT")[-1]
    assert hb.custom_mode == PX4.modes["AUTO.LOITER"] and hb.base_mode & 128


def test_px4_offboard_needs_a_setpoint_stream_first():
    c = Client(PX4)
    c.run(0.5)
    c.cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    c.cmd(mav.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7)
    c.run(5.0)
    assert c.cmd(mav.MAV_CMD_DO_SET_MODE, 1, 6) == mav.MAV_RESULT_DENIED
    lat, lon = c.v.frame.point_to_geodetic(20.0, 0.0)
    sp = mav.MAVLink_set_position_target_global_int_message(
        0, 1, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0b110111111000, round(lat * 1e7),
        round(lon * 1e7), 5.0, 0, 0, 0, 0, 0, 0, 0, 0)
    c.send(sp)
    c.run(0.1)
    assert c.cmd(mav.MAV_CMD_DO_SET_MODE, 1, 6) == mav.MAV_RESULT_ACCEPTED
    for _ in range(40):
        c.send(sp)
        c.run(0.25)
    assert c.v.state.x_m == pytest.approx(20.0, abs=0.5) and c.v.mode == "OFFBOARD"
    c.run(3.0)  # setpoints stop: PX4 leaves offboard
    assert c.v.mode == "AUTO.LOITER"


def upload(c, items):
    """Upload (frame, command, p1, p2, lat, lon, alt) tuples through the mission protocol."""
    c.got.clear()
    c.send(mav.MAVLink_mission_count_message(1, 1, len(items), 0))
    for _ in range(4 * len(items) + 4):
        c.run(0.05)
        reqs = [m for m in c.got if m.get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT")]
        acks = c.of("MISSION_ACK")
        if acks:
            return acks[-1].type
        if reqs:
            f, cmd, p1, p2, lat, lon, alt = items[reqs[-1].seq]
            c.got.clear()
            yaw = math.nan if cmd in (16, 22) else 0.0  # NaN where ArduPilot allows it
            c.send(mav.MAVLink_mission_item_int_message(1, 1, reqs[-1].seq, f, cmd, 0, 1, p1, p2,
                                                        0, yaw, round(lat * 1e7),
                                                        round(lon * 1e7), alt))
    raise AssertionError("upload did not finish")


@pytest.mark.parametrize("flavour", [PX4, ARDUPILOT])
def test_auto_walks_the_mission_takeoff_speed_change_waypoints_reached_in_order(flavour):
    c = Client(flavour)
    c.run(flavour.arm_settle_s + 3.5)  # past ArduPilot's EKF settling and boot NO_SPACE
    f = c.v.frame
    wp1 = f.point_to_geodetic(0.0, 60.0)
    wp2 = f.point_to_geodetic(60.0, 60.0)
    items = [(6, 22, 0, 0, *HOME, 10.0), (2, 178, 1, 4.0, 0, 0, 0),
             (6, 16, 0, 2.0, *wp1, 10.0), (6, 16, 0, 2.0, *wp2, 10.0)]
    if flavour.home_at_item0:
        items.insert(0, (0, 16, 0, 0, *HOME, 0.0))
    assert upload(c, items) == mav.MAV_MISSION_ACCEPTED
    first = 1 if flavour.home_at_item0 else 0
    assert c.cmd(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 42, 1e6) == mav.MAV_RESULT_ACCEPTED
    if flavour is ARDUPILOT:
        assert c.cmd(mav.MAV_CMD_DO_SET_MODE, 1, 4) == mav.MAV_RESULT_ACCEPTED  # GUIDED to arm
    assert c.cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    assert c.cmd(mav.MAV_CMD_MISSION_START, 0, 0) == mav.MAV_RESULT_ACCEPTED
    c.got.clear()
    c.run(12.0)
    assert c.v.state.alt_m == pytest.approx(10.0, abs=0.5)  # the take-off item
    speeds = []
    for _ in range(60):
        c.run(0.5)
        speeds.append(c.v.state.ground_speed_m_s)
    assert max(speeds) == pytest.approx(4.0, abs=0.05)  # DO_CHANGE_SPEED, not the 10 m/s cruise
    reached = [m.seq for m in c.of("MISSION_ITEM_REACHED")]
    if flavour.reached_do_items:  # ArduPilot reports the DO_CHANGE_SPEED done too
        assert reached == [first, first + 1, first + 2, first + 3]
    else:
        assert reached == [first, first + 2, first + 3]  # nav items only, in order
    currents = [m.seq for m in c.of("MISSION_CURRENT")]
    assert currents == sorted(currents) and first + 3 in currents
    x, y = c.v.state.position_m
    assert math.hypot(x - 60.0, y - 60.0) < 2.0


def test_rtl_climbs_returns_lands_and_disarms():
    c = Client(PX4)
    c.run(0.5)
    c.cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    c.cmd(mav.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7)
    c.run(4.0)
    lat, lon = c.v.frame.point_to_geodetic(50.0, 0.0)
    assert c.cmd(mav.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan, lat, lon, 488.0 + 5.0) == \
        mav.MAV_RESULT_ACCEPTED
    c.run(20.0)
    assert c.v.state.x_m == pytest.approx(50.0, abs=0.5) and c.v.state.alt_m == \
        pytest.approx(5.0, abs=0.3)
    assert c.cmd(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH) == mav.MAV_RESULT_ACCEPTED
    c.run(10.0)
    assert c.v.state.alt_m > 25.0  # climbs to the return altitude first
    c.run(60.0)
    assert c.v.state.alt_m == 0.0 and abs(c.v.state.x_m) < 2.0 and not c.v.armed
    assert c.v.battery_remaining() < 1.0


def test_gps_noise_scatters_reported_positions_not_the_vehicle():
    c = Client(PX4)
    c.v = MockVehicle(VehicleConfig(sysid=1, flavour=PX4, home_deg=HOME, gps_noise_m=3.0,
                                    seed=2), c.clock.now_s)
    c.mine, theirs = memory_pair("gcs", "vehicle")
    c.v.add_link("api", theirs, default_dests=[c.mine.local_addr])
    c.run(60.0)
    xs = [c.v.frame.point_to_local(m.lat / 1e7, m.lon / 1e7)[0]
          for m in c.of("GLOBAL_POSITION_INT")]
    sd = float(np.std(xs))
    assert 2.4 < sd < 3.6 and c.v.state.x_m == 0.0


@pytest.mark.parametrize("flavour,name", [(PX4, "MPC_XY_CRUISE"), (ARDUPILOT, "WPNAV_SPEED")])
def test_parameters_list_read_and_set(flavour, name):
    c = Client(flavour)
    c.run(0.2)
    c.got.clear()
    c.send(mav.MAVLink_param_request_list_message(1, 1))
    c.run(0.1)
    values = c.of("PARAM_VALUE")
    assert len(values) == len(flavour.params) == values[0].param_count
    assert {v.param_id for v in values} == set(flavour.params)
    c.got.clear()
    c.send(mav.MAVLink_param_set_message(1, 1, name.encode(), 7.0 if flavour is PX4 else 700.0,
                                         mav.MAV_PARAM_TYPE_REAL32))
    c.send(mav.MAVLink_param_set_message(1, 1, b"NO_SUCH_PARAM", 1.0, 9))
    c.run(0.1)
    echo = c.of("PARAM_VALUE")
    assert [v.param_id for v in echo] == [name]  # the unknown one is ignored, as autopilots do
    assert c.v.cruise_m_s == pytest.approx(7.0)
    c.got.clear()
    c.send(mav.MAVLink_param_request_read_message(1, 1, name.encode(), -1))
    c.run(0.1)
    assert c.of("PARAM_VALUE")[0].param_value == pytest.approx(echo[0].param_value)


def test_set_current_by_command_and_message_only_to_existing_items():
    c = Client(ARDUPILOT)
    c.run(3.5)  # past the boot NO_SPACE
    pts = [c.v.frame.point_to_geodetic(0.0, 20.0 * k) for k in range(1, 4)]
    items = [(0, 16, 0, 0, *HOME, 0.0)] + [(6, 16, 0, 0, *p, 10.0) for p in pts]
    assert upload(c, items) == mav.MAV_MISSION_ACCEPTED
    assert c.cmd(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 42, 1e6) == mav.MAV_RESULT_ACCEPTED
    assert c.cmd(mav.MAV_CMD_DO_SET_MISSION_CURRENT, 2) == mav.MAV_RESULT_ACCEPTED
    assert c.of("MISSION_CURRENT")[-1].seq == 2
    assert c.cmd(mav.MAV_CMD_DO_SET_MISSION_CURRENT, 4) == mav.MAV_RESULT_DENIED
    c.got.clear()
    c.send(mav.MAVLink_mission_set_current_message(1, 1, 1))
    c.run(0.1)
    assert c.of("MISSION_CURRENT")[-1].seq == 1 and c.v.mission.current_seq == 1


def test_px4_takes_mission_set_current_but_not_the_command():
    c = Client(PX4)
    c.run(0.2)
    pts = [c.v.frame.point_to_geodetic(0.0, 20.0 * k) for k in range(1, 4)]
    assert upload(c, [(6, 16, 0, 0, *p, 10.0) for p in pts]) == mav.MAV_MISSION_ACCEPTED
    # PX4 SITL answers MAV_CMD_DO_SET_MISSION_CURRENT with MAV_RESULT_UNSUPPORTED (measured)
    assert c.cmd(mav.MAV_CMD_DO_SET_MISSION_CURRENT, 2) == mav.MAV_RESULT_UNSUPPORTED
    c.got.clear()
    c.send(mav.MAVLink_mission_set_current_message(1, 1, 1))
    c.run(0.1)
    assert c.of("MISSION_CURRENT")[-1].seq == 1 and c.v.mission.current_seq == 1


def test_a_stalled_vehicle_is_silent_in_its_window_flies_on_and_answers_again():
    from dataclasses import replace

    c = Client(PX4)
    c.v.cfg = replace(c.v.cfg, stall_s=(2.0, 5.0))
    path = [(HOME[0] + 0.01, HOME[1])]
    c.v.fly_mission(path, alt_m=20.0)
    c.run(1.9)
    assert c.of("HEARTBEAT")
    c.got.clear()
    c.run(1.0)
    c.send(mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                            *[1.0] + [0.0] * 6))
    c.run(2.0)  # 1.9 .. 4.9 s: nothing comes out, nothing goes in
    assert c.got == []
    c.run(0.5)
    assert c.of("HEARTBEAT")
    assert c.cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    assert c.v.state.alt_m > 1.0  # it flew its mission meanwhile
