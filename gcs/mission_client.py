"""Mission transfer (MAVLink mission protocol) as pure state machines fed ``(message, now_s)``.

Each transaction is driven the same way: :meth:`start` gives the first messages to send;
every message from the vehicle goes to :meth:`on_message` and, whenever ``now_s`` passes
:attr:`deadline_s`, :meth:`on_tick` is called; both return the messages to send next. When
:attr:`done` is true, :meth:`result` returns the outcome or raises. No clocks, sockets or
sleeps in here: ``now_s`` is the caller's monotonic (or vehicle) clock, timeouts and retry
counts come from :class:`mission.config.MavlinkConfig` (spec defaults 1.5 s, 0.25 s, 5).

The codec turns :class:`mission.mission_items.MissionItem` values into MISSION_ITEM_INT
fields (lat/lon int x1e7, nav items in MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, DO items in
MAV_FRAME_MISSION) and back, and adds/strips ArduPilot's home item at seq 0, so callers never
see it.
"""

from __future__ import annotations

import enum
import logging
import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.config import MavlinkConfig
from mission.errors import UploadRejected, UploadTimeout
from mission.mission_items import (
    FRAME_GLOBAL,
    FRAME_GLOBAL_RELATIVE_ALT,
    FRAME_MISSION,
    NAV_COMMANDS,
    NAV_RETURN_TO_LAUNCH,
    NAV_WAYPOINT,
    MissionItem,
)

log = logging.getLogger(__name__)

Message = Any  # pymavlink MAVLink_message

MAV_MISSION_TYPE_MISSION = 0
MAV_MISSION_ACCEPTED = 0
MAV_MISSION_ERROR = 1
MAV_MISSION_NO_SPACE = 4
MAV_MISSION_INVALID_SEQUENCE = 13
MAV_MISSION_OPERATION_CANCELLED = 15
# MAV_FRAME *_INT variants, used on the wire with MISSION_ITEM_INT
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
_TO_INT_FRAME = {FRAME_GLOBAL: FRAME_GLOBAL_INT,
                 FRAME_GLOBAL_RELATIVE_ALT: FRAME_GLOBAL_RELATIVE_ALT_INT}
_FROM_INT_FRAME = {v: k for k, v in _TO_INT_FRAME.items()}
_F32 = struct.Struct("<f")


def mission_result_name(code: int) -> str:
    """``MAV_MISSION_NO_SPACE`` for 4, etc.; the number itself if the dialect does not know it."""
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(code)
    return entry.name if entry is not None else f"MAV_MISSION_RESULT {code}"


def _f32(value: float) -> float:
    """The value as it survives a float32 MAVLink field (NaN stays NaN)."""
    return float(_F32.unpack(_F32.pack(value))[0])


@dataclass(frozen=True, kw_only=True)
class WireItem:
    """A MISSION_ITEM_INT's fields (seq is the wire sequence number, home included)."""

    seq: int
    frame: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0  # lat x1e7 (or a local x for non-global frames)
    y: int = 0  # lon x1e7
    z: float = 0.0
    autocontinue: int = 1
    current: int = 0

    def to_message(self, target_system: int, target_component: int) -> Message:
        return mavlink.MAVLink_mission_item_int_message(
            target_system, target_component, self.seq, self.frame, self.command, self.current,
            self.autocontinue, self.param1, self.param2, self.param3, self.param4, self.x, self.y,
            self.z, MAV_MISSION_TYPE_MISSION)

    @classmethod
    def from_message(cls, msg: Message) -> WireItem:
        """From a MISSION_ITEM_INT, or a legacy MISSION_ITEM (float degrees)."""
        if msg.get_type() == "MISSION_ITEM":
            frame = _TO_INT_FRAME.get(msg.frame, msg.frame)
            x, y = round(msg.x * 1e7), round(msg.y * 1e7)
        else:
            frame, x, y = msg.frame, int(msg.x), int(msg.y)
        return cls(seq=msg.seq, frame=frame, command=msg.command, param1=msg.param1,
                   param2=msg.param2, param3=msg.param3, param4=msg.param4, x=x, y=y,
                   z=float(msg.z), autocontinue=msg.autocontinue, current=msg.current)


