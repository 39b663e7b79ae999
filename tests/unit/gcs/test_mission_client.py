"""The mission protocol state machines against a scripted vehicle on a simulated clock."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.mission_client import (
    MissionClear,
    MissionDownload,
    MissionSetCurrent,
    MissionUpload,
    UploadStatus,
    WireItem,
    decode_mission,
    encode_item,
    encode_mission,
    same_mission,
)
from mission.config import MavlinkConfig
from mission.errors import UploadRejected, UploadTimeout
from mission.mission_items import sweep_mission, waypoint
from tests.unit.gcs.mavlink_fakes import MissionResponder, drive

CFG = MavlinkConfig()  # spec defaults: 1.5 s, 0.25 s, 5 retries
TARGET = {"target_system": 1, "target_component": 1}
ITEMS = sweep_mission([(-33.91, 151.23), (-33.92, 151.24), (-33.93, 151.22)], alt_m=120.0,
                      speed_m_s=10.0, launch_deg=(-33.9, 151.2))


def upload(items=ITEMS, *, home=False, config=CFG):
    return MissionUpload(encode_mission(items, home_at_zero=home), config=config, **TARGET)


def kinds(msgs):
    return [m.get_type() for m in msgs]


# ---------------------------------------------------------------- codec

def test_nav_items_go_in_relative_alt_int_frame_and_do_items_in_mission_frame():
    wire = encode_mission(ITEMS, home_at_zero=False)
    assert [w.command for w in wire] == [22, 178, 16, 16, 16]
    assert [w.frame for w in wire] == [6, 2, 6, 6, 6]
    assert (wire[2].x, wire[2].y) == (-339100000, 1512300000)


def test_ardupilot_home_is_item_zero_on_the_wire_and_never_seen_by_callers():
    wire = encode_mission(ITEMS, home_at_zero=True, home_deg=(-33.9, 151.2, 20.0))
    assert len(wire) == len(ITEMS) + 1
    assert [w.seq for w in wire] == list(range(len(wire)))
    assert (wire[0].command, wire[0].frame, wire[0].x) == (16, 5, -339000000)
    back = decode_mission(wire, home_at_zero=True)
    assert same_mission(ITEMS, back)
    assert not same_mission(ITEMS, decode_mission(wire, home_at_zero=False))


@pytest.mark.parametrize("lat, lon", [(-89.9999999, -179.9999999), (0.0, 180.0),
                                      (51.4779, -0.0015), (-33.9123456, 151.2345678)])
def test_round_trip_keeps_lat_lon_to_1e7_degrees(lat, lon):
    item = waypoint(lat, lon, 87.3)
    back = decode_mission([encode_item(item, 0)], home_at_zero=False)[0]
    assert abs(back.lat_deg - lat) <= 0.5e-7 and abs(back.lon_deg - lon) <= 0.5e-7
    assert back.alt_m == pytest.approx(87.3, abs=1e-4)
    assert back.frame == item.frame and math.isnan(back.param4)


def test_same_mission_tells_one_unit_of_1e7_apart_and_ignores_unset_params():
    a = [waypoint(10.0, 20.0, 50.0)]
    assert not same_mission(a, [waypoint(10.0000001, 20.0, 50.0)])
    assert not same_mission(a, [waypoint(10.0, 20.0, 50.0, hold_s=3.0)])
    assert not same_mission(a, a + a)
    zeroed = [waypoint(10.0, 20.0, 50.0)]
    object.__setattr__(zeroed[0], "param4", 0.0)  # autopilot gave back 0 for the NaN yaw
    assert same_mission(a, zeroed)


def test_same_mission_compares_meaning_not_the_frames_ardupilot_echoes():
    # what ArduCopter 4.7 SITL gives back for our upload: DO items in frame 0 with x/y/z
    # unused, nav items in GLOBAL_RELATIVE_ALT (3) instead of the _INT variant, NaN as 0
    echoed = []
    for item in ITEMS:
        if item.is_nav:
            echoed.append(replace(item, param4=0.0))
        else:
            echoed.append(replace(item, frame=0, lat_deg=1.0, lon_deg=2.0, alt_m=3.0))
    wire = [encode_item(it, i) for i, it in enumerate(echoed)]
    wire = [replace(w, frame=3) if w.frame == 6 else w for w in wire]
    got = decode_mission(wire, home_at_zero=False)
    assert same_mission(ITEMS, got)
    # ... but a nav item in another frame, or a changed DO parameter, is another mission
    assert not same_mission(ITEMS, [replace(got[0], frame=0)] + got[1:])
    assert not same_mission(ITEMS, got[:1] + [replace(got[1], param2=7.0)] + got[2:])


# ---------------------------------------------------------------- upload

def test_clean_upload_sends_count_then_each_requested_item_once():
    v = MissionResponder()
    tx = upload()
    drive(tx, v)
    assert tx.result() is UploadStatus.ACCEPTED
    assert kinds(v.received) == ["MISSION_COUNT"] + ["MISSION_ITEM_INT"] * len(ITEMS)
    assert same_mission(ITEMS, decode_mission(v.stored, home_at_zero=False))


def test_legacy_mission_request_is_answered_with_mission_item_int():
    v = MissionResponder(use_legacy_request=True)
    tx = upload(home=True)
    drive(tx, v)
    assert tx.result() is UploadStatus.ACCEPTED
    assert set(kinds(v.received[1:])) == {"MISSION_ITEM_INT"}
    assert len(v.stored) == len(ITEMS) + 1


def test_lost_count_is_resent_after_the_mission_timeout():
    lost = []

    def drop_first_count(m):
        if m.get_type() == "MISSION_COUNT" and not lost:
            lost.append(m)
            return True
        return False

    v = MissionResponder(drop_in=drop_first_count)
    tx = upload()
    end = drive(tx, v)
    assert tx.result() is UploadStatus.ACCEPTED
    assert kinds(v.received).count("MISSION_COUNT") == 2
    assert end >= CFG.mission_timeout_s


def test_lost_request_makes_the_client_resend_its_last_item_after_the_item_timeout():
    dropped = []

    def drop_request_for_2(m):
        if m.get_type() == "MISSION_REQUEST_INT" and m.seq == 2 and not dropped:
            dropped.append(m)
            return True
        return False

    v = MissionResponder(drop_out=drop_request_for_2)
    tx = upload()
    end = drive(tx, v)
    assert tx.result() is UploadStatus.ACCEPTED
    assert [m.seq for m in v.received if m.get_type() == "MISSION_ITEM_INT"] == [0, 1, 1, 2, 3, 4]
    assert CFG.mission_item_timeout_s <= end < CFG.mission_timeout_s
    assert same_mission(ITEMS, decode_mission(v.stored, home_at_zero=False))


def test_lost_item_is_requested_again_and_sent_again():
    dropped = []

    def drop_item_3(m):
        if m.get_type() == "MISSION_ITEM_INT" and m.seq == 3 and not dropped:
            dropped.append(m)
            return True
        return False

    v = MissionResponder(drop_in=drop_item_3)
    tx = upload()
    drive(tx, v)
    assert tx.result() is UploadStatus.ACCEPTED
    assert same_mission(ITEMS, decode_mission(v.stored, home_at_zero=False))


def test_no_space_right_after_boot_is_retried_until_the_vehicle_takes_the_count():
    v = MissionResponder(no_space_answers=2)
    tx = upload()
    end = drive(tx, v)
    assert tx.result() is UploadStatus.ACCEPTED
    assert tx.no_space_answers == 2
    assert kinds(v.received).count("MISSION_COUNT") == 3
    assert end >= 2 * CFG.mission_timeout_s  # it waits before asking again


def test_no_space_for_ever_is_rejected_naming_the_result():
    v = MissionResponder(no_space_answers=100)
    tx = upload()
    drive(tx, v)
    with pytest.raises(UploadRejected, match="MAV_MISSION_NO_SPACE"):
        tx.result()
    assert kinds(v.received).count("MISSION_COUNT") == 1 + CFG.mission_retries


@pytest.mark.parametrize("code, name", [(2, "MAV_MISSION_UNSUPPORTED_FRAME"),
                                        (3, "MAV_MISSION_UNSUPPORTED"),
                                        (5, "MAV_MISSION_INVALID"),
                                        (14, "MAV_MISSION_DENIED")])
def test_error_ack_is_rejected_naming_the_mav_mission_result(code, name):
    v = MissionResponder(reject_with=code)
    tx = upload()
    drive(tx, v)
    with pytest.raises(UploadRejected, match=name) as err:
        tx.result()
    assert err.value.field == "mission upload" and "vehicle 1" in err.value.problem


def test_error_ack_to_the_last_item_is_left_to_the_download():
    # MAV_MISSION_ERROR is also ArduPilot's answer to a repeat of the last item after it
    # committed: the transaction cannot tell, the confirming download does (test_vehicle)
    v = MissionResponder(reject_with=1)
    tx = upload()
    drive(tx, v)
    assert tx.result() is UploadStatus.ACK_LOST and tx.last_item_answer == 1


def test_invalid_sequence_for_a_repeated_item_does_not_end_the_upload():
    # ArduPilot answers an item it already has with MISSION_ACK INVALID_SEQUENCE and keeps
    # requesting the next one (seen on SITL when our resend crossed its request)
    v = MissionResponder(use_legacy_request=True)
    tx = upload(home=True)
    out = tx.start(0.0)
    for m in out:
        v.handle(m)
    request = mavlink.MAVLink_mission_request_message(255, 0, 0, 0)
    assert kinds(tx.on_message(request, 0.1)) == ["MISSION_ITEM_INT"]
    ack = mavlink.MAVLink_mission_ack_message(255, 0, 13, 0)
    assert tx.on_message(ack, 0.2) == [] and not tx.done
    drive_rest = tx.on_message(mavlink.MAVLink_mission_request_message(255, 0, 1, 0), 0.3)
    assert [m.seq for m in drive_rest] == [1]


def test_silent_vehicle_times_out_after_the_configured_retries():
    v = MissionResponder(silent=True)
    tx = upload()
    end = drive(tx, v)
    with pytest.raises(UploadTimeout, match="never requested"):
        tx.result()
    assert kinds(v.received) == ["MISSION_COUNT"] * (1 + CFG.mission_retries)
    assert end == pytest.approx((1 + CFG.mission_retries) * CFG.mission_timeout_s, abs=0.1)


def test_timeouts_and_retries_come_from_the_config():
    cfg = MavlinkConfig(mission_timeout_s=4.0, mission_retries=2)
    v = MissionResponder(silent=True)
    tx = upload(config=cfg)
    end = drive(tx, v)
    with pytest.raises(UploadTimeout):
        tx.result()
    assert len(v.received) == 3
    assert end == pytest.approx(12.0, abs=0.1)


def test_vehicle_going_silent_mid_upload_times_out():
    v = MissionResponder()
    v.drop_in = lambda m: m.get_type() == "MISSION_ITEM_INT" and m.seq >= 2
    tx = upload()
    drive(tx, v)
    with pytest.raises(UploadTimeout, match="3 of 5"):
        tx.result()


def test_lost_final_ack_finishes_as_ack_lost_not_as_failure():
    v = MissionResponder(ack_after_done=None)
    v.drop_out = lambda m: m.get_type() == "MISSION_ACK"
    tx = upload()
    drive(tx, v)
    assert tx.result() is UploadStatus.ACK_LOST
    assert same_mission(ITEMS, decode_mission(v.stored, home_at_zero=False))  # committed


def test_error_ack_to_a_resent_last_item_is_ambiguous_so_ack_lost():
    first_ack = []

    def drop_first_ack(m):
        if m.get_type() == "MISSION_ACK" and not first_ack:
            first_ack.append(m)
            return True
        return False

    v = MissionResponder(ack_after_done=1, drop_out=drop_first_ack)  # ERROR: not receiving
    tx = upload()
    drive(tx, v)
    assert tx.result() is UploadStatus.ACK_LOST


def test_error_ack_to_a_duplicated_last_item_overtaking_the_accept_is_ack_lost():
    """The link delivers the last item twice; ArduPilot accepts the first and answers the
    repeat MAV_MISSION_ERROR, and that answer arrives first: a download decides."""

    class Duplicated(MissionResponder):
        def _handle(self, msg):
            out = super()._handle(msg)
            if msg.get_type() == "MISSION_ITEM_INT" and msg.seq == len(ITEMS) - 1:
                out = super()._handle(msg) + out  # the repeat's answer overtakes
            return out

    v = Duplicated(ack_after_done=1)
    tx = upload()
    drive(tx, v)
    assert tx.result() is UploadStatus.ACK_LOST
    assert same_mission(ITEMS, decode_mission(v.stored, home_at_zero=False))


def test_resent_last_item_reaccepted_is_accepted():
    first_ack = []

    def drop_first_ack(m):
        if m.get_type() == "MISSION_ACK" and not first_ack:
            first_ack.append(m)
            return True
        return False

    v = MissionResponder(ack_after_done=0, drop_out=drop_first_ack)
    tx = upload()
    drive(tx, v)
    assert tx.result() is UploadStatus.ACCEPTED


def test_empty_mission_upload_is_accepted_on_the_count():
    v = MissionResponder()
    tx = upload([])
    drive(tx, v)
    assert tx.result() is UploadStatus.ACCEPTED and v.stored == []


def test_requests_for_other_mission_types_or_out_of_range_are_ignored():
    tx = upload()
    tx.start(0.0)
    from pymavlink.dialects.v20 import ardupilotmega as m
    assert tx.on_message(m.MAVLink_mission_request_int_message(255, 190, 0, 1), 0.1) == []
    assert tx.on_message(m.MAVLink_mission_request_int_message(255, 190, 99, 0), 0.1) == []
    assert not tx.done


# ---------------------------------------------------------------- download, clear, current

def stored(items=ITEMS, home=False):
    return encode_mission(items, home_at_zero=home)


def test_download_returns_what_the_vehicle_holds():
    v = MissionResponder(stored=stored())
    tx = MissionDownload(config=CFG, **TARGET)
    drive(tx, v)
    assert same_mission(ITEMS, decode_mission(tx.result(), home_at_zero=False))
    assert kinds(v.received)[-1] == "MISSION_ACK"


def test_download_survives_lost_item_and_lost_count():
    seen = set()

    def lose_each_once(m):
        key = (m.get_type(), getattr(m, "seq", None))
        if key in {("MISSION_COUNT", None), ("MISSION_ITEM_INT", 2)} and key not in seen:
            seen.add(key)
            return True
        return False

    v = MissionResponder(stored=stored(), drop_out=lose_each_once)
    tx = MissionDownload(config=CFG, **TARGET)
    drive(tx, v)
    assert [w.seq for w in tx.result()] == list(range(len(ITEMS)))
    assert kinds(v.received).count("MISSION_REQUEST_LIST") == 2


def test_download_accepts_legacy_mission_item_in_degrees():
    v = MissionResponder(stored=stored())

    def legacy(msg):
        if msg.get_type() == "MISSION_REQUEST_INT":
            from pymavlink.dialects.v20 import ardupilotmega as m
            msg = m.MAVLink_mission_request_message(1, 1, msg.seq, 0)
        return MissionResponder._handle(v, msg)

    v._handle = legacy  # type: ignore[method-assign]
    tx = MissionDownload(config=CFG, **TARGET)
    drive(tx, v)
    got = decode_mission(tx.result(), home_at_zero=False)
    assert same_mission(ITEMS, got)


def test_download_of_empty_mission_and_silent_vehicle():
    tx = MissionDownload(config=CFG, **TARGET)
    drive(tx, MissionResponder())
    assert tx.result() == []
    tx = MissionDownload(config=CFG, **TARGET)
    drive(tx, MissionResponder(silent=True))
    with pytest.raises(UploadTimeout, match="REQUEST_LIST"):
        tx.result()


def test_download_error_ack_is_reported():
    v = MissionResponder(stored=stored())
    tx = MissionDownload(config=CFG, **TARGET)
    tx.start(0.0)
    from pymavlink.dialects.v20 import ardupilotmega as m
    tx.on_message(m.MAVLink_mission_count_message(255, 190, 3, 0), 0.1)
    tx.on_message(m.MAVLink_mission_ack_message(255, 190, 15, 0), 0.2)
    with pytest.raises(UploadRejected, match="MAV_MISSION_OPERATION_CANCELLED"):
        tx.result()
    assert v.stored


def test_clear_and_set_current():
    v = MissionResponder(stored=stored())
    tx = MissionClear(config=CFG, **TARGET)
    drive(tx, v)
    tx.result()
    assert v.stored == []
    v = MissionResponder(stored=stored())
    v.drop_in = lambda m: m.get_type() == "MISSION_SET_CURRENT" and len(v.received) < 2
    tx = MissionSetCurrent(3, config=CFG, **TARGET)
    drive(tx, v)
    assert tx.result() == 3 and v.current_seq == 3


def test_set_current_to_missing_item_times_out():
    v = MissionResponder(stored=stored())
    tx = MissionSetCurrent(40, config=CFG, **TARGET)
    drive(tx, v)
    with pytest.raises(UploadTimeout, match="item 40"):
        tx.result()


def test_wire_item_reads_both_item_kinds():
    w = WireItem(seq=1, frame=6, command=16, x=-339100000, y=1512300000, z=50.0)
    assert WireItem.from_message(w.to_message(1, 1)) == w


def test_vehicle_cancelling_mid_transfer_makes_the_upload_start_over():
    v = MissionResponder()
    cancelled = []
    plain = v._handle

    def cancel_once_at_item_2(msg):
        if msg.get_type() == "MISSION_ITEM_INT" and msg.seq == 2 and not cancelled:
            cancelled.append(msg)
            v._receiving = False
            return [v._ack(15)]  # MAV_MISSION_OPERATION_CANCELLED
        return plain(msg)

    v._handle = cancel_once_at_item_2  # type: ignore[method-assign]
    tx = upload()
    drive(tx, v)
    assert tx.result() is UploadStatus.ACCEPTED and tx.restarts == 1
    assert kinds(v.received).count("MISSION_COUNT") == 2
    assert same_mission(ITEMS, decode_mission(v.stored, home_at_zero=False))


def test_error_answers_to_items_of_a_cancelled_transfer_do_not_fail_the_new_one():
    # ArduPilot SITL on a starved machine: it cancelled the transfer, our answers to its
    # queued requests arrived after, and it answered each with MAV_MISSION_ERROR
    tx = upload(home=True)
    tx.start(0.0)
    req0 = mavlink.MAVLink_mission_request_message(255, 0, 0, 0)
    tx.on_message(req0, 0.1)
    cancel = mavlink.MAVLink_mission_ack_message(255, 0, 15, 0)
    assert kinds(tx.on_message(cancel, 0.2)) == ["MISSION_COUNT"]
    error = mavlink.MAVLink_mission_ack_message(255, 0, 1, 0)
    assert tx.on_message(error, 0.3) == [] and not tx.done
    assert [m.seq for m in tx.on_message(req0, 0.4)] == [0]


def test_px4_busy_answer_to_a_resent_count_mid_transfer_does_not_fail_the_upload():
    # PX4 SITL at 4x on a starved machine: our second MISSION_COUNT reached it once it was
    # past item 0; it answered MAV_MISSION_ERROR ("WPM: REJ. CMD: Busy") and went on requesting
    tx = upload()
    tx.start(0.0)
    assert kinds(tx.on_tick(CFG.mission_timeout_s + 0.01)) == ["MISSION_COUNT"]
    for seq in (0, 1):
        req = mavlink.MAVLink_mission_request_int_message(255, 0, seq, 0)
        assert [m.seq for m in tx.on_message(req, 2.0 + seq / 10)] == [seq]
    error = mavlink.MAVLink_mission_ack_message(255, 0, 1, 0)
    assert tx.on_message(error, 2.2) == [] and not tx.done
    req2 = mavlink.MAVLink_mission_request_int_message(255, 0, 2, 0)
    assert [m.seq for m in tx.on_message(req2, 2.3)] == [2]
    # one count only: the same answer is the vehicle's refusal
    tx = upload()
    tx.start(0.0)
    tx.on_message(mavlink.MAVLink_mission_request_int_message(255, 0, 0, 0), 0.1)
    tx.on_message(mavlink.MAVLink_mission_request_int_message(255, 0, 1, 0), 0.2)
    tx.on_message(error, 0.3)
    with pytest.raises(UploadRejected, match="MAV_MISSION_ERROR"):
        tx.result()


def test_vehicle_cancelling_every_time_ends_in_timeout():
    v = MissionResponder()
    plain = v._handle

    def always_cancel(msg):
        if msg.get_type() == "MISSION_ITEM_INT" and msg.seq == 1:
            v._receiving = False
            return [v._ack(15)]
        return plain(msg)

    v._handle = always_cancel  # type: ignore[method-assign]
    tx = upload()
    drive(tx, v)
    with pytest.raises(UploadTimeout, match="cancelled the transfer 6 times"):
        tx.result()


def test_a_stalled_download_resumes_with_the_items_it_already_has():
    v = MissionResponder(stored=stored())
    v.drop_out = lambda m: m.get_type() == "MISSION_ITEM_INT" and m.seq == 3
    first = MissionDownload(config=CFG, **TARGET)
    drive(first, v)
    with pytest.raises(UploadTimeout, match="after 3 of 5"):
        first.result()
    assert first.progressed
    v.drop_out = lambda m: False
    v.received.clear()
    again = MissionDownload(config=CFG, resume=first, **TARGET)
    drive(again, v)
    assert same_mission(ITEMS, decode_mission(again.result(), home_at_zero=False))
    assert [m.seq for m in v.received if m.get_type() == "MISSION_REQUEST_INT"] == [3, 4]


def test_a_late_error_answer_to_the_uploads_repeat_does_not_end_the_download():
    """ArduPilot answers a repeated upload item MAV_MISSION_ERROR; over a link that reorders,
    that answer can arrive during the confirming download."""
    from pymavlink.dialects.v20 import ardupilotmega as m

    tx = MissionDownload(config=CFG, **TARGET)
    tx.start(0.0)
    tx.on_message(m.MAVLink_mission_count_message(255, 190, 1, 0), 0.1)
    tx.on_message(m.MAVLink_mission_ack_message(255, 190, 1, 0), 0.2)  # MAV_MISSION_ERROR
    assert not tx.done
    tx.on_message(stored()[0].to_message(255, 190), 0.3)
    assert tx.done and len(tx.result()) == 1
