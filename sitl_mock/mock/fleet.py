"""N mock vehicles in one process on one asyncio loop, with PX4 SITL's port habits.

Drone i (0-based, sysid i+1) has three UDP sockets on 127.0.0.1, each bound to an ephemeral
port unless given: the API link sends to ``api_port_base + i`` (14540 + i), the ground-station
link to ``gcs_port`` (14550), and the payload link (like ArduPilot's SERIAL2) listens on
``payload_port_base + i`` when given, for the user-field emulator. Every link also answers
whoever talks to it.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

from mission.errors import InvalidFleet
from mission.frame import LocalFrame
from sitl_mock.mock.clock import Clock, ScaledClock
from sitl_mock.mock.faults import NO_FAULTS, LinkFaults
from sitl_mock.mock.transport import UdpTransport
from sitl_mock.mock.vehicle import MockVehicle, VehicleConfig

log = logging.getLogger(__name__)

HOME_SPACING_M = 5.0


@dataclass(frozen=True, kw_only=True)
class FleetPorts:
    api_port_base: int = 14540
    gcs_port: int = 14550
    payload_port_base: int | None = None  # None: ephemeral payload ports
    bind_port_base: int | None = None  # None: ephemeral vehicle-side ports for API/GCS links
    host: str = "127.0.0.1"


@dataclass(frozen=True, kw_only=True)
class FleetFaults:
    """Faults for every vehicle's API and GCS links, and per-vehicle deaths."""

    link: LinkFaults = NO_FAULTS
    kill_s: dict[int, float] = field(default_factory=dict)  # sysid -> vehicle time of death
    disarm_s: dict[int, float] = field(default_factory=dict)  # sysid -> its failsafe disarms it
    stall_s: dict[int, tuple[float, float]] = field(default_factory=dict)  # sysid -> silent then
    gps_noise_m: float = 0.0


def homes_deg(launch_deg: tuple[float, float], n: int,
              spacing_m: float = HOME_SPACING_M) -> list[tuple[float, float]]:
    """Homes a few metres apart: drone 1 on the launch point, the others ``spacing_m`` apart
    eastwards (so a launch on an area's south-west corner keeps every home on its border)."""
    frame = LocalFrame(launch_deg[0], launch_deg[1])
    return [frame.point_to_geodetic(i * spacing_m, 0.0) for i in range(n)]


class MockFleet:
    """Vehicles sysid 1..N on sockets; :meth:`run` ticks them until :meth:`stop`."""

    def __init__(self, configs: Sequence[VehicleConfig], *, ports: FleetPorts | None = None,
                 faults: FleetFaults | None = None, clock: Clock | None = None) -> None:
        if not configs:
            raise InvalidFleet("--drones", "no vehicles", "give --drones N with N >= 1")
        self.ports = ports or FleetPorts()
        self.faults = faults or FleetFaults()
        self.clock: Clock = clock or ScaledClock(1.0)
        self.speedup = getattr(self.clock, "speedup", 1.0)
        self.configs = [replace(c, die_at_s=self.faults.kill_s.get(c.sysid, c.die_at_s),
                                disarm_at_s=self.faults.disarm_s.get(c.sysid, c.disarm_at_s),
                                stall_s=self.faults.stall_s.get(c.sysid, c.stall_s),
                                gps_noise_m=self.faults.gps_noise_m or c.gps_noise_m)
                        for c in configs]
        self.vehicles: list[MockVehicle] = []
        self.endpoints: list[dict[str, tuple[str, int]]] = []
        self._transports: list[UdpTransport] = []
        self._stop = asyncio.Event()

    async def start(self) -> None:
        import time

        p = self.ports
        epoch_s = time.time()  # read once, at the edge: SYSTEM_TIME = epoch + vehicle time
        for i, cfg in enumerate(self.configs):
            v = MockVehicle(cfg, self.clock.now_s)
            v.unix_epoch_s = epoch_s
            base = None if p.bind_port_base is None else p.bind_port_base + 2 * i
            api = await UdpTransport.open(p.host, 0 if base is None else base)
            gcs = await UdpTransport.open(p.host, 0 if base is None else base + 1)
            payload_port = 0 if p.payload_port_base is None else p.payload_port_base + i
            payload = await UdpTransport.open(p.host, payload_port)
            self._transports += [api, gcs, payload]
            v.add_link("api", api, default_dests=[(p.host, p.api_port_base + i)],
                       faults=self.faults.link)
            v.add_link("gcs", gcs, default_dests=[(p.host, p.gcs_port)], faults=self.faults.link)
            v.add_link("payload", payload)
            self.vehicles.append(v)
            self.endpoints.append({"api_send_to": (p.host, p.api_port_base + i),
                                   "gcs_send_to": (p.host, p.gcs_port),
                                   "api_local": api.local_addr, "gcs_local": gcs.local_addr,
                                   "payload_local": payload.local_addr})

    def tick_wall_s(self) -> float:
        """Wall seconds between updates: finer at high speedup, within [2 ms, 10 ms]."""
        return min(0.01, max(0.002, 0.05 / self.speedup))

    async def run(self, duration_wall_s: float | None = None) -> None:
        """Tick every vehicle until :meth:`stop` (or for ``duration_wall_s``)."""
        if not self.vehicles:
            await self.start()
        loop = asyncio.get_running_loop()
        end = math.inf if duration_wall_s is None else loop.time() + duration_wall_s
        tick = self.tick_wall_s()
        while not self._stop.is_set() and loop.time() < end:
            now = self.clock.now_s()
            for v in self.vehicles:
                try:
                    v.update(now)
                except Exception:  # one broken vehicle must not stop the others
                    log.exception("vehicle %d failed to update", v.sysid)
            await asyncio.sleep(tick)

    def stop(self) -> None:
        self._stop.set()

    @property
    def stop_event(self) -> asyncio.Event:
        """Set when the fleet is told to stop (other tasks on the loop may wait on it)."""
        return self._stop

    def close(self) -> None:
        for t in self._transports:
            t.close()