def encode_item(item: MissionItem, seq: int) -> WireItem:
    """Degrees -> int x1e7; nav items in GLOBAL_RELATIVE_ALT_INT (6), DO items in MISSION (2)."""
    if item.is_nav or item.frame in _TO_INT_FRAME:
        frame = _TO_INT_FRAME.get(item.frame, item.frame)
    else:
        frame = FRAME_MISSION
    return WireItem(seq=seq, frame=frame, command=item.command, param1=_f32(item.param1),
                    param2=_f32(item.param2), param3=_f32(item.param3),
                    param4=_f32(item.param4), x=round(item.lat_deg * 1e7),
                    y=round(item.lon_deg * 1e7), z=_f32(item.alt_m),
                    autocontinue=int(item.autocontinue))


def decode_item(wire: WireItem) -> MissionItem:
    return MissionItem(command=wire.command, frame=_FROM_INT_FRAME.get(wire.frame, wire.frame),
                       param1=wire.param1, param2=wire.param2, param3=wire.param3,
                       param4=wire.param4, lat_deg=wire.x / 1e7, lon_deg=wire.y / 1e7,
                       alt_m=wire.z, autocontinue=bool(wire.autocontinue))


def home_item(home_deg: tuple[float, float, float] | None = None) -> WireItem:
    """ArduPilot's seq 0: home as an absolute waypoint (it ignores it on upload)."""
    lat, lon, alt = home_deg if home_deg is not None else (0.0, 0.0, 0.0)
    return WireItem(seq=0, frame=FRAME_GLOBAL_INT, command=NAV_WAYPOINT, x=round(lat * 1e7),
                    y=round(lon * 1e7), z=_f32(alt))


def encode_mission(items: Sequence[MissionItem], *, home_at_zero: bool,
                   home_deg: tuple[float, float, float] | None = None) -> list[WireItem]:
    """Wire items for an upload; ArduPilot (``home_at_zero``) gets a home item first."""
    offset = 1 if home_at_zero else 0
    wire = [home_item(home_deg)] if home_at_zero else []
    wire.extend(encode_item(item, seq + offset) for seq, item in enumerate(items))
    return wire


def decode_mission(wire: Sequence[WireItem], *, home_at_zero: bool) -> list[MissionItem]:
    """Caller's items from a download: ArduPilot's seq 0 (home) is dropped."""
    body = wire[1:] if home_at_zero else wire
    return [decode_item(w) for w in body]


