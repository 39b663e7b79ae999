"""A MAVLink relay that drops a seeded fraction of the traffic each way, for fault tests.

It sits between an autopilot's connection string and the control center's:

- ``tcp:HOST:PORT`` upstream (ArduPilot SITL's SERIAL0): the relay listens on a free TCP port
  (:attr:`LossyRelay.connect` is ``tcp:127.0.0.1:P``); every client that connects gets its own
  upstream connection. The byte stream is cut into whole MAVLink frames
  (:class:`FrameSplitter`: the 0xFD / 0xFE magic and the length byte) and whole frames are
  dropped, never bytes, so what passes is still a valid stream.
- ``udpin:HOST:PORT`` upstream (PX4 sends its API link to 14540+i): the relay binds that port
  and answers the autopilot where its datagrams come from; ``udpout:HOST:PORT`` /
  ``udp:HOST:PORT``: the relay sends to that port first. Downstream the relay sends to a free
  port the control center listens on (:attr:`LossyRelay.connect` is ``udpin:127.0.0.1:Q``).
  A datagram is one packet: it passes or is dropped whole.

Drops come from one seeded :class:`random.Random` per direction, so a run is repeatable given
the same traffic. :attr:`LossyRelay.uplink` (control center -> autopilot) and
:attr:`LossyRelay.downlink` count frames passed and dropped. The relay runs its own asyncio
loop in a daemon thread: :meth:`start` returns once it listens, :meth:`stop` closes every
socket and joins the thread; it is also a context manager.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import random
import threading
from dataclasses import dataclass
from typing import Any

from mission.errors import InvalidInput
from sitl_mock.mock.fleet import free_udp_ports

log = logging.getLogger(__name__)

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
HEADER_V1 = 6  # magic, len, seq, sysid, compid, msgid
HEADER_V2 = 10  # magic, len, incompat, compat, seq, sysid, compid, msgid (3 bytes)
CRC_LEN = 2
SIGNATURE_LEN = 13
SIGNED_FLAG = 0x01
START_TIMEOUT_S = 10.0
READ_CHUNK = 65536


class FrameSplitter:
    """Cuts a MAVLink byte stream into frames; bytes between frames come out on their own."""

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[tuple[bool, bytes]]:
        """``(is_frame, chunk)`` pairs for every complete piece so far, in order."""
        self._buf += data
        out: list[tuple[bool, bytes]] = []
        buf = self._buf
        start = 0
        while start < len(buf):
            magic = buf[start]
            if magic not in (MAGIC_V1, MAGIC_V2):
                end = start + 1
                while end < len(buf) and buf[end] not in (MAGIC_V1, MAGIC_V2):
                    end += 1
                out.append((False, bytes(buf[start:end])))
                start = end
                continue
            size = frame_size(buf, start)
            if size is None or start + size > len(buf):
                break  # wait for the rest of this frame
            out.append((True, bytes(buf[start:start + size])))
            start += size
        del buf[:start]
        return out


def frame_size(buf: bytes | bytearray, start: int = 0) -> int | None:
    """The length of the frame at ``buf[start]`` (a magic byte), or None if its header is
    still incomplete."""
    if buf[start] == MAGIC_V1:
        return None if len(buf) < start + 2 else HEADER_V1 + buf[start + 1] + CRC_LEN
    if len(buf) < start + 3:
        return None
    signed = buf[start + 2] & SIGNED_FLAG
    return HEADER_V2 + buf[start + 1] + CRC_LEN + (SIGNATURE_LEN if signed else 0)


@dataclass
class RelayCounts:
    """Frames (TCP) or datagrams (UDP) one way."""

    passed: int = 0
    dropped: int = 0

    @property
    def drop_fraction(self) -> float:
        total = self.passed + self.dropped
        return self.dropped / total if total else 0.0


class _Direction:
    def __init__(self, loss: float, rng: random.Random) -> None:
        self.loss = loss
        self.rng = rng
        self.counts = RelayCounts()

    def keep(self) -> bool:
        if self.loss > 0.0 and self.rng.random() < self.loss:
            self.counts.dropped += 1
            return False
        self.counts.passed += 1
        return True


def parse_endpoint(text: str) -> tuple[str, str, int]:
    """``("tcp" | "udpin" | "udpout", host, port)`` from a pymavlink connection string."""
    kind, _, rest = text.partition(":")
    host, _, port = rest.rpartition(":")
    kind = {"udp": "udpout"}.get(kind, kind)
    if kind not in ("tcp", "udpin", "udpout") or not host or not port.isdigit():
        raise InvalidInput("upstream", f"{text!r} is not a tcp:, udpin: or udpout: HOST:PORT",
                           "give e.g. tcp:127.0.0.1:5760 or udpin:127.0.0.1:14540")
    return kind, host, int(port)


class LossyRelay:
    """Relays ``upstream`` to :attr:`connect`, dropping ``loss_up`` / ``loss_down`` of it."""

    def __init__(self, upstream: str, *, loss: float = 0.0, loss_up: float | None = None,
                 loss_down: float | None = None, seed: int = 0, listen_port: int = 0) -> None:
        self.kind, self.host, self.port = parse_endpoint(upstream)
        up = loss if loss_up is None else loss_up
        down = loss if loss_down is None else loss_down
        for name, value in (("loss_up", up), ("loss_down", down)):
            if not 0.0 <= value <= 1.0:
                raise InvalidInput(name, f"{value} is not a fraction", "give 0 <= loss <= 1")
        self._up = _Direction(up, random.Random(f"{seed}-up"))
        self._down = _Direction(down, random.Random(f"{seed}-down"))
        self.listen_port = listen_port
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._stopping: asyncio.Event | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None

    @property
    def uplink(self) -> RelayCounts:
        """Control center -> autopilot."""
        return self._up.counts

    @property
    def downlink(self) -> RelayCounts:
        """Autopilot -> control center."""
        return self._down.counts

    @property
    def connect(self) -> str:
        """The connection string the control center uses instead of the autopilot's."""
        if self.kind == "tcp":
            return f"tcp:127.0.0.1:{self.listen_port}"
        return f"udpin:127.0.0.1:{self.listen_port}"

    def __enter__(self) -> LossyRelay:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> LossyRelay:
        if self._thread is not None:
            return self
        if self.listen_port == 0 and self.kind != "tcp":  # TCP: bound to port 0, read back
            self.listen_port = free_udp_ports(1)
        self._thread = threading.Thread(target=self._run_thread, name="lossy-relay",
                                        daemon=True)
        self._thread.start()
        if not self._ready.wait(START_TIMEOUT_S) or self._error is not None:
            self.stop()
            raise InvalidInput("relay", f"cannot listen on port {self.listen_port}: "
                               f"{self._error}", "give a free listen_port") from self._error
        return self

    def stop(self) -> None:
        if self._thread is None:
            return
        if self._loop is not None and self._stopping is not None:
            with contextlib.suppress(RuntimeError):  # the loop already ended
                self._loop.call_soon_threadsafe(self._stopping.set)
        self._thread.join()
        self._thread = None

    # -- the relay's own loop ------------------------------------------------------------
    def _run_thread(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as exc:  # noqa: BLE001 - reported to start()
            self._error = exc
            self._ready.set()

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stopping = asyncio.Event()
        if self.kind == "tcp":
            closers = await self._start_tcp()
        else:
            closers = await self._start_udp()
        self._ready.set()
        try:
            await self._stopping.wait()
        finally:
            for close in closers:
                close()
            tasks = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)

    async def _start_tcp(self) -> list[Any]:
        server = await asyncio.start_server(self._serve_client, "127.0.0.1", self.listen_port)
        self.listen_port = int(server.sockets[0].getsockname()[1])
        return [server.close]

    async def _serve_client(self, client_r: asyncio.StreamReader,
                            client_w: asyncio.StreamWriter) -> None:
        try:
            up_r, up_w = await asyncio.open_connection(self.host, self.port)
        except OSError as exc:
            log.warning("lossy relay: upstream %s:%d refused: %s", self.host, self.port, exc)
            client_w.close()
            return
        pumps = [asyncio.create_task(self._pump(client_r, up_w, self._up)),
                 asyncio.create_task(self._pump(up_r, client_w, self._down))]
        try:
            await asyncio.wait(pumps, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for task in pumps:
                task.cancel()
            for w in (client_w, up_w):
                w.close()
            await asyncio.gather(*pumps, return_exceptions=True)

    @staticmethod
    async def _pump(reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                    way: _Direction) -> None:
        splitter = FrameSplitter()
        while True:
            try:
                data = await reader.read(READ_CHUNK)
            except ConnectionError:
                return
            if not data:
                return
            out = b"".join(chunk for is_frame, chunk in splitter.feed(data)
                           if not is_frame or way.keep())
            if out:
                writer.write(out)
                try:
                    await writer.drain()
                except ConnectionError:
                    return

    async def _start_udp(self) -> list[Any]:
        loop = asyncio.get_running_loop()
        relay = self
        vehicle_addr: list[tuple[str, int] | None] = [
            None if self.kind == "udpin" else (self.host, self.port)]
        client_addr = ("127.0.0.1", self.listen_port)

        class _Side(asyncio.DatagramProtocol):
            def __init__(self, on_datagram: Any) -> None:
                self.on_datagram = on_datagram

            def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
                self.on_datagram(data, addr)

            def error_received(self, exc: Exception) -> None:  # nobody listening yet
                log.debug("lossy relay: %s", exc)

        def from_vehicle(data: bytes, addr: tuple[str, int]) -> None:
            vehicle_addr[0] = addr
            if relay._down.keep():
                client_t.sendto(data, client_addr)

        def from_client(data: bytes, addr: tuple[str, int]) -> None:
            if vehicle_addr[0] is not None and relay._up.keep():
                vehicle_t.sendto(data, vehicle_addr[0])

        vehicle_local = (self.host, self.port) if self.kind == "udpin" else ("0.0.0.0", 0)
        # the client side first: the vehicle's first datagram may come at once
        client_t, _ = await loop.create_datagram_endpoint(lambda: _Side(from_client),
                                                          local_addr=("127.0.0.1", 0))
        vehicle_t, _ = await loop.create_datagram_endpoint(lambda: _Side(from_vehicle),
                                                           local_addr=vehicle_local)
        return [vehicle_t.close, client_t.close]
