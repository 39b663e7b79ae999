"""Fakes for the MAVLink layer's tests: a scripted mission/command responder and an in-memory
autopilot that speaks it over :func:`gcs.link.memory_pair`.

The responder is pure (message in -> replies out) so the state machines can be driven on a
simulated clock; :class:`FakeAutopilot` wraps it in an asyncio task for :class:`Vehicle` tests.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.link import MemoryTransport
from gcs.mission_client import WireItem

ACCEPTED = 0
NO_SPACE = 4


@dataclass
class MissionResponder:
    """An autopilot's mission and command handling, with knobs for every fault."""

    sysid: int = 1
    compid: int = 1
    use_legacy_request: bool = False  # answer with MISSION_REQUEST like ArduPilot
    no_space_answers: int = 0  # refuse this many MISSION_COUNTs with NO_SPACE
    reject_with: int | None = None  # answer the upload's last item with this MAV_MISSION_RESULT
    ack_after_done: int | None = ACCEPTED  # reply to an item that arrives after completion
    drop_in: Callable[[Any], bool] = lambda m: False  # lose a message to the vehicle
    drop_out: Callable[[Any], bool] = lambda m: False  # lose a message from the vehicle
    silent: bool = False
    stored: list[WireItem] = field(default_factory=list)
    command_results: dict[int, deque[int]] = field(default_factory=dict)  # cmd -> results queue
    commands_seen: list[Any] = field(default_factory=list)
    current_seq: int = 0
    _incoming: list[WireItem | None] = field(default_factory=list)
    _receiving: bool = False
    received: list[Any] = field(default_factory=list)

    def handle(self, msg: Any) -> list[Any]:
        self.received.append(msg)
        if self.silent or self.drop_in(msg):
            return []
        out = [r for r in self._handle(msg) if not self.drop_out(r)]
        return out

    def _request(self, seq: int) -> Any:
        if self.use_legacy_request:
            return mavlink.MAVLink_mission_request_message(255, 190, seq, 0)
        return mavlink.MAVLink_mission_request_int_message(255, 190, seq, 0)

    def _ack(self, code: int) -> Any:
        return mavlink.MAVLink_mission_ack_message(255, 190, code, 0)

    def _handle(self, msg: Any) -> list[Any]:  # noqa: C901 - one branch per message kind
        kind = msg.get_type()
        if kind == "MISSION_COUNT":
            if self.no_space_answers > 0:
                self.no_space_answers -= 1
                return [self._ack(NO_SPACE)]
            if msg.count == 0:
                self.stored = []
                return [self._ack(ACCEPTED)]
            self._incoming = [None] * msg.count
            self._receiving = True
            return [self._request(0)]
        if kind == "MISSION_ITEM_INT":
            if not self._receiving:
                return [] if self.ack_after_done is None else [self._ack(self.ack_after_done)]
            expected = next(i for i, w in enumerate(self._incoming) if w is None)
            if msg.seq != expected:
                return [self._request(expected)]  # lost item or duplicate: ask again
            self._incoming[msg.seq] = WireItem.from_message(msg)
            if msg.seq + 1 < len(self._incoming):
                return [self._request(msg.seq + 1)]
            if self.reject_with is not None:
                self._receiving = False
                return [self._ack(self.reject_with)]
            self.stored = [w for w in self._incoming if w is not None]
            self._receiving = False
            return [self._ack(ACCEPTED)]
        if kind == "MISSION_REQUEST_LIST":
            return [mavlink.MAVLink_mission_count_message(255, 190, len(self.stored), 0)]
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if not 0 <= msg.seq < len(self.stored):
                return [self._ack(13)]  # MAV_MISSION_INVALID_SEQUENCE
            w = self.stored[msg.seq]
            if kind == "MISSION_REQUEST":
                return [mavlink.MAVLink_mission_item_message(
                    255, 190, w.seq, 3 if w.frame == 6 else w.frame, w.command, 0,
                    w.autocontinue, w.param1, w.param2, w.param3, w.param4, w.x / 1e7,
                    w.y / 1e7, w.z, 0)]
            return [w.to_message(255, 190)]
        if kind == "MISSION_CLEAR_ALL":
            self.stored = []
            return [self._ack(ACCEPTED)]
        if kind == "MISSION_SET_CURRENT":
            if msg.seq < len(self.stored):
                self.current_seq = msg.seq
            return [mavlink.MAVLink_mission_current_message(self.current_seq, len(self.stored))]
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self.commands_seen.append(msg)
            results = self.command_results.get(msg.command)
            result = results.popleft() if results else ACCEPTED
            if results is not None and not results:
                del self.command_results[msg.command]
            if result is None:  # scripted silence
                return []
            replies = [mavlink.MAVLink_command_ack_message(msg.command, result)]
            return replies + self.on_command(msg, result)
        return []

    def on_command(self, msg: Any, result: int) -> list[Any]:
        """Hook for :class:`FakeAutopilot` to change state on an accepted command."""
        return []