def _param_same(a: float, b: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return True  # an unset (NaN) parameter may come back as 0 or as the default
    return _f32(a) == _f32(b)


# Commands whose x/y/z are a place; every other item's frame and x/y/z carry no meaning
# (ArduPilot downloads DO items in frame 0 and RTL with zeros whatever was uploaded).
_POSITIONAL = NAV_COMMANDS - {NAV_RETURN_TO_LAUNCH}


def same_mission(sent: Sequence[MissionItem], got: Sequence[MissionItem]) -> bool:
    """Whether a downloaded mission means what was uploaded, at wire precision.

    Compares what the autopilot will do, not the bytes it echoes: commands, autocontinue and
    every parameter that was set (not NaN; an unset one may come back as 0 or a default);
    for items that go somewhere, the frame (``*_INT`` or not), lat/lon (int x1e7) and the
    altitude (float32, to 1 cm: ArduPilot stores centimetres). A DO item's frame and its
    unused x/y/z are ignored.
    """
    if len(sent) != len(got):
        return False
    for i, (a, b) in enumerate(zip(sent, got, strict=True)):
        wa, wb = encode_item(a, i), encode_item(b, i)
        if (wa.command, wa.autocontinue) != (wb.command, wb.autocontinue):
            return False
        if wa.command in _POSITIONAL and ((wa.frame, wa.x, wa.y) != (wb.frame, wb.x, wb.y)
                                          or abs(wa.z - wb.z) > 0.01):
            return False
        if not all(_param_same(x, y) for x, y in zip(a.params, b.params, strict=True)):
            return False
    return True


class UploadStatus(enum.Enum):
    ACCEPTED = "accepted"  # the vehicle sent MISSION_ACK(ACCEPTED)
    ACK_LOST = "ack_lost"  # every item went out but no final ACK came: confirm by download


class _Transaction:
    """Common driving logic: a deadline, a retry counter, a terminal result or error."""

    accepts: frozenset[str] = frozenset()

    def __init__(self, *, target_system: int, target_component: int,
                 config: MavlinkConfig) -> None:
        self.target_system = target_system
        self.target_component = target_component
        self.config = config
        self.deadline_s = math.inf
        self.done = False
        self.retries_used = 0
        self._tries = 0
        self._error: Exception | None = None
        self._result: Any = None

    @property
    def vehicle(self) -> str:
        return f"vehicle {self.target_system}"

    def _arm(self, now_s: float, timeout_s: float, *, fresh: bool) -> None:
        if fresh:
            self._tries = 0
        self.deadline_s = now_s + timeout_s

    def _retry(self, now_s: float, timeout_s: float) -> bool:
        """Count one retry; False (and the transaction failed) when they are used up."""
        self._tries += 1
        self.retries_used += 1
        if self._tries > self.config.mission_retries:
            return False
        self.deadline_s = now_s + timeout_s
        return True

    def _finish(self, result: Any = None) -> list[Message]:
        self.done, self._result, self.deadline_s = True, result, math.inf
        return []

    def _fail(self, error: Exception) -> list[Message]:
        self.done, self._error, self.deadline_s = True, error, math.inf
        return []

    def result(self) -> Any:
        if not self.done:
            raise RuntimeError("transaction still running")
        if self._error is not None:
            raise self._error
        return self._result

    def start(self, now_s: float) -> list[Message]:
        raise NotImplementedError

    def on_message(self, msg: Message, now_s: float) -> list[Message]:
        raise NotImplementedError

    def on_tick(self, now_s: float) -> list[Message]:
        raise NotImplementedError

    def _is_mission(self, msg: Message) -> bool:
        return getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION) == MAV_MISSION_TYPE_MISSION


