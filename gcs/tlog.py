"""Telemetry logs in the MAVProxy / QGroundControl ``.tlog`` format.

A tlog is a flat sequence of records: an 8-byte big-endian timestamp in microseconds since the
Unix epoch, then one raw MAVLink packet exactly as it went over the wire. ``pymavlink``'s
``mavutil.mavlink_connection("flight.tlog")``, MAVProxy and QGroundControl replay it.

The timestamp is the one place where wall-clock time is right: it is what the format records
(replay tools show it as the time of day). No timeout anywhere is computed from it.
"""

from __future__ import annotations

import logging
import struct
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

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


class TlogWriter:
    """Append raw MAVLink packets, each behind its 8-byte big-endian microsecond stamp.

    Every record is flushed at once, so a crash loses nothing already seen.
    """

    def __init__(self, path: str | Path, *, append: bool = True,
                 clock_us: Callable[[], int] = wall_clock_us) -> None:
        self.path = Path(path)
        self._clock_us = clock_us
        try:
            self._file: BinaryIO | None = open(self.path, "ab" if append else "wb")  # noqa: SIM115
        except OSError as exc:
            raise LinkError("tlog", f"cannot open {self.path} ({exc.strerror})",
                            "give a writable output folder") from exc
        self.records = 0

    def write(self, packet: bytes, *, timestamp_us: int | None = None) -> None:
        if self._file is None or not packet:
            return
        stamp = self._clock_us() if timestamp_us is None else timestamp_us
        self._file.write(_STAMP.pack(stamp) + packet)
        self._file.flush()
        self.records += 1

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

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
