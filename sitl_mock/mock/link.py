"""A mock vehicle's MAVLink links and the routing between them.

:class:`Link` is one link: a transport, its MAVLink codec, the peers heard on it, its fault
queues (one per direction) and its telemetry streams. :class:`Router` owns a vehicle's links and
follows the MAVLink routing rules: a message for another system or component is forwarded to the
links where that address was heard; a broadcast is handled and forwarded to every other link.
That is how the user-field emulator's NAMED_VALUE_INT "USERS" on the payload link reaches the
ground station and API links. What the vehicle itself sends goes to the link it is answering, to
the links where its target was heard, or to all.
"""

from __future__ import annotations

import heapq
import itertools
import logging
from collections.abc import Callable, Iterable
from typing import Any

from pymavlink.dialects.v20 import common as mav

from gcs.signing import disable_signing, enable_signing, keep_timestamp_current
from sitl_mock.mock.faults import NO_FAULTS, FaultInjector, LinkFaults
from sitl_mock.mock.transport import Addr, Transport

log = logging.getLogger(__name__)

COMPID = 1
UNSIGNED_ACCEPTED = frozenset({mav.MAVLINK_MSG_ID_RADIO_STATUS})  # ArduPilot's accept list

Source = tuple[int, int]  # (sysid, compid) of a sender
Handler = Callable[["Link", Any, Source, float], None]


class Stream:
    """One telemetry stream of a link: its interval and when it is next due (vehicle time)."""

    __slots__ = ("interval_s", "next_s")

    def __init__(self, interval_s: float, next_s: float) -> None:
        self.interval_s = interval_s
        self.next_s = next_s


class Link:
    """One MAVLink link of a vehicle: a transport, its codec, its peers, faults and streams."""

    def __init__(self, name: str, transport: Transport, *, sysid: int,
                 default_dests: Iterable[Addr] = (), faults: LinkFaults = NO_FAULTS,
                 seed: int | str = 0, boot_s: float = 0.0) -> None:
        self.name = name
        self.boot_s = boot_s  # fault windows are in time since the vehicle's boot
        self.transport = transport
        self.mav = mav.MAVLink(None, srcSystem=sysid, srcComponent=COMPID)
        self.mav.robust_parsing = True
        self.default_dests = list(default_dests)
        self.peers: list[Addr] = []
        self.seen: set[Source] = set()
        self.out_faults = FaultInjector(faults, seed=f"{seed}:{name}:out")
        self.in_faults = FaultInjector(faults, seed=f"{seed}:{name}:in")
        self._out: list[tuple[float, int, bytes]] = []
        self._in: list[tuple[float, int, bytes, Addr]] = []
        self._n = itertools.count()
        self.streams: dict[int, Stream] = {}
        self.bad_frames = 0  # signature failures included
        self.sent = 0

    def dests(self) -> list[Addr]:
        out = list(self.default_dests)
        out.extend(p for p in self.peers if p not in out)
        return out

    def note_peer(self, addr: Addr) -> None:
        if addr not in self.peers:
            self.peers.append(addr)
            del self.peers[:-8]

    def heard(self, tsys: int, tcomp: int) -> bool:
        """Whether system ``tsys`` (component ``tcomp``, 0 for any) was heard on this link."""
        return any(s == tsys and (tcomp == 0 or c == tcomp) for s, c in self.seen)

    def set_signing_key(self, key: bytes | None, *, link_id: int) -> None:
        if key is None:
            disable_signing(self.mav)
        else:
            enable_signing(self.mav, key, link_id=link_id, accept_unsigned=UNSIGNED_ACCEPTED)

    def encode(self, msg: Any) -> bytes:
        keep_timestamp_current(self.mav)
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return bytes(buf)

    def send_raw(self, data: bytes, now_s: float) -> None:
        for t in self.out_faults.schedule(now_s - self.boot_s):
            t += self.boot_s
            if t <= now_s:
                self._deliver_out(data)
            else:
                heapq.heappush(self._out, (t, next(self._n), data))

    def send(self, msg: Any, now_s: float) -> None:
        self.send_raw(self.encode(msg), now_s)

    def _deliver_out(self, data: bytes) -> None:
        for addr in self.dests():
            self.transport.send(data, addr)
            self.sent += 1

    def receive(self, data: bytes, addr: Addr, now_s: float) -> list[tuple[bytes, Addr]]:
        """Datagrams to process now (the rest wait in the fault queue)."""
        out = []
        for t in self.in_faults.schedule(now_s - self.boot_s):
            t += self.boot_s
            if t <= now_s:
                out.append((data, addr))
            else:
                heapq.heappush(self._in, (t, next(self._n), data, addr))
        return out

    def due_in(self, now_s: float) -> list[tuple[bytes, Addr]]:
        out = []
        while self._in and self._in[0][0] <= now_s:
            _, _, data, addr = heapq.heappop(self._in)
            out.append((data, addr))
        return out

    def flush(self, now_s: float) -> None:
        while self._out and self._out[0][0] <= now_s:
            _, _, data = heapq.heappop(self._out)
            self._deliver_out(data)

    def parse(self, data: bytes) -> list[Any]:
        good, bad = parse_datagram(self.mav, data)
        self.bad_frames += bad
        return good