class MissionUpload(_Transaction):
    """MISSION_COUNT -> answer each MISSION_REQUEST_INT / MISSION_REQUEST -> MISSION_ACK.

    A NO_SPACE answer to MISSION_COUNT (an autopilot still booting) is retried after the
    mission timeout; an OPERATION_CANCELLED mid-transfer (the vehicle's own timeouts ran out)
    starts the transfer over, at most ``mission_retries`` times. Any other error ACK ends in
    :class:`UploadRejected` naming the result; running out of retries before the last item
    went out ends in :class:`UploadTimeout`; a lost final ACK ends in
    :attr:`UploadStatus.ACK_LOST` (the caller confirms by download).
    """

    accepts = frozenset({"MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"})

    def __init__(self, wire: Sequence[WireItem], *, target_system: int, target_component: int,
                 config: MavlinkConfig) -> None:
        super().__init__(target_system=target_system, target_component=target_component,
                         config=config)
        self.wire = list(wire)
        self._phase = "count"  # count -> items -> ack
        self._last_sent: int | None = None
        self.requested: set[int] = set()
        self.no_space_answers = 0
        self._waiting_out_no_space = False
        self.restarts = 0
        self._stray_error: int | None = None
        # an error answer to the last item taken as the repeat's (ACK_LOST): named if the
        # download then shows the mission was not stored after all
        self.last_item_answer: int | None = None
        self.counts_sent = 0  # MISSION_COUNTs of the current transfer (since the last restart)

    @property
    def progressed(self) -> bool:
        """Whether the vehicle requested any item (worth another attempt after a timeout)."""
        return bool(self.requested)

    def _count(self) -> Message:
        self.counts_sent += 1
        return mavlink.MAVLink_mission_count_message(self.target_system, self.target_component,
                                                     len(self.wire), MAV_MISSION_TYPE_MISSION)

    def start(self, now_s: float) -> list[Message]:
        self._arm(now_s, self.config.mission_timeout_s, fresh=True)
        return [self._count()]

    def _item(self, seq: int) -> Message:
        self._last_sent = seq
        return self.wire[seq].to_message(self.target_system, self.target_component)

    def on_message(self, msg: Message, now_s: float) -> list[Message]:
        if self.done or not self._is_mission(msg):
            return []
        kind = msg.get_type()
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            seq = msg.seq
            if not 0 <= seq < len(self.wire):
                log.warning("%s requested item %d of %d; ignored", self.vehicle, seq,
                            len(self.wire))
                return []
            fresh = seq not in self.requested
            self.requested.add(seq)
            self._phase = "ack" if seq == len(self.wire) - 1 else "items"
            timeout = (self.config.mission_timeout_s if self._phase == "ack"
                       else self.config.mission_item_timeout_s)
            self._arm(now_s, timeout, fresh=fresh)
            return [self._item(seq)]
        if kind == "MISSION_ACK":
            return self._on_ack(msg.type, now_s)
        return []

    def _on_ack(self, code: int, now_s: float) -> list[Message]:
        if code == MAV_MISSION_ACCEPTED:
            if len(self.requested) == len(self.wire):
                return self._finish(UploadStatus.ACCEPTED)
            return self._fail(UploadRejected(
                "mission upload", f"{self.vehicle} accepted after only {len(self.requested)} "
                f"of {len(self.wire)} items", "upload again; check the autopilot's logs"))
        if code == MAV_MISSION_OPERATION_CANCELLED and self._phase != "count":
            # the vehicle gave up on the transfer (its own timeouts): start it over
            self.restarts += 1
            if self.restarts > self.config.mission_retries:
                return self._fail(UploadTimeout(
                    "mission upload", f"{self.vehicle} cancelled the transfer "
                    f"{self.restarts} times", "check the link quality and retry"))
            log.info("%s cancelled the upload; starting over", self.vehicle)
            self._phase, self._last_sent = "count", None
            self.requested.clear()
            self.counts_sent = 0
            self._arm(now_s, self.config.mission_timeout_s, fresh=True)
            return [self._count()]
        if self._phase == "ack" and (self._tries > 0 or code == MAV_MISSION_ERROR):
            # an error after the last item went out twice (resent by us, or duplicated by the
            # link): the vehicle may have committed the upload and refused the repeat
            # (ArduPilot answers it MAV_MISSION_ERROR, its ACCEPTED lost or overtaken); a
            # download decides
            log.info("%s answered %s to a repeated last item", self.vehicle,
                     mission_result_name(code))
            self.last_item_answer = code
            return self._finish(UploadStatus.ACK_LOST)
        if code == MAV_MISSION_ERROR and self._phase == "items" and self.counts_sent > 1:
            # PX4's answer to a resent count that arrived once it was past item 0 ("WPM: REJ.
            # CMD: Busy"): it keeps the transfer open and goes on requesting (measured on SITL)
            log.info("%s refused a resent MISSION_COUNT mid-transfer; going on", self.vehicle)
            self._stray_error = code
            return []
        if code == MAV_MISSION_INVALID_SEQUENCE and self._phase != "count":
            # ArduPilot's answer to a repeated item it already has (our resend crossed its
            # next request); the transfer stays open and its next request follows
            log.info("%s refused a repeated item (MAV_MISSION_INVALID_SEQUENCE); going on",
                     self.vehicle)
            return []
        if self._phase == "count" and (self.restarts or self._tries) and (
                code != MAV_MISSION_NO_SPACE):
            # Not an answer to this count: to an item of a transfer the vehicle cancelled
            # (our replies to its queued requests crossed the cancel: ArduPilot answers
            # MAV_MISSION_ERROR), or to a count resent while the vehicle was already busy
            # with the first (PX4: "WPM: REJ. CMD: Busy"). Both seen on a starved machine;
            # the vehicle's requests, or the count's own timeout, decide.
            log.info("%s answered %s to a stray message of the upload; ignored",
                     self.vehicle, mission_result_name(code))
            self._stray_error = code
            return []
        if code == MAV_MISSION_NO_SPACE and self._phase == "count":
            self.no_space_answers += 1
            if not self._retry(now_s, self.config.mission_timeout_s):
                return self._fail(UploadRejected(
                    "mission upload", f"{self.vehicle} answered MAV_MISSION_NO_SPACE to "
                    f"{self.no_space_answers} MISSION_COUNTs of {len(self.wire)} items",
                    "wait for the autopilot to finish booting or shorten the mission"))
            self._waiting_out_no_space = True
            return []  # resend the count when the deadline passes
        return self._fail(UploadRejected(
            "mission upload", f"{self.vehicle} answered {mission_result_name(code)}",
            "fix the mission for this autopilot and upload again"))

    def on_tick(self, now_s: float) -> list[Message]:
        if self.done or now_s < self.deadline_s:
            return []
        if self._phase == "count":
            if self._waiting_out_no_space:
                self._waiting_out_no_space = False
                self._arm(now_s, self.config.mission_timeout_s, fresh=False)
                return [self._count()]
            if not self._retry(now_s, self.config.mission_timeout_s):
                said = ("" if self._stray_error is None
                        else f" (it answered {mission_result_name(self._stray_error)})")
                return self._fail(UploadTimeout(
                    "mission upload", f"{self.vehicle} never requested an item after "
                    f"{self._tries} MISSION_COUNTs{said}",
                    "check the link and the target system id"))
            return [self._count()]
        timeout = (self.config.mission_timeout_s if self._phase == "ack"
                   else self.config.mission_item_timeout_s)
        if not self._retry(now_s, timeout):
            if self._phase == "ack":
                return self._finish(UploadStatus.ACK_LOST)
            return self._fail(UploadTimeout(
                "mission upload", f"{self.vehicle} stopped answering after requesting "
                f"{len(self.requested)} of {len(self.wire)} items", "check the link and retry"))
        assert self._last_sent is not None
        return [self._item(self._last_sent)]


