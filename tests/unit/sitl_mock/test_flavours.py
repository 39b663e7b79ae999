"""Flavour encodings and the vehicle's flavour-specific behaviour, on a fake clock in memory."""

from __future__ import annotations

import math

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
    assert c.cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_TEMPORARILY_REJECTED
    c.run(ARDUPILOT.arm_settle_s)
    assert c.cmd(mav.MAV_CMD_DO_SET_MODE, 1, 4) == mav.MAV_RESULT_ACCEPTED  # GUIDED
    assert c.cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED


@pytest.mark.parametrize("flavour,result", [(PX4, mav.MAV_RESULT_DENIED),
                                            (ARDUPILOT, mav.MAV_RESULT_FAILED)])
def test_takeoff_while_disarmed_is_refused(flavour, result):
    c = Client(flavour)
    c.run(0.5)
    assert c.cmd(mav.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6, 10.0) == result


@pytest.mark.parametrize("flavour,auto", [(PX4, (1, 4, 4)), (ARDUPILOT, (1, 3, 0))])
def test_auto_without_a_mission_fails(flavour, auto):
    c = Client(flavour)
    c.run(0.5)
    assert c.cmd(mav.MAV_CMD_DO_SET_MODE, *auto) == mav.MAV_RESULT_FAILED
    assert c.cmd(mav.MAV_CMD_MISSION_START, 0, 0) == mav.MAV_RESULT_FAILED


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
