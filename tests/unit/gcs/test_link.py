"""Connection strings, routing by system id, GCS heartbeats, failures as LinkError."""

from __future__ import annotations

import asyncio

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.link import MavLink, memory_pair, parse_connection
from mission.errors import LinkError
from tests.unit.gcs.mavlink_fakes import FakeAutopilot


@pytest.mark.parametrize("text, kind, host, port", [
    ("udpin:0.0.0.0:14550", "udpin", "0.0.0.0", 14550),
    ("udpout:127.0.0.1:14540", "udpout", "127.0.0.1", 14540),
    ("udp:127.0.0.1:14550", "udpin", "127.0.0.1", 14550),
    ("tcp:127.0.0.1:5760", "tcp", "127.0.0.1", 5760),
    (" tcp:localhost:5762 ", "tcp", "localhost", 5762),
])
def test_network_connection_strings(text, kind, host, port):
    spec = parse_connection(text)
    assert (spec.kind, spec.host, spec.port) == (kind, host, port)


def test_serial_connection_strings():
    spec = parse_connection("/dev/ttyUSB0,57600")
    assert (spec.kind, spec.device, spec.baud) == ("serial", "/dev/ttyUSB0", 57600)
    assert parse_connection("/dev/ttyACM0").baud == 57600
    assert parse_connection("COM3,115200").device == "COM3"


@pytest.mark.parametrize("text, problem", [
    ("", "empty"), ("udpin:14550", "HOST:PORT"), ("tcp:127.0.0.1:http", "not a number"),
    ("udpout:127.0.0.1:70000", "out of range"), ("/dev/ttyUSB0,fast", "baud"),
    ("http://example.com", "cannot read"),
])
def test_bad_connection_strings_say_what_is_wrong(text, problem):
    with pytest.raises(LinkError, match=problem) as err:
        parse_connection(text)
    assert "udpin:HOST:PORT" in err.value.fix or "1-65535" in err.value.fix


async def test_one_link_routes_messages_by_system_id():
    ours, theirs = memory_pair()
    a = FakeAutopilot(theirs, sysid=2, heartbeat_period_s=0.02)
    b = FakeAutopilot(theirs, sysid=3, autopilot=12, heartbeat_period_s=0.02)
    a.start(), b.start()
    got: dict[int, set[int]] = {2: set(), 3: set()}
    everything: list[int] = []
    async with MavLink(ours, heartbeat_period_s=None) as link:
        link.add_listener(lambda m: got[2].add(m.get_srcSystem()), sysid=2)
        link.add_listener(lambda m: got[3].add(m.get_srcSystem()), sysid=3)
        link.add_listener(lambda m: everything.append(m.get_srcSystem()))
        await asyncio.sleep(0.15)
    await a.stop(), await b.stop()
    assert got == {2: {2}, 3: {3}}
    assert set(everything) == {2, 3}
    assert set(link.systems_seen) == {2, 3}
    assert link.systems_seen[3].autopilot == 12


async def test_gcs_heartbeat_at_the_configured_period():
    ours, theirs = memory_pair()
    parser = mavlink.MAVLink(None)
    async with MavLink(ours, heartbeat_period_s=0.05):
        await asyncio.sleep(0.26)
    heartbeats = []
    while not theirs._inbox.empty():
        data = theirs._inbox.get_nowait()
        heartbeats += [m for m in parser.parse_buffer(data) or () if m.get_type() == "HEARTBEAT"]
    assert 3 <= len(heartbeats) <= 6  # ~1 per period; fewer only if the machine is busy
    assert all(m.type == 6 and m.get_srcSystem() == 255 for m in heartbeats)  # MAV_TYPE_GCS


async def test_a_failing_listener_does_not_stop_the_link():
    ours, theirs = memory_pair()
    ap = FakeAutopilot(theirs, sysid=2, heartbeat_period_s=0.02).start()
    seen = []

    def broken(msg):
        raise RuntimeError("bug in a listener")

    async with MavLink(ours, heartbeat_period_s=None) as link:
        link.add_listener(broken)
        link.add_listener(lambda m: seen.append(m))
        await asyncio.sleep(0.1)
    await ap.stop()
    assert len(seen) >= 3


async def test_garbage_on_the_wire_is_skipped():
    ours, theirs = memory_pair()
    seen = []
    async with MavLink(ours, heartbeat_period_s=None) as link:
        link.add_listener(seen.append)
        mav = mavlink.MAVLink(None, srcSystem=9, srcComponent=1)
        good = mavlink.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(mav)
        theirs.send(b"\x00\x01line noise" + good)
        await asyncio.sleep(0.05)
    assert [m.get_type() for m in seen] == ["HEARTBEAT"]


async def test_silence_and_a_dead_transport_are_link_errors():
    ours, _theirs = memory_pair("quiet")
    async with MavLink(ours, heartbeat_period_s=None) as link:
        with pytest.raises(LinkError, match="no autopilot heartbeat within 0.1 s"):
            await link.wait_for_system(timeout_s=0.1)
        ours.close()
        await asyncio.sleep(0.01)
        with pytest.raises(LinkError, match="closed"):
            link.send(link.heartbeat_message())


async def test_a_stream_continues_a_frame_in_the_next_read_a_datagram_never_does():
    """TCP and serial reads cut frames anywhere; a UDP datagram is whole, so a frame cut at its
    end is broken and dropped (counted), never joined with the next datagram's bytes."""
    mav = mavlink.MAVLink(None, srcSystem=9, srcComponent=1)
    frames = [bytes(mavlink.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(mav))
              for _ in range(3)]
    wire = b"".join(frames)
    for datagrams, reads, expected in ((False, [wire[:5], wire[5:20], wire[20:]], 3),
                                       (True, [frames[0][:5], frames[1], frames[2]], 2)):
        ours, theirs = memory_pair(datagrams=datagrams)
        seen = []
        async with MavLink(ours, heartbeat_period_s=None) as link:
            link.add_listener(seen.append)
            for chunk in reads:
                theirs.send(chunk)
            await asyncio.sleep(0.05)
        assert len(seen) == expected
        assert link.rejected["bad_frame"] == 3 - expected
