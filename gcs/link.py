"""MAVLink links from pymavlink connection strings, behind one small typed interface.

``udpin:0.0.0.0:14550`` (listen, answer every peer heard), ``udpout:127.0.0.1:14540`` (send
to one address), ``tcp:127.0.0.1:5760`` (connect), ``/dev/ttyUSB0,57600`` (serial, through
pymavlink's mavutil, wrapped here once). :func:`memory_pair` gives two connected in-memory
transports for unit tests.

A :class:`MavLink` owns one transport: it parses packets in a background task, appends every
packet seen and sent to a tlog, hands each message to the listeners registered for its system
id (so one link can carry many vehicles), and sends a GCS HEARTBEAT at a fixed period.
The dialect is fixed (ardupilotmega, MAVLink 2), never chosen by an environment variable.

Without signing, a link trusts what it can see (issue 9): each datagram is parsed on its own,
so a broken frame never swallows the next one (a stream link keeps a partial frame, which the
next read continues); a system id is taken from the one source (UDP address) that first spoke
for it, and frames for it from any other source are dropped; a ``udpin`` link answers at most
:data:`MAX_UDP_PEERS` peers, the most recently heard. Every dropped frame is counted in
:attr:`MavLink.rejected`.

With a signing key (:mod:`gcs.signing`) the signature is the trust: only frames signed with the
key and newer than their stream's last are taken, from any source; unsigned, wrongly signed
and replayed frames are dropped and counted. While the link provisions (until
:meth:`MavLink.stop_provisioning`), an autopilot heard unsigned is sent the key with
SETUP_SIGNING, as MAVProxy's ``signing setup`` does; the key crosses the link in the clear
then, so provision over a link you trust, or key the vehicles beforehand.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections import Counter, OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.signing import enable_signing, keep_timestamp_current, rejection, signing_timestamp
from gcs.tlog import TlogWriter
from mission.errors import LinkError

log = logging.getLogger(__name__)

MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = 190  # MAV_COMP_ID_MISSIONPLANNER
DEFAULT_HEARTBEAT_PERIOD_S = 1.0
_UDP_MAX_BYTES = 65535
PROVISION_PERIOD_S = 1.0  # SETUP_SIGNING has no answer: sent again until signed frames come
_link_ids = iter(range(1, 1 << 30))
MAX_UDP_PEERS = 8
"""Peers a ``udpin`` link answers, the most recently heard: a ground station, MAVProxy or
mavlink-router in front of a few vehicles is a handful of addresses; spoofed source ports must
not make every send a flood (20,000 ports took one send 297 ms)."""

FOREIGN_SOURCES_LOGGED = 16
"""Second sources logged (once each); beyond, only counted: spoofed ports must not grow memory."""

Message = Any  # a pymavlink MAVLink_message; pymavlink ships no type stubs
Listener = Callable[[Message], None]


@dataclass(frozen=True, kw_only=True)
class ConnectionSpec:
    """A parsed pymavlink connection string."""

    kind: str  # "udpin" | "udpout" | "tcp" | "serial"
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 57600
    text: str = ""


def parse_connection(text: str) -> ConnectionSpec:
    """Read a pymavlink connection string; raise :class:`LinkError` naming what is wrong."""
    s = text.strip()
    fix = "write udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or /dev/ttyX,BAUD"
    if not s:
        raise LinkError("connect", "empty connection string", fix)
    for kind in ("udpin", "udpout", "udp", "tcp"):
        if s.startswith(kind + ":"):
            rest = s[len(kind) + 1:]
            host, sep, port_text = rest.rpartition(":")
            if not sep or not host:
                raise LinkError("connect", f"{text!r} has no HOST:PORT", fix)
            try:
                port = int(port_text)
            except ValueError:
                raise LinkError("connect", f"{text!r}: port {port_text!r} is not a number",
                                fix) from None
            if not 0 < port < 65536:
                raise LinkError("connect", f"{text!r}: port {port} out of range", "use 1-65535")
            # pymavlink's bare "udp:" listens, like udpin
            return ConnectionSpec(kind="udpin" if kind == "udp" else kind, host=host, port=port,
                                  text=s)
    if "," in s or s.startswith(("/dev/", "COM")):
        device, _, baud_text = s.partition(",")
        try:
            baud = int(baud_text) if baud_text else 57600
        except ValueError:
            raise LinkError("connect", f"{text!r}: baud {baud_text!r} is not a number",
                            fix) from None
        return ConnectionSpec(kind="serial", device=device, baud=baud, text=s)
    raise LinkError("connect", f"cannot read connection string {text!r}", fix)


Source = Hashable | None
"""Where a read came from: a UDP ``(host, port)``; None on a stream (one peer only)."""


class Transport(Protocol):
    """Bytes in, bytes out; :meth:`recv` raises :class:`LinkError` when the transport is gone.

    ``datagrams``: every read is a whole datagram (UDP), so a frame never continues into the
    next read. :meth:`recv_from` also says where the read came from; :meth:`note_peer` tells a
    transport that answers whoever talks to it (``udpin``) that a source sent valid MAVLink.
    """

    name: str
    datagrams: bool

    async def recv(self) -> bytes: ...

    async def recv_from(self) -> tuple[bytes, Source]: ...

    def note_peer(self, source: Source) -> None: ...

    def send(self, data: bytes) -> None: ...

    def close(self) -> None: ...


class _Closed(Exception):
    pass


class MemoryTransport:
    """One end of an in-memory pair; ``loss`` drops outgoing packets for fault tests."""

    def __init__(self, name: str, *, datagrams: bool = True) -> None:
        self.name = name
        self.datagrams = datagrams
        self.peer: MemoryTransport | None = None
        self._inbox: asyncio.Queue[bytes | None] = asyncio.Queue()
        self.drop: Callable[[bytes], bool] | None = None
        self.closed = False

    async def recv(self) -> bytes:
        data = await self._inbox.get()
        if data is None:
            raise LinkError(self.name, "transport closed", "reopen the link")
        return data

    async def recv_from(self) -> tuple[bytes, Source]:
        return await self.recv(), None

    def note_peer(self, source: Source) -> None:
        pass

    def send(self, data: bytes) -> None:
        if self.closed or self.peer is None or self.peer.closed:
            return
        if self.drop is not None and self.drop(data):
            return
        self.peer._inbox.put_nowait(data)

    def close(self) -> None:
        self.closed = True
        self._inbox.put_nowait(None)


def memory_pair(name: str = "memory", *, datagrams: bool = True
                ) -> tuple[MemoryTransport, MemoryTransport]:
    a = MemoryTransport(f"{name}:a", datagrams=datagrams)
    b = MemoryTransport(f"{name}:b", datagrams=datagrams)
    a.peer, b.peer = b, a
    return a, b


class _Datagrams(asyncio.DatagramProtocol):
    def __init__(self) -> None:
        self.inbox: asyncio.Queue[tuple[bytes, tuple[str, int]] | None] = asyncio.Queue()

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.inbox.put_nowait((data, addr))

    def error_received(self, exc: Exception) -> None:  # ICMP port unreachable etc.
        log.debug("udp error: %s", exc)

    def connection_lost(self, exc: Exception | None) -> None:
        self.inbox.put_nowait(None)


class UdpTransport:
    """``udpin`` answers the peers it heard last (at most :data:`MAX_UDP_PEERS`); ``udpout``
    sends to one fixed address."""

    datagrams = True

    def __init__(self, name: str, transport: asyncio.DatagramTransport, protocol: _Datagrams,
                 remote: tuple[str, int] | None) -> None:
        self.name = name
        self._transport = transport
        self._protocol = protocol
        self._remote = remote
        self._peers: OrderedDict[tuple[str, int], None] = OrderedDict()  # oldest first
        self.peers_dropped = 0

    @classmethod
    async def open(cls, spec: ConnectionSpec) -> UdpTransport:
        loop = asyncio.get_running_loop()
        try:
            if spec.kind == "udpin":
                transport, protocol = await loop.create_datagram_endpoint(
                    _Datagrams, local_addr=(spec.host, spec.port))
                return cls(spec.text, transport, protocol, None)
            transport, protocol = await loop.create_datagram_endpoint(
                _Datagrams, remote_addr=(spec.host, spec.port))
            return cls(spec.text, transport, protocol, (spec.host, spec.port))
        except OSError as exc:
            raise LinkError(spec.text, f"cannot open UDP socket ({exc.strerror or exc})",
                            "check the address and that the port is free") from exc

    @property
    def local_port(self) -> int:
        return int(self._transport.get_extra_info("sockname")[1])

    @property
    def peers(self) -> list[tuple[str, int]]:
        return list(self._peers)

    async def recv_from(self) -> tuple[bytes, Source]:
        item = await self._protocol.inbox.get()
        if item is None:
            raise LinkError(self.name, "UDP socket closed", "reopen the link")
        return item

    async def recv(self) -> bytes:
        """A datagram, its source answered from now on (for users without a parser)."""
        data, addr = await self.recv_from()
        self.note_peer(addr)
        return data

    def note_peer(self, source: Source) -> None:
        if self._remote is not None or not isinstance(source, tuple):
            return
        if source in self._peers:
            self._peers.move_to_end(source)
            return
        self._peers[source] = None
        if len(self._peers) > MAX_UDP_PEERS:
            old, _ = self._peers.popitem(last=False)
            if self.peers_dropped == 0:
                log.warning("%s: more than %d peers; answering the %d heard last (%s "
                            "dropped)", self.name, MAX_UDP_PEERS, MAX_UDP_PEERS, old)
            self.peers_dropped += 1

    def send(self, data: bytes) -> None:
        if self._transport.is_closing():
            return
        if self._remote is not None:
            self._transport.sendto(data)
        else:
            for addr in self._peers:
                self._transport.sendto(data, addr)

    def close(self) -> None:
        self._transport.close()


class TcpTransport:
    datagrams = False

    def __init__(self, name: str, reader: asyncio.StreamReader,
                 writer: asyncio.StreamWriter) -> None:
        self.name = name
        self._reader = reader
        self._writer = writer

    @classmethod
    async def open(cls, spec: ConnectionSpec, *, timeout_s: float = 5.0) -> TcpTransport:
        try:
            reader, writer = await asyncio.wait_for(
                asyncio.open_connection(spec.host, spec.port), timeout_s)
        except (OSError, TimeoutError) as exc:
            why = getattr(exc, "strerror", None) or "timed out"
            raise LinkError(spec.text, f"cannot connect ({why})",
                            "start the autopilot or check the address") from exc
        return cls(spec.text, reader, writer)

    async def recv(self) -> bytes:
        try:
            data = await self._reader.read(4096)
        except OSError as exc:
            raise LinkError(self.name, f"TCP connection failed ({exc})", "reconnect") from exc
        if not data:
            raise LinkError(self.name, "TCP connection closed by the peer", "reconnect")
        return data

    async def recv_from(self) -> tuple[bytes, Source]:
        return await self.recv(), None

    def note_peer(self, source: Source) -> None:
        pass

    def send(self, data: bytes) -> None:
        if not self._writer.is_closing():
            self._writer.write(data)

    def close(self) -> None:
        self._writer.close()


class SerialTransport:
    """A serial port through pymavlink's mavutil (the only place it is used), read in a thread."""

    datagrams = False

    def __init__(self, name: str, conn: Any) -> None:
        self.name = name
        self._conn = conn
        self._closed = False

    @classmethod
    async def open(cls, spec: ConnectionSpec) -> SerialTransport:
        from pymavlink import mavutil

        try:
            conn = await asyncio.to_thread(mavutil.mavlink_connection, spec.device,
                                           baud=spec.baud, autoreconnect=False)
        except Exception as exc:  # mavutil raises bare SerialException/OSError/others
            raise LinkError(spec.text, f"cannot open serial port ({exc})",
                            "check the device name and permissions") from exc
        return cls(spec.text, conn)

    async def recv(self) -> bytes:
        while not self._closed:
            try:
                data = await asyncio.to_thread(self._conn.recv, 1024)
            except Exception as exc:
                raise LinkError(self.name, f"serial read failed ({exc})", "reconnect") from exc
            if data:
                return bytes(data)
            await asyncio.sleep(0.005)
        raise LinkError(self.name, "serial port closed", "reopen the link")

    async def recv_from(self) -> tuple[bytes, Source]:
        return await self.recv(), None

    def note_peer(self, source: Source) -> None:
        pass

    def send(self, data: bytes) -> None:
        if not self._closed:
            self._conn.write(data)

    def close(self) -> None:
        self._closed = True
        self._conn.close()