class MissionDownload(_Transaction):
    """MISSION_REQUEST_LIST -> MISSION_COUNT -> request every item -> send MISSION_ACK."""

    accepts = frozenset({"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK"})

    def __init__(self, *, target_system: int, target_component: int, config: MavlinkConfig,
                 resume: MissionDownload | None = None) -> None:
        super().__init__(target_system=target_system, target_component=target_component,
                         config=config)
        self.count: int | None = None
        self.items: dict[int, WireItem] = {}
        # items already fetched by a download that timed out, kept if the count still matches
        self._resume_count = resume.count if resume is not None else None
        self._resume_items = dict(resume.items) if resume is not None else {}

    @property
    def progressed(self) -> bool:
        """Whether the vehicle answered at all (worth another attempt after a timeout)."""
        return self.count is not None

    def _request_list(self) -> Message:
        return mavlink.MAVLink_mission_request_list_message(
            self.target_system, self.target_component, MAV_MISSION_TYPE_MISSION)

    def _request(self, seq: int) -> Message:
        return mavlink.MAVLink_mission_request_int_message(
            self.target_system, self.target_component, seq, MAV_MISSION_TYPE_MISSION)

    def _ack(self) -> Message:
        return mavlink.MAVLink_mission_ack_message(self.target_system, self.target_component,
                                                   MAV_MISSION_ACCEPTED, MAV_MISSION_TYPE_MISSION)

    def start(self, now_s: float) -> list[Message]:
        self._arm(now_s, self.config.mission_timeout_s, fresh=True)
        return [self._request_list()]

    def _next(self, now_s: float, *, fresh: bool) -> list[Message]:
        assert self.count is not None
        seq = len(self.items)
        if seq >= self.count:
            self._finish([self.items[i] for i in range(self.count)])
            return [self._ack()]
        self._arm(now_s, self.config.mission_item_timeout_s, fresh=fresh)
        return [self._request(seq)]

    def on_message(self, msg: Message, now_s: float) -> list[Message]:
        if self.done or not self._is_mission(msg):
            return []
        kind = msg.get_type()
        if kind == "MISSION_COUNT":
            if self.count is None:
                self.count = msg.count
                if msg.count == self._resume_count:
                    self.items = self._resume_items
                return self._next(now_s, fresh=True)
            return []  # a duplicate answer to a resent request list
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM") and self.count is not None:
            if msg.seq != len(self.items):
                return []  # a late duplicate
            self.items[msg.seq] = WireItem.from_message(msg)
            return self._next(now_s, fresh=True)
        if kind == "MISSION_ACK" and msg.type in (MAV_MISSION_ERROR,
                                                   MAV_MISSION_INVALID_SEQUENCE):
            # ArduPilot's late answer to a repeat of the upload's items (a link that
            # duplicates or reorders): not about this download, whose own timeouts decide
            log.info("%s: %s during a download; ignored", self.vehicle,
                     mission_result_name(msg.type))
            return []
        if kind == "MISSION_ACK" and msg.type != MAV_MISSION_ACCEPTED:
            return self._fail(UploadRejected(
                "mission download", f"{self.vehicle} answered {mission_result_name(msg.type)}",
                "retry the download"))
        return []

    def on_tick(self, now_s: float) -> list[Message]:
        if self.done or now_s < self.deadline_s:
            return []
        if self.count is None:
            if not self._retry(now_s, self.config.mission_timeout_s):
                return self._fail(UploadTimeout(
                    "mission download", f"{self.vehicle} never answered MISSION_REQUEST_LIST",
                    "check the link and the target system id"))
            return [self._request_list()]
        if not self._retry(now_s, self.config.mission_item_timeout_s):
            return self._fail(UploadTimeout(
                "mission download", f"{self.vehicle} stopped sending items after "
                f"{len(self.items)} of {self.count}", "check the link and retry"))
        return [self._request(len(self.items))]


