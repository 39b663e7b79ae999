"""The bus over MAVLink: a remote agent's reports reach the registry, the registry comes back."""

from __future__ import annotations

import asyncio
import dataclasses

import pytest

from gcs.agent import DroneTrack, FleetBus
from gcs.link import MavLink, memory_pair
from gcs.remote_agent import MAV_COMP_ID_ONBOARD_COMPUTER, BusBridge, RemoteBus
from mission.deployment import Spot
from mission.strategies.observation import SearchInFlight


async def _pair(drop_first: int = 0):
    ground_t, air_t = memory_pair("bus")
    dropped = {"n": 0}
    if drop_first:
        def drop(_data: bytes) -> bool:
            dropped["n"] += 1
            return dropped["n"] <= drop_first
        air_t.drop = drop
    ground = MavLink(ground_t, heartbeat_period_s=None).start()
    air = MavLink(air_t, source_system=2, source_component=MAV_COMP_ID_ONBOARD_COMPUTER,
                  heartbeat_period_s=None).start()
    fleet = FleetBus(dedupe_m=100.0)
    bridge = BusBridge(ground, fleet, {2: 1}).start()
    remote = RemoteBus(air, drone=1, dedupe_m=100.0).start()
    return ground, air, fleet, bridge, remote


async def _until(pred, timeout_s: float = 3.0) -> bool:
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while loop.time() < end:
        if pred():
            return True
        await asyncio.sleep(0.02)
    return pred()


async def _close(ground, air, bridge, remote):
    await remote.close()
    await bridge.close()
    await air.close()
    await ground.close()


async def test_a_remote_report_is_detected_once_and_shared_back():
    ground, air, fleet, bridge, remote = await _pair()
    try:
        spot = Spot(position_m=(120.5, -40.25), users=17, drone=1, t_s=33.5)
        remote.report(1, [spot], [], encounter=((100.0, -40.0), 0.0))
        assert await _until(lambda: len(fleet.detected) == 1)
        got = fleet.detected[0]
        assert got.drone == 1 and got.users == 17 and abs(got.t_s - 33.5) < 1e-6
        assert abs(got.position_m[0] - 120.5) < 1e-3 and abs(got.position_m[1] + 40.25) < 1e-3
        assert await _until(lambda: len(remote.detected) == 1)
        assert remote.detected[0].drone == 1 and remote.detected[0].users == 17
        # repeats of one report (the loss healing) are not reports of their own
        await asyncio.sleep(1.2)
        assert len(fleet.reports) == 1
        # a cluster another drone detected reaches this agent too
        fleet.report(0, [Spot(position_m=(900.0, 900.0), users=30, drone=0, t_s=50.0)], [])
        assert await _until(lambda: len(remote.detected) == 2)
        assert {s.drone for s in remote.detected} == {0, 1}
    finally:
        await _close(ground, air, bridge, remote)


async def test_a_lost_report_heals_by_repetition():
    ground, air, fleet, bridge, remote = await _pair(drop_first=2)  # ENC and SPOT lost
    try:
        remote.report(1, [Spot(position_m=(5.0, 6.0), users=9, drone=1, t_s=2.0)], [])
        assert await _until(lambda: len(fleet.detected) == 1)
    finally:
        await _close(ground, air, bridge, remote)


async def test_tracks_go_both_ways_for_collision_avoidance():
    ground, air, fleet, bridge, remote = await _pair()
    try:
        remote.tracks[1] = DroneTrack(position_m=(10.0, 20.0), velocity_m_s=(3.0, -1.0), t_s=4.0)
        assert await _until(lambda: 1 in fleet.tracks
                            and fleet.tracks[1].velocity_m_s == (3.0, -1.0))
        assert fleet.tracks[1].position_m == (10.0, 20.0)
        fleet.tracks[0] = DroneTrack(position_m=(30.0, 20.0), velocity_m_s=(-2.0, 0.0), t_s=4.1)
        assert await _until(lambda: 0 in remote.tracks
                            and remote.tracks[0].velocity_m_s == (-2.0, 0.0))
        near = remote.neighbours(1, (10.0, 20.0), 50.0)
        assert len(near) == 1 and near[0].position_m == pytest.approx((30.0, 20.0), abs=0.5)
        assert remote.neighbours(1, (10.0, 20.0), 5.0) == ()
    finally:
        await _close(ground, air, bridge, remote)


