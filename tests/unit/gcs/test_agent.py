"""The onboard agent runtime: mission-item mapping, the shared registry, command execution."""

from __future__ import annotations

import asyncio
import math

import pytest

from gcs.agent import CommandExecutor, DroneTrack, FleetBus, path_index_of_seq
from gcs.link import MavLink, memory_pair
from gcs.vehicle import Vehicle
from mission.config import MavlinkConfig
from mission.deployment import Spot
from mission.frame import LocalFrame
from mission.mission_items import sweep_mission
from mission.strategies import FollowMission, GoTo, Hold
from tests.unit.gcs.mavlink_fakes import FakeAutopilot

FAST = MavlinkConfig(mission_timeout_s=0.1, mission_item_timeout_s=0.03, command_timeout_s=0.1,
                     link_lost_after_s=0.5, arm_retry_s=0.01, arm_attempts=4)
PATH = [(-33.91, 151.23), (-33.92, 151.24), (-33.93, 151.25)]
ARDUPILOT, PX4 = 3, 12


def spot(x, y, users=900, drone=0, t=1.0):
    return Spot(position_m=(x, y), users=users, drone=drone, t_s=t)


def test_mission_items_map_to_path_waypoints():
    items = sweep_mission(PATH, alt_m=50.0, speed_m_s=10.0, launch_deg=(-33.9, 151.2))
    # take-off (0) and speed (1) fly to the first waypoint; then waypoint k is item k + 2
    assert [path_index_of_seq(items, s) for s in range(len(items))] == [0, 0, 0, 1, 2]
    assert path_index_of_seq(items, len(items)) == len(PATH)  # past the end: done
    no_takeoff = sweep_mission(PATH, alt_m=50.0, speed_m_s=10.0)
    assert [path_index_of_seq(no_takeoff, s) for s in range(4)] == [0, 0, 1, 2]


def test_a_second_report_of_a_cluster_is_merged_keeping_the_better_spot():
    bus = FleetBus(dedupe_m=250.0)
    changes = []
    bus.on_change = lambda: changes.append(len(bus.detected))
    bus.report(0, [spot(0.0, 0.0, users=880)], [])
    bus.report(1, [spot(200.0, 0.0, users=905, drone=1)], [])  # within R_d: same cluster
    assert len(bus.detected) == 1 and bus.detected[0].users == 905
    bus.report(2, [spot(2000.0, 0.0, drone=2)], [])  # far away: another cluster
    assert len(bus.detected) == 2 and changes == [1, 1, 2]
    assert len(bus.reports) == 3


def test_a_report_whose_encounter_a_detected_spot_explains_is_the_same_cluster():
    """Two neighbours search one cluster on their strip border; the reports end 260 m apart
    (more than R_d) but the first spot explains the encounter that started the second search."""
    bus = FleetBus(dedupe_m=250.0)
    bus.report(0, [spot(162.0, -400.0, drone=0)], [])
    second = spot(116.0, -147.0, drone=1)
    assert math.dist(second.position_m, bus.detected[0].position_m) > 250.0
    bus.report(1, [second], [], encounter=((-100.0, 0.0), 0.0))  # heading east at y = 0
    assert len(bus.detected) == 1
    # without that encounter (or with one the spot cannot explain) it would count as new
    other = FleetBus(dedupe_m=250.0)
    other.report(0, [spot(162.0, -400.0, drone=0)], [])
    other.report(1, [second], [], encounter=((900.0, 0.0), 0.0))
    assert len(other.detected) == 2


def test_neighbours_leave_out_drones_still_launching_and_stale_tracks():
    bus = FleetBus(dedupe_m=250.0)
    bus.tracks[0] = DroneTrack(position_m=(0.0, 0.0), velocity_m_s=(1.0, 0.0), t_s=1.0)
    bus.tracks[1] = DroneTrack(position_m=(30.0, 0.0), velocity_m_s=(0.0, 0.0), t_s=1.0)
    bus.tracks[2] = DroneTrack(position_m=(0.0, 30.0), velocity_m_s=(0.0, 0.0), t_s=1.0,
                               launching=True)
    bus.tracks[3] = DroneTrack(position_m=(0.0, -30.0), velocity_m_s=(0.0, 0.0), t_s=1.0,
                               received_s=-1e9)
    bus.tracks[4] = DroneTrack(position_m=(5000.0, 0.0), velocity_m_s=(0.0, 0.0), t_s=1.0)
    near = bus.neighbours(0, (0.0, 0.0), 500.0)
    assert [n.position_m for n in near] == [(30.0, 0.0)]


