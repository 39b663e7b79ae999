"""Links over real sockets on free ports: UDP both ways, TCP, 20 % loss, unreachable peers."""

from __future__ import annotations

import asyncio
import random
import socket

import pytest

from gcs.link import (
    ConnectionSpec,
    TcpTransport,
    UdpTransport,
    open_link,
    parse_connection,
)
from gcs.mission_client import same_mission
from gcs.tlog import TlogWriter, read_tlog
from gcs.vehicle import connect_vehicle
from mission.config import MavlinkConfig
from mission.errors import LinkError
from mission.mission_items import sweep_mission
from tests.unit.gcs.mavlink_fakes import FakeAutopilot

pytestmark = pytest.mark.integration
FAST = MavlinkConfig(mission_timeout_s=0.2, mission_item_timeout_s=0.05, command_timeout_s=0.2,
                     link_lost_after_s=2.0, arm_retry_s=0.05)
ITEMS = sweep_mission([(-33.91 + i * 1e-3, 151.23 - i * 1e-3) for i in range(30)], alt_m=60.0,
                      speed_m_s=10.0, launch_deg=(-33.9, 151.2))


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def test_udpin_link_answers_the_vehicle_that_talks_to_it(tmp_path):
    port = free_port()
    tlog = TlogWriter(tmp_path / "flight.tlog")
    link = await open_link(f"udpin:127.0.0.1:{port}", tlog=tlog, heartbeat_period_s=0.1)
    vehicle_side = await UdpTransport.open(ConnectionSpec(kind="udpout", host="127.0.0.1",
                                                          port=port, text="ap"))
    ap = FakeAutopilot(vehicle_side, sysid=3, heartbeat_period_s=0.05).start()
    v = await connect_vehicle("udpin", link=link, config=FAST)
    await v.request_streams()
    assert await v.upload_mission(ITEMS) is not None
    assert same_mission(ITEMS, await v.download_mission())
    await ap.stop()
    await link.close()
    tlog.close()
    assert len(list(read_tlog(tmp_path / "flight.tlog"))) == link.sent + link.received


async def test_udpout_link_and_20_percent_loss_both_ways():
    rng = random.Random(5)
    port = free_port()
    vehicle_side = await UdpTransport.open(ConnectionSpec(kind="udpin", host="127.0.0.1",
                                                          port=port, text="ap"))
    ap = FakeAutopilot(vehicle_side, sysid=4, heartbeat_period_s=0.05,
                       drop_in=lambda m: rng.random() < 0.2,
                       drop_out=lambda m: rng.random() < 0.2).start()
    v = await connect_vehicle(f"udpout:127.0.0.1:{port}", config=FAST, timeout_s=3.0)
    await v.upload_mission(ITEMS)
    assert same_mission(ITEMS, await v.download_mission())
    await v.arm()
    await ap.stop()
    await v.link.close()


async def test_tcp_link():
    server_done = asyncio.Event()
    aps = []

    async def serve(reader, writer):
        ap = FakeAutopilot(TcpTransport("ap", reader, writer), sysid=6,
                           heartbeat_period_s=0.05).start()
        aps.append(ap)
        await server_done.wait()

    server = await asyncio.start_server(serve, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    v = await connect_vehicle(f"tcp:127.0.0.1:{port}", config=FAST)
    assert v.sysid == 6
    await v.upload_mission(ITEMS)
    assert same_mission(ITEMS, await v.download_mission())
    server_done.set()
    for ap in aps:
        await ap.stop()
    await v.link.close()
    server.close()


async def test_unreachable_connections_are_clear_link_errors():
    with pytest.raises(LinkError, match="cannot connect"):
        await connect_vehicle(f"tcp:127.0.0.1:{free_port(socket.SOCK_STREAM)}", config=FAST)
    with pytest.raises(LinkError, match="no autopilot heartbeat within 0.3 s"):
        await connect_vehicle(f"udpout:127.0.0.1:{free_port()}", config=FAST, timeout_s=0.3)
    with pytest.raises(LinkError, match="cannot open serial port"):
        await connect_vehicle("/dev/ttyNOPE0,57600", config=FAST)
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    try:
        port = busy.getsockname()[1]
        with pytest.raises(LinkError, match="cannot open UDP socket"):
            await open_link(f"udpin:127.0.0.1:{port}")
    finally:
        busy.close()
    assert parse_connection("udpin:0.0.0.0:14550").kind == "udpin"
