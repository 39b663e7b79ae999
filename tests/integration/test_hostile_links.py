"""The control center's links against hostile peers over real UDP sockets (issue 9, rows 1-4):
broken frames between datagrams, forged messages from another source, spoofed source ports."""

from __future__ import annotations

import asyncio
import socket

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs import link as gcs_link
from gcs.link import open_link
from gcs.vehicle import Vehicle

pytestmark = pytest.mark.integration


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Peer:
    """A plain UDP socket speaking MAVLink as one system/component."""

    def __init__(self, port: int, *, sysid: int, compid: int = 1) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.dest = ("127.0.0.1", port)
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)

    def frame(self, msg, *, compid: int | None = None) -> bytes:
        if compid is not None:
            self.mav.srcComponent = compid
        buf = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def send(self, msg, *, compid: int | None = None) -> None:
        self.sock.sendto(self.frame(msg, compid=compid), self.dest)

    def raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.dest)

    def close(self) -> None:
        self.sock.close()


def heartbeat():
    return mavlink.MAVLink_heartbeat_message(2, 12, 1, 0, 4, 3)  # quadrotor, PX4


def users(value: int, t_ms: int = 1000):
    return mavlink.MAVLink_named_value_int_message(t_ms, b"USERS", value)


def position(lat_deg: float, t_ms: int = 1000):
    return mavlink.MAVLink_global_position_int_message(t_ms, round(lat_deg * 1e7), 1512000000,
                                                       80000, 60000, 0, 0, 0, 9000)


async def until(predicate, timeout_s: float = 5.0) -> None:
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while not predicate() and loop.time() < end:
        await asyncio.sleep(0.01)


async def test_a_broken_frame_never_swallows_the_next_datagram():
    """Row 1: a 1-byte ``\\xfd`` after every real datagram and a 3-byte frame header every 10th
    (from the drone's own address, as a spoofing attacker would): all 1000 real ones get
    through (before: 91 of 1000)."""
    port = free_port()
    link = await open_link(f"udpin:127.0.0.1:{port}", heartbeat_period_s=None)
    got = []
    link.add_listener(got.append, sysid=1)
    drone = Peer(port, sysid=1)
    try:
        for i in range(1000):
            drone.send(users(i, t_ms=i))
            drone.raw(b"\xfd\x09\x00" if i % 10 == 9 else b"\xfd")
            if i % 20 == 19:  # let the receiver catch up: a full socket buffer drops datagrams
                await until(lambda n=i + 1: len(got) >= n, timeout_s=0.5)
        await until(lambda: len(got) == 1000)
    finally:
        drone.close()
        await link.close()
    assert [m.value for m in got] == list(range(1000))
    assert link.rejected["bad_frame"] == 1000


async def test_forged_messages_from_another_source_are_rejected_and_counted():
    """Rows 2-3: USERS, SYS_STATUS, HEARTBEAT and GLOBAL_POSITION_INT with drone 2's system id
    from another UDP port change nothing and are counted; the drone's own ones still count."""
    port = free_port()
    link = await open_link(f"udpin:127.0.0.1:{port}", heartbeat_period_s=None)
    v = Vehicle(link, 2)
    drone, payload_forger = Peer(port, sysid=2), Peer(port, sysid=2, compid=25)
    try:
        drone.send(heartbeat())
        drone.send(position(-33.9))
        await until(lambda: v.telemetry.position is not None)
        payload_forger.send(users(3997))
        payload_forger.send(mavlink.MAVLink_sys_status_message(0, 0, 0, 0, 11000, 0, 5, 0, 0, 0,
                                                               0, 0, 0), compid=1)
        payload_forger.send(position(-34.5), compid=1)
        payload_forger.send(mavlink.MAVLink_heartbeat_message(2, 12, 129, 0, 4, 3), compid=1)
        await until(lambda: sum(link.rejected.values()) == 4)
        assert dict(link.rejected) == {"other_source": 4}
        t = v.telemetry
        assert t.users is None and t.battery is None and not t.armed
        assert t.position.lat_deg == pytest.approx(-33.9)
        drone.send(users(12), compid=25)  # the payload behind the autopilot: same source
        await until(lambda: v.telemetry.users is not None)
        assert v.telemetry.users.users == 12
    finally:
        drone.close()
        payload_forger.close()
        await link.close()


