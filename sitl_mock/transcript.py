"""Transcripts: one scripted pymavlink client session, and what a client sees of the autopilot.

The same session (:func:`run_session`) runs against a real SITL instance (ArduCopter or PX4
SIH, :func:`record_real`) and against the mock's flavour in memory on a fake clock
(:func:`record_mock`); :func:`compare` lists where the two differ. The real transcripts are kept
as fixtures (``tests/sitl/transcripts/*.json``) so that the mock is held to them without the
binaries. The session, in order (each step one entry of ``steps``):

1. ``boot``: the first HEARTBEAT (autopilot, type, mode, state);
2. ``upload_nan_waypoint``: an upload at once (MISSION_COUNT, retried while refused): what
   answers each attempt, which request message asks for items, the final MISSION_ACK. The
   mission: NAV_TAKEOFF, DO_CHANGE_SPEED, a NAV_WAYPOINT with NaN params 1-4, three more
   waypoints, all MISSION_ITEM_INT in MAV_FRAME_GLOBAL_RELATIVE_ALT_INT (ArduPilot: a home
   placeholder first, as its clients send); ``download_after_nan_waypoint``: what was kept;
3. ``upload`` / ``download``: the same mission with only param4 (yaw) NaN, and the items as
   they come back (frames, params, home item, current flag);
4. ``unasked``: the messages that stream before anything is asked for;
5. ``set_message_interval`` / ``request_data_stream``: the answer and what streams then;
6. ``arm_early``: arming right away (GUIDED first on ArduPilot);
7. ``modes``: DO_SET_MODE to each mode on the ground: the answer and the HEARTBEAT's mode;
8. ``arm_ready``: arming retried every 2 s until accepted (when, what refused it), then
   ``download_after_arm`` (home known by then);
9. ``takeoff``: NAV_TAKEOFF to 10 m: answers, modes seen, altitude reached;
10. ``auto``: AUTO / MISSION_START: answers, MISSION_CURRENT and MISSION_ITEM_REACHED;
11. ``set_current``: MISSION_SET_CURRENT to the last waypoint, DO_SET_MISSION_CURRENT: answers
    and where the vehicle goes;
12. ``guided``: ArduPilot: SET_POSITION_TARGET_GLOBAL_INT in GUIDED; both: DO_REPOSITION as
    COMMAND_INT in frames 0, 3, 5, 6 and as COMMAND_LONG: answers, modes and where it goes;
13. ``payload``: a NAMED_VALUE_INT sent into the payload port: does it reach the GCS link?

Keys starting with ``_`` are for the reader (times, rates, distances); :func:`compare` looks at
the rest. Times are vehicle seconds; waits follow the vehicle clock (``time_boot_ms``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from pymavlink.dialects.v20 import common as mav

from mission.frame import LocalFrame

log = logging.getLogger(__name__)

HOME = (-35.3632, 149.1652, 584.0)  # lat, lon, alt AMSL: ArduPilot's autotest home
GCS_SYSID, GCS_COMPID = 255, 190
PAYLOAD_COMPID = 25
ALT_M = 10.0
COMMAND_TRIES = 3  # MAVSDK's MavlinkCommandSender::DEFAULT_RETRIES
# messages the mock knows how to send: where a stream comparison looks
WATCHED = ("HEARTBEAT", "SYS_STATUS", "SYSTEM_TIME", "GPS_RAW_INT", "ATTITUDE",
           "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "MISSION_CURRENT", "VFR_HUD",
           "BATTERY_STATUS", "EXTENDED_SYS_STATE", "HOME_POSITION")
ARDUPILOT_MODES = {"LOITER": 5, "AUTO": 3, "RTL": 6, "LAND": 9, "GUIDED": 4}
PX4_MODES = {"LOITER": (4, 3), "MISSION": (4, 4), "POSCTL": (3, 0), "RTL": (4, 5),
             "OFFBOARD": (6, 0), "LOITER_AGAIN": (4, 3)}
# waypoints of the session's mission, metres (east, north) from home
WAYPOINTS_M = ((0.0, 60.0), (60.0, 60.0), (60.0, 0.0), (30.0, 30.0))
REPOSITIONS = (("int_frame0", 0), ("int_frame3", 3), ("int_frame5", 5), ("int_frame6", 6),
               ("long", None))


class Port(Protocol):
    """A client's view of one vehicle: its GCS link and its payload link."""

    def send(self, msg: Any) -> None: ...

    def send_payload(self, msg: Any) -> None: ...

    def pump(self, wait_s: float) -> list[Any]:
        """Messages from the vehicle's GCS link during about ``wait_s`` vehicle seconds."""
        ...

    def t_boot_s(self) -> float:
        """The vehicle's time since boot, as last heard."""
        ...

    def close(self) -> None: ...


