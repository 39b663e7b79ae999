"""The gcs Vehicle against the sitl_mock autopilot fleet over real UDP sockets, both flavours.

Per-drone links (the API ports, 14540 + i habit) and one shared link carrying every system id
(the ground-station port): connect, upload, download identical, arm, take off, AUTO,
MISSION_CURRENT advancing, GUIDED goto, set_current.
"""

from __future__ import annotations

import asyncio
import contextlib
import math

import pytest

mock = pytest.importorskip("sitl_mock.mock.fleet")

from gcs.autopilot import Flavour  # noqa: E402
from gcs.link import open_link  # noqa: E402
from gcs.mission_client import same_mission  # noqa: E402
from gcs.vehicle import Vehicle, connect_vehicle, vehicles_on_link  # noqa: E402
from mission.config import MavlinkConfig  # noqa: E402
from mission.errors import LinkError  # noqa: E402
from mission.frame import LocalFrame  # noqa: E402
from mission.mission_items import sweep_mission  # noqa: E402
from sitl_mock.mock.clock import ScaledClock  # noqa: E402
from sitl_mock.mock.flavours import FLAVOURS  # noqa: E402

pytestmark = pytest.mark.integration
LAUNCH = (-33.91, 151.23)
SPEEDUP = 10.0
ALT_M = 30.0
CFG = MavlinkConfig(link_lost_after_s=10.0)  # spec timing, run on the mock's vehicle clock
# 20 % loss each way: a command's round trip gets through 64 % of the time, so 6 sends all fail
# 0.2 % of the time; a link this bad is configured with more retries (0.36 ** 11 ~ 1e-5).
LOSSY_CFG = MavlinkConfig(link_lost_after_s=10.0, command_retries=10)


def path_near(home, n=6, step_m=60.0):
    frame = LocalFrame(*home)
    return [frame.point_to_geodetic(step_m * (k % 2), step_m * (k + 1)) for k in range(n)]


@contextlib.asynccontextmanager
async def fleet(flavour: str, drones: int):
    base = mock.free_udp_ports(drones + 1)
    ports = mock.FleetPorts(api_port_base=base, gcs_port=base + drones)
    configs = mock.fleet_configs(drones=drones, flavour=FLAVOURS[flavour], launch_deg=LAUNCH)
    f = mock.MockFleet(configs, ports=ports, clock=ScaledClock(SPEEDUP))
    await f.start()
    task = asyncio.create_task(f.run())
    try:
        yield f, ports
    finally:
        f.stop()
        await task
        f.close()


async def fixed_home(v: Vehicle) -> tuple[float, float]:
    """Where the vehicle is once it has a position fix (ArduPilot reports 0, 0 before)."""
    await v.wait_until(lambda t: t.position is not None and bool(
        t.position.lat_deg or t.position.lon_deg), timeout_s=60.0, what="a position fix")
    return (v.telemetry.position.lat_deg, v.telemetry.position.lon_deg)


