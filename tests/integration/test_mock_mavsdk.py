"""MAVSDK (native binding, ``mavsdk`` >= 4, no server process) flies the mock fleet.

Connect to drone 2 of a two-drone PX4 fleet on its own API port, see health and position, upload
a mission with mission_raw (waypoints and a DO_CHANGE_SPEED in frame 2), download it identical,
arm, take off, start the mission and watch MAVSDK's mission progress advance.
"""

from __future__ import annotations

import asyncio
import math
import time

import pytest

from sitl_mock.mock.clock import ScaledClock
from sitl_mock.mock.flavours import PX4
from sitl_mock.mock.fleet import FleetPorts, FleetThread, fleet_configs, free_udp_ports

ma = pytest.importorskip("mavsdk.asyncio")
pytestmark = pytest.mark.integration

LAUNCH = (47.3977, 8.5456)
TIMEOUT_S = 30.0


async def first(agen, pred, timeout_s=TIMEOUT_S):
    async def run():
        async for x in agen:
            if pred(x):
                return x
        return None

    try:
        return await asyncio.wait_for(run(), timeout_s)
    finally:
        await agen.aclose()


def offset(lat, lon, north_m, east_m):
    r = 6378137.0
    return (lat + math.degrees(north_m / r),
            lon + math.degrees(east_m / (r * math.cos(math.radians(lat)))))


async def test_mavsdk_flies_the_mock_mission_raw_round_trip_and_progress():
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins import mission_raw as pmr

    base = free_udp_ports(3)
    ports = FleetPorts(api_port_base=base, gcs_port=base + 2)
    configs = fleet_configs(drones=2, flavour=PX4, launch_deg=LAUNCH)
    with FleetThread(configs, ports=ports, clock=ScaledClock(10.0)):
        cfg = ma.Configuration.create_with_component_type(ma.ComponentType.GROUND_STATION)
        sdk = ma.Mavsdk(cfg)
        try:
            await sdk.add_any_connection(f"udpin://127.0.0.1:{base + 1}")  # drone 2's API port
            system = None
            end = time.monotonic() + TIMEOUT_S
            while system is None and time.monotonic() < end:
                for s in await sdk.get_systems():
                    if await s.has_autopilot() and await s.is_connected():
                        system = s
                await asyncio.sleep(0.1)
            assert system is not None, "MAVSDK found no autopilot"
            assert await system.get_system_id() == 2
            tel, act = TelemetryAsync(system), ActionAsync(system)
            raw = MissionRawAsync(system)

            health = await first(tel.subscribe_health(),
                                 lambda h: h.is_global_position_ok and h.is_home_position_ok)
            assert health.is_armable and health.is_gyrometer_calibration_ok
            home = await first(tel.subscribe_home(), lambda p: p.latitude_deg != 0)
            assert home.latitude_deg == pytest.approx(configs[1].home_deg[0], abs=1e-6)
            pos = await first(tel.subscribe_position(), lambda p: p.latitude_deg != 0)
            assert pos.relative_altitude_m == pytest.approx(0.0, abs=0.1)

            pts = [offset(home.latitude_deg, home.longitude_deg, 15.0 + 20.0 * (i // 2),
                          25.0 * (i % 2)) for i in range(6)]
            items = [pmr.MissionItem(seq=0, frame=2, command=178, current=1, autocontinue=1,
                                     param1=1.0, param2=8.0, param3=-1.0, param4=0.0, x=0, y=0,
                                     z=0.0, mission_type=0)]
            for i, (la, lo) in enumerate(pts, start=1):
                items.append(pmr.MissionItem(seq=i, frame=6, command=16, current=0,
                                             autocontinue=1, param1=0.0, param2=2.0,
                                             param3=0.0, param4=float("nan"),
                                             x=round(la * 1e7), y=round(lo * 1e7),
                                             z=15.0 + i, mission_type=0))
            await raw.upload_mission(items)
            back = await raw.download_mission()
            assert [(d.seq, d.frame, d.command, d.x, d.y, round(d.z, 3), d.param2)
                    for d in back] == [(u.seq, u.frame, u.command, u.x, u.y, round(u.z, 3),
                                        u.param2) for u in items]

            await act.arm()
            assert await first(tel.subscribe_armed(), bool)
            await act.takeoff()
            up = await first(tel.subscribe_position(), lambda p: p.relative_altitude_m > 1.0)
            assert up is not None and await first(tel.subscribe_in_air(), bool)

            seen = []

            async def watch():
                async for p in raw.subscribe_mission_progress():
                    seen.append(p.current)
                    if p.current - seen[0] >= 3:
                        return p

            watcher = asyncio.ensure_future(watch())
            await asyncio.sleep(0.2)
            await raw.start_mission()
            progress = await asyncio.wait_for(watcher, TIMEOUT_S)
            assert progress.total == len(items) and progress.current >= 3
            assert seen == sorted(seen)  # never went backwards
            now = await first(tel.subscribe_position(), lambda p: True)
            north_m = (now.latitude_deg - up.latitude_deg) * 111_320.0
            assert north_m > 10.0  # it flew the first legs of the survey, northwards
        finally:
            sdk.destroy()