# ---------------------------------------------------------------------- the session
class Session:
    """The scripted client: sends, waits on the vehicle clock, keeps what it saw."""

    def __init__(self, port: Port, *, home: tuple[float, float, float] = HOME) -> None:
        self.port = port
        self.home = home
        self.frame = LocalFrame(home[0], home[1])
        self.seen: list[Any] = []
        self.last: dict[str, Any] = {}
        self.ardupilot = False

    # waiting
    def pump(self, wait_s: float) -> list[Any]:
        got = [m for m in self.port.pump(wait_s) if m.get_srcSystem() == 1]
        for m in got:
            self.last[m.get_type()] = m
        self.seen.extend(got)
        return got

    def collect(self, wait_s: float) -> list[Any]:
        end = self.port.t_boot_s() + wait_s
        out: list[Any] = []
        while self.port.t_boot_s() < end:
            out.extend(self.pump(min(0.2, max(0.05, end - self.port.t_boot_s()))))
        return out

    def wait(self, pred: Callable[[Any], bool], timeout_s: float) -> Any | None:
        end = self.port.t_boot_s() + timeout_s
        while True:
            for m in self.pump(0.05):
                if pred(m):
                    return m
            if self.port.t_boot_s() >= end:
                return None

    def wait_all(self, pred: Callable[[Any], bool], timeout_s: float) -> list[Any]:
        return [m for m in self.collect(timeout_s) if pred(m)]

    # commands
    def command_long(self, command: int, *p: float, confirmation: int = 0) -> Any:
        q = list(p) + [0.0] * (7 - len(p))
        self.port.send(mav.MAVLink_command_long_message(1, 1, command, confirmation, *q))

    def command(self, command: int, *p: float, wait_s: float = 3.0) -> int | None:
        """COMMAND_LONG, the final COMMAND_ACK result (IN_PROGRESS answers are waited past);
        sent again while unanswered, ``confirmation`` counting the resends, up to
        ``COMMAND_TRIES`` times as MAVSDK does (a loaded PX4 dropped an ack twice in a row)."""
        for attempt in range(COMMAND_TRIES):
            self.command_long(command, *p, confirmation=attempt)
            result = self._final_ack(command, wait_s)
            if result is not None:
                return result
        return None

    def command_int(self, command: int, frame: int, p: list[float], x: int, y: int, z: float,
                    wait_s: float = 3.0) -> int | None:
        for _ in range(COMMAND_TRIES):  # COMMAND_INT has no confirmation field
            self.port.send(mav.MAVLink_command_int_message(1, 1, frame, command, 0, 0, *p, x, y,
                                                           z))
            result = self._final_ack(command, wait_s)
            if result is not None:
                return result
        return None

    def _final_ack(self, command: int, wait_s: float) -> int | None:
        end = self.port.t_boot_s() + wait_s
        result = None
        while self.port.t_boot_s() < end:
            ack = self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command,
                            end - self.port.t_boot_s())
            if ack is None:
                break
            result = int(ack.result)
            if result != mav.MAV_RESULT_IN_PROGRESS:
                break
        return result

    def heartbeat_after(self, wait_s: float = 1.5) -> Any | None:
        self.wait(lambda m: m.get_type() == "HEARTBEAT", 0.0)  # flush
        return self.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1,
                         wait_s)

    def set_mode(self, main: int, sub: int = 0) -> int | None:
        return self.command(mav.MAV_CMD_DO_SET_MODE, 1, main, sub)

    # positions
    def position_m(self) -> tuple[float, float, float] | None:
        m = self.last.get("GLOBAL_POSITION_INT")
        if m is None:
            return None
        x, y = self.frame.point_to_local(m.lat / 1e7, m.lon / 1e7)
        return (x, y, m.relative_alt / 1000.0)

    def latlon_e7(self, east_m: float, north_m: float) -> tuple[int, int]:
        lat, lon = self.frame.point_to_geodetic(east_m, north_m)
        return round(lat * 1e7), round(lon * 1e7)

    def distance_to(self, east_m: float, north_m: float) -> float:
        p = self.position_m()
        return math.inf if p is None else math.hypot(p[0] - east_m, p[1] - north_m)

    def wait_near(self, east_m: float, north_m: float, timeout_s: float,
                  within_m: float = 3.0) -> tuple[float, float | None]:
        """Wait until within ``within_m`` of a point: (distance then, vehicle seconds taken)."""
        t0 = self.port.t_boot_s()
        while self.port.t_boot_s() < t0 + timeout_s:
            self.pump(0.2)
            if self.distance_to(east_m, north_m) < within_m:
                return self.distance_to(east_m, north_m), round(self.port.t_boot_s() - t0, 1)
        return self.distance_to(east_m, north_m), None

    def statustexts(self, msgs: list[Any]) -> list[str]:
        out: list[str] = []
        for m in msgs:
            if m.get_type() == "STATUSTEXT":
                text = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
                text = text.rstrip("\x00")
                if text not in out:
                    out.append(text)
        return out


def _mode_of(hb: Any | None) -> dict[str, Any]:
    if hb is None:
        return {"custom_mode": None, "armed": None}
    return {"custom_mode": int(hb.custom_mode), "armed": bool(hb.base_mode & 128)}


def _nan(v: float) -> float | str:
    return "nan" if isinstance(v, float) and math.isnan(v) else round(float(v), 4)