def fleet_configs(*, drones: int, flavour, launch_deg: tuple[float, float], seed: int = 0,
                  **vehicle_kwargs) -> list[VehicleConfig]:  # type: ignore[no-untyped-def]
    """One :class:`VehicleConfig` per drone, homes a few metres apart at the launch point."""
    if drones < 1:
        raise InvalidFleet("--drones", f"must be at least 1, got {drones}", "give --drones N >= 1")
    return [VehicleConfig(sysid=i + 1, flavour=flavour, home_deg=h, seed=seed, **vehicle_kwargs)
            for i, h in enumerate(homes_deg(launch_deg, drones))]


class FleetThread:
    """A :class:`MockFleet` on its own asyncio loop in a background thread (tests, notebooks).

    ``with FleetThread(configs, ports=..., clock=ScaledClock(10)) as fleet: ...`` starts it and
    stops it on exit; ``fleet.endpoints`` says where each vehicle listens.
    """

    def __init__(self, configs: Sequence[VehicleConfig], **kwargs) -> None:  # type: ignore[no-untyped-def]
        import threading

        self._configs = configs
        self._kwargs = kwargs
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._main, name="mock-fleet", daemon=True)
        self._loop: asyncio.AbstractEventLoop | None = None
        self.fleet: MockFleet | None = None
        self.error: BaseException | None = None

    def _main(self) -> None:
        async def body() -> None:
            self._loop = asyncio.get_running_loop()
            self.fleet = MockFleet(self._configs, **self._kwargs)
            try:
                await self.fleet.start()
            except BaseException as exc:
                self.error = exc
                self._ready.set()
                raise
            self._ready.set()
            try:
                await self.fleet.run()
            finally:
                self.fleet.close()

        try:
            asyncio.run(body())
        except BaseException as exc:  # reported to the caller by __enter__
            self.error = self.error or exc

    def __enter__(self) -> MockFleet:
        self._thread.start()
        self._ready.wait(10.0)
        if self.error is not None or self.fleet is None:
            raise RuntimeError(f"mock fleet did not start: {self.error!r}")
        return self.fleet

    def __exit__(self, *exc: object) -> None:
        if self._loop is not None and self.fleet is not None:
            self._loop.call_soon_threadsafe(self.fleet.stop)
        self._thread.join(10.0)

    def call(self, fn, *args):  # type: ignore[no-untyped-def]
        """Run ``fn(*args)`` on the fleet's loop thread and return its result."""
        import concurrent.futures

        fut: concurrent.futures.Future = concurrent.futures.Future()

        def go() -> None:
            try:
                fut.set_result(fn(*args))
            except BaseException as exc:
                fut.set_exception(exc)

        assert self._loop is not None
        self._loop.call_soon_threadsafe(go)
        return fut.result(10.0)


def _ephemeral_port_low() -> int:
    """The first port the kernel hands out as an automatic source port (Linux's default 32768)."""
    try:
        with open("/proc/sys/net/ipv4/ip_local_port_range", encoding="ascii") as f:
            return int(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


def free_udp_ports(n: int, host: str = "127.0.0.1") -> int:
    """A base port such that base .. base+n-1 are all free for UDP right now (tests, the demo).

    Chosen below the kernel's ephemeral range: a port in it can be taken by any socket's
    automatic source port between this check and the caller's bind.
    """
    import random
    import socket

    high = max(20000 + n, min(_ephemeral_port_low(), 60000)) - n
    for _ in range(200):
        base = random.randint(20000, high)
        socks = []
        try:
            for k in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind((host, base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise OSError("no free run of UDP ports found")