def test_neighbours_a_climb_out_layer_or_more_above_or_below_are_separated_already():
    bus = FleetBus(dedupe_m=250.0)
    bus.tracks[1] = DroneTrack(position_m=(20.0, 0.0), velocity_m_s=(0.0, 0.0), t_s=1.0,
                               alt_m=115.0)  # one 15 m layer above
    bus.tracks[2] = DroneTrack(position_m=(0.0, 20.0), velocity_m_s=(0.0, 0.0), t_s=1.0,
                               alt_m=108.0)  # 8 m above: still a conflict
    bus.tracks[3] = DroneTrack(position_m=(0.0, -20.0), velocity_m_s=(0.0, 0.0), t_s=1.0)
    near = bus.neighbours(0, (0.0, 0.0), 500.0, alt_m=100.0, vertical_separation_m=15.0)
    assert [n.position_m for n in near] == [(0.0, 20.0), (0.0, -20.0)]  # unknown height: kept
    assert len(bus.neighbours(0, (0.0, 0.0), 500.0)) == 3  # no height of its own: all


async def executor_rig(autopilot):
    ours, theirs = memory_pair()
    ap = FakeAutopilot(theirs, autopilot=autopilot, sysid=5).start()
    link = MavLink(ours, heartbeat_period_s=None).start()
    v = Vehicle(link, 5, config=FAST)
    await v.wait_heartbeat(timeout_s=1.0)
    items = sweep_mission(PATH, alt_m=50.0, speed_m_s=10.0, launch_deg=(-33.9, 151.2))
    await v.upload_mission(items)
    ex = CommandExecutor(v, LocalFrame(-33.91, 151.23), alt_m=50.0, cruise_speed_m_s=10.0)
    ex.items = items
    return ap, link, v, ex


@pytest.mark.parametrize("autopilot", [ARDUPILOT, PX4])
async def test_follow_mission_sets_the_waypoints_item_then_auto_once(autopilot):
    ap, link, v, ex = await executor_rig(autopilot)
    try:
        await ex.apply(FollowMission(from_index=1))
        # waypoint 1 is mission item 3 (take-off, speed, waypoint 0, waypoint 1)
        assert ap.current_seq == 3 + (1 if autopilot == ARDUPILOT else 0)
        modes = [m for m in ap.commands_seen if m.command == 176]
        assert len(modes) == 1
        await asyncio.sleep(0.1)  # the heartbeat now says AUTO
        await ex.apply(FollowMission(from_index=1))
        assert len([m for m in ap.commands_seen if m.command == 176]) == 1  # not sent again
    finally:
        await ap.stop()
        await link.close()


async def test_goto_on_ardupilot_is_guided_and_a_position_target_every_time():
    ap, link, v, ex = await executor_rig(ARDUPILOT)
    try:
        await ex.apply(GoTo(position_m=(100.0, 50.0), speed_m_s=10.0))
        await ex.apply(GoTo(position_m=(100.0, 50.0), speed_m_s=10.0))
        await asyncio.sleep(0.05)
        assert ap.custom_mode == 4  # GUIDED
        assert len(ap.position_targets) == 2  # unacknowledged, so re-sent each step
        t = ap.position_targets[-1]
        x, y = LocalFrame(-33.91, 151.23).point_to_local(t.lat_int / 1e7, t.lon_int / 1e7)
        assert math.hypot(x - 100.0, y - 50.0) < 0.05 and t.alt == 50.0
    finally:
        await ap.stop()
        await link.close()


async def test_goto_on_px4_is_a_reposition_sent_again_only_when_the_target_moves():
    ap, link, v, ex = await executor_rig(PX4)
    try:
        await v.request_streams(timeout_s=1.0)  # the home altitude: PX4 repositions go AMSL
        await ex.apply(GoTo(position_m=(100.0, 50.0), speed_m_s=10.0))
        await ex.apply(GoTo(position_m=(100.3, 50.0), speed_m_s=10.0))  # < 1 m: same target
        await ex.apply(GoTo(position_m=(130.0, 50.0), speed_m_s=10.0))
        reps = [m for m in ap.commands_seen if m.command == 192]
        assert len(reps) == 2
        x, y = LocalFrame(-33.91, 151.23).point_to_local(reps[-1].x / 1e7, reps[-1].y / 1e7)
        assert math.hypot(x - 130.0, y - 50.0) < 0.05
    finally:
        await ap.stop()
        await link.close()