async def fly_one(v: Vehicle) -> None:
    await v.request_streams()
    home = await fixed_home(v)
    items = sweep_mission(path_near(home), alt_m=ALT_M, speed_m_s=10.0, launch_deg=home)
    await v.upload_mission(items)
    assert same_mission(items, await v.download_mission())

    await v.takeoff(ALT_M)
    await v.wait_until(lambda t: t.armed, timeout_s=30.0, what="armed")
    await v.wait_until(lambda t: t.position.alt_rel_m > ALT_M - 3, timeout_s=60.0,
                       what="take-off altitude")
    await v.start_mission()
    await v.wait_until(lambda t: t.mode == "AUTO", timeout_s=30.0, what="AUTO")
    seen = set()

    def advanced(t):
        if t.mission_current is not None:
            seen.add(t.mission_current)
        return bool(seen) and max(seen) >= 4

    await v.wait_until(advanced, timeout_s=200.0, what="MISSION_CURRENT 4")
    assert len(seen) >= 2  # it went through several items, reported without the home item

    await v.set_current(2)
    await v.wait_until(lambda t: t.mission_current == 2, timeout_s=30.0, what="current 2")

    target = LocalFrame(*home).point_to_geodetic(-80.0, 40.0)
    await v.goto(*target, ALT_M + 5)
    guided = "GUIDED" if v.flavour is Flavour.ARDUPILOT else "LOITER"
    await v.wait_until(lambda t: t.mode == guided, timeout_s=30.0, what=guided)

    def near(t):
        p = t.position
        dx, dy = LocalFrame(*target).point_to_local(p.lat_deg, p.lon_deg)
        return math.hypot(float(dx), float(dy)) < 5.0

    await v.wait_until(near, timeout_s=200.0, what="goto target reached")


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
async def test_vehicle_flies_the_mock_over_per_drone_links(flavour):
    async with fleet(flavour, 2) as (f, ports):
        vehicles = await asyncio.gather(*(
            connect_vehicle(f"udpin:127.0.0.1:{ports.api_port_base + i}", config=CFG,
                            timeout_s=5.0, clock=f.clock.now_s, clock_rate=SPEEDUP)
            for i in range(2)))
        assert sorted(v.sysid for v in vehicles) == [1, 2]
        assert {v.flavour for v in vehicles} == {Flavour(flavour)}
        try:
            await asyncio.gather(*(fly_one(v) for v in vehicles))
        finally:
            for v in vehicles:
                await v.link.close()


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
async def test_one_shared_link_carries_every_system_id(flavour):
    async with fleet(flavour, 3) as (f, ports):
        link = await open_link(f"udpin:127.0.0.1:{ports.gcs_port}")
        try:
            vehicles = await vehicles_on_link(link, 3, config=CFG, timeout_s=5.0,
                                              clock=f.clock.now_s, clock_rate=SPEEDUP)
            assert [v.sysid for v in vehicles] == [1, 2, 3]

            async def upload(v):
                await v.request_streams()
                home = await fixed_home(v)
                items = sweep_mission(path_near(home, n=10 + v.sysid), alt_m=ALT_M,
                                      speed_m_s=10.0, launch_deg=home)
                await v.upload_mission(items)
                return items, await v.download_mission()

            for items, got in await asyncio.gather(*(upload(v) for v in vehicles)):
                assert same_mission(items, got)
        finally:
            await link.close()


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
async def test_20_percent_loss_duplicates_and_reordering_on_the_link(flavour):
    faults = mock.FleetFaults(link=mock.LinkFaults(loss=0.2, duplicate=0.05, reorder=0.05))
    base = mock.free_udp_ports(2)
    f = mock.MockFleet(mock.fleet_configs(drones=1, flavour=FLAVOURS[flavour], launch_deg=LAUNCH),
                       ports=mock.FleetPorts(api_port_base=base, gcs_port=base + 1),
                       faults=faults, clock=ScaledClock(SPEEDUP))
    await f.start()
    task = asyncio.create_task(f.run())
    v = await connect_vehicle(f"udpin:127.0.0.1:{base}", config=LOSSY_CFG, timeout_s=5.0,
                              clock=f.clock.now_s, clock_rate=SPEEDUP)
    try:
        await v.request_streams()
        home = await fixed_home(v)
        items = sweep_mission(path_near(home, n=40, step_m=20.0), alt_m=ALT_M, speed_m_s=10.0,
                              launch_deg=home)
        await v.upload_mission(items)
        assert same_mission(items, await v.download_mission())
        await v.takeoff(ALT_M)
        await v.wait_until(lambda t: t.position.alt_rel_m > ALT_M - 3, timeout_s=100.0,
                           what="take-off altitude")
        await v.start_mission()
        await v.wait_until(lambda t: (t.mission_current or 0) >= 3, timeout_s=200.0,
                           what="mission progress")
        await v.goto(*LocalFrame(*home).point_to_geodetic(30.0, 0.0), ALT_M, method="reposition")
        assert f.vehicles[0].behaviour in ("GUIDED", "HOLD")
    finally:
        await v.link.close()
        f.stop()
        await task
        f.close()


async def test_a_dead_drone_is_a_link_error_for_it_alone():
    base = mock.free_udp_ports(3)
    f = mock.MockFleet(mock.fleet_configs(drones=2, flavour=FLAVOURS["ardupilot"],
                                          launch_deg=LAUNCH),
                       ports=mock.FleetPorts(api_port_base=base, gcs_port=base + 2),
                       faults=mock.FleetFaults(kill_s={2: 20.0}), clock=ScaledClock(SPEEDUP))
    await f.start()
    task = asyncio.create_task(f.run())
    alive, dead = await asyncio.gather(*(
        connect_vehicle(f"udpin:127.0.0.1:{base + i}", sysid=i + 1, config=CFG, timeout_s=5.0,
                        clock=f.clock.now_s, clock_rate=SPEEDUP) for i in range(2)))
    try:
        await asyncio.gather(alive.request_streams(), dead.request_streams())
        while f.clock.now_s() < 20.0 + CFG.link_lost_after_s + 1.0:
            await asyncio.sleep(0.05)
        assert dead.is_lost and not alive.is_lost
        home = await fixed_home(alive)
        items = sweep_mission(path_near(home), alt_m=ALT_M, speed_m_s=10.0, launch_deg=home)
        results = await asyncio.gather(alive.upload_mission(items), dead.upload_mission(items),
                                       return_exceptions=True)
        assert not isinstance(results[0], Exception)
        assert isinstance(results[1], LinkError) and "vehicle 2" in str(results[1])
    finally:
        for v in (alive, dead):
            await v.link.close()
        f.stop()
        await task
        f.close()