def mission_items(s: Session, *, nan_waypoint: bool = False,
                  do_frame: int = mav.MAV_FRAME_MISSION) -> list[Any]:
    """The session's mission as MISSION_ITEM_INT messages (seq from 0)."""
    rel = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    nan = math.nan
    home_lat, home_lon = round(s.home[0] * 1e7), round(s.home[1] * 1e7)
    rows: list[tuple[int, list[float], int, int, float]] = []
    if s.ardupilot:  # the home placeholder ArduPilot's clients send at seq 0
        rows.append((mav.MAV_CMD_NAV_WAYPOINT, [0, 0, 0, 0], home_lat, home_lon, 0.0))
    rows.append((mav.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, nan], home_lat, home_lon, ALT_M))
    rows.append((mav.MAV_CMD_DO_CHANGE_SPEED, [1, 5, -1, 0], 0, 0, 0.0))
    for k, (e, n) in enumerate(WAYPOINTS_M):
        lat, lon = s.latlon_e7(e, n)
        params = [nan, nan, nan, nan] if k == 0 and nan_waypoint else [0, 0, 0, nan]
        rows.append((mav.MAV_CMD_NAV_WAYPOINT, params, lat, lon, ALT_M))
    return [mav.MAVLink_mission_item_int_message(
        1, 1, seq, do_frame if cmd == mav.MAV_CMD_DO_CHANGE_SPEED else rel, cmd, 0, 1, *p, x, y,
        z, 0) for seq, (cmd, p, x, y, z) in enumerate(rows)]


def _upload(s: Session, step: str, **kind: Any) -> dict[str, Any]:
    items = mission_items(s, **kind)
    start = len(s.seen)
    last_seq = -1
    attempts: list[str] = []
    requests: list[str] = []
    final = None
    for _ in range(6):
        s.port.send(mav.MAVLink_mission_count_message(1, 1, len(items), 0))
        first = s.wait(lambda m: m.get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT",
                                                  "MISSION_ACK"), 3.0)
        if first is None:
            attempts.append("silence")
            continue
        if first.get_type() == "MISSION_ACK":
            attempts.append(f"MISSION_ACK:{first.type}")
            s.collect(1.0)
            continue
        attempts.append(first.get_type())
        msg: Any = first
        while msg is not None:
            if msg.get_type() == "MISSION_ACK":
                final = int(msg.type)
                break
            if msg.get_type() not in requests:
                requests.append(msg.get_type())
            if 0 <= msg.seq < len(items):
                last_seq = int(msg.seq)
                s.port.send(items[msg.seq])
            msg = s.wait(lambda m: m.get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT",
                                                    "MISSION_ACK"), 3.0)
        break
    return {"step": step, "_attempts": attempts, "answered": attempts[-1] if attempts else None,
            "request_types": requests, "refused_item": None if final in (0, None) else last_seq,
            "_statustexts": s.statustexts(s.seen[start:])[:3],
            "final_ack": final, "count": len(items), "_t_boot_s": round(s.port.t_boot_s(), 1)}


def _download(s: Session, step: str) -> dict[str, Any]:
    s.port.send(mav.MAVLink_mission_request_list_message(1, 1, 0))
    count = s.wait(lambda m: m.get_type() == "MISSION_COUNT", 3.0)
    out: dict[str, Any] = {"step": step, "count": None if count is None else count.count,
                           "items": []}
    if count is None:
        return out
    home_lat, home_lon = round(s.home[0] * 1e7), round(s.home[1] * 1e7)
    for seq in range(count.count):
        it = None
        for _ in range(3):
            s.port.send(mav.MAVLink_mission_request_int_message(1, 1, seq, 0))
            it = s.wait(lambda m, q=seq: m.get_type() in ("MISSION_ITEM_INT", "MISSION_ITEM")
                        and m.seq == q, 2.0)
            if it is not None:
                break
        if it is None:
            out["items"].append({"seq": seq, "missing": True})
            continue
        x, y = int(it.x), int(it.y)
        # ArduPilot downloads every item with current 0; PX4 marks its current item, which
        # after the same steps was item 0 in one session and none in the next: for the reader
        current_key = "current" if s.ardupilot else "_current"
        row = {"seq": seq, "type": it.get_type(), "frame": int(it.frame),
               "command": int(it.command), current_key: int(it.current),
               "autocontinue": int(it.autocontinue),
               "params": [_nan(it.param1), _nan(it.param2), _nan(it.param3), _nan(it.param4)],
               "latlon_set": bool(x or y),
               "dx_e7": x - home_lat if x else 0, "dy_e7": y - home_lon if y else 0,
               "z": round(float(it.z), 2)}
        if seq == 0 and s.ardupilot:  # home: the vehicle's own altitude, to the metre
            row["z"] = round(float(it.z))
            row["z_minus_home_amsl"] = round(float(it.z) - s.home[2])
        out["items"].append(row)
    s.port.send(mav.MAVLink_mission_ack_message(1, 1, 0, 0))
    return out


def _rates(msgs: list[Any], window_s: float) -> dict[str, float]:
    counts: dict[str, int] = {}
    for m in msgs:
        counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    return {k: round(v / window_s, 1) for k, v in sorted(counts.items())}


