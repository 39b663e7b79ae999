"""One datagram transport protocol: an asyncio UDP implementation and an in-memory pair.

A transport sends ``bytes`` to an address and hands every received datagram, with its source
address, to one receiver callback. :func:`memory_pair` queues datagrams until :meth:`pump` is
called, so a unit test decides when each side sees its input (no recursion, no threads).
"""

from __future__ import annotations

import asyncio
import logging
from collections import deque
from collections.abc import Callable
from typing import Protocol

from mission.errors import LinkError

log = logging.getLogger(__name__)

Addr = tuple[str, int]
Receiver = Callable[[bytes, Addr], None]


class Transport(Protocol):
    local_addr: Addr

    def send(self, data: bytes, addr: Addr) -> None: ...

    def set_receiver(self, receiver: Receiver) -> None: ...

    def close(self) -> None: ...


class _Datagrams(asyncio.DatagramProtocol):
    def __init__(self, owner: UdpTransport) -> None:
        self.owner = owner

    def datagram_received(self, data: bytes, addr: tuple) -> None:  # type: ignore[override]
        receiver = self.owner._receiver
        if receiver is not None:
            try:
                receiver(data, (addr[0], addr[1]))
            except Exception:  # a bad packet must never stop the socket
                log.exception("receiver failed on a datagram from %s", addr)

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable when nobody listens on 14550 yet: normal for UDP, not an error.
        log.debug("udp %s: %s", self.owner.local_addr, exc)


class UdpTransport:
    """A bound UDP socket on the running asyncio loop."""

    def __init__(self) -> None:
        self._receiver: Receiver | None = None
        self._transport: asyncio.DatagramTransport | None = None
        self.local_addr: Addr = ("", 0)

    @classmethod
    async def open(cls, host: str = "127.0.0.1", port: int = 0) -> UdpTransport:
        self = cls()
        loop = asyncio.get_running_loop()
        try:
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _Datagrams(self), local_addr=(host, port))
        except OSError as exc:
            raise LinkError(f"udp {host}:{port}", f"cannot bind ({exc.strerror})",
                            "choose another port or stop whatever uses it") from exc
        self._transport = transport
        sock = transport.get_extra_info("sockname")
        self.local_addr = (sock[0], sock[1])
        return self

    def send(self, data: bytes, addr: Addr) -> None:
        if self._transport is not None and not self._transport.is_closing():
            self._transport.sendto(data, addr)

    def set_receiver(self, receiver: Receiver) -> None:
        self._receiver = receiver

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()


class MemoryTransport:
    """One end of an in-memory datagram pair; see :func:`memory_pair`."""

    def __init__(self, name: str) -> None:
        self.local_addr: Addr = (name, 0)
        self.peer: MemoryTransport | None = None
        self.inbox: deque[tuple[bytes, Addr]] = deque()
        self._receiver: Receiver | None = None
        self.closed = False

    def send(self, data: bytes, addr: Addr) -> None:
        if self.peer is not None and not self.closed and addr == self.peer.local_addr:
            self.peer.inbox.append((bytes(data), self.local_addr))

    def set_receiver(self, receiver: Receiver) -> None:
        self._receiver = receiver

    def pump(self) -> int:
        """Hand every queued datagram to the receiver; returns how many."""
        n = 0
        while self.inbox:
            data, addr = self.inbox.popleft()
            n += 1
            if self._receiver is not None:
                self._receiver(data, addr)
        return n

    def recv_all(self) -> list[tuple[bytes, Addr]]:
        """Take the queued datagrams without a receiver (test clients)."""
        out = list(self.inbox)
        self.inbox.clear()
        return out

    def close(self) -> None:
        self.closed = True


def memory_pair(a_name: str = "a", b_name: str = "b") -> tuple[MemoryTransport, MemoryTransport]:
    a, b = MemoryTransport(a_name), MemoryTransport(b_name)
    a.peer, b.peer = b, a
    return a, b