@pytest.mark.parametrize("autopilot", [ARDUPILOT, PX4])
async def test_goto_with_its_own_altitude_flies_that_layer_and_a_new_layer_is_sent(autopilot):
    """A deployment transit's layer: the target's altitude is the layer's (relative on
    ArduPilot, AMSL on PX4), and the same point at the mission altitude is a new target."""
    ap, link, v, ex = await executor_rig(autopilot)
    try:
        await v.request_streams(timeout_s=1.0)
        await ex.apply(GoTo(position_m=(100.0, 50.0), speed_m_s=10.0, alt_m=80.0))
        await ex.apply(GoTo(position_m=(100.0, 50.0), speed_m_s=10.0))  # settle on the spot
        await asyncio.sleep(0.05)
        if autopilot == ARDUPILOT:
            alts = [t.alt for t in ap.position_targets]
        else:
            assert v.home_amsl_m is not None
            alts = [round(m.z - v.home_amsl_m, 3) for m in ap.commands_seen if m.command == 192]
        assert alts == [80.0, 50.0]
    finally:
        await ap.stop()
        await link.close()


async def test_hold_targets_where_the_drone_is():
    ap, link, v, ex = await executor_rig(PX4)
    try:
        await v.request_streams(timeout_s=1.0)
        await ex.apply(Hold())
        rep = [m for m in ap.commands_seen if m.command == 192][-1]
        assert (rep.x, rep.y) == (round(ap.lat_deg * 1e7), round(ap.lon_deg * 1e7))
    finally:
        await ap.stop()
        await link.close()


@pytest.mark.parametrize("autopilot", [ARDUPILOT, PX4])
async def test_a_replaced_mission_is_flown_from_the_start_waypoint_at_once(autopilot):
    """A takeover's new mission: ArduCopter in AUTO would fly the new list's item at its old
    index (measured: 10 s towards the failed drone's strip), so the start is set with it."""
    from gcs.agent import Agent
    from mission.mission_items import nav_index_of_waypoint

    ap, link, v, ex = await executor_rig(autopilot)
    try:
        ap.current_seq = 5  # flying the old mission's last lane
        ap.received.clear()
        agent = Agent(drone=0, vehicle=v, strategy=None, frame=LocalFrame(-33.91, 151.23),
                      items=[], path_m=PATH, alt_m=50.0, cruise_speed_m_s=10.0,
                      sample_period_s=0.5, bus=FleetBus(dedupe_m=250.0), neighbour_range_m=0.0)
        new_path = [(-33.9, 151.2), *PATH]
        items = sweep_mission(new_path, alt_m=50.0, speed_m_s=10.0)
        await agent.replace_mission(items, [(0.0, 0.0)] * len(new_path), None, start_index=1)
        offset = 1 if autopilot == ARDUPILOT else 0  # ArduPilot's home at item 0
        assert ap.current_seq == nav_index_of_waypoint(items, 1) + offset
        # and before the confirming download (seconds over a lossy link)
        kinds = [m.get_type() for m in ap.received]
        assert kinds.index("MISSION_SET_CURRENT") < kinds.index("MISSION_REQUEST_LIST")
    finally:
        await ap.stop()
        await link.close()


def test_neighbours_are_where_their_last_track_says_they_are_by_now():
    """A track half a wall second old, of a vehicle running 10x: 5 s of its flight later."""
    import time

    bus = FleetBus(dedupe_m=250.0)
    bus.tracks[1] = DroneTrack(position_m=(100.0, 0.0), velocity_m_s=(-10.0, 0.0), t_s=1.0,
                               clock_rate=10.0, received_s=time.monotonic() - 0.5)
    (near,) = bus.neighbours(0, (0.0, 0.0), 500.0)
    assert near.position_m[0] == pytest.approx(50.0, abs=1.0)
    assert near.velocity_m_s == (-10.0, 0.0)
