"""The mission protocol state machine, one test per path of https://mavlink.io/en/services/mission.html.

Pure: messages in, messages out, time passed by hand (vehicle seconds).
"""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mav

from sitl_mock.mock.flavours import ARDUPILOT, PX4
from sitl_mock.mock.mission_server import MissionServer, MissionTiming, home_item

GCS = (250, 190)
OTHER_GCS = (251, 190)
T = MissionTiming()


def item(seq, lat=47.0, lon=8.0, alt=20.0, *, frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
         command=mav.MAV_CMD_NAV_WAYPOINT, mission_type=0, target=1):
    return mav.MAVLink_mission_item_int_message(target, 1, seq, frame, command, 0, 1, 0.0, 2.0,
                                                0.0, math.nan, round(lat * 1e7), round(lon * 1e7),
                                                alt, mission_type)


def count(n, mission_type=0, target=1, comp=1):
    return mav.MAVLink_mission_count_message(target, comp, n, mission_type)


def types(out):
    return [m.get_type() for m in out]


def ack_of(out):
    acks = [m for m in out if m.get_type() == "MISSION_ACK"]
    assert len(acks) == 1, types(out)
    return acks[0].type


def server(flavour=PX4, **kw):
    return MissionServer(sysid=1, flavour=flavour, timing=kw.pop("timing", T),
                         home=home_item(47.0, 8.0, 488.0), boot_s=-100.0, **kw)


