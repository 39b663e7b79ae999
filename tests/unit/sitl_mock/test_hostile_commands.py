"""The mock autopilot against hostile numbers (issue 9, row 10): NaN and infinite command
parameters, a DO_JUMP with NaN parameters, SET_MESSAGE_INTERVAL of 1 us. Every command gets a
COMMAND_ACK, nothing logs a traceback, and no stream runs faster than the mock's cap."""

from __future__ import annotations

import logging
import math
import random
import struct

import pytest
from pymavlink.dialects.v20 import common as mav

from sitl_mock.mock.clock import FakeClock
from sitl_mock.mock.flavours import ARDUPILOT, PX4
from sitl_mock.mock.transport import memory_pair
from sitl_mock.mock.vehicle import MockVehicle, VehicleConfig

HOME = (-33.91, 151.23)
EXTREMES = [math.nan, math.inf, -math.inf, 0.0, -1.0, 1.0, 1e38, -1e38, 2.0**31, 65535.0]


class Rig:
    """One mock vehicle on a fake clock, a client on an in-memory link."""

    def __init__(self, flavour=PX4) -> None:
        self.clock = FakeClock()
        self.v = MockVehicle(VehicleConfig(sysid=1, flavour=flavour, home_deg=HOME, seed=3),
                             self.clock.now_s)
        self.mine, theirs = memory_pair("gcs", "vehicle")
        self.theirs = theirs
        self.v.add_link("api", theirs, default_dests=[self.mine.local_addr])
        self.mav = mav.MAVLink(None, srcSystem=255, srcComponent=190)
        self.inbox: list = []

    def send(self, msg) -> None:
        self.mine.send(bytes(msg.pack(self.mav)), self.theirs.local_addr)
        self.mav.seq = (self.mav.seq + 1) % 256

    def run(self, secs: float, dt: float = 0.002) -> list:
        out = []
        end = self.clock.t_s + secs
        while self.clock.t_s < end:
            self.clock.advance(dt)
            self.theirs.pump()
            self.v.update()
            for data, _ in self.mine.recv_all():
                out += [m for m in self.mav.parse_buffer(data) or []
                        if m.get_type() != "BAD_DATA"]
        self.inbox += out
        return out


def no_tracebacks(caplog) -> None:
    bad = [r for r in caplog.records if r.exc_info or r.levelno >= logging.ERROR]
    assert not bad, bad[0].getMessage()


@pytest.mark.parametrize("flavour", [PX4, ARDUPILOT], ids=["px4", "ardupilot"])
def test_random_commands_with_nan_and_inf_are_all_acknowledged(flavour, caplog):
    rig = Rig(flavour)
    rig.run(1.0)
    rng = random.Random(9)
    commands = sorted({176, 400, 22, 21, 20, 300, 224, 192, 178, 512, 520, 410, 511, 510, 179,
                       193, 177, 31000})
    sent = []
    for i in range(600):
        cmd = rng.choice(commands)
        params = [rng.choice(EXTREMES) for _ in range(7)]
        if i % 2:
            rig.send(mav.MAVLink_command_long_message(1, 1, cmd, 0, *params))
        else:
            x, y = (rng.choice([0, 2**31 - 1, -(2**31), 123456789]) for _ in range(2))
            rig.send(mav.MAVLink_command_int_message(1, 1, rng.choice([0, 3, 5, 6, 11]), cmd,
                                                     0, 0, *params[:4], x, y, params[6]))
        sent.append(cmd)
        if i % 5 == 0:  # setpoints with the same numbers (acted on in GUIDED)
            e = [rng.choice(EXTREMES) for _ in range(9)]
            rig.send(mav.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 0, *e, 0, 0))
            rig.send(mav.MAVLink_set_position_target_global_int_message(
                0, 1, 1, 6, 0, rng.choice([0, 2**31 - 1, -(2**31)]), 0, *e[2:], 0, 0))
        rig.run(0.01)
    rig.run(1.0)
    acks = [m.command for m in rig.inbox if m.get_type() == "COMMAND_ACK"]
    assert sorted(acks) == sorted(sent)
    no_tracebacks(caplog)