async def test_users_only_from_the_payload_component_or_the_autopilot():
    """USERS from component 25 (the emulator, routed by the autopilot) or from the autopilot
    itself (one that re-sends its payload's count) is a sample; from any other component of
    the drone it is rejected and counted on the vehicle."""
    port = free_port()
    link = await open_link(f"udpin:127.0.0.1:{port}", heartbeat_period_s=None)
    v = Vehicle(link, 2)
    drone = Peer(port, sysid=2)
    try:
        drone.send(heartbeat())
        drone.send(users(7), compid=99)
        drone.send(users(8), compid=25)
        await until(lambda: v.telemetry.users is not None)
        assert v.telemetry.users.users == 8 and v.users_rejected == 1
        drone.send(users(9, t_ms=2000), compid=1)
        await until(lambda: v.telemetry.users.users == 9)
        assert v.users_rejected == 1
    finally:
        drone.close()
        await link.close()


async def test_a_shared_link_takes_every_system_from_its_one_router():
    """One mavlink-router / MAVProxy output carries every drone: one address, many system ids."""
    port = free_port()
    link = await open_link(f"udpin:127.0.0.1:{port}", heartbeat_period_s=None)
    router = Peer(port, sysid=1)
    try:
        for sysid in (1, 2, 3):
            router.mav.srcSystem = sysid
            router.send(heartbeat())
        await until(lambda: len(link.systems_seen) == 3)
        assert sorted(link.systems_seen) == [1, 2, 3] and not link.rejected
    finally:
        router.close()
        await link.close()


async def test_spoofed_source_ports_keep_a_bounded_peer_list():
    """Row 4: 20,000 source ports on a udpin link (garbage and valid frames, as a spoofer on the
    network would send them) leave at most MAX_UDP_PEERS peers; one send emits at most that many
    datagrams and still reaches the real autopilot (before: 20,000 datagrams, 297 ms)."""
    port = free_port()
    link = await open_link(f"udpin:127.0.0.1:{port}", heartbeat_period_s=None)
    drone = Peer(port, sysid=1)
    forger = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = bytes(heartbeat().pack(forger))
    drone_addr = drone.sock.getsockname()
    try:
        drone.send(heartbeat())
        await until(lambda: 1 in link.systems_seen)
        receive = link.transport._protocol.datagram_received  # what the kernel hands up
        for k in range(20_000):
            receive(frame if k % 2 else b"\xfd\x01\x02", ("127.0.0.1", 1024 + k))
            if k % 500 == 0:
                await asyncio.sleep(0)
        drone.send(heartbeat())
        await until(lambda: link.transport._protocol.inbox.empty(), timeout_s=20)
        await asyncio.sleep(0.05)
        sent = []
        real_sendto = link.transport._transport.sendto
        link.transport._transport.sendto = lambda data, addr=None: sent.append(addr)
        link.send(link.heartbeat_message())
        link.transport._transport.sendto = real_sendto
    finally:
        drone.close()
        await link.close()
    cap = getattr(gcs_link, "MAX_UDP_PEERS", 8)
    assert len(link.transport.peers) <= cap
    assert len(sent) <= cap
    assert drone_addr in sent
    assert link.rejected["other_source"] == 10_000


def test_the_emulator_hears_only_its_drone_and_never_joins_datagrams():
    """The user-field emulator's link (sitl_mock.emulator): a broken frame between the drone's
    datagrams loses nothing, and a HEARTBEAT or position from any other address is ignored (it
    would make the emulator count for the wrong system or the wrong place)."""
    from mission.frame import LocalFrame
    from sitl_mock.emulator import DroneCounter, _UdpLink
    from sitl_mock.mock.transport import memory_pair

    class Field:
        frame = LocalFrame(-33.9, 151.2)

        @staticmethod
        def count_within(xy, radius_m):
            return 5

    ours, drone_end = memory_pair("emulator", "drone")
    counter = DroneCounter(Field(), radius_m=100.0, period_s=0.5)
    link = _UdpLink(counter, ours, drone_end.local_addr)
    mav = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    forger = mavlink.MAVLink(None, srcSystem=9, srcComponent=1)
    link._on_datagram(bytes(heartbeat().pack(forger)), ("127.0.0.1", 666))
    drone_end.send(bytes(heartbeat().pack(mav)), ours.local_addr)
    for i in range(100):
        drone_end.send(bytes(position(-33.9, t_ms=1000 + 100 * i).pack(mav)), ours.local_addr)
        drone_end.send(b"\xfd", ours.local_addr)
        link._on_datagram(bytes(position(-34.5, t_ms=1000 + 100 * i).pack(mav)),
                          ("127.0.0.1", 666))
    ours.pump()
    assert counter.sysid == 3
    assert counter.positions == 100
