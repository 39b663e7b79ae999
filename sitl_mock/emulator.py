"""The user-field emulator: its own MAVLink node giving each drone its connected-user count.

One link per drone. On each link it waits for the autopilot's HEARTBEAT (component 1), asks for
GLOBAL_POSITION_INT with SET_MESSAGE_INTERVAL on that same link (ArduPilot sends nothing
unasked; REQUEST_DATA_STREAM as a fallback), and every ``period_s`` of the drone's own clock
(``time_boot_ms``, i.e. vehicle time: T_s of seed section 3.2) answers with NAMED_VALUE_INT
``USERS`` = the users within R_d of the drone (:meth:`UserField.count_within`). Messages carry
the drone's system id and payload component id 25, so an autopilot that routes MAVLink forwards
them to its ground station as it would a companion computer's.

:class:`DroneCounter` is the pure per-drone logic; :class:`UserEmulator` runs it over asyncio UDP
(the mock fleet's payload ports) and :func:`run_mavutil` over pymavlink connection strings
(``sweepsearch emulate --connect ...``) against any autopilot.
"""

from __future__ import annotations

import asyncio
import logging
import math
import os
import time
from collections.abc import Sequence
from typing import Any

from pymavlink.dialects.v20 import common as mav

from gcs.signing import enable_signing, keep_timestamp_current
from sitl_mock.mock.link import parse_datagram
from sitl_mock.mock.transport import UdpTransport

log = logging.getLogger(__name__)

PAYLOAD_COMPID = 25  # MAV_COMP_ID_USER1
USERS_NAME = b"USERS"
HEARTBEAT_PERIOD_S = 1.0  # wall seconds: before a drone is heard there is no vehicle clock
REQUEST_RETRY_S = 2.0
KEEP_MESSAGES = frozenset({"HEARTBEAT", "GLOBAL_POSITION_INT", "COMMAND_ACK", "STATUSTEXT",
                           "MISSION_CURRENT", "MISSION_ITEM_REACHED"})  # the last two: no streams
STREAM_OFF_RETRY_S = 5.0
"""Wall seconds before a stream turned off but still arriving is turned off again."""


def radius_of(config: Any) -> float:
    """R_d from the scenario: given directly, or from the A2G channel model (seed eq. 1-4)."""
    from mission.channel import radius_and_altitude

    return float(radius_and_altitude(config.radio, config.fleet.altitude_m)[0])


