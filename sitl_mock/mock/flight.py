"""A mock vehicle's flight model: one physics step at a time, by behaviour.

:meth:`FlightModel.step` moves the vehicle ``h`` seconds with the point-mass kinematics of
:mod:`sitl_mock.kinematics`: towards the position target (mission item, GUIDED target, take-off
column, landing spot), along a GUIDED velocity target until it times out, home in three stages
for RTL (climb to the return altitude, fly back, descend), or down under gravity once the motors
have stopped (fault injection). It also keeps the landed / in-air state, auto-disarms on the
ground, integrates the battery and ends a take-off. Mission progress (is the item reached?) is
:mod:`sitl_mock.mock.mission_progress`'s.
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mav

from sitl_mock.kinematics import KinematicState, step_to_position, step_velocity
from sitl_mock.mock.flavours import MAV_AUTOPILOT_PX4

if TYPE_CHECKING:
    from sitl_mock.mock.vehicle import MockVehicle

log = logging.getLogger(__name__)

AUTO_DISARM_S = 10.0  # PX4 COM_DISARM_PRFLT / ArduPilot DISARM_DELAY
OFFBOARD_SETPOINT_TIMEOUT_S = 1.0  # PX4 COM_OF_LOSS_T (rounded up)
GRAVITY_M_S2 = 9.81


class FlightModel:
    """Physics, landed state, auto-disarm and battery of one vehicle."""

    def __init__(self, vehicle: MockVehicle) -> None:
        self.v = vehicle
        self.flight_s = 0.0  # battery use: seconds of flight (ground idle at 5 %)
        self.rtl_stage = ""  # "climb", "return", "land" while returning
        self.falling = False  # disarmed by a fault in the air

    def _fall(self, h: float) -> None:
        """One step of a free fall, stopped on the ground."""
        s = self.v.state
        vz = s.vz_m_s - GRAVITY_M_S2 * h
        alt = max(0.0, s.alt_m + vz * h)
        down = alt > 0
        self.v.state = KinematicState(x_m=s.x_m + s.vx_m_s * h, y_m=s.y_m + s.vy_m_s * h,
                                      alt_m=alt, vx_m_s=s.vx_m_s if down else 0.0,
                                      vy_m_s=s.vy_m_s if down else 0.0,
                                      vz_m_s=vz if down else 0.0)

    def battery_remaining(self) -> float:
        return max(0.0, 1.0 - self.flight_s / self.v.cfg.battery_capacity_s)

    def step(self, h: float, t: float) -> None:
        v = self.v
        die = v.cfg.die_at_s
        if die is not None and not v.dead and t - v.boot_s >= die:
            v.dead = True
            log.info("sysid %d: died at %.1f s (fault injection)", v.sysid, t - v.boot_s)
        off = v.cfg.disarm_at_s
        if off is not None and v.armed and t - v.boot_s >= off:
            v.cfg = replace(v.cfg, disarm_at_s=None)  # once
            v.statustext("Failsafe activated")
            v.disarm(t)
            self.falling = True
            log.info("sysid %d: disarmed at %.1f s (fault injection)", v.sysid, t - v.boot_s)
        stall = v.cfg.stall_s
        if stall is not None and not v.dead:
            silent = stall[0] <= t - v.boot_s < stall[1]
            if silent != v.silent:
                log.info("sysid %d: %s at %.1f s (fault injection)", v.sysid,
                         "stalled" if silent else "answers again", t - v.boot_s)
            v.silent = silent
        if self.falling and not v.armed and v.state.alt_m > 0:  # motors off in the air
            self._fall(h)
        if v.dead:
            if v.state.alt_m > 0:
                self._fall(h)
            else:
                v.silent = True
            v.armed = False
            return
        if v.armed:
            self.flight_s += h if v.in_air else 0.05 * h
        if not v.armed:
            return
        s = v.state
        b = v.behaviour
        if b == "RTL":
            self._rtl(h, t)
        elif b == "GUIDED" and v.velocity_target is not None:
            vn, ve, vd, until = v.velocity_target
            if t > until:
                v.velocity_target = None
                v.hold_here()
            else:
                v.state = step_velocity(s, (ve, vn), h, v.limits, -vd)
                if v.state.alt_m < 0:
                    v.state = KinematicState(x_m=v.state.x_m, y_m=v.state.y_m)
        elif v.target is not None:
            x, y, z = v.target
            if b == "MISSION" and v.progress.climb_first:
                v.state = step_to_position(s, (s.x_m, s.y_m), z, h, v.limits, 0.0)
            elif b == "LAND":
                v.state = step_to_position(s, (x, y), 0.0 if math.hypot(
                    x - s.x_m, y - s.y_m) < 1.0 else s.alt_m, h, v.limits, v.speed_m_s)
            else:
                v.state = step_to_position(s, (x, y), z, h, v.limits, v.speed_m_s)
        if b == "GUIDED" and v.flavour.offboard_needs_setpoints and (
                t - v.last_setpoint_s > OFFBOARD_SETPOINT_TIMEOUT_S) and v.in_air:
            v.statustext("Offboard: setpoints lost, holding", mav.MAV_SEVERITY_WARNING)
            v.set_mode(v.flavour.mode_for["HOLD"], t)
        self._landed_logic(t)
        if b == "TAKEOFF" and v.state.alt_m >= v.takeoff_alt_m - 0.1:
            if v.flavour.autopilot == MAV_AUTOPILOT_PX4:
                v.mode = "AUTO.LOITER"
                v.behaviour = "HOLD"
            else:
                v.behaviour = "GUIDED"
            v.target = (v.state.x_m, v.state.y_m, v.takeoff_alt_m)
        elif b == "MISSION":
            v.progress.step(t)

    def _rtl(self, h: float, t: float) -> None:
        v = self.v
        s = v.state
        hx, hy = v.home_xy_m
        stage = self.rtl_stage or "climb"
        far = math.hypot(hx - s.x_m, hy - s.y_m) > v.cfg.acceptance_radius_m
        if stage == "climb":
            want = max(s.alt_m, v.cfg.rtl_alt_m) if far else s.alt_m
            v.state = step_to_position(s, (s.x_m, s.y_m), want, h, v.limits, 0.0)
            if abs(v.state.alt_m - want) < 0.2:
                self.rtl_stage = "return"
        elif stage == "return":
            v.state = step_to_position(s, (hx, hy), s.alt_m, h, v.limits, v.speed_m_s)
            if not far:
                self.rtl_stage = "land"
        else:
            v.state = step_to_position(s, (hx, hy), 0.0, h, v.limits, v.speed_m_s)
        self._landed_logic(t)

    def _landed_logic(self, t: float) -> None:
        v = self.v
        s = v.state
        if s.alt_m > 0.3:
            if not v.in_air:
                v.in_air = True
            return
        if v.in_air and s.vz_m_s <= 0.0 and v.behaviour in ("LAND", "RTL", "MISSION"):
            if s.alt_m <= 0.05:
                v.in_air = False
                v.landed_since_s = t
                v.state = KinematicState(x_m=s.x_m, y_m=s.y_m)
                v.statustext("Landed")
        if not v.in_air and v.behaviour not in ("TAKEOFF",) and not (
                v.behaviour == "MISSION" and v.progress.climb_first) and (
                t - max(v.landed_since_s, v.armed_at_s) >= AUTO_DISARM_S
                or v.behaviour in ("LAND", "RTL") and t - v.landed_since_s >= 2.0):
            v.disarm(t)
