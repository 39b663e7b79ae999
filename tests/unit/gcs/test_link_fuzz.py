"""The control center's link and vehicle fed generated frames (issue 9, fuzzing): every message
type the vehicle reads with extreme field values, random bytes, truncated frames, bad CRCs and
unknown ids. Nothing raises, nothing logs a traceback, and a normal HEARTBEAT still gets
through afterwards. ``FUZZ_FRAMES`` sets the count (20,000 here; the issue's 100,000 with
``FUZZ_FRAMES=100000``)."""

from __future__ import annotations

import asyncio
import logging
import math
import os
import random
import struct

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.link import MavLink, memory_pair
from gcs.vehicle import Vehicle

FRAMES = int(os.environ.get("FUZZ_FRAMES", "20000"))
TYPES = ["HEARTBEAT", "GLOBAL_POSITION_INT", "MISSION_CURRENT", "SYS_STATUS", "BATTERY_STATUS",
         "HOME_POSITION", "NAMED_VALUE_INT", "STATUSTEXT", "COMMAND_ACK", "MISSION_ACK",
         "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_COUNT", "MISSION_ITEM_INT",
         "MISSION_ITEM_REACHED", "EXTENDED_SYS_STATE", "ATTITUDE", "VFR_HUD", "DEBUG_VECT",
         "MESSAGE_INTERVAL", "AUTOPILOT_VERSION", "PARAM_VALUE"]
INT_RANGES = {"int8_t": (-2**7, 2**7 - 1), "uint8_t": (0, 2**8 - 1),
              "int16_t": (-2**15, 2**15 - 1), "uint16_t": (0, 2**16 - 1),
              "int32_t": (-2**31, 2**31 - 1), "uint32_t": (0, 2**32 - 1),
              "int64_t": (-2**63, 2**63 - 1), "uint64_t": (0, 2**64 - 1)}
FLOATS = [math.nan, math.inf, -math.inf, 0.0, -0.0, 1e38, -1e38, 1e-38, 1.0, -1.0]


def value(rng: random.Random, kind: str):
    if kind in INT_RANGES:
        lo, hi = INT_RANGES[kind]
        return rng.choice([lo, hi, 0, 1, rng.randint(lo, hi)])
    if kind in ("float", "double"):
        return rng.choice([*FLOATS, rng.uniform(-1e6, 1e6)])
    return bytes(rng.randrange(256) for _ in range(rng.randint(0, 4)))  # char


def extreme_message(rng: random.Random, name: str):
    cls = getattr(mavlink, f"MAVLink_{name.lower()}_message")
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    args = []
    for field, kind in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        n = lengths.get(field, 0)
        if name == "NAMED_VALUE_INT" and field == "name":
            args.append(rng.choice([b"USERS", b"USER", b"\xff\xfe"]))
        elif kind == "char":
            args.append(bytes(rng.randrange(256) for _ in range(rng.randint(0, n or 1))))
        elif n:
            args.append([value(rng, kind) for _ in range(n)])
        else:
            args.append(value(rng, kind))
    return cls(*args)


def frames(rng: random.Random, count: int):
    mav = mavlink.MAVLink(None, srcSystem=5, srcComponent=1)
    for _ in range(count):
        mav.srcComponent = rng.choice([1, 1, 1, 25, 191, 0])
        try:
            buf = bytes(extreme_message(rng, rng.choice(TYPES)).pack(mav))
        except (struct.error, OverflowError, ValueError, TypeError):
            continue  # a value pymavlink cannot put on the wire cannot arrive either
        mav.seq = (mav.seq + 1) % 256
        roll = rng.random()
        if roll < 0.1:
            buf = buf[:rng.randrange(len(buf))]  # truncated
        elif roll < 0.2:
            i = rng.randrange(len(buf))
            buf = buf[:i] + bytes([buf[i] ^ 0xFF]) + buf[i + 1:]  # a flipped byte: bad CRC
        elif roll < 0.25:
            buf = bytes(rng.randrange(256) for _ in range(rng.randint(0, 300)))
        elif roll < 0.3:
            buf = b"\xfd" + bytes([rng.randrange(256)]) + buf[2:]  # length field lies
        yield buf


async def test_generated_frames_never_crash_the_link_or_the_vehicle(caplog):
    ours, theirs = memory_pair()
    link = MavLink(ours, heartbeat_period_s=None).start()
    vehicle = Vehicle(link, 5)
    rng = random.Random(2026)
    sent = 0
    for buf in frames(rng, FRAMES):
        theirs.send(buf)
        sent += 1
        if sent % 500 == 0:
            await asyncio.sleep(0)
    await asyncio.sleep(0.05)
    while not ours._inbox.empty():
        await asyncio.sleep(0.01)
    good = mavlink.MAVLink(None, srcSystem=5, srcComponent=1)
    theirs.send(bytes(mavlink.MAVLink_heartbeat_message(2, 12, 129, 7, 4, 3).pack(good)))
    await asyncio.sleep(0.05)
    await link.close()
    print(f"{sent} frames: {link.received} dispatched, rejected {dict(link.rejected)}")
    assert link.error is None and sent > 0.9 * FRAMES and link.received > FRAMES // 2
    assert vehicle.telemetry.custom_mode == 7 and vehicle.telemetry.armed
    tracebacks = [r for r in caplog.records if r.exc_info or r.levelno >= logging.ERROR]
    assert not tracebacks, tracebacks[0].getMessage()