class DroneCounter:
    """One drone's link: learns its sysid, asks for positions, emits USERS every period."""

    def __init__(self, field: Any, *, radius_m: float, period_s: float,
                 compid: int = PAYLOAD_COMPID, own_sysid: int = 200) -> None:
        self.field = field
        self.radius_m = radius_m
        self.period_ms = period_s * 1000.0
        self.compid = compid
        self.own_sysid = own_sysid  # used only until the drone's sysid is known
        self.sysid: int | None = None
        self.next_due_ms: float | None = None
        self.last_boot_ms = -1
        self.positions = 0
        self.sent = 0
        self.last_count: int | None = None
        self._last_hb_s = -1e9
        self._last_request_s = -1e9
        self.px4 = False
        self._off_sent_s: dict[int, float] = {}  # message id -> when it was turned off

    @property
    def src_sysid(self) -> int:
        return self.sysid if self.sysid is not None else self.own_sysid

    def interval_us(self) -> float:
        """GLOBAL_POSITION_INT interval asked for: four per sample period."""
        return self.period_ms * 1000.0 / 4.0

    def on_message(self, msg: Any, wall_s: float) -> list[Any]:
        kind = msg.get_type()
        src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
        if kind == "HEARTBEAT":
            if (self.sysid is None and src_comp == 1
                    and msg.autopilot != mav.MAV_AUTOPILOT_INVALID
                    and msg.type != mav.MAV_TYPE_GCS):
                self.sysid = src_sys
                self.px4 = msg.autopilot == mav.MAV_AUTOPILOT_PX4
                log.info("emulator: drone sysid %d heard", src_sys)
                return self._requests(wall_s)
            return []
        if src_sys != self.sysid or src_comp != 1:
            return []
        if kind != "GLOBAL_POSITION_INT":
            return self._stream_off(msg, wall_s) if self.px4 and kind not in KEEP_MESSAGES else []
        self.positions += 1
        if msg.lat == 0 and msg.lon == 0:
            return []  # no fix yet (ArduPilot's first ~10 s): no place to count users around
        t_ms = int(msg.time_boot_ms)
        if self.next_due_ms is None or t_ms < self.last_boot_ms:  # first fix, or a reboot
            self.next_due_ms = float(t_ms)
        self.last_boot_ms = t_ms
        if t_ms < self.next_due_ms:
            return []
        self.next_due_ms += self.period_ms
        if self.next_due_ms <= t_ms:
            self.next_due_ms = t_ms + self.period_ms
        x, y = self.field.frame.point_to_local(msg.lat / 1e7, msg.lon / 1e7)
        count = int(self.field.count_within((x, y), self.radius_m))
        self.last_count = count
        self.sent += 1
        return [mav.MAVLink_named_value_int_message(t_ms, USERS_NAME, count)]

    def _stream_off(self, msg: Any, wall_s: float) -> list[Any]:
        """Turn off a stream this payload does not read (PX4).

        PX4 runs its onboard payload link at 4000 B/s, shared by some forty streams in
        proportion: with them all on, GLOBAL_POSITION_INT comes every second or two instead of
        every T_s / 4, and USERS samples more than 1.5 T_s apart detect no encounter.
        """
        mid = msg.get_msgId()
        if wall_s - self._off_sent_s.get(mid, -math.inf) < STREAM_OFF_RETRY_S:
            return []
        self._off_sent_s[mid] = wall_s
        assert self.sysid is not None
        return [mav.MAVLink_command_long_message(self.sysid, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL,
                                                 0, mid, -1, 0, 0, 0, 0, 0)]

    def on_tick(self, wall_s: float) -> list[Any]:
        out: list[Any] = []
        if wall_s - self._last_hb_s >= HEARTBEAT_PERIOD_S:
            self._last_hb_s = wall_s
            out.append(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_ONBOARD_CONTROLLER,
                                                     mav.MAV_AUTOPILOT_INVALID, 0, 0,
                                                     mav.MAV_STATE_ACTIVE, 3))
        if self.sysid is not None and self.positions == 0 and (
                wall_s - self._last_request_s >= REQUEST_RETRY_S):
            out.extend(self._requests(wall_s))
        return out

    def _requests(self, wall_s: float) -> list[Any]:
        self._last_request_s = wall_s
        assert self.sysid is not None
        return [
            mav.MAVLink_command_long_message(self.sysid, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                             mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                                             self.interval_us(), 0, 0, 0, 0, 0),
            mav.MAVLink_request_data_stream_message(self.sysid, 1, mav.MAV_DATA_STREAM_POSITION,
                                                    max(1, round(4000.0 / self.period_ms)), 1),
        ]


class _UdpLink:
    def __init__(self, counter: DroneCounter, transport: UdpTransport, remote: tuple[str, int],
                 *, signing_key: bytes | None = None) -> None:
        self.counter = counter
        self.transport = transport
        self.remote = remote
        self.mav = mav.MAVLink(None, srcSystem=counter.own_sysid, srcComponent=counter.compid)
        self.mav.robust_parsing = True
        if signing_key is not None:  # signs USERS, takes only signed positions
            enable_signing(self.mav, signing_key, link_id=0)
        self.ignored = 0  # datagrams from elsewhere and broken frames
        transport.set_receiver(self._on_datagram)

    def _on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        if addr != self.remote:  # only the drone's payload port speaks for the drone
            self.ignored += 1
            return
        msgs, bad = parse_datagram(self.mav, data)
        self.ignored += bad
        now = time.monotonic()
        for m in msgs:
            if m.get_type() != "BAD_DATA":
                self.send(self.counter.on_message(m, now))

    def send(self, msgs: Sequence[Any]) -> None:
        for m in msgs:
            self.mav.srcSystem = self.counter.src_sysid
            keep_timestamp_current(self.mav)
            buf = m.pack(self.mav)
            self.mav.seq = (self.mav.seq + 1) % 256
            self.transport.send(bytes(buf), self.remote)


class UserEmulator:
    """The emulator over asyncio UDP, one link per drone (the mock fleet's payload ports)."""

    def __init__(self, field: Any, *, radius_m: float, period_s: float,
                 signing_key: bytes | None = None) -> None:
        self.field = field
        self.radius_m = radius_m
        self.period_s = period_s
        self.signing_key = signing_key
        self.links: list[_UdpLink] = []

    async def add_udp_link(self, host: str, port: int) -> DroneCounter:
        counter = DroneCounter(self.field, radius_m=self.radius_m, period_s=self.period_s)
        transport = await UdpTransport.open("127.0.0.1", 0)
        link = _UdpLink(counter, transport, (host, port), signing_key=self.signing_key)
        self.links.append(link)
        link.send(counter.on_tick(time.monotonic()))
        return counter

    @property
    def counters(self) -> list[DroneCounter]:
        return [k.counter for k in self.links]

    async def run(self, stop: asyncio.Event) -> None:
        while not stop.is_set():
            now = time.monotonic()
            for link in self.links:
                link.send(link.counter.on_tick(now))
            try:
                await asyncio.wait_for(stop.wait(), 0.2)
            except TimeoutError:
                pass

    def close(self) -> None:
        for link in self.links:
            link.transport.close()