def _stamped_rate(msgs: list[Any]) -> float | None:
    """Messages per vehicle second, from their own time_boot_ms."""
    if len(msgs) < 3:
        return None
    span_s = (msgs[-1].time_boot_ms - msgs[0].time_boot_ms) / 1000.0
    return round((len(msgs) - 1) / span_s, 1) if span_s > 0 else None


def _streams(s: Session, boot_msgs: list[Any]) -> list[dict[str, Any]]:
    steps = []
    window = 4.0
    msgs = boot_msgs + s.collect(window)
    types = sorted({m.get_type() for m in msgs})
    steps.append({"step": "unasked", "watched": [t for t in WATCHED if t in types],
                  "_all": types})
    # SET_MESSAGE_INTERVAL: GLOBAL_POSITION_INT at 4 Hz
    result = s.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                       250_000)
    s.collect(1.0)  # the new rate settles
    msgs = s.collect(window)
    gpi = _stamped_rate([m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"])
    steps.append({"step": "set_message_interval", "ack": result,
                  "gpi_at_requested_rate": gpi is not None and abs(gpi - 4.0) <= 1.0,
                  "_gpi_hz": gpi, "_rates": _rates(msgs, window)})
    s.port.send(mav.MAVLink_request_data_stream_message(1, 1, mav.MAV_DATA_STREAM_ALL, 4, 1))
    msgs = s.collect(window)
    types = sorted({m.get_type() for m in msgs})
    steps.append({"step": "request_data_stream",  # HOME_POSITION: once, when home is set
                  "watched": [t for t in WATCHED if t in types and t != "HOME_POSITION"],
                  "_rates": _rates(msgs, window)})
    return steps


NOISY = ("ATTITUDE", "ATTITUDE_QUATERNION", "ATTITUDE_TARGET", "HIGHRES_IMU", "ODOMETRY",
         "LOCAL_POSITION_NED", "ALTITUDE", "DISTANCE_SENSOR", "POSITION_TARGET_LOCAL_NED",
         "SERVO_OUTPUT_RAW", "VFR_HUD", "TIMESYNC", "RAW_IMU", "SCALED_IMU2", "SCALED_IMU3",
         "RC_CHANNELS", "SCALED_PRESSURE", "SCALED_PRESSURE2", "VIBRATION", "NAV_CONTROLLER_OUTPUT")


def _quiet(s: Session) -> None:
    """Stop the streams the session does not read (not recorded: a Python client cannot keep
    up with PX4's hundreds of messages per vehicle second at a speedup)."""
    for name in NOISY:
        msg_id = getattr(mav, f"MAVLINK_MSG_ID_{name}", None)
        if msg_id is not None:
            s.command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, -1)
            s.collect(0.05)
    s.collect(1.0)


def _arm_early(s: Session) -> dict[str, Any]:
    out: dict[str, Any] = {"step": "arm_early", "_t_boot_s": round(s.port.t_boot_s(), 1)}
    if s.ardupilot:
        out["guided_ack"] = s.set_mode(ARDUPILOT_MODES["GUIDED"])
    start = len(s.seen)
    out["arm_ack"] = s.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    s.collect(0.5)
    out["_statustexts"] = s.statustexts(s.seen[start:])[:4]
    if out["arm_ack"] == mav.MAV_RESULT_ACCEPTED:
        out["disarm_ack"] = s.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    return out


def _modes(s: Session) -> dict[str, Any]:
    answers: dict[str, Any] = {}
    if s.ardupilot:
        for name, number in ARDUPILOT_MODES.items():
            ack = s.set_mode(number)
            answers[name] = {"ack": ack, **_mode_of(s.heartbeat_after())}
    else:
        for name, (main, sub) in PX4_MODES.items():
            ack = s.set_mode(main, sub)
            answers[name] = {"ack": ack, **_mode_of(s.heartbeat_after())}
    return {"step": "modes", "answers": answers, "_t_boot_s": round(s.port.t_boot_s(), 1)}


def _arm_ready(s: Session, timeout_s: float = 150.0) -> dict[str, Any]:
    results: list[int | None] = []
    start = len(s.seen)
    end = s.port.t_boot_s() + timeout_s
    accepted_at = None
    while s.port.t_boot_s() < end:
        if s.ardupilot:
            s.set_mode(ARDUPILOT_MODES["GUIDED"])
        r = s.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        if r not in results:
            results.append(r)
        if r == mav.MAV_RESULT_ACCEPTED:
            accepted_at = s.port.t_boot_s()
            break
        s.collect(2.0)
    prearm = [t for t in s.statustexts(s.seen[start:]) if "rearm" in t.lower() or "arm" in t]
    # what refused it is in results; when it was accepted depends on when the session got
    # there (PX4: at once, 29.3 s or 30.4 s into its boot on a loaded machine), for the reader
    return {"step": "arm_ready", "results": results,
            "_accepted_after_30s_boot": accepted_at is not None and accepted_at >= 30.0,
            "_accepted_at_t_boot_s": None if accepted_at is None else round(accepted_at, 1),
            "_statustexts": prearm[:4]}


def _takeoff(s: Session) -> dict[str, Any]:
    if s.ardupilot:
        alt = ALT_M
        lat = lon = 0.0
    else:
        alt = s.home[2] + ALT_M
        lat = lon = math.nan
    ack = s.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, lat, lon, alt)
    modes: list[int] = []

    def note_modes(msgs: list[Any]) -> None:
        for m in msgs:
            if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 \
                    and int(m.custom_mode) not in modes:
                modes.append(int(m.custom_mode))

    end = s.port.t_boot_s() + 25.0
    while s.port.t_boot_s() < end:
        note_modes(s.pump(0.1))
        p = s.position_m()
        if p is not None and p[2] >= ALT_M - 1.0:
            break
    # the modes through the settle too: PX4 leaves TAKEOFF for LOITER as it reaches the
    # altitude, before or after the position shows it depending on the machine's load
    note_modes(s.collect(3.0))
    hb = s.heartbeat_after()
    p = s.position_m()
    # 3 m: PX4 SIH settles 9.6-11 m above a home whose baro altitude drifts, and more on a
    # loaded machine; still apart from PX4's own default take-off altitude (2.5 m)
    return {"step": "takeoff", "ack": ack, "modes_seen": modes,
            "reached_alt": p is not None and abs(p[2] - ALT_M) < 3.0,
            "mode_after": _mode_of(hb), "_alt_m": None if p is None else round(p[2], 1)}