def parse_datagram(codec: Any, data: bytes) -> tuple[list[Any], int]:
    """The messages of one whole datagram and how many broken frames it held.

    A frame cut at the datagram's end is dropped: UDP never continues it in the next datagram,
    so its bytes must not swallow the next one's real frames.
    """
    bad = 0
    try:
        msgs = codec.parse_buffer(data) or []
    except Exception:  # pymavlink raises on some malformed frames even when robust
        bad += 1
        msgs = []
    if codec.buf_len() > 0:
        bad += 1
        codec.buf = bytearray()
        codec.buf_index = 0
        codec.expected_length = mav.HEADER_LEN_V1 + 2
    good = []
    for m in msgs:
        if m.get_type() == "BAD_DATA":
            bad += 1
        else:
            good.append(m)
    return good, bad


class Router:
    """A vehicle's links: datagrams in (through the fault queues), routed or handed to
    ``handle``; messages out to the right links.

    ``is_silent()`` (a crashed vehicle: nothing in or out) and ``is_dead()`` (motors stopped:
    still forwards, handles nothing) are asked on every message.
    """

    def __init__(self, *, sysid: int, handle: Handler, is_silent: Callable[[], bool],
                 is_dead: Callable[[], bool]) -> None:
        self.sysid = sysid
        self.links: list[Link] = []
        self._handle = handle
        self._is_silent = is_silent
        self._is_dead = is_dead

    def add(self, link: Link) -> None:
        self.links.append(link)

    # ------------------------------------------------------------------ in
    def on_datagram(self, link: Link, data: bytes, addr: Addr, now_s: float) -> None:
        for d, a in link.receive(data, addr, now_s):
            self.process(link, d, a, now_s)

    def pump_due(self, now_s: float) -> None:
        """Process the inbound datagrams whose fault delay has passed."""
        for link in self.links:
            for d, a in link.due_in(now_s):
                self.process(link, d, a, now_s)

    def process(self, link: Link, data: bytes, addr: Addr, now_s: float) -> None:
        if self._is_silent():
            return
        link.note_peer(addr)
        for msg in link.parse(data):
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            link.seen.add(src)
            try:
                self._route(link, msg, src, now_s)
            except Exception:  # never let one message take the vehicle down
                log.exception("sysid %d: failed on %s", self.sysid, msg.get_type())

    def _route(self, link: Link, msg: Any, src: Source, now_s: float) -> None:
        tsys = getattr(msg, "target_system", 0)
        tcomp = getattr(msg, "target_component", 0)
        if tsys not in (0, self.sysid) or (tsys == self.sysid and tcomp not in (0, COMPID)):
            raw = bytes(msg.get_msgbuf())
            for other in self.links:
                if other is not link and other.heard(tsys, tcomp):
                    other.send_raw(raw, now_s)
            return
        if src[0] != self.sysid or src[1] != COMPID:
            raw = bytes(msg.get_msgbuf())
            for other in self.links:
                if other is not link:
                    other.send_raw(raw, now_s)
        if self._is_dead():
            return
        self._handle(link, msg, src, now_s)

    # ------------------------------------------------------------------ out
    def send(self, msg: Any, now_s: float, *, link: Link | None = None) -> None:
        """Send to one link, to the links where the message's target was heard, or to all."""
        if self._is_silent():
            return
        if link is not None:
            link.send(msg, now_s)
            return
        tsys = getattr(msg, "target_system", 0)
        tcomp = getattr(msg, "target_component", 0)
        links = self.links
        if tsys:
            links = [k for k in self.links if k.heard(tsys, tcomp)] or self.links
        for k in links:
            k.send(msg, now_s)

    def broadcast(self, msg: Any, now_s: float) -> None:
        """Send on every link, encoded once per link (HEARTBEAT)."""
        for link in self.links:
            link.send(msg, now_s)

    def flush(self, now_s: float) -> None:
        for link in self.links:
            link.flush(now_s)