async def open_transport(spec: ConnectionSpec) -> Transport:
    if spec.kind in ("udpin", "udpout"):
        return await UdpTransport.open(spec)
    if spec.kind == "tcp":
        return await TcpTransport.open(spec)
    return await SerialTransport.open(spec)


class MavLink:
    """One MAVLink connection: parse, log, route by system id, send heartbeats."""

    def __init__(self, transport: Transport, *, tlog: TlogWriter | None = None,
                 source_system: int = GCS_SYSTEM_ID, source_component: int = GCS_COMPONENT_ID,
                 heartbeat_period_s: float | None = DEFAULT_HEARTBEAT_PERIOD_S,
                 signing_key: bytes | None = None, link_id: int | None = None) -> None:
        self.transport = transport
        self.name = transport.name
        self.tlog = tlog
        self.source_system = source_system
        self.source_component = source_component
        self._mav = mavlink.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self._mav.robust_parsing = True
        self.signing_key = signing_key
        self._plain = mavlink.MAVLink(None)  # reads what a signing link refused, to explain it
        self._plain.robust_parsing = True
        self._signed_systems: set[int] = set()  # systems heard signed with the key
        self._provisioning = signing_key is not None
        self._provisioned_at: dict[int, float] = {}
        if signing_key is not None:
            enable_signing(self._mav, signing_key,
                           link_id=next(_link_ids) if link_id is None else link_id)
        self._listeners: dict[int | None, list[Listener]] = {}
        self._heartbeat_period_s = heartbeat_period_s
        self._tasks: list[asyncio.Task[None]] = []
        self.error: LinkError | None = None
        self.systems_seen: dict[int, Message] = {}  # sysid -> its latest autopilot HEARTBEAT
        self._heard = asyncio.Event()
        self.sent = 0
        self.received = 0
        self._sources: dict[int, Source] = {}  # system id -> the source first heard for it
        self._foreign: set[tuple[int, Source]] = set()  # the second sources logged
        # "bad_frame", "other_source"; signing: "unsigned", "bad_signature", "replayed"
        self.rejected: Counter[str] = Counter()

    def start(self) -> MavLink:
        if not self._tasks:
            self._tasks.append(asyncio.create_task(self._receive(), name=f"rx {self.name}"))
            if self._heartbeat_period_s:
                self._tasks.append(asyncio.create_task(self._heartbeats(),
                                                       name=f"hb {self.name}"))
        return self

    async def close(self) -> None:
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, LinkError):
                await task
        self._tasks.clear()
        self.transport.close()

    async def __aenter__(self) -> MavLink:
        return self.start()

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    def add_listener(self, listener: Listener, *, sysid: int | None = None) -> None:
        """Call ``listener(msg)`` for every message from ``sysid`` (every message if None)."""
        self._listeners.setdefault(sysid, []).append(listener)

    def remove_listener(self, listener: Listener, *, sysid: int | None = None) -> None:
        with contextlib.suppress(KeyError, ValueError):
            self._listeners[sysid].remove(listener)

    def send(self, msg: Message) -> None:
        """Pack with this link's source ids and sequence number, log and send."""
        if self.error is not None:
            raise self.error
        keep_timestamp_current(self._mav)
        buf = msg.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        self.transport.send(buf)
        if self.tlog is not None:
            self.tlog.write(buf)
        self.sent += 1

    def heartbeat_message(self) -> Message:
        return mavlink.MAVLink_heartbeat_message(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0,
                                                 MAV_STATE_ACTIVE, 3)

    async def wait_for_system(self, *, timeout_s: float) -> int:
        """Block until any autopilot heartbeat arrives; its system id."""
        try:
            await asyncio.wait_for(self._heard.wait(), timeout_s)
        except TimeoutError:
            raise LinkError(self.name, f"no autopilot heartbeat within {timeout_s:g} s",
                            "check the connection string and that the autopilot runs") from None
        return next(iter(self.systems_seen))

    def dispatch(self, msg: Message) -> None:
        """Route one parsed message (public so tests and replays can inject)."""
        sysid = msg.get_srcSystem()
        if msg.get_type() == "HEARTBEAT" and msg.type != MAV_TYPE_GCS \
                and msg.autopilot != MAV_AUTOPILOT_INVALID:
            self.systems_seen[sysid] = msg
            self._heard.set()
        for key in (sysid, None):
            for listener in list(self._listeners.get(key, ())):
                try:
                    listener(msg)
                except Exception:  # one bad listener must not stop the link
                    log.exception("%s: listener failed on %s", self.name, msg.get_type())

    def _parse(self, data: bytes) -> list[Message]:
        try:
            msgs = self._mav.parse_buffer(data) or []
        except Exception:  # pymavlink raises on some malformed frames even when robust
            msgs = [mavlink.MAVLink_bad_data(bytearray(data), "parser error")]
            self._reset_parser()
        if self.transport.datagrams and self._mav.buf_len() > 0:
            # a frame cut at the datagram's end: UDP never continues it in the next datagram
            msgs.append(mavlink.MAVLink_bad_data(self._mav.buf[self._mav.buf_index:],
                                                 "truncated"))
            self._reset_parser()
        return msgs

    def _reset_parser(self) -> None:
        self._mav.buf = bytearray()
        self._mav.buf_index = 0
        self._mav.expected_length = mavlink.HEADER_LEN_V1 + 2

    def _trusted(self, sysid: int, source: Source) -> bool:
        """A system id is taken from the first source that spoke for it (the one router of a
        shared link carries many); without signing a second source can only be a forger or a
        misrouted copy."""
        first = self._sources.setdefault(sysid, source)
        if first == source:
            return True
        if len(self._foreign) < FOREIGN_SOURCES_LOGGED and (sysid, source) not in self._foreign:
            self._foreign.add((sysid, source))
            log.warning("%s: system %d also heard from %s; only %s is trusted for it, frames "
                        "from elsewhere are ignored", self.name, sysid, source, first)
        return False

    async def _receive(self) -> None:
        try:
            while True:
                data, source = await self.transport.recv_from()
                accepted = False
                for msg in self._parse(data):
                    if msg.get_type() == "BAD_DATA":
                        if self.signing_key is not None and msg.reason == "Invalid signature":
                            self._refused(msg.data, source)
                        else:
                            self.rejected["bad_frame"] += 1
                        continue
                    if self.signing_key is not None:
                        self._signed_systems.add(msg.get_srcSystem())
                    elif not self._trusted(msg.get_srcSystem(), source):
                        self.rejected["other_source"] += 1
                        continue
                    accepted = True
                    self.received += 1
                    if self.tlog is not None:
                        self.tlog.write(bytes(msg.get_msgbuf()))
                    self.dispatch(msg)
                if accepted:
                    self.transport.note_peer(source)
        except LinkError as exc:
            self.error = exc
            log.warning("%s", exc)

    def stop_provisioning(self) -> None:
        """From now on no vehicle is sent the key, whatever it says unsigned."""
        self._provisioning = False

    def _refused(self, frame: bytes, source: Source) -> None:
        assert self.signing_key is not None
        self.rejected[rejection(frame, self.signing_key)] += 1
        if not self._provisioning:
            return
        msgs = self._plain.parse_buffer(bytes(frame)) or []
        self._reset_plain()
        hb = next((m for m in msgs if m.get_type() == "HEARTBEAT"), None)
        if hb is None or hb.type == MAV_TYPE_GCS or hb.autopilot == MAV_AUTOPILOT_INVALID:
            return
        sysid = hb.get_srcSystem()
        now = asyncio.get_running_loop().time()
        if sysid in self._signed_systems or now - self._provisioned_at.get(sysid, -1e9) \
                < PROVISION_PERIOD_S:
            return
        self._provisioned_at[sysid] = now
        log.info("%s: setting up signing on system %d (SETUP_SIGNING)", self.name, sysid)
        self.transport.note_peer(source)
        with contextlib.suppress(LinkError):
            self.send(mavlink.MAVLink_setup_signing_message(
                sysid, hb.get_srcComponent(), list(self.signing_key), signing_timestamp()))

    def _reset_plain(self) -> None:
        self._plain.buf = bytearray()
        self._plain.buf_index = 0
        self._plain.expected_length = mavlink.HEADER_LEN_V1 + 2

    async def _heartbeats(self) -> None:
        assert self._heartbeat_period_s
        while self.error is None:
            with contextlib.suppress(LinkError):
                self.send(self.heartbeat_message())
            await asyncio.sleep(self._heartbeat_period_s)


async def open_link(connection: str, *, tlog: TlogWriter | None = None,
                    source_system: int = GCS_SYSTEM_ID, source_component: int = GCS_COMPONENT_ID,
                    heartbeat_period_s: float | None = DEFAULT_HEARTBEAT_PERIOD_S,
                    signing_key: bytes | None = None, link_id: int | None = None) -> MavLink:
    """Open and start a link; raise :class:`LinkError` if the connection cannot be opened."""
    spec = parse_connection(connection)
    transport = await open_transport(spec)
    link = MavLink(transport, tlog=tlog, source_system=source_system,
                   source_component=source_component, heartbeat_period_s=heartbeat_period_s,
                   signing_key=signing_key, link_id=link_id)
    return link.start()