def _auto(s: Session) -> dict[str, Any]:
    out: dict[str, Any] = {"step": "auto"}
    start = len(s.seen)
    if s.ardupilot:
        out["auto_ack"] = s.set_mode(ARDUPILOT_MODES["AUTO"])
    out["mission_start_ack"] = s.command(mav.MAV_CMD_MISSION_START, 0, 0)
    first_wp = 3 if s.ardupilot else 2
    s.wait(lambda m: m.get_type() == "MISSION_ITEM_REACHED" and m.seq >= first_wp, 60.0)
    msgs = s.seen[start:]
    currents: list[int] = []
    for m in msgs:
        if m.get_type() == "MISSION_CURRENT" and int(m.seq) not in currents:
            currents.append(int(m.seq))
    out["first_waypoint_current"] = first_wp in currents
    out["_mission_current_seqs"] = currents
    out["reached"] = sorted({int(m.seq) for m in msgs if m.get_type() == "MISSION_ITEM_REACHED"})
    out["mode_after"] = _mode_of(s.heartbeat_after())
    e, n = WAYPOINTS_M[0]
    out["at_first_waypoint"] = s.distance_to(e, n) < 5.0
    return out


def _set_current(s: Session) -> dict[str, Any]:
    first_wp = 3 if s.ardupilot else 2
    last = first_wp + len(WAYPOINTS_M) - 1
    s.port.send(mav.MAVLink_mission_set_current_message(1, 1, last))
    cur = s.wait(lambda m: m.get_type() == "MISSION_CURRENT" and m.seq == last, 3.0)
    e, n = WAYPOINTS_M[-1]
    before = s.distance_to(e, n)
    after, took = s.wait_near(e, n, 30.0)
    out = {"step": "set_current", "message_current_seen": cur is not None,
           "goes_to_item": after < 5.0, "_distance_m": [round(before, 1), round(after, 1)],
           "_took_s": took}
    out["command_ack"] = s.command(mav.MAV_CMD_DO_SET_MISSION_CURRENT, first_wp + 1)
    cur = s.wait(lambda m: m.get_type() == "MISSION_CURRENT" and m.seq == first_wp + 1, 3.0)
    out["command_current_seen"] = cur is not None
    e, n = WAYPOINTS_M[1]
    before = s.distance_to(e, n)
    after, took = s.wait_near(e, n, 30.0)
    out["command_goes_to_item"] = after < 5.0
    out["_command_distance_m"] = [round(before, 1), round(after, 1)]
    out["_command_took_s"] = took
    return out


def _guided(s: Session) -> dict[str, Any]:
    out: dict[str, Any] = {"step": "guided"}
    wait_s = 30.0
    if s.ardupilot:
        out["guided_ack"] = s.set_mode(ARDUPILOT_MODES["GUIDED"])
        e, n = -30.0, -30.0
        lat, lon = s.latlon_e7(e, n)
        for _ in range(3):
            s.port.send(mav.MAVLink_set_position_target_global_int_message(
                0, 1, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0b110111111000, lat, lon,
                ALT_M, 0, 0, 0, 0, 0, 0, 0, 0))
            s.collect(0.1)
        d, took = s.wait_near(e, n, wait_s)
        p = s.position_m()
        out["setpoint"] = {"reached": d < 5.0, "_took_s": took,
                           "mode_after": _mode_of(s.heartbeat_after()),
                           "_distance_m": round(s.distance_to(e, n), 1),
                           "_alt_m": None if p is None else round(p[2], 1)}
    targets = ((-30.0, 30.0), (30.0, 30.0), (30.0, -30.0), (0.0, -30.0), (-30.0, 0.0))
    for (name, frame), (e, n) in zip(REPOSITIONS, targets, strict=True):
        lat, lon = s.latlon_e7(e, n)
        alt_rel = ALT_M + 2.0
        relative = frame in (3, 6)
        z = alt_rel if relative else s.home[2] + alt_rel
        if frame is None:  # COMMAND_LONG: no frame; ArduPilot and PX4 read param7 as AMSL
            z = s.home[2] + alt_rel
            ack = s.command(mav.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, lat / 1e7, lon / 1e7,
                            z)
        else:
            ack = s.command_int(mav.MAV_CMD_DO_REPOSITION, frame, [-1, 1, 0, math.nan], lat, lon,
                                z)
        before = s.distance_to(e, n)
        d, took = s.wait_near(e, n, wait_s)
        s.collect(2.0)
        p = s.position_m()
        out[name] = {"ack": ack, "reached": d < 5.0, "_took_s": took,
                     "alt_ok": None if ack != mav.MAV_RESULT_ACCEPTED else (
                         p is not None and abs(p[2] - alt_rel) < 1.5),
                     "mode_after": _mode_of(s.heartbeat_after()),
                     "_distance_m": [round(before, 1), round(d, 1)],
                     "_alt_m": None if p is None else round(p[2], 1)}
    return out


