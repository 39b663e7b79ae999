"""The .tlog is MAVProxy/QGC format: pymavlink's own reader replays every message we saw."""

from __future__ import annotations

import asyncio
import struct

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.link import MavLink, memory_pair
from gcs.tlog import TlogWriter, read_tlog
from tests.unit.gcs.mavlink_fakes import FakeAutopilot


def packet(mav, msg):
    buf = msg.pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return buf


def test_records_are_big_endian_microseconds_then_the_raw_packet(tmp_path):
    mav = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    p = packet(mav, mavlink.MAVLink_heartbeat_message(2, 3, 0, 4, 4, 3))
    path = tmp_path / "a.tlog"
    with TlogWriter(path, clock_us=lambda: 1_700_000_000_123_456) as w:
        w.write(p)
    data = path.read_bytes()
    assert data[:8] == struct.pack(">Q", 1_700_000_000_123_456)
    assert data[8:] == p
    assert [r.packet for r in read_tlog(path)] == [p]


def test_pymavlink_replays_the_tlog_with_our_timestamps(tmp_path):
    mav = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    path = tmp_path / "flight.tlog"
    stamps = iter(range(1_700_000_000_000_000, 1_800_000_000_000_000, 500_000))
    with TlogWriter(path, clock_us=lambda: next(stamps)) as w:
        w.write(packet(mav, mavlink.MAVLink_heartbeat_message(2, 3, 0, 4, 4, 3)))
        w.write(packet(mav, mavlink.MAVLink_global_position_int_message(
            1000, -339000000, 1512000000, 50000, 30000, 0, 0, 0, 9000)))
        w.write(packet(mav, mavlink.MAVLink_named_value_int_message(1500, b"USERS", 42)))
    conn = mavutil.mavlink_connection(str(path))
    got = []
    while (msg := conn.recv_match()) is not None:
        got.append(msg)
    assert [m.get_type() for m in got] == ["HEARTBEAT", "GLOBAL_POSITION_INT", "NAMED_VALUE_INT"]
    assert got[1].lat == -339000000 and got[2].value == 42
    assert got[0]._timestamp == 1_700_000_000.0
    assert got[2]._timestamp == 1_700_000_001.0


def test_appending_keeps_earlier_records(tmp_path):
    path = tmp_path / "flight.tlog"
    mav = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    for _ in range(2):
        with TlogWriter(path) as w:
            w.write(packet(mav, mavlink.MAVLink_heartbeat_message(2, 3, 0, 4, 4, 3)))
    assert len(list(read_tlog(path))) == 2


def test_truncated_tail_is_skipped(tmp_path):
    path = tmp_path / "flight.tlog"
    mav = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    with TlogWriter(path) as w:
        w.write(packet(mav, mavlink.MAVLink_heartbeat_message(2, 3, 0, 4, 4, 3)))
    path.write_bytes(path.read_bytes() + b"\x00" * 8 + b"\xfd\x09")  # crash mid-record
    assert len(list(read_tlog(path))) == 1


async def test_a_link_logs_every_message_seen_and_sent(tmp_path):
    path = tmp_path / "flight.tlog"
    ours, theirs = memory_pair()
    ap = FakeAutopilot(theirs, sysid=4, heartbeat_period_s=0.02).start()
    tlog = TlogWriter(path)
    async with MavLink(ours, tlog=tlog, heartbeat_period_s=0.02) as link:
        await link.wait_for_system(timeout_s=2.0)
        await asyncio.sleep(0.1)
    sent, received = link.sent, link.received
    await ap.stop()
    tlog.close()
    conn = mavutil.mavlink_connection(str(path))
    by_source = {}
    while (msg := conn.recv_match()) is not None:
        by_source.setdefault(msg.get_srcSystem(), []).append(msg.get_type())
    assert len(by_source[255]) == sent and "HEARTBEAT" in by_source[255]
    assert len(by_source[4]) == received and "HEARTBEAT" in by_source[4]
    assert sent >= 3 and received >= 3