def drive(tx: Any, vehicle: MissionResponder, *, latency_s: float = 0.01,
          limit_s: float = 300.0) -> float:
    """Run a transaction against a responder on a simulated clock; the end time."""
    now = 0.0
    to_vehicle: deque[Any] = deque(tx.start(now))
    while not tx.done:
        assert now < limit_s, "transaction never finished"
        if to_vehicle:
            replies = vehicle.handle(to_vehicle.popleft())
            now += latency_s
            for reply in replies:
                to_vehicle.extend(tx.on_message(reply, now))
        else:
            now = max(now, tx.deadline_s)
        if not tx.done and now >= tx.deadline_s:
            to_vehicle.extend(tx.on_tick(now))
    for msg in to_vehicle:  # what the finishing step still sends (a download's final ACK)
        vehicle.handle(msg)
    return now


class FakeAutopilot(MissionResponder):
    """An in-memory autopilot: heartbeats, position, modes, arming with refusals, missions."""

    def __init__(self, transport: MemoryTransport, *, autopilot: int = 3, sysid: int = 1,
                 refuse_arm: int = 0, heartbeat_period_s: float = 0.05, **kw: Any) -> None:
        super().__init__(sysid=sysid, **kw)
        self.transport = transport
        self.autopilot = autopilot
        self.refuse_arm = refuse_arm
        self.heartbeat_period_s = heartbeat_period_s
        self.armed = False
        self.custom_mode = 0
        self.lat_deg, self.lon_deg, self.alt_rel_m = -33.9, 151.2, 0.0
        self.streaming = False
        self.position_targets: list[Any] = []
        self.users = 0
        self.boot_ms = 0
        self._mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self._tasks: list[asyncio.Task[None]] = []
        self.heartbeats = True

    def start(self) -> FakeAutopilot:
        self._tasks = [asyncio.create_task(self._rx()), asyncio.create_task(self._tx())]
        return self

    async def stop(self) -> None:
        for t in self._tasks:
            t.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t

    def send(self, msg: Any) -> None:
        if self.drop_out(msg):
            return
        buf = msg.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        self.transport.send(buf)

    async def _rx(self) -> None:
        parser = mavlink.MAVLink(None)
        while True:
            data = await self.transport.recv()
            for msg in parser.parse_buffer(data) or ():
                if msg.get_type() == "SET_POSITION_TARGET_GLOBAL_INT":
                    self.position_targets.append(msg)
                elif msg.get_type() == "REQUEST_DATA_STREAM":
                    self.streaming = True
                if getattr(msg, "target_system", self.sysid) not in (0, self.sysid):
                    continue
                self.received.append(msg)
                if self.silent or self.drop_in(msg):
                    continue
                for reply in self._handle(msg):
                    self.send(reply)

    async def _tx(self) -> None:
        while True:
            self.boot_ms += int(self.heartbeat_period_s * 1000)
            if self.heartbeats and not self.silent:
                base = 1 | (128 if self.armed else 0)
                self.send(mavlink.MAVLink_heartbeat_message(2, self.autopilot, base,
                                                            self.custom_mode, 4, 3))
                if self.streaming:
                    self.send(mavlink.MAVLink_global_position_int_message(
                        self.boot_ms, round(self.lat_deg * 1e7), round(self.lon_deg * 1e7),
                        round((20 + self.alt_rel_m) * 1000), round(self.alt_rel_m * 1000),
                        100, -50, 0, 9000))
                    self.send(mavlink.MAVLink_mission_current_message(self.current_seq,
                                                                      len(self.stored)))
            await asyncio.sleep(self.heartbeat_period_s)

    def on_command(self, msg: Any, result: int) -> list[Any]:
        if msg.command == 511:
            self.streaming = True
        if result != ACCEPTED:
            return []
        if msg.command == 400:
            self.armed = msg.param1 == 1
        elif msg.command == 176:
            if self.autopilot == 12:
                self.custom_mode = (int(msg.param2) << 16) | (int(msg.param3) << 24)
            else:
                self.custom_mode = int(msg.param2)
        elif msg.command == 22:
            self.alt_rel_m = msg.param7 if self.autopilot == 3 else msg.param7 - 20
        elif msg.command == 192:
            self.lat_deg, self.lon_deg = msg.x / 1e7, msg.y / 1e7
        return []

    def _handle(self, msg: Any) -> list[Any]:
        if msg.get_type() == "COMMAND_LONG" and msg.command == 400 and msg.param1 == 1 \
                and self.refuse_arm > 0:
            self.refuse_arm -= 1
            self.commands_seen.append(msg)
            self.send(mavlink.MAVLink_statustext_message(3, b"PreArm: EKF not ready"))
            return [mavlink.MAVLink_command_ack_message(400, 4)]  # MAV_RESULT_FAILED
        return super()._handle(msg)
