"""Telemetry logs in the MAVProxy / QGroundControl ``.tlog`` format.

A tlog is a flat sequence of records: an 8-byte big-endian timestamp in microseconds since the
Unix epoch, then one raw MAVLink packet exactly as it went over the wire. ``pymavlink``'s
``mavutil.mavlink_connection("flight.tlog")``, MAVProxy and QGroundControl replay it.

The timestamp is the one place where wall-clock time is right: it is what the format records
(replay tools show it as the time of day). No timeout anywhere is computed from it.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import struct
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from gcs.run_outputs import RunOutputs
from mission.errors import LinkError

log = logging.getLogger(__name__)

_STAMP = struct.Struct(">Q")
_MAGIC_V1 = 0xFE
_MAGIC_V2 = 0xFD


def wall_clock_us() -> int:
    """Microseconds since the Unix epoch: the tlog record stamp, never used for timeouts."""
    return time.time_ns() // 1000


@dataclass(frozen=True, kw_only=True)
class TlogRecord:
    timestamp_us: int
    packet: bytes


TLOG_BUFFER_BYTES = 32 * 1024 * 1024
"""Memory for the records waiting while the tlog cannot be written (a full or read-only disk),
Python's per-record overhead included: about 400,000 records, over an hour of 3 drones at
real time (the mock fleet sends about 85 records a second). Beyond it the oldest are dropped,
and counted."""
_RECORD_OVERHEAD_BYTES = 48  # a bytes object's header and its deque slot
_BATCH_BYTES = 64 * 1024  # records joined into one write when a backlog drains


class TlogWriter:
    """Append raw MAVLink packets, each behind its 8-byte big-endian microsecond stamp.

    Every record goes to the file at once (one ``os.write``, no user-space buffer), so a crash
    or a kill loses nothing already seen. A record is in the file whole or not at all: a short
    write (a disk filling up) is cut back to the last whole record. When the file cannot be
    written, the records wait in memory (at most ``buffer_bytes``, oldest dropped first) and
    are written, in order, by the next write that succeeds; ``outputs`` hears of it.
    """

    def __init__(self, path: str | Path, *, append: bool = True,
                 clock_us: Callable[[], int] = wall_clock_us,
                 outputs: RunOutputs | None = None, buffer_bytes: int | None = None) -> None:
        self.path = Path(path)
        self._clock_us = clock_us
        self.outputs = outputs if outputs is not None else RunOutputs(self.path.parent)
        self.buffer_bytes = TLOG_BUFFER_BYTES if buffer_bytes is None else buffer_bytes
        flags = os.O_WRONLY | os.O_CREAT | (os.O_APPEND if append else os.O_TRUNC)
        try:
            self._fd: int | None = os.open(self.path, flags, 0o666)
        except OSError as exc:
            raise LinkError("tlog", f"cannot open {self.path} ({exc.strerror})",
                            "give a writable output folder") from exc
        self._end = os.lseek(self._fd, 0, os.SEEK_END)  # the end of the last whole record
        self._cut = False  # a short write left a cut record after _end, not yet truncated
        if append and self._end > 0:
            self._cut_tail()
        self._backlog: deque[bytes] = deque()
        self._backlog_bytes = 0
        self._failing = False
        self.records = 0  # written to the file
        self.dropped = 0  # lost for good (a full buffer, or still waiting at close)

    def _cut_tail(self) -> None:
        """Appending to a log a crashed run left: cut a last record it left half written (a
        power cut mid-write), so what this run appends is read after it, not taken for the
        rest of that record."""
        assert self._fd is not None
        try:
            end = whole_records_end(self.path.read_bytes())
            if end < self._end:
                log.warning("%s: a cut record at its end (byte %d of %d) removed before "
                            "appending", self.path, end, self._end)
                os.ftruncate(self._fd, end)
                self._end = end
        except OSError as exc:  # unreadable: appended to as it is
            log.warning("%s: cannot check its last record (%s)", self.path, exc.strerror)

    def write(self, packet: bytes, *, timestamp_us: int | None = None) -> None:
        if self._fd is None or not packet:
            return
        stamp = self._clock_us() if timestamp_us is None else timestamp_us
        record = _STAMP.pack(stamp) + packet
        self._backlog.append(record)
        self._backlog_bytes += len(record) + _RECORD_OVERHEAD_BYTES
        self._drain()
        dropped = 0
        while self._backlog_bytes > self.buffer_bytes:
            self._backlog_bytes -= len(self._backlog.popleft()) + _RECORD_OVERHEAD_BYTES
            dropped += 1
        if dropped:
            self.dropped += dropped
            self.outputs.drop(self.path.name, dropped)

    @property
    def waiting(self) -> int:
        """Records in memory, not yet in the file."""
        return len(self._backlog)

    def _drain(self) -> None:
        assert self._fd is not None
        while self._backlog:
            if self._cut:  # never write after a cut record: the reader would stop there
                try:
                    os.ftruncate(self._fd, self._end)
                except OSError as exc:
                    self._failed(exc)
                    return
                self._cut = False
            batch: list[bytes] = []
            size = 0
            for record in self._backlog:
                if batch and size + len(record) > _BATCH_BYTES:
                    break
                batch.append(record)
                size += len(record)
            try:
                n = os.write(self._fd, b"".join(batch) if len(batch) > 1 else batch[0])
            except OSError as exc:  # nothing was written
                self._failed(exc)
                return
            whole = used = 0
            for record in batch:
                if used + len(record) > n:
                    break
                used += len(record)
                whole += 1
            for _ in range(whole):
                self._backlog_bytes -= len(self._backlog.popleft()) + _RECORD_OVERHEAD_BYTES
            self._end += used
            self.records += whole
            if used < size:  # a short write: cut back to the last whole record
                if n > used:
                    self._cut = True
                    with contextlib.suppress(OSError):
                        os.ftruncate(self._fd, self._end)
                        self._cut = False
                self._failed(OSError(errno.ENOSPC, f"short write ({n} of {size} bytes)"))
                return
        if self._failing:
            self._failing = False
            self.outputs.written(self.path.name)

    def _failed(self, exc: OSError) -> None:
        self._failing = True
        self.outputs.failed(self.path.name, exc)

    def close(self) -> None:
        """Write what waits (a last try), count what cannot be, close."""
        if self._fd is None:
            return
        if self._backlog:
            self._drain()
        if self._backlog:
            self.dropped += len(self._backlog)
            self.outputs.drop(self.path.name, len(self._backlog))
            self._backlog.clear()
            self._backlog_bytes = 0
        with contextlib.suppress(OSError):
            os.close(self._fd)
        self._fd = None

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _packet_length(buf: bytes, start: int) -> int | None:
    """Length of the MAVLink packet at ``start`` (v1 or v2, incl. signature), None if not one."""
    if start >= len(buf):
        return None
    magic = buf[start]
    if magic == _MAGIC_V1 and start + 1 < len(buf):
        return 6 + buf[start + 1] + 2
    if magic == _MAGIC_V2 and start + 2 < len(buf):
        signed = buf[start + 2] & 0x01
        return 10 + buf[start + 1] + 2 + (13 if signed else 0)
    return None


def whole_records_end(data: bytes) -> int:
    """The byte offset just past the last whole record of a tlog's content."""
    pos = 0
    while pos + _STAMP.size < len(data):
        length = _packet_length(data, pos + _STAMP.size)
        if length is None or pos + _STAMP.size + length > len(data):
            break
        pos += _STAMP.size + length
    return pos


def read_tlog(path: str | Path) -> Iterator[TlogRecord]:
    """Yield every (timestamp, raw packet) record; stops at the first truncated record."""
    data = Path(path).read_bytes()
    pos = 0
    while pos + _STAMP.size < len(data):
        (stamp,) = _STAMP.unpack_from(data, pos)
        length = _packet_length(data, pos + _STAMP.size)
        if length is None or pos + _STAMP.size + length > len(data):
            log.warning("%s: unreadable record at byte %d, stopping", path, pos)
            return
        start = pos + _STAMP.size
        yield TlogRecord(timestamp_us=stamp, packet=data[start:start + length])
        pos = start + length
