"""COMMAND_LONG / COMMAND_INT transactions: retries, confirmation, every MAV_RESULT."""

from __future__ import annotations

import math
from collections import deque

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.commands_client import (
    CommandRefused,
    CommandTimeout,
    CommandTransaction,
    command,
)
from mission.config import MavlinkConfig
from mission.errors import CommandRejected, LinkError
from tests.unit.gcs.mavlink_fakes import MissionResponder, drive

CFG = MavlinkConfig()
TARGET = {"target_system": 7, "target_component": 1}
ARM = command(400, 1)


def tx(spec=ARM, config=CFG, **kw):
    return CommandTransaction(spec, config=config, **TARGET, **kw)


def test_accepted_on_first_send():
    v = MissionResponder()
    t = tx()
    drive(t, v)
    assert t.result().result == 0
    assert len(v.commands_seen) == 1
    msg = v.commands_seen[0]
    assert (msg.get_type(), msg.target_system, msg.command, msg.param1) == \
        ("COMMAND_LONG", 7, 400, 1.0)


def test_lost_ack_is_resent_with_confirmation_counting_up():
    v = MissionResponder(command_results={400: deque([None, None, 0])})
    t = tx()
    end = drive(t, v)
    t.result()
    assert [m.confirmation for m in v.commands_seen] == [0, 1, 2]
    assert end == pytest.approx(2 * CFG.command_timeout_s, abs=0.1)


def test_no_answer_times_out_after_the_configured_retries():
    cfg = MavlinkConfig(command_timeout_s=0.5, command_retries=3)
    v = MissionResponder(silent=True)
    t = tx(config=cfg)
    end = drive(t, v)
    with pytest.raises(CommandTimeout, match="MAV_CMD_COMPONENT_ARM_DISARM on vehicle 7"):
        t.result()
    assert len(v.received) == 4
    assert end == pytest.approx(2.0, abs=0.05)
    assert issubclass(CommandTimeout, LinkError)


@pytest.mark.parametrize("result, name, temporary", [
    (1, "MAV_RESULT_TEMPORARILY_REJECTED", True), (2, "MAV_RESULT_DENIED", False),
    (3, "MAV_RESULT_UNSUPPORTED", False), (4, "MAV_RESULT_FAILED", False),
    (6, "MAV_RESULT_CANCELLED", False)])
def test_refusals_name_the_result_and_say_whether_to_try_later(result, name, temporary):
    v = MissionResponder(command_results={400: deque([result])})
    t = tx()
    drive(t, v)
    with pytest.raises(CommandRefused, match=name) as err:
        t.result()
    assert err.value.temporary is temporary and err.value.result == result
    assert isinstance(err.value, CommandRejected)
    assert len(v.commands_seen) == 1  # a refusal is an answer: not resent


def test_in_progress_waits_for_the_final_ack_without_resending():
    t = tx()
    t.start(0.0)
    t.on_message(mavlink.MAVLink_command_ack_message(400, 5, 40), 0.1)
    assert not t.done and t.progress == 40
    assert t.on_tick(CFG.command_timeout_s + 0.2) == []  # past the normal timeout: no resend
    assert t.sends == 1
    t.on_message(mavlink.MAVLink_command_ack_message(400, 0), 5.0)
    assert t.done and t.result().result == 0


def test_in_progress_that_never_finishes_times_out():
    t = tx(in_progress_timeout_s=3.0)
    t.start(0.0)
    t.on_message(mavlink.MAVLink_command_ack_message(400, 5, 255), 0.1)
    assert t.progress is None
    t.on_tick(2.0)
    assert not t.done
    t.on_tick(3.2)
    with pytest.raises(CommandTimeout, match="IN_PROGRESS"):
        t.result()


def test_acks_for_other_commands_are_ignored():
    t = tx()
    t.start(0.0)
    t.on_message(mavlink.MAVLink_command_ack_message(176, 4), 0.1)
    assert not t.done


def test_command_int_carries_lat_lon_as_int_1e7():
    spec = command(192, -1, 1, 0, math.nan, -33.9123456, -70.5, 55.0, use_int=True, frame=6)
    msg = spec.to_message(7, 1, 0)
    assert msg.get_type() == "COMMAND_INT"
    assert (msg.x, msg.y, msg.z, msg.frame) == (-339123456, -705000000, 55.0, 6)
    with pytest.raises(ValueError):
        command(16, *range(8))


def test_a_refusal_of_a_resend_is_marked_resent():
    v = MissionResponder(command_results={22: deque([None, 4])})  # ACK lost, then FAILED
    t = tx(command(22, 0, 0, 0, 0, 0, 0, 30))
    drive(t, v)
    with pytest.raises(CommandRefused) as err:
        t.result()
    assert err.value.resent
    v = MissionResponder(command_results={22: deque([4])})
    t = tx(command(22, 0, 0, 0, 0, 0, 0, 30))
    drive(t, v)
    with pytest.raises(CommandRefused) as err:
        t.result()
    assert not err.value.resent