def test_a_do_jump_with_nan_parameters_then_mission_start(caplog):
    rig = Rig()
    lat, lon = round(HOME[0] * 1e7) + 1000, round(HOME[1] * 1e7)
    items = [mav.MAVLink_mission_item_int_message(
        1, 1, 0, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0,
        math.nan, lat, lon, 20.0, 0),
        mav.MAVLink_mission_item_int_message(
        1, 1, 1, mav.MAV_FRAME_MISSION, mav.MAV_CMD_DO_JUMP, 0, 1, math.nan, math.nan, 0, 0,
        0, 0, 0.0, 0),
        mav.MAVLink_mission_item_int_message(
        1, 1, 2, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0,
        math.nan, lat + 500, lon, 20.0, 0)]
    rig.send(mav.MAVLink_mission_count_message(1, 1, len(items), 0))
    for _ in range(50):
        for m in rig.run(0.05):
            if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                rig.send(items[m.seq])
        if any(m.get_type() == "MISSION_ACK" for m in rig.inbox):
            break
    rig.run(6.0)  # past the arming settle time
    rig.send(mav.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    rig.run(0.2)
    rig.send(mav.MAVLink_command_long_message(1, 1, 300, 0, 0, 0, 0, 0, 0, 0, 0))
    rig.run(30.0, dt=0.02)
    acks = {m.command: m.result for m in rig.inbox if m.get_type() == "COMMAND_ACK"}
    assert 300 in acks
    no_tracebacks(caplog)
    assert rig.v.armed  # still flying the mission, the broken jump skipped


def test_a_one_microsecond_message_interval_is_clamped(caplog):
    rig = Rig()
    rig.run(2.0)
    before = len(rig.run(2.0))
    streams = [24, 30, 32, 33, 74, 1, 147, 242, 245, 42, 36]
    for msg_id in streams:
        rig.send(mav.MAVLink_command_long_message(1, 1, 511, 0, msg_id, 1, 0, 0, 0, 0, 0))
    rig.run(0.5)
    after = rig.run(2.0)
    per_stream = {i: sum(1 for m in after if m.get_msgId() == i) for i in streams}
    assert max(per_stream.values()) <= 2.0 * 50 + 1  # 50 Hz of vehicle time per stream
    assert len(after) <= before + 2.0 * 50 * len(streams)
    no_tracebacks(caplog)


MOCK_TYPES = ["COMMAND_LONG", "COMMAND_INT", "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM",
              "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK",
              "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT", "SET_MODE", "REQUEST_DATA_STREAM",
              "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET", "TIMESYNC",
              "SET_POSITION_TARGET_GLOBAL_INT", "SET_POSITION_TARGET_LOCAL_NED", "HEARTBEAT",
              "NAMED_VALUE_INT", "MISSION_REQUEST_PARTIAL_LIST", "MISSION_WRITE_PARTIAL_LIST"]


@pytest.mark.parametrize("flavour", [PX4, ARDUPILOT], ids=["px4", "ardupilot"])
def test_generated_frames_never_crash_the_mock(flavour, caplog):
    """Every message type the mock reads, aimed at it, with extreme field values (plus broken
    frames): no traceback, and it still answers a normal client afterwards. ``FUZZ_FRAMES``
    sets the count (10,000 per flavour here)."""
    import os

    from tests.unit.gcs.test_link_fuzz import extreme_message

    rig = Rig(flavour)
    rig.run(0.5)
    rng = random.Random(7)
    count = int(os.environ.get("FUZZ_FRAMES", "10000"))
    for i in range(count):
        msg = extreme_message(rng, rng.choice(MOCK_TYPES))
        for field in ("target_system", "target_component"):
            if hasattr(msg, field) and rng.random() < 0.9:
                setattr(msg, field, 1 if field == "target_system" else rng.choice([0, 1]))
        try:
            buf = bytes(msg.pack(rig.mav))
        except (struct.error, OverflowError, ValueError, TypeError):
            continue
        rig.mav.seq = (rig.mav.seq + 1) % 256
        if rng.random() < 0.1:
            buf = buf[:rng.randrange(len(buf))]
        rig.mine.send(buf, rig.theirs.local_addr)
        if i % 20 == 0:
            rig.run(0.01, dt=0.005)
            rig.inbox.clear()
    rig.run(0.5)
    rig.inbox.clear()
    rig.send(mav.MAVLink_command_long_message(1, 1, 512, 0, 242, 0, 0, 0, 0, 0, 0))
    rig.run(0.5)
    assert any(m.get_type() == "HOME_POSITION" for m in rig.inbox)
    no_tracebacks(caplog)