def _payload(s: Session) -> dict[str, Any]:
    hb = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID,
                                       0, 0, mav.MAV_STATE_ACTIVE, 3)
    got: list[Any] = []
    for k in range(10):
        s.port.send_payload(hb)
        s.port.send_payload(mav.MAVLink_named_value_int_message(k, b"USERS", 40 + k))
        got += [m for m in s.collect(0.5) if m.get_type() == "NAMED_VALUE_INT"]
    got += [m for m in s.collect(2.0) if m.get_type() == "NAMED_VALUE_INT"]
    first = got[0] if got else None
    return {"step": "payload", "forwarded": bool(got),
            "source": None if first is None else [first.get_srcSystem(),
                                                   first.get_srcComponent()],
            "_count": len(got)}


def run_session(port: Port, *, home: tuple[float, float, float] = HOME,
                arm_timeout_s: float = 150.0,
                on_step: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Run the scripted session; the transcript as a JSON-ready dict (``on_step`` sees it
    grow, step by step)."""
    s = Session(port, home=home)
    hb = s.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 600.0)
    if hb is None:
        raise RuntimeError("no HEARTBEAT from the vehicle")
    s.ardupilot = int(hb.autopilot) == mav.MAV_AUTOPILOT_ARDUPILOTMEGA
    out: dict[str, Any] = {"autopilot": "ardupilot" if s.ardupilot else "px4",
                           "home": list(home), "steps": []}

    def add(step: dict[str, Any]) -> None:
        out["steps"].append(step)
        log.info("%s done at t_boot %.1f s", step["step"], port.t_boot_s())
        if on_step is not None:
            on_step(out)

    add({"step": "boot", "autopilot": int(hb.autopilot), "type": int(hb.type), **_mode_of(hb),
         "_system_status": int(hb.system_status), "_t_boot_s": round(port.t_boot_s(), 1)})
    add(_upload(s, "upload_do_in_global_frame", do_frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT))
    add(_download(s, "download_after_do_in_global_frame"))
    add(_upload(s, "upload_nan_waypoint", nan_waypoint=True))
    add(_download(s, "download_after_nan_waypoint"))
    add(_upload(s, "upload"))
    add(_download(s, "download"))
    boot_msgs = [m for m in s.seen if m.get_type() not in
                 ("MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK", "MISSION_COUNT",
                  "MISSION_ITEM_INT", "MISSION_ITEM")]
    for step in _streams(s, boot_msgs):
        add(step)
    _quiet(s)
    add(_arm_early(s))
    add(_modes(s))
    add(_arm_ready(s, arm_timeout_s))
    add(_download(s, "download_after_arm"))
    for fn in (_takeoff, _auto, _set_current, _guided, _payload):
        add(fn(s))
    return out


# ---------------------------------------------------------------------- the mock, in memory
class MockPort:
    """The mock vehicle on a fake clock over in-memory links (GCS and payload)."""

    def __init__(self, flavour: Any, *, home: tuple[float, float, float] = HOME,
                 dt_s: float = 0.05, **config: Any) -> None:
        from sitl_mock.mock.clock import FakeClock
        from sitl_mock.mock.transport import memory_pair
        from sitl_mock.mock.vehicle import MockVehicle, VehicleConfig

        self.clock = FakeClock()
        self.dt_s = dt_s
        self.vehicle = MockVehicle(VehicleConfig(sysid=1, flavour=flavour,
                                                 home_deg=(home[0], home[1]),
                                                 home_amsl_m=home[2], **config), self.clock.now_s)
        self._gcs, gcs_v = memory_pair("gcs", "vehicle-gcs")
        self._pay, pay_v = memory_pair("payload", "vehicle-payload")
        self.vehicle.add_link("gcs", gcs_v, default_dests=[self._gcs.local_addr])
        self.vehicle.add_link("payload", pay_v, default_dests=[self._pay.local_addr])
        self._gcs_mav = mav.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self._pay_mav = mav.MAVLink(None, srcSystem=1, srcComponent=PAYLOAD_COMPID)
        self._rx = mav.MAVLink(None)
        self._rx.robust_parsing = True
        self._next_hb_s = 0.0

    def _encode(self, codec: Any, msg: Any) -> bytes:
        data = bytes(msg.pack(codec))
        codec.seq = (codec.seq + 1) % 256
        return data

    def send(self, msg: Any) -> None:
        self._gcs.send(self._encode(self._gcs_mav, msg), ("vehicle-gcs", 0))

    def send_payload(self, msg: Any) -> None:
        self._pay.send(self._encode(self._pay_mav, msg), ("vehicle-payload", 0))

    def pump(self, wait_s: float) -> list[Any]:
        out: list[Any] = []
        end = self.clock.t_s + max(wait_s, self.dt_s)
        while self.clock.t_s < end - 1e-9:
            if self.clock.t_s >= self._next_hb_s:
                self._next_hb_s = self.clock.t_s + 1.0
                self.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS,
                                                        mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
            for link in self.vehicle.links:
                link.transport.pump()  # type: ignore[attr-defined]
            self.clock.advance(self.dt_s)
            self.vehicle.update()
            for data, _ in self._gcs.recv_all():
                out.extend(m for m in (self._rx.parse_buffer(data) or [])
                           if m.get_type() != "BAD_DATA")
            self._pay.recv_all()
        return out

    def t_boot_s(self) -> float:
        return self.clock.t_s

    def close(self) -> None:
        pass


def record_mock(autopilot: str, **config: Any) -> dict[str, Any]:
    """The session against the mock's flavour ``autopilot`` ("ardupilot" or "px4")."""
    from sitl_mock.mock.flavours import FLAVOURS

    return run_session(MockPort(FLAVOURS[autopilot], **config))


# ---------------------------------------------------------------------- real SITL
class MavutilPort:
    """A real vehicle through pymavlink: the GCS link and the payload link."""

    def __init__(self, gcs_url: str, payload_url: str, *, speedup: float) -> None:
        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink import mavutil

        self.speedup = speedup
        self.gcs = _connect(mavutil, gcs_url)
        with contextlib.suppress(AttributeError, OSError):  # PX4 floods: a big UDP buffer
            self.gcs.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.payload = _connect(mavutil, payload_url, source_component=PAYLOAD_COMPID,
                                source_system=1)
        self._boot_s: float | None = None  # from time_boot_ms
        self._boot_wall = time.monotonic()
        self._beats = 0  # vehicle HEARTBEATs heard: a 1 Hz clock before any time_boot_ms
        self._t0 = time.monotonic()
        self._last_hb = 0.0

    def send(self, msg: Any) -> None:
        self.gcs.mav.send(msg)

    def send_payload(self, msg: Any) -> None:
        self.payload.mav.send(msg)

    def t_boot_s(self) -> float:
        """The last time_boot_ms heard (before any: HEARTBEATs counted), plus at most 0.3 s
        extrapolated at the nominal speedup (the vehicle may run slower on a loaded machine)."""
        ahead = min((time.monotonic() - self._boot_wall) * self.speedup, 0.3)
        if self._boot_s is None and self._beats == 0:  # nothing heard yet: the wall clock
            return (time.monotonic() - self._t0) * self.speedup
        if self._boot_s is None:
            return self._beats + ahead
        return self._boot_s + ahead

    def pump(self, wait_s: float) -> list[Any]:
        out: list[Any] = []
        end = time.monotonic() + max(wait_s / self.speedup, 0.005)
        while True:
            now = time.monotonic()
            if now - self._last_hb >= 0.5:
                self._last_hb = now
                self.gcs.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            m = self.gcs.recv_match(blocking=True, timeout=max(0.0, min(0.02, end - now)))
            if m is not None and m.get_type() != "BAD_DATA":
                ms = getattr(m, "time_boot_ms", None)
                if ms is not None and m.get_srcSystem() == 1:
                    self._boot_s = ms / 1000.0
                    self._boot_wall = time.monotonic()
                elif (self._boot_s is None and m.get_type() == "HEARTBEAT"
                      and m.get_srcSystem() == 1 and m.get_srcComponent() == 1):
                    self._beats += 1
                    self._boot_wall = time.monotonic()
                out.append(m)
            while self.payload.recv_match(blocking=False) is not None:
                pass
            if time.monotonic() >= end:
                return out

    def close(self) -> None:
        self.gcs.close()
        self.payload.close()


def _connect(mavutil: Any, url: str, **kw: Any) -> Any:
    deadline = time.monotonic() + 30.0
    while True:
        try:
            return mavutil.mavlink_connection(url, source_system=kw.get("source_system", GCS_SYSID),
                                              source_component=kw.get("source_component",
                                                                      GCS_COMPID),
                                              dialect="common", autoreconnect=True)
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def _free_tcp(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) != 0


def _free_udp(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


@dataclass
class RealInstance:
    gcs_url: str
    payload_url: str
    speedup: float


@contextlib.contextmanager
def ardupilot_instance(binary: str, *, speedup: float = 10.0, instance: int | None = None,
                       home: tuple[float, float, float] = HOME) -> Iterator[RealInstance]:
    """One ArduCopter SITL in its own temp working directory; killed (process group) after."""
    parm = Path(binary).resolve().with_name("copter.parm")
    if instance is None:
        instance = next(i for i in range(20, 60) if all(
            _free_tcp(5760 + 10 * i + k) for k in range(4)))
    work = tempfile.mkdtemp(prefix="ap-transcript-")
    cmd = [str(Path(binary).resolve()), "--model", "+", "--speedup", str(speedup), "--defaults",
           str(parm), f"-I{instance}", "--sysid", "1",
           "--home", f"{home[0]},{home[1]},{home[2]},0", "-w"]
    proc = subprocess.Popen(cmd, cwd=work, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        base = 5760 + 10 * instance
        yield RealInstance(f"tcp:127.0.0.1:{base}", f"tcp:127.0.0.1:{base + 2}", speedup)
    finally:
        _stop(proc)
        shutil.rmtree(work, ignore_errors=True)


@contextlib.contextmanager
def px4_instance(launcher: str, *, speedup: float = 10.0, instance: int | None = None,
                 home: tuple[float, float, float] = HOME) -> Iterator[RealInstance]:
    """One PX4 SITL (SIH) in its own temp working directory; killed (process group) after."""
    if instance is None:
        instance = next(i for i in range(9, 0, -1) if all(
            _free_udp(p) for p in (14540 + i, 14580 + i, 18570 + i, 14280 + i, 14030 + i)))
    work = tempfile.mkdtemp(prefix="px4-transcript-")
    env = dict(os.environ, PX4_HOME_LAT=str(home[0]), PX4_HOME_LON=str(home[1]),
               PX4_HOME_ALT=str(home[2]), PX4_PARAM_MAV_SYS_ID="1")  # the session talks to 1
    proc = subprocess.Popen([str(Path(launcher).resolve()), str(instance), work, str(speedup)],
                            cwd=work, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        yield RealInstance(f"udpin:127.0.0.1:{14540 + instance}",
                           f"udpout:127.0.0.1:{14280 + instance}", speedup)
    finally:
        _stop(proc)
        shutil.rmtree(work, ignore_errors=True)


def _stop(proc: subprocess.Popen[bytes]) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(5.0)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(5.0)


def record_real(autopilot: str, binary: str, *, speedup: float = 10.0,
                on_step: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """The session against a real SITL instance started for it (and stopped after)."""
    launch = ardupilot_instance if autopilot == "ardupilot" else px4_instance
    with launch(binary, speedup=speedup) as inst:
        port = MavutilPort(inst.gcs_url, inst.payload_url, speedup=inst.speedup)
        try:
            return run_session(port, on_step=on_step)
        finally:
            port.close()


# ---------------------------------------------------------------------- comparing
def compare(real: dict[str, Any], mock: dict[str, Any]) -> list[str]:
    """Every difference a client could see, as ``step.key: real X, mock Y`` lines."""
    diffs: list[str] = []
    by_step = {s["step"]: s for s in mock["steps"]}
    for r in real["steps"]:
        m = by_step.get(r["step"])
        if m is None:
            diffs.append(f"{r['step']}: missing in the mock transcript")
            continue
        _diff(r["step"], r, m, diffs)
    return diffs


def _diff(path: str, r: Any, m: Any, out: list[str]) -> None:
    if isinstance(r, dict) and isinstance(m, dict):
        for k in r:
            if k.startswith("_") or k == "step":
                continue
            if k not in m:
                out.append(f"{path}.{k}: real {r[k]!r}, mock has none")
            else:
                _diff(f"{path}.{k}", r[k], m[k], out)
    elif isinstance(r, list) and isinstance(m, list) and r and all(
            isinstance(x, dict) for x in r):
        if len(r) != len(m):
            out.append(f"{path}: real {len(r)} entries, mock {len(m)}")
        for k, (a, b) in enumerate(zip(r, m, strict=False)):
            _diff(f"{path}[{k}]", a, b, out)
    elif r != m:
        out.append(f"{path}: real {r!r}, mock {m!r}")


def load(path: str | Path) -> dict[str, Any]:
    return json.loads(Path(path).read_text(encoding="utf-8"))


def save(transcript: dict[str, Any], path: str | Path) -> None:
    Path(path).write_text(json.dumps(transcript, indent=1) + "\n", encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("autopilot", choices=("ardupilot", "px4"))
    ap.add_argument("--binary", help="arducopter or px4-sitl: record the real one")
    ap.add_argument("--speedup", type=float, default=10.0)
    ap.add_argument("--out", help="write the transcript here (JSON)")
    ap.add_argument("--compare", help="a transcript (JSON) to compare with the mock's")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    # SIGTERM (timeout, CI) unwinds like Ctrl-C, so the SITL instance is stopped
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    def partial(t: dict[str, Any]) -> None:
        if args.out:
            save(t, args.out)

    if args.binary:
        t = record_real(args.autopilot, args.binary, speedup=args.speedup, on_step=partial)
    else:
        t = record_mock(args.autopilot)
    if args.out:
        save(t, args.out)
    else:
        sys.stdout.write(json.dumps(t, indent=1) + "\n")
    if args.compare:
        diffs = compare(load(args.compare), t)
        for d in diffs:
            sys.stdout.write(d + "\n")
        return 1 if diffs else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