def upload(s, items, src=GCS, t=0.0):
    """A well-behaved client: answers each request at once; returns the final ACK type."""
    out = s.handle(count(len(items)), src, t)
    while True:
        reqs = [m for m in out if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST")]
        if not reqs:
            return ack_of(out)
        out = s.handle(items[reqs[0].seq], src, t)


def wps(n, alt=20.0):
    return [item(i, 47.0 + i * 1e-4, 8.0, alt) for i in range(n)]


def stored_alts(s):
    return [it.z for it in s.items]


def test_upload_requests_each_item_and_acks_only_after_the_last():
    s = server()
    out = s.handle(count(3), GCS, 0.0)
    assert types(out) == ["MISSION_REQUEST_INT"] and out[0].seq == 0
    assert (out[0].target_system, out[0].target_component) == GCS
    out = s.handle(item(0), GCS, 0.0)
    assert types(out) == ["MISSION_REQUEST_INT"] and out[0].seq == 1
    out = s.handle(item(1), GCS, 0.0)
    assert types(out) == ["MISSION_REQUEST_INT"] and out[0].seq == 2
    out = s.handle(item(2, alt=33.0), GCS, 0.0)
    assert ack_of(out) == mav.MAV_MISSION_ACCEPTED
    assert len(s.items) == 3 and s.items[2].z == 33.0


def test_ardupilot_asks_with_legacy_request_and_keeps_home_at_item_0():
    s = server(ARDUPILOT)
    out = s.handle(count(3), GCS, 0.0)
    assert types(out) == ["MISSION_REQUEST"]
    assert upload(s, [item(0, 1.0, 1.0), item(1), item(2)]) == mav.MAV_MISSION_ACCEPTED
    assert s.items[0].lat_deg == pytest.approx(47.0) and s.items[0].z == 488.0  # home, not 1,1
    assert s.first_seq == 1


def test_out_of_sequence_item_is_dropped_and_the_expected_one_re_requested():
    s = server()
    s.handle(count(3), GCS, 0.0)
    s.handle(item(0), GCS, 0.0)
    out = s.handle(item(2), GCS, 0.0)  # skipped item 1
    assert types(out) == ["MISSION_REQUEST_INT"] and out[0].seq == 1
    s.handle(item(1), GCS, 0.0)
    assert ack_of(s.handle(item(2), GCS, 0.0)) == mav.MAV_MISSION_ACCEPTED
    assert len(s.items) == 3


def test_duplicate_item_straight_after_the_request_is_ignored_a_stale_one_re_requests():
    s = server()
    s.handle(count(3), GCS, 0.0)
    s.handle(item(0), GCS, 0.0)
    assert s.handle(item(0), GCS, 0.01) == []  # our request for 1 is fresh
    out = s.handle(item(0), GCS, 0.2)  # client timed out: our request may be lost
    assert types(out) == ["MISSION_REQUEST_INT"] and out[0].seq == 1


def test_unanswered_request_is_resent_every_item_timeout_then_the_upload_is_cancelled():
    s = server()
    assert upload(s, wps(2, alt=10.0)) == mav.MAV_MISSION_ACCEPTED
    s.handle(count(3), GCS, 1.0)
    s.handle(item(0, alt=50.0), GCS, 1.0)
    assert s.tick(1.0 + T.item_timeout_s * 0.9) == []
    t = 1.0
    for _ in range(T.retries):
        t += T.item_timeout_s
        out = s.tick(t)
        assert types(out) == ["MISSION_REQUEST_INT"] and out[0].seq == 1
    out = s.tick(t + T.item_timeout_s)
    assert ack_of(out) == mav.MAV_MISSION_OPERATION_CANCELLED
    assert not s.uploading
    assert stored_alts(s) == [10.0, 10.0]  # PX4: the old mission stays


def test_retries_come_from_the_timing_config():
    s = server(timing=MissionTiming(item_timeout_s=0.1, retries=2))
    s.handle(count(2), GCS, 0.0)
    assert types(s.tick(0.11)) == ["MISSION_REQUEST_INT"]
    assert types(s.tick(0.22)) == ["MISSION_REQUEST_INT"]
    assert ack_of(s.tick(0.33)) == mav.MAV_MISSION_OPERATION_CANCELLED


def test_ardupilot_upload_is_not_atomic_a_cancelled_upload_leaves_partial_writes():
    s = server(ARDUPILOT)
    assert upload(s, wps(4, alt=10.0)) == mav.MAV_MISSION_ACCEPTED
    s.handle(count(4), GCS, 1.0)
    s.handle(item(0), GCS, 1.0)
    s.handle(item(1, alt=77.0), GCS, 1.0)
    s.handle(mav.MAVLink_mission_ack_message(1, 1, mav.MAV_MISSION_OPERATION_CANCELLED), GCS, 1.0)
    assert stored_alts(s)[1:] == [77.0, 10.0, 10.0]


def test_client_cancel_stops_requests_and_keeps_the_stored_mission():
    s = server()
    upload(s, wps(3, alt=10.0))
    s.handle(count(3), GCS, 1.0)
    s.handle(item(0, alt=99.0), GCS, 1.0)
    out = s.handle(mav.MAVLink_mission_ack_message(1, 1, mav.MAV_MISSION_OPERATION_CANCELLED),
                   GCS, 1.0)
    assert out == [] and not s.uploading
    assert s.tick(5.0) == []
    assert stored_alts(s) == [10.0, 10.0, 10.0]


def test_last_item_repeated_after_the_ack_gets_the_ack_again():
    s = server()
    items = wps(3)
    assert upload(s, items) == mav.MAV_MISSION_ACCEPTED
    assert ack_of(s.handle(items[2], GCS, 0.5)) == mav.MAV_MISSION_ACCEPTED
    assert s.handle(items[1], GCS, 0.5) == []  # not the last one: nothing to re-ack
    assert s.handle(items[2], OTHER_GCS, 0.5) == []  # not our partner


@pytest.mark.parametrize("flavour", [PX4, ARDUPILOT])
def test_count_beyond_capacity_gets_no_space_and_keeps_the_mission(flavour):
    s = server(flavour)
    upload(s, wps(3, alt=10.0))
    before = stored_alts(s)
    assert ack_of(s.handle(count(flavour.mission_capacity + 1), GCS, 1.0)) == \
        mav.MAV_MISSION_NO_SPACE
    assert types(s.handle(count(flavour.mission_capacity), GCS, 1.0)) in (
        ["MISSION_REQUEST_INT"], ["MISSION_REQUEST"])
    s.handle(mav.MAVLink_mission_ack_message(1, 1, mav.MAV_MISSION_OPERATION_CANCELLED), GCS, 1.0)
    if flavour.atomic_upload:
        assert stored_alts(s) == before


def test_unsupported_frame_is_refused_and_the_mission_kept():
    s = server()
    upload(s, wps(2, alt=10.0))
    s.handle(count(2), GCS, 1.0)
    out = s.handle(item(0, frame=mav.MAV_FRAME_BODY_FRD), GCS, 1.0)
    assert ack_of(out) == mav.MAV_MISSION_UNSUPPORTED_FRAME
    assert not s.uploading and stored_alts(s) == [10.0, 10.0]


def test_unknown_command_in_an_item_is_unsupported():
    s = server()
    s.handle(count(1), GCS, 0.0)
    assert ack_of(s.handle(item(0, command=31010), GCS, 0.0)) == mav.MAV_MISSION_UNSUPPORTED


@pytest.mark.parametrize("lat,lon,ok", [
    (90.0, 8.0, mav.MAV_MISSION_ACCEPTED),
    (90.0000001, 8.0, mav.MAV_MISSION_INVALID_PARAM5_X),
    (-90.0000001, 8.0, mav.MAV_MISSION_INVALID_PARAM5_X),
    (47.0, 180.0, mav.MAV_MISSION_ACCEPTED),
    (47.0, 180.0000001, mav.MAV_MISSION_INVALID_PARAM6_Y),
    (47.0, -180.0000001, mav.MAV_MISSION_INVALID_PARAM6_Y),
])
def test_coordinates_are_checked_at_their_limits(lat, lon, ok):
    s = server()
    s.handle(count(1), GCS, 0.0)
    assert ack_of(s.handle(item(0, lat, lon), GCS, 0.0)) == ok


def test_change_speed_in_frame_mission_is_stored_without_a_position_check():
    s = server()
    speed = mav.MAVLink_mission_item_int_message(1, 1, 1, mav.MAV_FRAME_MISSION,
                                                 mav.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 1.0, 8.0,
                                                 -1.0, 0.0, 0, 0, 0.0)
    assert upload(s, [item(0), speed]) == mav.MAV_MISSION_ACCEPTED
    assert s.items[1].frame == mav.MAV_FRAME_MISSION and s.items[1].param2 == 8.0


def test_messages_for_another_system_or_component_are_ignored():
    s = server()
    assert s.handle(count(3, target=200), GCS, 0.0) == []
    assert s.handle(count(3, comp=154), GCS, 0.0) == []
    assert not s.uploading
    assert s.handle(count(3, target=1, comp=0), GCS, 0.0) != []  # component 0: broadcast


def test_download_count_items_int_form_and_out_of_range_request():
    s = server()
    upload(s, wps(3))
    out = s.handle(mav.MAVLink_mission_request_list_message(1, 1, 0), GCS, 1.0)
    assert types(out) == ["MISSION_COUNT"] and out[0].count == 3
    out = s.handle(mav.MAVLink_mission_request_message(1, 1, 1, 0), GCS, 1.0)  # legacy
    assert types(out) == ["MISSION_ITEM_INT"] and out[0].seq == 1
    assert out[0].x == round((47.0 + 1e-4) * 1e7)
    out = s.handle(mav.MAVLink_mission_request_int_message(1, 1, 3, 0), GCS, 1.0)
    assert ack_of(out) == mav.MAV_MISSION_INVALID_SEQUENCE


def test_count_zero_and_clear_all_clear_the_mission():
    s = server()
    upload(s, wps(3))
    assert ack_of(s.handle(count(0), GCS, 1.0)) == mav.MAV_MISSION_ACCEPTED
    assert s.items == [] and not s.has_mission
    upload(s, wps(2))
    out = s.handle(mav.MAVLink_mission_clear_all_message(1, 1, 0), GCS, 2.0)
    assert ack_of(out) == mav.MAV_MISSION_ACCEPTED and s.items == []
    a = server(ARDUPILOT)
    upload(a, wps(3))
    a.handle(mav.MAVLink_mission_clear_all_message(1, 1, 0), GCS, 2.0)
    assert a.items == []  # ArduCopter SITL: a cleared mission downloads as 0 items, home too


def test_fence_and_rally_accept_an_empty_list_only_and_unknown_types_are_unsupported():
    s = server()
    assert ack_of(s.handle(count(0, mission_type=1), GCS, 0.0)) == mav.MAV_MISSION_ACCEPTED
    assert ack_of(s.handle(count(2, mission_type=2), GCS, 0.0)) == mav.MAV_MISSION_NO_SPACE
    assert ack_of(s.handle(count(2, mission_type=7), GCS, 0.0)) == mav.MAV_MISSION_UNSUPPORTED
    out = s.handle(mav.MAVLink_mission_request_list_message(1, 1, 1), GCS, 0.0)
    assert out[0].get_type() == "MISSION_COUNT" and out[0].count == 0 and out[0].mission_type == 1


def test_a_second_client_is_denied_while_an_upload_is_alive_then_may_take_over():
    s = server()
    s.handle(count(3), GCS, 0.0)
    assert ack_of(s.handle(count(2), OTHER_GCS, 0.1)) == mav.MAV_MISSION_DENIED
    out = s.handle(count(2), OTHER_GCS, 0.1 + T.timeout_s + 0.01)
    assert types(out) == ["MISSION_REQUEST_INT"] and out[0].target_system == OTHER_GCS[0]


def test_ardupilot_answers_the_first_count_right_after_boot_with_no_space_once():
    s = MissionServer(sysid=1, flavour=ARDUPILOT, timing=T, home=home_item(47, 8, 488),
                      boot_s=0.0)
    assert ack_of(s.handle(count(2), GCS, 0.5)) == mav.MAV_MISSION_NO_SPACE
    assert types(s.handle(count(2), GCS, 0.6)) == ["MISSION_REQUEST"]


def test_partial_write_replaces_a_range_in_ardupilot_and_is_unsupported_in_px4():
    a = server(ARDUPILOT)
    upload(a, wps(5, alt=10.0))
    out = a.handle(mav.MAVLink_mission_write_partial_list_message(1, 1, 2, 3), GCS, 1.0)
    assert types(out) == ["MISSION_REQUEST"] and out[0].seq == 2
    a.handle(item(2, alt=42.0), GCS, 1.0)
    assert ack_of(a.handle(item(3, alt=43.0), GCS, 1.0)) == mav.MAV_MISSION_ACCEPTED
    assert stored_alts(a)[1:] == [10.0, 42.0, 43.0, 10.0]
    bad = a.handle(mav.MAVLink_mission_write_partial_list_message(1, 1, 3, 9), GCS, 2.0)
    assert ack_of(bad) == mav.MAV_MISSION_INVALID_SEQUENCE
    p = server(PX4)
    upload(p, wps(3))
    out = p.handle(mav.MAVLink_mission_write_partial_list_message(1, 1, 1, 1), GCS, 1.0)
    assert ack_of(out) == mav.MAV_MISSION_UNSUPPORTED


def test_legacy_float_mission_item_is_stored_as_int_degrees():
    s = server()
    s.handle(count(1), GCS, 0.0)
    legacy = mav.MAVLink_mission_item_message(1, 1, 0, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                              mav.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
                                              -33.91, 151.23, 15.0)
    assert ack_of(s.handle(legacy, GCS, 0.0)) == mav.MAV_MISSION_ACCEPTED
    assert s.items[0].x == -339100000 and s.items[0].y == 1512300000


def test_set_current_only_to_an_existing_item():
    s = server()
    upload(s, wps(3))
    assert s.set_current(2) and s.current_seq == 2
    assert not s.set_current(3) and s.current_seq == 2


def test_a_new_mission_keeps_ardupilots_current_index():
    """Measured on ArduCopter SITL in AUTO: after an upload MISSION_CURRENT stays at the old
    index ("Auto mission changed, restarted command"), so the new list's item there is flown."""
    ap = server(ARDUPILOT)
    upload(ap, wps(6))
    assert ap.set_current(4)
    assert upload(ap, wps(6, alt=30.0)) == mav.MAV_MISSION_ACCEPTED
    assert ap.current_seq == 4
    assert upload(ap, wps(3)) == mav.MAV_MISSION_ACCEPTED
    assert ap.current_seq == ap.first_seq  # index 4 is gone
