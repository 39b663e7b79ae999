"""The async Vehicle against an in-memory fake autopilot, in both flavours."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
from collections import deque

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.autopilot import Flavour
from gcs.link import MavLink, memory_pair
from gcs.mission_client import UploadStatus, decode_mission, same_mission
from gcs.vehicle import UNANSWERED_ATTEMPTS, Vehicle, connect_vehicle
from mission.config import MavlinkConfig
from mission.errors import CommandRejected, LinkError, UploadRejected, UploadTimeout
from mission.mission_items import sweep_mission
from tests.unit.gcs.mavlink_fakes import FakeAutopilot

FAST = MavlinkConfig(mission_timeout_s=0.1, mission_item_timeout_s=0.03, command_timeout_s=0.1,
                     link_lost_after_s=0.5, arm_retry_s=0.01, arm_attempts=4)
ITEMS = sweep_mission([(-33.91, 151.23), (-33.92, 151.24)], alt_m=60.0, speed_m_s=10.0,
                      launch_deg=(-33.9, 151.2))
ARDUPILOT, PX4 = 3, 12


async def rig(autopilot=ARDUPILOT, **kw):
    ours, theirs = memory_pair()
    ap = FakeAutopilot(theirs, autopilot=autopilot, sysid=5, **kw).start()
    link = MavLink(ours, heartbeat_period_s=0.1).start()
    vehicle = Vehicle(link, 5, config=FAST)
    await vehicle.wait_heartbeat(timeout_s=1.0)
    return ap, link, vehicle


async def teardown(ap, link):
    await ap.stop()
    await link.close()


@pytest.mark.parametrize("autopilot, flavour", [(ARDUPILOT, Flavour.ARDUPILOT),
                                                (PX4, Flavour.PX4)])
async def test_heartbeat_fixes_the_flavour_and_streams_give_position(autopilot, flavour):
    ap, link, v = await rig(autopilot)
    assert v.flavour is flavour and not v.is_lost
    assert v.telemetry.position is None  # nothing until asked
    await v.request_streams()
    t = v.telemetry
    assert t.position.lat_deg == pytest.approx(-33.9) and t.heading_deg == 90.0
    assert t.velocity.north_m_s == 1.0 and t.velocity.east_m_s == -0.5
    assert t.time_boot_ms > 0
    await teardown(ap, link)


@pytest.mark.parametrize("autopilot", [ARDUPILOT, PX4])
async def test_upload_then_download_is_identical_and_home_is_hidden(autopilot):
    ap, link, v = await rig(autopilot)
    assert await v.upload_mission(ITEMS) is UploadStatus.ACCEPTED
    assert same_mission(ITEMS, await v.download_mission())
    on_vehicle = decode_mission(ap.stored, home_at_zero=False)
    assert len(on_vehicle) == len(ITEMS) + (1 if autopilot == ARDUPILOT else 0)
    await v.clear_mission()
    assert ap.stored == [] and await v.download_mission() == []
    await teardown(ap, link)


async def test_lost_final_ack_is_confirmed_by_download():
    ap, link, v = await rig(ack_after_done=None)
    ap.drop_out = lambda m: m.get_type() == "MISSION_ACK"
    assert await v.upload_mission(ITEMS) is UploadStatus.ACK_LOST
    assert same_mission(ITEMS, decode_mission(ap.stored, home_at_zero=True))
    await teardown(ap, link)


@pytest.mark.parametrize("code, name", [(1, "MAV_MISSION_ERROR"),
                                        (2, "MAV_MISSION_UNSUPPORTED_FRAME")])
async def test_rejected_upload_names_the_result(code, name):
    ap, link, v = await rig(reject_with=code)
    with pytest.raises(UploadRejected, match=name):
        await v.upload_mission(ITEMS)
    await teardown(ap, link)


async def test_arm_retries_while_the_ekf_is_not_ready():
    ap, link, v = await rig(refuse_arm=2)
    await v.arm()
    assert v.telemetry.armed
    assert [m.command for m in ap.commands_seen] == [400, 400, 400]
    await teardown(ap, link)


async def test_arm_refused_for_ever_says_what_the_vehicle_said():
    ap, link, v = await rig(refuse_arm=99)
    with pytest.raises(CommandRejected, match="refused 4 times.*EKF not ready"):
        await v.arm()
    await teardown(ap, link)


async def test_arm_denied_for_good_reason_is_not_retried():
    ap, link, v = await rig(command_results={400: deque([3])})  # UNSUPPORTED
    with pytest.raises(CommandRejected, match="refused 1 times"):
        await v.arm()
    await teardown(ap, link)


async def test_ardupilot_takeoff_is_guided_arm_takeoff():
    ap, link, v = await rig(ARDUPILOT)
    await v.request_streams()
    await v.takeoff(40.0)
    cmds = [m for m in ap.commands_seen if m.command != 511]
    assert [m.command for m in cmds] == [176, 400, 22]
    assert cmds[0].param2 == 4 and cmds[2].param7 == 40.0
    await v.wait_until(lambda t: t.mode == "GUIDED" and t.armed, timeout_s=1.0, what="guided")
    await v.start_mission()
    await v.wait_until(lambda t: t.mode == "AUTO", timeout_s=1.0, what="AUTO")
    await teardown(ap, link)


async def test_px4_takeoff_is_arm_then_takeoff_at_amsl():
    ap, link, v = await rig(PX4)
    await v.request_streams()
    await v.takeoff(40.0)
    assert [m.command for m in ap.commands_seen if m.command != 511] == [400, 22]
    takeoff = [m for m in ap.commands_seen if m.command == 22][0]
    assert takeoff.param7 == pytest.approx(60.0)  # ground at 20 m AMSL + 40 m
    await teardown(ap, link)


async def test_set_current_counts_without_the_home_item():
    ap, link, v = await rig(ARDUPILOT)
    await v.request_streams()
    await v.upload_mission(ITEMS)
    await v.set_current(2)
    assert ap.current_seq == 3
    await v.wait_until(lambda t: t.mission_current == 2, timeout_s=1.0, what="current 2")
    await teardown(ap, link)


async def test_goto_ardupilot_position_target_in_guided_px4_reposition():
    ap, link, v = await rig(ARDUPILOT)
    await v.goto(-33.95, 151.25, 70.0)
    await asyncio.sleep(0.05)
    assert ap.custom_mode == 4
    target = ap.position_targets[-1]
    assert (target.lat_int, target.lon_int, target.alt) == (-339500000, 1512500000, 70.0)
    await teardown(ap, link)
    ap, link, v = await rig(PX4)
    await v.request_streams()  # PX4's reposition altitude is AMSL: the home altitude first
    await v.goto(-33.95, 151.25, 70.0)
    cmd = ap.commands_seen[-1]
    assert cmd.get_type() == "COMMAND_INT" and cmd.command == 192
    # real PX4 takes it only in MAV_FRAME_GLOBAL_INT (AMSL); relative frames are refused
    assert (cmd.x, cmd.y, cmd.frame) == (-339500000, 1512500000, 5)
    assert cmd.z == pytest.approx(70.0 + v.home_amsl_m, abs=0.01)
    await teardown(ap, link)


async def test_an_unread_px4_stream_still_arriving_is_switched_off_again():
    ap, link, v = await rig(PX4)
    await v.request_streams()

    def switch_offs(mid):
        return sum(1 for m in ap.commands_seen if m.command == 511 and m.param1 == mid
                   and m.param2 == -1)

    assert switch_offs(30) == 1  # ATTITUDE: one of PX4's unread high-rate streams
    attitude = mavlink.MAVLink_attitude_message(0, 0, 0, 0, 0, 0, 0)
    await asyncio.sleep(0.05)
    ap.send(attitude)  # within STREAM_OFF_RESEND_S of the first: in flight, not resent
    await asyncio.sleep(0.05)
    assert switch_offs(30) == 1
    v._stream_off_sent[30] -= 10.0  # a while later, it still arrives: the switch-off was lost
    ap.send(attitude)
    ap.send(attitude)
    await asyncio.sleep(0.05)
    assert switch_offs(30) == 2 and switch_offs(105) == 1
    await teardown(ap, link)
    ap, link, v = await rig(ARDUPILOT)  # ArduPilot streams nothing unasked: nothing to stop
    await v.request_streams()
    ap.send(mavlink.MAVLink_attitude_message(0, 0, 0, 0, 0, 0, 0))
    await asyncio.sleep(0.05)
    assert not [m for m in ap.commands_seen if m.command == 511 and m.param2 == -1]
    await teardown(ap, link)


async def test_battery_charge_state_is_kept_across_sys_status():
    ap, link, v = await rig(PX4)
    ap.send(mavlink.MAVLink_battery_status_message(0, 0, 0, 0, [65535] * 10, -1, -1, -1, 34,
                                                   0, 3))
    await asyncio.sleep(0.05)
    assert v.telemetry.battery.charge_state == 3 and v.telemetry.battery.remaining_pct == 34
    ap.send(mavlink.MAVLink_sys_status_message(0, 0, 0, 0, 15000, -1, 33, 0, 0, 0, 0, 0, 0))
    await asyncio.sleep(0.05)
    assert v.telemetry.battery.charge_state == 3 and v.telemetry.battery.remaining_pct == 33
    await teardown(ap, link)


async def test_users_count_from_the_configured_component_with_vehicle_time():
    ap, link, _ = await rig()
    v = Vehicle(link, 5, config=dataclasses.replace(FAST, users_component=154))
    other, payload = (mavlink.MAVLink(None, srcSystem=5, srcComponent=c) for c in (25, 154))
    ap.transport.send(mavlink.MAVLink_named_value_int_message(1000, b"USERS", 99).pack(other))
    ap.transport.send(mavlink.MAVLink_named_value_int_message(123456, b"USERS", 37)
                      .pack(payload))
    await v.wait_until(lambda t: t.users is not None, timeout_s=1.0, what="USERS")
    assert (v.telemetry.users.users, v.telemetry.users.time_boot_ms) == (37, 123456)
    assert v.users_rejected == 1
    await teardown(ap, link)


async def test_a_vehicle_that_stops_answering_is_lost_and_its_calls_fail():
    ap, link, v = await rig()
    ap.silent = True
    await asyncio.sleep(FAST.link_lost_after_s + 0.1)
    assert v.is_lost
    with pytest.raises(LinkError):
        await v.upload_mission(ITEMS)
    with pytest.raises(LinkError):
        await v.set_mode("AUTO")
    await teardown(ap, link)


async def test_connect_vehicle_finds_the_system_or_fails_clearly():
    ours, theirs = memory_pair("m")
    ap = FakeAutopilot(theirs, sysid=8, heartbeat_period_s=0.05).start()
    link = MavLink(ours, heartbeat_period_s=None).start()
    v = await connect_vehicle("memory", link=link, config=FAST)
    assert v.sysid == 8 and v.flavour is Flavour.ARDUPILOT
    await teardown(ap, link)
    ours, _ = memory_pair("m2")
    with pytest.raises(LinkError, match="no autopilot heartbeat"):
        await connect_vehicle("memory", link=MavLink(ours).start(), config=FAST)


async def test_named_values_and_statustext_go_out():
    ap, link, v = await rig()
    v.send_named_value("DETECTED", 3)
    v.statustext("cluster 3 found")
    await asyncio.sleep(0.05)
    kinds = {m.get_type(): m for m in ap.received}
    assert kinds["NAMED_VALUE_INT"].name == "DETECTED" and kinds["NAMED_VALUE_INT"].value == 3
    assert kinds["STATUSTEXT"].text == "cluster 3 found"
    await teardown(ap, link)


async def test_a_download_stalled_by_a_burst_of_loss_is_resumed():
    ap, link, v = await rig()
    await v.upload_mission(ITEMS)
    lost = []

    def burst(m):  # item 2 lost more times than the protocol retries
        if m.get_type() == "MISSION_ITEM_INT" and m.seq == 2 and len(lost) < 8:
            lost.append(m)
            return True
        return False

    ap.drop_out = burst
    assert same_mission(ITEMS, await v.download_mission())
    assert len(lost) == 8
    await teardown(ap, link)


async def test_a_transfer_a_heartbeating_vehicle_never_answers_is_run_again_then_fails():
    ap, link, v = await rig()
    ap.drop_in = lambda m: m.get_type().startswith("MISSION_")
    with pytest.raises(UploadTimeout, match="never requested"):
        await v.upload_mission(ITEMS)
    counts = sum(m.get_type() == "MISSION_COUNT" for m in ap.received)
    assert counts == UNANSWERED_ATTEMPTS * (FAST.mission_retries + 1)
    await teardown(ap, link)


async def test_a_transfer_to_a_vehicle_whose_heartbeat_stopped_is_not_run_again():
    ap, link, v = await rig()
    ap.silent = True  # no heartbeat, no answer: lost before the protocol's retries run out
    with pytest.raises(UploadTimeout, match="never requested"):
        await v.upload_mission(ITEMS)
    assert sum(m.get_type() == "MISSION_COUNT" for m in ap.received) == FAST.mission_retries + 1
    await teardown(ap, link)


async def test_a_command_lost_on_every_resend_is_sent_again_while_the_heartbeat_goes_on():
    ap, link, v = await rig()
    lost = []
    ap.drop_in = lambda m: (m.get_type() == "COMMAND_LONG" and m.command == 400
                            and len(lost) <= FAST.command_retries and not lost.append(m))
    await v.arm()
    assert v.telemetry.armed
    assert len(lost) == FAST.command_retries + 1  # the first transaction, every send lost
    await teardown(ap, link)


async def test_a_command_to_a_vehicle_whose_heartbeat_stopped_fails_after_one_transaction():
    ap, link, v = await rig()
    ap.silent = True
    with pytest.raises(LinkError, match="never answered"):
        await v.arm()
    assert sum(m.get_type() == "COMMAND_LONG" for m in ap.received) == FAST.command_retries + 1
    await teardown(ap, link)


async def test_takeoff_whose_ack_was_lost_is_not_a_failure_when_the_vehicle_climbs():
    # the first NAV_TAKEOFF is accepted (the fake climbs) but its ACK is lost; the resend is
    # refused as a real ArduPilot refuses a take-off in the air
    ap, link, v = await rig(ARDUPILOT, command_results={22: deque([0, 4])})
    await v.request_streams()
    lost = []
    ap.drop_out = lambda m: (m.get_type() == "COMMAND_ACK" and m.command == 22
                             and not lost and not lost.append(m))
    await v.takeoff(40.0)
    assert [m.command for m in ap.commands_seen if m.command == 22] == [22, 22]
    assert v.telemetry.position.alt_rel_m == 40.0
    await teardown(ap, link)


async def test_takeoff_refused_on_the_ground_is_reported():
    ap, link, v = await rig(ARDUPILOT, command_results={22: deque([None, 4])})
    await v.request_streams()
    with pytest.raises(CommandRejected, match="MAV_CMD_NAV_TAKEOFF.*MAV_RESULT_FAILED"):
        await v.takeoff(40.0)
    await teardown(ap, link)


async def test_message_stream_yields_this_vehicles_messages_and_cleans_up():
    ap, link, v = await rig()
    taps_before = len(v._taps)
    got = []
    async with contextlib.aclosing(v.messages("HEARTBEAT")) as stream:
        async for msg in stream:
            got.append(msg)
            if len(got) == 2:
                break
    assert [m.get_srcSystem() for m in got] == [5, 5]
    assert len(v._taps) == taps_before
    with pytest.raises(LinkError, match="nothing not seen within 0.05 s"):
        await v.wait_until(lambda t: False, timeout_s=0.05, what="nothing")
    assert len(v._taps) == taps_before
    await teardown(ap, link)