class MissionClear(_Transaction):
    """MISSION_CLEAR_ALL -> MISSION_ACK."""

    accepts = frozenset({"MISSION_ACK"})

    def _clear(self) -> Message:
        return mavlink.MAVLink_mission_clear_all_message(
            self.target_system, self.target_component, MAV_MISSION_TYPE_MISSION)

    def start(self, now_s: float) -> list[Message]:
        self._arm(now_s, self.config.mission_timeout_s, fresh=True)
        return [self._clear()]

    def on_message(self, msg: Message, now_s: float) -> list[Message]:
        if self.done or not self._is_mission(msg) or msg.get_type() != "MISSION_ACK":
            return []
        if msg.type == MAV_MISSION_ACCEPTED:
            return self._finish(None)
        return self._fail(UploadRejected(
            "mission clear", f"{self.vehicle} answered {mission_result_name(msg.type)}",
            "retry; some autopilots refuse while flying a mission"))

    def on_tick(self, now_s: float) -> list[Message]:
        if self.done or now_s < self.deadline_s:
            return []
        if not self._retry(now_s, self.config.mission_timeout_s):
            return self._fail(UploadTimeout(
                "mission clear", f"{self.vehicle} never acknowledged MISSION_CLEAR_ALL",
                "check the link"))
        return [self._clear()]


class MissionSetCurrent(_Transaction):
    """MISSION_SET_CURRENT(seq) until MISSION_CURRENT reports that seq (wire numbering)."""

    accepts = frozenset({"MISSION_CURRENT"})

    def __init__(self, seq: int, *, target_system: int, target_component: int,
                 config: MavlinkConfig) -> None:
        super().__init__(target_system=target_system, target_component=target_component,
                         config=config)
        self.seq = seq

    def _set(self) -> Message:
        return mavlink.MAVLink_mission_set_current_message(self.target_system,
                                                           self.target_component, self.seq)

    def start(self, now_s: float) -> list[Message]:
        self._arm(now_s, self.config.mission_timeout_s, fresh=True)
        return [self._set()]

    def on_message(self, msg: Message, now_s: float) -> list[Message]:
        if not self.done and msg.get_type() == "MISSION_CURRENT" and msg.seq == self.seq:
            return self._finish(self.seq)
        return []

    def on_tick(self, now_s: float) -> list[Message]:
        if self.done or now_s < self.deadline_s:
            return []
        if not self._retry(now_s, self.config.mission_timeout_s):
            return self._fail(UploadTimeout(
                "mission set current", f"{self.vehicle} never reported item {self.seq} "
                "as current", "check the item exists and the link"))
        return [self._set()]