async def test_a_search_in_flight_reaches_the_other_agents_and_its_end_too():
    ground, air, fleet, bridge, remote = await _pair()
    try:
        search = SearchInFlight(drone=0, encounter_m=(100.0, 200.0), heading_rad=1.25)
        track = DroneTrack(position_m=(110.0, 230.0), velocity_m_s=(1.0, 9.0), t_s=7.0)
        fleet.tracks[0] = track
        fleet.tracks[0] = dataclasses.replace(track, searching=search)  # set after the step
        assert await _until(lambda: remote.searching(1) != ())
        got = remote.searching(1)[0]
        assert got.drone == 0 and got.encounter_m == pytest.approx((100.0, 200.0))
        assert got.heading_rad == pytest.approx(1.25)
        fleet.tracks[0] = DroneTrack(position_m=(130.0, 240.0), velocity_m_s=(1.0, 9.0), t_s=7.5)
        assert await _until(lambda: remote.searching(1) == ())
        # the remote agent's own search reaches the control center's bus
        mine = SearchInFlight(drone=1, encounter_m=(-50.0, 5.0), heading_rad=-0.5)
        remote.tracks[1] = DroneTrack(position_m=(-40.0, 9.0), velocity_m_s=(0.0, 0.0),
                                      t_s=8.0, searching=mine)
        assert await _until(lambda: fleet.searching(0) != ())
        assert fleet.searching(0)[0].encounter_m == pytest.approx((-50.0, 5.0))
    finally:
        await _close(ground, air, bridge, remote)


class _FakeStrategy:
    phase = "arc"
    breakpoint = ((40.0, -10.0), 3)


class _FakeAgent:
    strategy = _FakeStrategy()
    phase = "arc"
    position_m = (55.0, -12.0)
    last_t_s = 81.25
    path_index = 4
    steps, samples, missing = 300, 290, 10


async def test_the_control_center_mirrors_a_remote_agent_and_deploys_it():
    from gcs.remote_agent import RemoteAgentProxy

    ground, air, fleet, bridge, remote = await _pair()
    try:
        proxy = RemoteAgentProxy(drone=1, items=[], path_m=[(0.0, 0.0), (100.0, 0.0)])
        steps = []
        proxy.on_step = lambda a, _d: steps.append(a.steps)
        bridge.add_proxy(proxy)
        remote.send_state(_FakeAgent())
        assert await _until(lambda: proxy.steps == 300)
        assert proxy.phase == "arc" and proxy.path_index == 4
        assert proxy.position_m == (55.0, -12.0) and proxy.last_t_s == 81.25
        assert proxy.strategy.breakpoint == ((40.0, -10.0), 3)
        assert (proxy.samples, proxy.missing) == (290, 10) and steps == [300]
        targets = []
        remote.on_deploy = lambda target, alt, spots: targets.append((target, alt, spots))
        proxy.strategy.deploy((700.0, 120.0), 145.0)  # flown there in a layer 45 m up
        assert await _until(lambda: targets == [((700.0, 120.0), 145.0, None)])
        await asyncio.sleep(0.7)  # re-sent periodically, acted on once
        assert targets == [((700.0, 120.0), 145.0, None)]
        holds = []
        remote.on_hold = holds.append
        proxy.strategy.hold((650.0, 100.0), 160.0)  # the separation monitor's hold
        assert await _until(lambda: holds == [((650.0, 100.0), 160.0)])
        proxy.strategy.release()
        assert await _until(lambda: holds[-1:] == [None])
        await asyncio.sleep(0.7)
        assert holds == [((650.0, 100.0), 160.0), None]
    finally:
        await _close(ground, air, bridge, remote)


class _DeployingStrategy:
    breakpoint = None
    deployed_spot_m = (760.0, 120.0)
    deployed_users = 412


class _DeployingAgent(_FakeAgent):
    strategy = _DeployingStrategy()
    phase = "deploying"
    position_m = (760.0, 120.0)


async def test_a_remote_agent_gets_every_spot_to_refine_its_own_and_reports_its_best_point():
    """The agent builds its refinement cell from every drone's spot (as the control center
    does for an in-process agent), and the best point it has climbed to comes back: the
    control center deploys there, scores it and saves it for a resume."""
    from gcs.remote_agent import RemoteAgentProxy

    ground, air, fleet, bridge, remote = await _pair(drop_first=0)
    try:
        proxy = RemoteAgentProxy(drone=1, items=[], path_m=[(0.0, 0.0), (100.0, 0.0)])
        bridge.add_proxy(proxy)
        targets = []
        remote.on_deploy = lambda target, alt, spots: targets.append((target, alt, spots))
        bridge.set_deployment([(-500.0, 0.0), (700.0, 120.0), None], refine=True)
        proxy.strategy.deploy((700.0, 120.0), None)
        assert await _until(lambda: bool(targets))
        assert targets == [((700.0, 120.0), None, ((-500.0, 0.0), (700.0, 120.0), None))]
        steps = []
        proxy.on_step = lambda a, _d: steps.append(a.strategy.deployed_spot_m)
        remote.send_state(_DeployingAgent())
        assert await _until(lambda: bool(steps))
        assert steps == [(760.0, 120.0)]  # known by the step's end, when the state is saved
        assert proxy.strategy.deployed_users == 412 and proxy.phase == "deploying"
        bridge.set_deployment([(-500.0, 0.0), (700.0, 120.0), None], refine=False)
        assert await _until(lambda: len(targets) == 2)
        assert targets[1] == ((700.0, 120.0), None, None)  # hover at the spot, no climb
    finally:
        await _close(ground, air, bridge, remote)