CONNECT_TIMEOUT_S = 60.0
"""Wall seconds a connection is retried: started beside the autopilots, the emulator may try
before an autopilot's port listens (ArduPilot SITL opens its serial ports a few seconds in)."""


def _open(text: str, sysid: int, signing_key: bytes | None = None) -> Any:
    from pymavlink import mavutil

    from mission.errors import LinkError

    if signing_key is not None:
        # mavutil starts in MAVLink 1 and swaps in a fresh, unsigned codec at the first MAVLink 2
        # byte (setting MAVLINK20 then, for the whole process); set first, the codec stays ours
        os.environ["MAVLINK20"] = "1"
    deadline = time.monotonic() + CONNECT_TIMEOUT_S
    while True:
        try:
            conn = mavutil.mavlink_connection(text, source_system=sysid,
                                              source_component=PAYLOAD_COMPID, dialect="common",
                                              retries=0)
            if signing_key is not None:
                enable_signing(conn.mav, signing_key, link_id=0)
            return conn
        except OSError as exc:
            if time.monotonic() >= deadline:
                raise LinkError(text, f"cannot connect for {CONNECT_TIMEOUT_S:g} s "
                                f"({exc.strerror or exc})",
                                "start the autopilot first, or check the --connect string") \
                    from None
            time.sleep(0.5)


def run_mavutil(field: Any, connections: Sequence[str], *, radius_m: float, period_s: float,
                duration_s: float | None = None, stop: Any = None,
                signing_key: bytes | None = None) -> list[DroneCounter]:
    """The emulator over pymavlink connection strings (one per drone), until ``stop`` is set."""

    conns = []
    counters = []
    for text in connections:
        counter = DroneCounter(field, radius_m=radius_m, period_s=period_s)
        conn = _open(text, counter.own_sysid, signing_key)
        conns.append(conn)
        counters.append(counter)
    end = None if duration_s is None else time.monotonic() + duration_s
    try:
        while (stop is None or not stop.is_set()) and (end is None or time.monotonic() < end):
            busy = False
            now = time.monotonic()
            for conn, counter in zip(conns, counters, strict=True):
                outs = counter.on_tick(now)
                while True:
                    try:
                        m = conn.recv_msg()
                    except Exception:  # a serial hiccup or garbage: keep going
                        m = None
                    if m is None:
                        break
                    busy = True
                    if m.get_type() != "BAD_DATA":
                        outs.extend(counter.on_message(m, now))
                for out in outs:
                    conn.mav.srcSystem = counter.src_sysid
                    keep_timestamp_current(conn.mav)
                    conn.mav.send(out)
            if not busy:
                time.sleep(0.005)
    finally:
        for conn in conns:
            conn.close()
    return counters


def users_extent_area(csv_text: str, *, margin_m: float, source: str = "users CSV") -> Any:
    """An operating area around the users of a ``lat,lon`` CSV: their convex hull + ``margin_m``.

    For ``--users`` without ``--area``: the users' own extent defines the frame and the bounds.
    Bad lines are left for :func:`sitl_mock.user_field.load_users_csv` to report.
    """
    import csv
    import io

    import numpy as np
    import shapely
    from shapely.geometry import MultiPoint

    from mission.area import area_from_latlon
    from mission.errors import InvalidUsers
    from mission.frame import LocalFrame

    lats, lons = [], []
    for row in csv.DictReader(io.StringIO(csv_text)):
        row = {(k or "").strip().lower(): v for k, v in row.items()}
        try:
            lat, lon = float(row["lat"]), float(row["lon"])
        except (KeyError, TypeError, ValueError):
            continue
        if -90 <= lat <= 90 and -180 <= lon <= 180:
            lats.append(lat)
            lons.append(lon)
    if not lats:
        raise InvalidUsers(source, "has no users", "write a header 'lat,lon' and one user a line,"
                           " or give --area")
    frame = LocalFrame.centred_on(lats, lons)
    x, y = frame.to_local(np.asarray(lats), np.asarray(lons))
    hull = shapely.convex_hull(MultiPoint(np.column_stack([x, y]))).buffer(
        margin_m, quad_segs=4)
    xy = np.asarray(hull.exterior.coords)[:-1]
    hl, hn = frame.to_geodetic(xy[:, 0], xy[:, 1])
    return area_from_latlon(list(zip(hl.tolist(), hn.tolist(), strict=True)),
                            allow_convex_hull=True, field=source)
