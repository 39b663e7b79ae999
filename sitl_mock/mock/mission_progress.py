"""A mock vehicle flying its stored mission: which item is current, when it is reached.

The mission protocol (upload, download, clear) is :mod:`sitl_mock.mock.mission_server`'s; this
is the execution. :meth:`MissionProgress.load_item` points the vehicle at the current item,
running the DO items on the way (DO_CHANGE_SPEED, DO_JUMP with its repeat count) and turning to
RTL at NAV_RETURN_TO_LAUNCH; :meth:`MissionProgress.step` (each physics step in AUTO) decides
whether the item is reached (acceptance radius or the waypoint's own, hold time, take-off
altitude, landed) and moves on, sending MISSION_ITEM_REACHED and MISSION_CURRENT. A new upload
while flying restarts at the first item; an empty one ends the mission.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mav

from sitl_mock.mock.mission_server import GLOBAL_FRAMES, StoredItem

if TYPE_CHECKING:
    from sitl_mock.mock.link import Link
    from sitl_mock.mock.vehicle import MockVehicle

NAV_WITH_TARGET = frozenset({
    mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_LOITER_UNLIM, mav.MAV_CMD_NAV_LOITER_TURNS,
    mav.MAV_CMD_NAV_LOITER_TIME, mav.MAV_CMD_NAV_LAND, mav.MAV_CMD_NAV_TAKEOFF,
    mav.MAV_CMD_NAV_LOITER_TO_ALT, mav.MAV_CMD_NAV_SPLINE_WAYPOINT,
})


class MissionProgress:
    """Where one vehicle is in its mission, and the rules that move it on."""

    def __init__(self, vehicle: MockVehicle) -> None:
        self.v = vehicle
        self.done = False  # the last item was reached (MISSION_STATE_COMPLETE)
        self.climb_first = False  # on the ground at an item: climb before flying to it
        self._wp_hold_until: float | None = None
        self._jumps: dict[int, int] = {}  # DO_JUMP seq -> repeats left
        self._version = vehicle.mission.version

    def send_current(self, now: float, *, link: Link | None = None,
                     reply_to: Link | None = None) -> None:
        """MISSION_CURRENT on a change: to ``link``, or to every link (ArduPilot: to the links
        that stream it and to ``reply_to``, the link that set it; it pushes nothing else)."""
        v = self.v
        msg = v.telemetry.mission_current()
        if link is not None or v.flavour.mission_current_unasked:
            v.send(msg, now, link=link)
            return
        for k in v.links:
            if (k is reply_to or mav.MAVLINK_MSG_ID_MISSION_CURRENT in k.streams) and (
                    not v.silent):
                k.send(msg, now)

    def after_change(self, now: float) -> None:
        """React to a changed stored mission (upload, clear)."""
        v = self.v
        if v.mission.version != self._version:
            self._version = v.mission.version
            self.done = False
            self._jumps.clear()
            if v.behaviour == "MISSION":
                if v.mission.has_mission:
                    self.load_item(now)
                else:
                    v.set_mode(v.flavour.mode_for["HOLD"], now)
            self.send_current(now)

    def start(self, now: float) -> None:
        mission = self.v.mission
        if mission.current_seq < mission.first_seq:
            mission.set_current(mission.first_seq)
        self.done = False
        self.load_item(now)
        self.send_current(now)

    def set_current(self, seq: int, now: float, *, link: Link | None = None) -> bool:
        """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT from ``link``; False if there is no
        item ``seq``."""
        if not self.v.mission.set_current(seq):
            return False
        self.done = False
        self.load_item(now)
        self.send_current(now, reply_to=link)
        return True

    def load_item(self, now: float) -> None:
        """Point the vehicle at the current mission item (only while flying the mission)."""
        v = self.v
        self._wp_hold_until = None
        if v.behaviour != "MISSION" or not v.armed:
            return
        items = v.mission.items
        seq = v.mission.current_seq
        while seq < len(items) and not self.done:
            it = items[seq]
            if it.command == mav.MAV_CMD_DO_CHANGE_SPEED:
                if math.isfinite(it.param2) and it.param2 > 0:
                    v.speed_m_s = it.param2
                elif it.param2 == -1:
                    v.speed_m_s = v.cruise_m_s
                seq = self._advance(seq, now, reached=v.flavour.reached_do_items)
                continue
            if it.command == mav.MAV_CMD_DO_JUMP:
                if not (math.isfinite(it.param1) and math.isfinite(it.param2)):
                    # no item to jump to, no count: skipped, as an unusable DO item is
                    v.statustext(f"Mission: DO_JUMP {seq} has no target, skipped",
                                 mav.MAV_SEVERITY_WARNING)
                    seq = self._advance(seq, now, reached=False)
                    continue
                left = self._jumps.setdefault(seq, int(it.param2))
                target = int(it.param1)
                if left != 0 and v.mission.first_seq <= target < len(items):
                    self._jumps[seq] = left - 1
                    v.mission.current_seq = target
                    seq = target
                    self.send_current(now)
                    continue
                seq = self._advance(seq, now, reached=False)
                continue
            if it.command == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                v.behaviour = "RTL"
                v.flight.rtl_stage = "climb"
                return
            if it.command not in NAV_WITH_TARGET:
                seq = self._advance(seq, now, reached=v.flavour.reached_do_items)
                continue
            if it.command == mav.MAV_CMD_NAV_TAKEOFF and v.in_air:
                # already flying: both autopilots move on with no MISSION_ITEM_REACHED
                seq = self._advance(seq, now, reached=False)
                continue
            v.target = self._item_target(it)
            self.climb_first = not v.in_air
            return
        self.finish(now)

    def _item_target(self, it: StoredItem) -> tuple[float, float, float]:
        v = self.v
        x, y = v.state.x_m, v.state.y_m
        if it.frame in GLOBAL_FRAMES and (it.x or it.y):
            x, y = v.frame.point_to_local(it.lat_deg, it.lon_deg)
        relative = it.frame not in (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT)
        alt = it.z if relative else it.z - v.home_amsl_m
        if it.command == mav.MAV_CMD_NAV_LAND:
            alt = 0.0
        elif it.command == mav.MAV_CMD_NAV_TAKEOFF:
            x, y = v.state.x_m, v.state.y_m
            alt = max(alt, 1.0)
        else:
            alt = max(alt, 1.0)
        return (x, y, alt)

    def _advance(self, seq: int, now: float, *, reached: bool) -> int:
        v = self.v
        if reached:
            v.send(mav.MAVLink_mission_item_reached_message(seq), now)
        seq += 1
        if seq >= len(v.mission.items):
            self.done = True
            return seq
        v.mission.current_seq = seq
        self.send_current(now)
        return seq

    def finish(self, now: float) -> None:
        self.done = True
        self.v.hold_here()
        if self.v.flavour.hold_mode_after_mission and self.v.behaviour == "MISSION":
            self.v.mode = self.v.flavour.mode_for["HOLD"]
            self.v.behaviour = "HOLD"
        self.send_current(now)
        self.v.statustext("Mission finished")

    def step(self, now: float) -> None:
        """One physics step in AUTO: is the current item done? Then on to the next."""
        v = self.v
        if self.done or v.target is None:
            return
        items = v.mission.items
        seq = v.mission.current_seq
        if seq >= len(items):
            return
        it = items[seq]
        x, y, z = v.target
        if self.climb_first:
            if v.state.alt_m >= min(z, 2.5) - 0.3:
                self.climb_first = False
            return
        if it.command == mav.MAV_CMD_NAV_TAKEOFF:
            done = v.state.alt_m >= z - 0.3
        elif it.command == mav.MAV_CMD_NAV_LAND:
            done = not v.in_air
        else:
            radius = it.param2 if it.command == mav.MAV_CMD_NAV_WAYPOINT and it.param2 > 0 \
                else v.cfg.acceptance_radius_m
            done = math.hypot(x - v.state.x_m, y - v.state.y_m) <= radius and abs(
                z - v.state.alt_m) <= max(1.0, radius)
            if done and it.command == mav.MAV_CMD_NAV_WAYPOINT and it.param1 > 0:
                if self._wp_hold_until is None:
                    self._wp_hold_until = now + it.param1
                done = now >= self._wp_hold_until
        if done:
            self._advance(seq, now, reached=True)
            if not self.done:
                self.load_item(now)
            else:
                self.finish(now)
