"""The .tlog is MAVProxy/QGC format: pymavlink's own reader replays every message we saw."""

from __future__ import annotations

import asyncio
import contextlib
import errno
import logging
import os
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


def test_a_run_resumed_after_a_cut_record_appends_after_the_last_whole_one(tmp_path):
    """A crash left half a record; the resumed run's records must not be read as its rest."""
    path = tmp_path / "flight.tlog"
    mav = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    with TlogWriter(path) as w:
        w.write(packet(mav, mavlink.MAVLink_heartbeat_message(2, 3, 0, 4, 4, 3)))
    path.write_bytes(path.read_bytes() + b"\x00" * 8 + b"\xfd\x09\x00")  # cut mid-record
    with TlogWriter(path) as w:
        w.write(packet(mav, mavlink.MAVLink_named_value_int_message(1500, b"USERS", 42)))
    assert len(list(read_tlog(path))) == 2
    conn = mavutil.mavlink_connection(str(path))
    got = []
    while (msg := conn.recv_match()) is not None:
        got.append(msg.get_type())
    assert got == ["HEARTBEAT", "NAMED_VALUE_INT"]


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


# ---------------------------------------------------------------- a folder that fails
def heartbeats(count):
    mav = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    return [packet(mav, mavlink.MAVLink_heartbeat_message(2, 3, 0, k, 4, 3))
            for k in range(count)]


def fd_of(path):
    """The file descriptor this process holds open on ``path``."""
    for name in os.listdir("/proc/self/fd"):
        with contextlib.suppress(OSError):
            if os.readlink(f"/proc/self/fd/{name}") == str(path):
                return int(name)
    raise AssertionError(f"{path} is not open")


def replayed(path):
    conn = mavutil.mavlink_connection(str(path))
    got = []
    while (msg := conn.recv_match()) is not None:
        got.append(msg)
    conn.close()
    return got


def test_a_full_disk_never_stops_the_writer_and_says_so_once(tmp_path, caplog):
    path = tmp_path / "flight.tlog"
    path.symlink_to("/dev/full")  # every write: a real ENOSPC
    w = TlogWriter(path)
    with caplog.at_level(logging.INFO):
        for p in heartbeats(5):
            w.write(p)
        w.close()
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1, [r.getMessage() for r in warnings]
    assert "ENOSPC" in warnings[0].getMessage() and str(tmp_path) in warnings[0].getMessage()
    assert w.records == 0 and w.dropped == 5


def test_records_seen_while_the_disk_was_full_are_written_when_it_has_room(tmp_path, caplog):
    path = tmp_path / "flight.tlog"
    ps = heartbeats(10)
    stamps = iter(range(1_700_000_000_000_000, 1_800_000_000_000_000, 1000))
    w = TlogWriter(path, clock_us=lambda: next(stamps))
    w.write(ps[0])
    fd = fd_of(path)
    saved = os.dup(fd)
    full = os.open("/dev/full", os.O_WRONLY)
    with caplog.at_level(logging.INFO):
        os.dup2(full, fd)  # the disk is full from here on
        for p in ps[1:6]:
            w.write(p)
        os.dup2(saved, fd)  # room again
        for p in ps[6:]:
            w.write(p)
    w.close()
    os.close(saved)
    os.close(full)
    got = replayed(path)
    assert [m.custom_mode for m in got] == list(range(10))  # every one, in order
    stamps_s = [m._timestamp for m in got]
    assert stamps_s == sorted(stamps_s)
    levels = [(r.levelno, r.getMessage()) for r in caplog.records]
    assert [lv for lv, _ in levels] == [logging.WARNING, logging.INFO], levels
    assert "again" in levels[1][1]


def test_the_memory_held_is_bounded_and_the_oldest_records_go_first(tmp_path):
    path = tmp_path / "flight.tlog"
    path.symlink_to("/dev/full")
    ps = heartbeats(10)
    w = TlogWriter(path, buffer_bytes=3 * (8 + len(ps[0]) + 48))  # 48: Python's overhead
    for p in ps:
        w.write(p)
    assert w.waiting == 3 and w.dropped == 7
    assert w.outputs.dropped == {"flight.tlog": 7}
    w.close()


def test_a_short_write_is_cut_back_to_the_last_whole_record(tmp_path, monkeypatch, caplog):
    """A disk filling up writes part of a record: the file never keeps a cut one."""
    path = tmp_path / "flight.tlog"
    ps = heartbeats(4)
    real_write = os.write
    calls = {"n": 0}

    def short_on_the_second(fd, data):
        calls["n"] += 1
        if calls["n"] == 2:  # half a record reaches the disk, then it is full
            return real_write(fd, bytes(data)[:len(data) // 2])
        if calls["n"] == 3:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_write(fd, data)

    w = TlogWriter(path)
    monkeypatch.setattr(os, "write", short_on_the_second)
    with caplog.at_level(logging.WARNING):
        w.write(ps[0])
        w.write(ps[1])  # short
        assert path.stat().st_size == 8 + len(ps[0])  # cut back at once
        w.write(ps[2])  # ENOSPC
        w.write(ps[3])  # room again: 1, 2 and 3 go out
    w.close()
    assert [m.custom_mode for m in replayed(path)] == [0, 1, 2, 3]
    assert sum(8 + len(r.packet) for r in read_tlog(path)) == path.stat().st_size
    assert len([r for r in caplog.records if r.levelno == logging.WARNING]) == 1
