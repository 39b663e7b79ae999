"""The MAVLink mission protocol, vehicle side, as a pure state machine.

Fed ``(message, source, now_s)`` and ticked with ``now_s`` (vehicle seconds); returns the
messages to send, each addressed with ``target_system`` / ``target_component`` so the vehicle
routes it to the link its partner was heard on. Follows https://mavlink.io/en/services/mission.html:

- upload: MISSION_COUNT -> MISSION_REQUEST_INT (MISSION_REQUEST in the ArduPilot flavour) per
  item -> MISSION_ACK after the last item only; items out of sequence are dropped and the
  expected one re-requested; a request unanswered for ``item_timeout_s`` is re-sent, at most
  ``retries`` times in a row, then the upload is cancelled (MISSION_ACK OPERATION_CANCELLED);
- a failed or cancelled upload never replaces the stored mission when the flavour's upload is
  atomic (PX4); ArduPilot writes items as they arrive;
- a repeated last item after the ACK gets the ACK again (the client missed it);
- download: MISSION_REQUEST_LIST -> MISSION_COUNT, MISSION_REQUEST(_INT) -> MISSION_ITEM_INT
  (always the INT form, also for a legacy MISSION_REQUEST), a seq out of range ->
  MISSION_ACK INVALID_SEQUENCE; ArduPilot answers from its storage form (float frames, DO
  items in frame 0, NaN as 0, ``current`` 0), PX4 as uploaded but a waypoint's NaN param3 as 0;
- ArduPilot refuses NaN parameters except where the command allows one (param4, the yaw, of
  NAV_WAYPOINT / LAND / TAKEOFF: MAV_MISSION_INVALID_PARAMn); PX4 refuses DO items in a
  global frame (MAV_MISSION_UNSUPPORTED: they go in MAV_FRAME_MISSION);
- MISSION_CLEAR_ALL, MISSION_COUNT 0 (clear), MISSION_WRITE_PARTIAL_LIST (ArduPilot);
- fence and rally: an empty list is accepted, anything else gets NO_SPACE;
- every error gets its MAV_MISSION_RESULT: NO_SPACE, INVALID_SEQUENCE, UNSUPPORTED_FRAME,
  UNSUPPORTED (command), INVALID_PARAM5_X / INVALID_PARAM6_Y (latitude / longitude out of range),
  DENIED (busy with another partner), UNSUPPORTED (mission type).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mav

from sitl_mock.mock.flavours import Flavour

log = logging.getLogger(__name__)

MISSION, FENCE, RALLY, ALL = 0, 1, 2, 255

SUPPORTED_FRAMES = frozenset({
    mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_MISSION, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mav.MAV_FRAME_GLOBAL_INT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mav.MAV_FRAME_GLOBAL_TERRAIN_ALT, mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
})
GLOBAL_FRAMES = SUPPORTED_FRAMES - {mav.MAV_FRAME_MISSION}
_FLOAT_LATLON_FRAMES = frozenset({mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                  mav.MAV_FRAME_GLOBAL_TERRAIN_ALT})
# commands whose x/y are a position
POSITION_COMMANDS = frozenset({
    mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_LOITER_UNLIM, mav.MAV_CMD_NAV_LOITER_TURNS,
    mav.MAV_CMD_NAV_LOITER_TIME, mav.MAV_CMD_NAV_LAND, mav.MAV_CMD_NAV_TAKEOFF,
    mav.MAV_CMD_NAV_LOITER_TO_ALT, mav.MAV_CMD_NAV_SPLINE_WAYPOINT,
})
SUPPORTED_COMMANDS = POSITION_COMMANDS | frozenset({
    mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, mav.MAV_CMD_DO_CHANGE_SPEED, mav.MAV_CMD_DO_JUMP,
    mav.MAV_CMD_NAV_DELAY, mav.MAV_CMD_CONDITION_DELAY, mav.MAV_CMD_CONDITION_YAW,
    mav.MAV_CMD_DO_SET_HOME, mav.MAV_CMD_DO_SET_ROI_LOCATION, mav.MAV_CMD_DO_SET_ROI_NONE,
    mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST, mav.MAV_CMD_DO_DIGICAM_CONTROL,
    mav.MAV_CMD_DO_MOUNT_CONTROL, mav.MAV_CMD_IMAGE_START_CAPTURE,
    mav.MAV_CMD_IMAGE_STOP_CAPTURE, mav.MAV_CMD_VIDEO_START_CAPTURE,
    mav.MAV_CMD_VIDEO_STOP_CAPTURE, mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
    mav.MAV_CMD_NAV_VTOL_TAKEOFF, mav.MAV_CMD_NAV_VTOL_LAND,
})


@dataclass(frozen=True, kw_only=True)
class MissionTiming:
    """Spec defaults (mavlink.io mission protocol): 1500 ms, 250 ms per item, 5 retries."""

    timeout_s: float = 1.5
    item_timeout_s: float = 0.25
    retries: int = 5


@dataclass(frozen=True, kw_only=True)
class StoredItem:
    """One mission item exactly as uploaded (MISSION_ITEM_INT fields; x/y are deg * 1e7)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = MISSION

    @property
    def lat_deg(self) -> float:
        return self.x / 1e7

    @property
    def lon_deg(self) -> float:
        return self.y / 1e7


Source = tuple[int, int]  # (sysid, compid) of the sender


@dataclass
class _Upload:
    partner: Source
    mission_type: int
    count: int  # items expected in total (end index + 1 for a partial write)
    expected: int
    items: list[StoredItem]
    last_request_s: float
    retries: int = 0
    partial: bool = False


@dataclass
class _Done:
    partner: Source
    mission_type: int
    last_seq: int


def home_item(lat_deg: float, lon_deg: float, alt_amsl_m: float) -> StoredItem:
    """ArduPilot's item 0: home as a NAV_WAYPOINT in the GLOBAL frame (altitude AMSL)."""
    return StoredItem(seq=0, frame=mav.MAV_FRAME_GLOBAL, command=mav.MAV_CMD_NAV_WAYPOINT,
                      current=0, autocontinue=1, param1=0.0, param2=0.0, param3=0.0,
                      param4=0.0, x=round(lat_deg * 1e7), y=round(lon_deg * 1e7),
                      z=float(alt_amsl_m))


class MissionServer:
    """The vehicle's side of the mission protocol for one system id."""

    def __init__(self, *, sysid: int, flavour: Flavour, compid: int = 1,
                 timing: MissionTiming | None = None,
                 home: StoredItem | None = None, boot_s: float = 0.0) -> None:
        self.sysid = sysid
        self.compid = compid
        self.flavour = flavour
        self.timing = timing or MissionTiming()
        self.stored: dict[int, list[StoredItem]] = {MISSION: [], FENCE: [], RALLY: []}
        self.home = home or home_item(0.0, 0.0, 0.0)
        if flavour.home_at_item0:
            self.stored[MISSION] = [self.home]
        self.current_seq = self.first_seq
        self.version = 0  # bumped whenever the stored mission changes
        self.boot_s = boot_s  # vehicle time of boot (the ArduPilot NO_SPACE quirk)
        self._boot_quirk_used = False
        self._up: _Upload | None = None
        self._done: _Done | None = None

    # ------------------------------------------------------------------ queries
    @property
    def first_seq(self) -> int:
        """The first item a mission run starts at (1 where item 0 is home)."""
        return 1 if self.flavour.home_at_item0 else 0

    @property
    def items(self) -> list[StoredItem]:
        return self.stored[MISSION]

    @property
    def has_mission(self) -> bool:
        return len(self.items) > self.first_seq

    @property
    def uploading(self) -> bool:
        return self._up is not None

    def set_home(self, home: StoredItem) -> None:
        self.home = home
        if self.flavour.home_at_item0 and self.items:
            self.items[0] = home

    def load(self, items: list[StoredItem]) -> None:
        """Store a mission directly, as if uploaded (tests and benchmarks)."""
        self._up = None
        self._store(MISSION, list(items))

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the current item; False if it does not exist."""
        if not self.first_seq <= seq < len(self.items):
            return False
        self.current_seq = seq
        return True

    # ------------------------------------------------------------------ input
    def handle(self, msg: Any, src: Source, now_s: float) -> list[Any]:
        """React to one received message; unrelated messages give []."""
        kind = msg.get_type()
        handler = _HANDLERS.get(kind)
        if handler is None:
            return []
        if getattr(msg, "target_system", self.sysid) != self.sysid:
            return []  # for another vehicle on a shared link
        if getattr(msg, "target_component", 0) not in (0, self.compid):
            return []
        return handler(self, msg, src, now_s)

    def tick(self, now_s: float) -> list[Any]:
        """Re-request an unanswered item; give up after ``retries`` re-requests in a row."""
        up = self._up
        if up is None or now_s - up.last_request_s < self.timing.item_timeout_s:
            return []
        if up.retries >= self.timing.retries:
            log.info("sysid %d: upload from %s cancelled: no item %d after %d re-requests",
                     self.sysid, up.partner, up.expected, up.retries)
            self._abort()
            return [self._ack(up.partner, mav.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)]
        up.retries += 1
        return [self._request(up, now_s)]

    # ------------------------------------------------------------------ helpers
    def _ack(self, to: Source, result: int, mission_type: int) -> Any:
        return mav.MAVLink_mission_ack_message(to[0], to[1], result, mission_type)

    def _request(self, up: _Upload, now_s: float) -> Any:
        up.last_request_s = now_s
        if self.flavour.legacy_mission_request:
            return mav.MAVLink_mission_request_message(up.partner[0], up.partner[1], up.expected,
                                                       up.mission_type)
        return mav.MAVLink_mission_request_int_message(up.partner[0], up.partner[1], up.expected,
                                                       up.mission_type)

    def _abort(self) -> None:
        self._up = None

    def _store(self, mission_type: int, items: list[StoredItem]) -> None:
        if mission_type == MISSION and self.flavour.home_at_item0:
            items = [self.home, *items[1:]]
        self.stored[mission_type] = items
        if mission_type == MISSION:
            self.version += 1
            if not (self.flavour.upload_keeps_current
                    and self.first_seq <= self.current_seq < len(items)):
                self.current_seq = self.first_seq

    def _clear(self, mission_type: int) -> None:
        types = (MISSION, FENCE, RALLY) if mission_type == ALL else (mission_type,)
        for t in types:
            self._store(t, [])
            if t == MISSION and (not self.flavour.home_at_item0
                                 or self.flavour.clear_removes_home):
                self.stored[MISSION] = []

    def _validate(self, item: StoredItem) -> int:
        """MAV_MISSION_ACCEPTED or the error an autopilot gives this item."""
        if item.frame not in SUPPORTED_FRAMES:
            return mav.MAV_MISSION_UNSUPPORTED_FRAME
        if item.command not in SUPPORTED_COMMANDS:
            return mav.MAV_MISSION_UNSUPPORTED
        if (self.flavour.do_items_in_mission_frame and item.frame in GLOBAL_FRAMES
                and item.command not in POSITION_COMMANDS | {mav.MAV_CMD_DO_SET_ROI_LOCATION}):
            return mav.MAV_MISSION_UNSUPPORTED  # PX4: DO items in MAV_FRAME_MISSION
        if self.flavour.rejects_nan_params:  # ArduPilot's AP_Mission::sanity_check_params
            may_be_nan = _NAN_ALLOWED.get(item.command, ())
            params = (item.param1, item.param2, item.param3, item.param4)
            for k, value in enumerate(params):
                if math.isinf(value) or (math.isnan(value) and k not in may_be_nan):
                    return mav.MAV_MISSION_INVALID_PARAM1 + k
        if item.command in POSITION_COMMANDS and item.frame in GLOBAL_FRAMES:
            if not -90e7 <= item.x <= 90e7:
                return mav.MAV_MISSION_INVALID_PARAM5_X
            if not -180e7 <= item.y <= 180e7:
                return mav.MAV_MISSION_INVALID_PARAM6_Y
            if not math.isfinite(item.z):
                return mav.MAV_MISSION_INVALID_PARAM7
        return mav.MAV_MISSION_ACCEPTED

    # ------------------------------------------------------------------ upload
    def _on_count(self, msg: Any, src: Source, now_s: float) -> list[Any]:
        mtype = getattr(msg, "mission_type", MISSION)
        count = int(msg.count)
        if mtype not in (MISSION, FENCE, RALLY):
            return [self._ack(src, mav.MAV_MISSION_UNSUPPORTED, mtype)]
        busy = self._up
        if busy is not None and busy.partner != src and (
                now_s - busy.last_request_s < self.timing.timeout_s):
            return [self._ack(src, mav.MAV_MISSION_DENIED, mtype)]
        self._up = None
        self._done = None
        if mtype != MISSION:
            if count == 0:
                self._clear(mtype)
                return [self._ack(src, mav.MAV_MISSION_ACCEPTED, mtype)]
            return [self._ack(src, mav.MAV_MISSION_NO_SPACE, mtype)]
        if (not self._boot_quirk_used and self.flavour.boot_no_space_s > 0
                and now_s - self.boot_s < self.flavour.boot_no_space_s):
            self._boot_quirk_used = True  # ArduPilot: storage not ready right after boot
            return [self._ack(src, mav.MAV_MISSION_NO_SPACE, mtype)]
        if count > self.flavour.mission_capacity:
            return [self._ack(src, mav.MAV_MISSION_NO_SPACE, mtype)]
        if count == 0:
            self._clear(MISSION)
            return [self._ack(src, mav.MAV_MISSION_ACCEPTED, mtype)]
        if not self.flavour.atomic_upload:
            kept = self.items[:count]  # ArduPilot truncates the stored mission at once
            self._store(MISSION, kept if kept else [self.home])
        up = _Upload(partner=src, mission_type=mtype, count=count, expected=0, items=[],
                     last_request_s=now_s)
        self._up = up
        return [self._request(up, now_s)]

    def _on_partial(self, msg: Any, src: Source, now_s: float) -> list[Any]:
        mtype = getattr(msg, "mission_type", MISSION)
        if not self.flavour.partial_write or mtype != MISSION:
            return [self._ack(src, mav.MAV_MISSION_UNSUPPORTED, mtype)]
        start, end = int(msg.start_index), int(msg.end_index)
        n = len(self.items)
        if end == -1:
            end = start
        if not (0 <= start <= end < n):
            return [self._ack(src, mav.MAV_MISSION_INVALID_SEQUENCE, mtype)]
        self._done = None
        up = _Upload(partner=src, mission_type=mtype, count=end + 1, expected=start, items=[],
                     last_request_s=now_s, partial=True)
        self._up = up
        return [self._request(up, now_s)]

    def _on_item(self, msg: Any, src: Source, now_s: float) -> list[Any]:
        mtype = getattr(msg, "mission_type", MISSION)
        up = self._up
        seq = int(msg.seq)
        if up is None or up.partner != src or up.mission_type != mtype:
            done = self._done
            if done is not None and done.partner == src and done.mission_type == mtype and (
                    seq == done.last_seq):
                return [self._ack(src, mav.MAV_MISSION_ERROR if self.flavour.strict_item_sequence
                                  else mav.MAV_MISSION_ACCEPTED, mtype)]
            return []
        if seq != up.expected and self.flavour.strict_item_sequence:
            return [self._ack(src, mav.MAV_MISSION_INVALID_SEQUENCE, mtype)]  # keeps waiting
        if seq != up.expected:
            if seq < up.expected:  # a duplicate: answer it only if our request may be lost
                up.retries = 0
                if now_s - up.last_request_s >= 0.5 * self.timing.item_timeout_s:
                    return [self._request(up, now_s)]
                return []
            return [self._request(up, now_s)]  # out of sequence: drop, ask for the expected
        item = _item_from(msg, mtype)
        result = self._validate(item)
        if result != mav.MAV_MISSION_ACCEPTED:
            log.info("sysid %d: item %d refused (%d)", self.sysid, seq, result)
            self._abort()
            return [self._ack(src, result, mtype)]
        up.retries = 0
        if self.flavour.atomic_upload:
            up.items.append(item)
        else:
            self._write_in_place(item)
        up.expected += 1
        if up.expected < up.count:
            return [self._request(up, now_s)]
        self._up = None
        self._done = _Done(partner=src, mission_type=mtype, last_seq=seq)
        if self.flavour.atomic_upload:
            self._store(mtype, up.items)
        elif up.partial:
            self.version += 1
        log.debug("sysid %d: mission of %d items accepted", self.sysid, up.count)
        return [self._ack(src, mav.MAV_MISSION_ACCEPTED, mtype)]

    def _write_in_place(self, item: StoredItem) -> None:
        items = self.items
        if item.seq == 0 and self.flavour.home_at_item0:
            return  # ArduPilot keeps its own home at 0
        if item.seq < len(items):
            items[item.seq] = item
        else:
            items.append(item)
        self.version += 1

    def _on_gcs_ack(self, msg: Any, src: Source, now_s: float) -> list[Any]:
        up = self._up
        if up is not None and up.partner == src:
            log.info("sysid %d: upload ended by the client (MISSION_ACK %d)", self.sysid, msg.type)
            self._abort()
        return []

    # ------------------------------------------------------------------ download
    def _on_request_list(self, msg: Any, src: Source, now_s: float) -> list[Any]:
        mtype = getattr(msg, "mission_type", MISSION)
        if mtype not in self.stored:
            return [self._ack(src, mav.MAV_MISSION_UNSUPPORTED, mtype)]
        return [mav.MAVLink_mission_count_message(src[0], src[1], len(self.stored[mtype]), mtype)]

    def _on_request(self, msg: Any, src: Source, now_s: float) -> list[Any]:
        mtype = getattr(msg, "mission_type", MISSION)
        up = self._up
        if up is not None and up.partner == src:
            return []  # mid-upload a request from our partner makes no sense
        items = self.stored.get(mtype)
        if items is None:
            return [self._ack(src, mav.MAV_MISSION_UNSUPPORTED, mtype)]
        seq = int(msg.seq)
        if not 0 <= seq < len(items):
            return [self._ack(src, mav.MAV_MISSION_INVALID_SEQUENCE, mtype)]
        it = items[seq]
        current = 1 if (mtype == MISSION and seq == self.current_seq) else 0
        if self.flavour.download_normalised:
            item = _as_stored_by_ardupilot(src, it, mtype)
            if msg.get_type() == "MISSION_REQUEST" and self.flavour.legacy_request_float_item:
                return [_float_item(item)]
            return [item]
        p3 = it.param3
        if it.command == mav.MAV_CMD_NAV_WAYPOINT and math.isnan(p3) and (
                self.flavour.waypoint_nan_param3_as_0):
            p3 = 0.0  # PX4 keeps no NaN pass radius (measured: NaN params 1, 2, 4 come back)
        return [mav.MAVLink_mission_item_int_message(
            src[0], src[1], seq, it.frame, it.command, current, it.autocontinue,
            it.param1, it.param2, p3, it.param4, it.x, it.y, it.z, mtype)]

    def _on_clear(self, msg: Any, src: Source, now_s: float) -> list[Any]:
        mtype = getattr(msg, "mission_type", MISSION)
        if mtype not in (MISSION, FENCE, RALLY, ALL):
            return [self._ack(src, mav.MAV_MISSION_UNSUPPORTED, mtype)]
        self._up = None
        self._done = None
        self._clear(mtype)
        return [self._ack(src, mav.MAV_MISSION_ACCEPTED, mtype)]


# param indexes (0-based) ArduPilot lets be NaN, per command; every other NaN is refused
_NAN_ALLOWED: dict[int, tuple[int, ...]] = {
    mav.MAV_CMD_NAV_WAYPOINT: (3,), mav.MAV_CMD_NAV_LAND: (3,), mav.MAV_CMD_NAV_TAKEOFF: (3,),
    mav.MAV_CMD_NAV_VTOL_TAKEOFF: (3,), mav.MAV_CMD_NAV_VTOL_LAND: (2, 3),
}
# ArduPilot keeps positions as float-frame locations: the _INT frames come back without _INT
_FLOAT_FRAME = {mav.MAV_FRAME_GLOBAL_INT: mav.MAV_FRAME_GLOBAL,
                mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: mav.MAV_FRAME_GLOBAL_TERRAIN_ALT}


def _as_stored_by_ardupilot(to: Source, it: StoredItem, mission_type: int) -> Any:
    """A download as ArduPilot answers it: the item rebuilt from its storage form.

    Measured on ArduCopter SITL (tests/sitl/transcripts/ardupilot.json): position items in the
    float frames (GLOBAL_RELATIVE_ALT_INT -> GLOBAL_RELATIVE_ALT), items without a position
    (DO_CHANGE_SPEED ...) in frame 0 with x = y = z = 0, NaN parameters as 0, the altitude in
    whole centimetres, and ``current`` 0 on every item.
    """
    if it.command in POSITION_COMMANDS or it.seq == 0:
        frame = _FLOAT_FRAME.get(it.frame, it.frame)
        x, y, z = it.x, it.y, round(it.z * 100) / 100
    else:
        frame, x, y, z = mav.MAV_FRAME_GLOBAL, 0, 0, 0.0
    p = [0.0 if math.isnan(v) else v for v in (it.param1, it.param2, it.param3, it.param4)]
    return mav.MAVLink_mission_item_int_message(to[0], to[1], it.seq, frame, it.command, 0,
                                                it.autocontinue, *p, x, y, z, mission_type)


def _float_item(it: Any) -> Any:
    """MISSION_ITEM (float x / y, degrees in the global frames) from a MISSION_ITEM_INT."""
    x, y = (it.x / 1e7, it.y / 1e7) if it.frame in GLOBAL_FRAMES else (float(it.x), float(it.y))
    return mav.MAVLink_mission_item_message(
        it.target_system, it.target_component, it.seq, it.frame, it.command, it.current,
        it.autocontinue, it.param1, it.param2, it.param3, it.param4, x, y, it.z, it.mission_type)


def _item_from(msg: Any, mission_type: int) -> StoredItem:
    """A stored item from MISSION_ITEM_INT, or from a legacy float MISSION_ITEM."""
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM":
        if msg.frame in _FLOAT_LATLON_FRAMES and all(math.isfinite(v) for v in (x, y)):
            x, y = round(x * 1e7), round(y * 1e7)
        else:
            x, y = (int(v) if math.isfinite(v) else 2**31 - 1 for v in (x, y))
    return StoredItem(seq=int(msg.seq), frame=int(msg.frame), command=int(msg.command),
                      current=int(msg.current), autocontinue=int(msg.autocontinue),
                      param1=msg.param1, param2=msg.param2, param3=msg.param3,
                      param4=msg.param4, x=int(x), y=int(y), z=float(msg.z),
                      mission_type=mission_type)


_HANDLERS = {
    "MISSION_COUNT": MissionServer._on_count,
    "MISSION_WRITE_PARTIAL_LIST": MissionServer._on_partial,
    "MISSION_ITEM_INT": MissionServer._on_item,
    "MISSION_ITEM": MissionServer._on_item,
    "MISSION_ACK": MissionServer._on_gcs_ack,
    "MISSION_REQUEST_LIST": MissionServer._on_request_list,
    "MISSION_REQUEST_INT": MissionServer._on_request,
    "MISSION_REQUEST": MissionServer._on_request,
    "MISSION_CLEAR_ALL": MissionServer._on_clear,
}

__all__ = ["MissionServer", "MissionTiming", "StoredItem", "home_item"]
