"""Multicopter point-mass kinematics shared by the fast simulator and the MAVLink mock.

A vehicle is a point with a horizontal velocity limited in magnitude (``speed_m_s``) and in rate
of change (``accel_m_s2``), and a vertical velocity limited by ``climb_m_s`` / ``descent_m_s``.
Position targets are approached on a braking curve, so the vehicle stops at the target without
overshoot (what a GUIDED position target or an AUTO waypoint does on a real autopilot).

In AUTO (:func:`fly` with an origin) the vehicle follows the line from one waypoint to the
next, as ArduPilot's and PX4's mission navigation do, so a lane is flown where it was planned.

Pure Python floats (``math``), no numpy: one step costs a few microseconds, and the cruise fast
path (:func:`cruise_step`) takes whole sample periods at once when the motion is exactly uniform.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

_EPS_M = 1e-9


@dataclass(frozen=True, kw_only=True, slots=True)
class KinematicLimits:
    speed_m_s: float  # horizontal ground speed limit
    accel_m_s2: float  # horizontal acceleration limit
    climb_m_s: float = 3.0
    descent_m_s: float = 2.0


@dataclass(frozen=True, kw_only=True, slots=True)
class KinematicState:
    """Position in the area's local frame (x east, y north, altitude up) and velocity."""

    x_m: float
    y_m: float
    alt_m: float = 0.0
    vx_m_s: float = 0.0
    vy_m_s: float = 0.0
    vz_m_s: float = 0.0

    @property
    def position_m(self) -> tuple[float, float]:
        return (self.x_m, self.y_m)

    @property
    def velocity_m_s(self) -> tuple[float, float]:
        return (self.vx_m_s, self.vy_m_s)

    @property
    def ground_speed_m_s(self) -> float:
        return math.hypot(self.vx_m_s, self.vy_m_s)


def braking_speed_m_s(distance_m: float, accel_m_s2: float, dt_s: float) -> float:
    """Highest speed from which a vehicle decelerating ``accel`` per step of ``dt`` stops in time.

    Solves v^2 / (2a) + v dt / 2 = d (the discrete braking distance), so that integrating with
    step ``dt`` never carries the vehicle past the target.
    """
    if distance_m <= 0.0:
        return 0.0
    half = 0.5 * accel_m_s2 * dt_s
    return -half + math.sqrt(half * half + 2.0 * accel_m_s2 * distance_m)


def _vertical(alt_m: float, vz_m_s: float, target_alt_m: float | None, dt_s: float,
              limits: KinematicLimits) -> tuple[float, float]:
    if target_alt_m is None:
        return alt_m, 0.0
    dz = target_alt_m - alt_m
    if abs(dz) <= _EPS_M:
        return target_alt_m, 0.0
    vmax = limits.climb_m_s if dz > 0 else limits.descent_m_s
    want = min(vmax, braking_speed_m_s(abs(dz), limits.accel_m_s2, dt_s), abs(dz) / dt_s)
    want = math.copysign(want, dz)
    dv = want - vz_m_s
    lim = limits.accel_m_s2 * dt_s
    if dv > lim:
        dv = lim
    elif dv < -lim:
        dv = -lim
    vz = vz_m_s + dv
    new_alt = alt_m + vz * dt_s
    if (target_alt_m - new_alt) * dz <= 0.0:  # reached or passed: stop on the target
        return target_alt_m, 0.0
    return new_alt, vz


_ON_TRACK_M = 1e-3
TRACK_LOOKAHEAD_M = 15.0
"""Track following (AUTO) steers at a point this far ahead along the leg, so the vehicle flies
the line from one waypoint to the next, as ArduPilot's and PX4's mission navigation do."""


def _step_xy(x: float, y: float, vx: float, vy: float, tx: float, ty: float, dt_s: float,
             cruise: float, vmax: float, accel: float,
             origin: tuple[float, float] | None = None) -> tuple[float, float, float, float]:
    """The horizontal part of :func:`step_to_position` on plain floats.

    With ``origin`` the vehicle follows the line origin -> target: it steers at a point
    :data:`TRACK_LOOKAHEAD_M` ahead of its projection on the line (the speed still comes from
    the distance to the target).
    """
    ex = tx - x
    ey = ty - y
    dist = math.hypot(ex, ey)
    if dist <= _EPS_M:
        return tx, ty, 0.0, 0.0
    half = 0.5 * accel * dt_s
    brake = -half + math.sqrt(half * half + 2.0 * accel * dist)
    want = min(cruise, brake, dist / dt_s)
    ux = ex / dist
    uy = ey / dist
    if origin is not None:
        lx, ly = tx - origin[0], ty - origin[1]
        seg = math.hypot(lx, ly)
        if seg > _EPS_M:
            lx /= seg
            ly /= seg
            along = (x - origin[0]) * lx + (y - origin[1]) * ly
            cross = (x - origin[0]) * ly - (y - origin[1]) * lx
            if abs(cross) < _ON_TRACK_M and abs(vx * ly - vy * lx) < _ON_TRACK_M:
                # On the line to a millimetre: put it exactly there (so the cruise fast path
                # applies instead of an endless exponential approach).
                x, y = origin[0] + lx * along, origin[1] + ly * along
                ex, ey = tx - x, ty - y
                dist = math.hypot(ex, ey)
                if dist <= _EPS_M:
                    return tx, ty, 0.0, 0.0
                ux, uy = ex / dist, ey / dist
                want = min(cruise, -half + math.sqrt(half * half + 2.0 * accel * dist),
                           dist / dt_s)
                sp = vx * ux + vy * uy
                vx, vy = ux * sp, uy * sp
            elif along + TRACK_LOOKAHEAD_M < seg:
                cx = origin[0] + lx * (along + TRACK_LOOKAHEAD_M) - x
                cy = origin[1] + ly * (along + TRACK_LOOKAHEAD_M) - y
                cd = math.hypot(cx, cy)
                ux, uy = cx / cd, cy / cd
    dvx = ux * want - vx
    dvy = uy * want - vy
    dv = math.hypot(dvx, dvy)
    lim = accel * dt_s
    if dv > lim:
        dvx *= lim / dv
        dvy *= lim / dv
    vx += dvx
    vy += dvy
    sp = math.hypot(vx, vy)
    if sp > vmax:
        vx *= vmax / sp
        vy *= vmax / sp
    nx = x + vx * dt_s
    ny = y + vy * dt_s
    # Past the target (projection beyond it) or within a rounding error: stop on it.
    rx = tx - nx
    ry = ty - ny
    if rx * ex + ry * ey <= 0.0 and math.hypot(rx, ry) <= max(sp * dt_s, 1e-6):
        return tx, ty, 0.0, 0.0
    return nx, ny, vx, vy


def step_to_position(
    state: KinematicState,
    target_xy_m: tuple[float, float],
    target_alt_m: float | None,
    dt_s: float,
    limits: KinematicLimits,
    speed_m_s: float | None = None,
) -> KinematicState:
    """One step of ``dt_s`` toward a position target, stopping on it without overshoot.

    The wanted velocity points at the target with magnitude min(cruise, braking speed); the
    velocity moves toward it by at most ``accel * dt`` and never exceeds the speed limit.
    ``speed_m_s`` is the commanded cruise speed (clipped to the limit); ``target_alt_m`` None
    keeps the altitude.
    """
    cruise = limits.speed_m_s if speed_m_s is None else min(speed_m_s, limits.speed_m_s)
    alt, vz = _vertical(state.alt_m, state.vz_m_s, target_alt_m, dt_s, limits)
    x, y, vx, vy = _step_xy(state.x_m, state.y_m, state.vx_m_s, state.vy_m_s, target_xy_m[0],
                            target_xy_m[1], dt_s, cruise, limits.speed_m_s, limits.accel_m_s2)
    return KinematicState(x_m=x, y_m=y, alt_m=alt, vx_m_s=vx, vy_m_s=vy, vz_m_s=vz)


def fly(
    state: KinematicState,
    waypoints_m: Sequence[tuple[float, float]],
    index: int,
    target_alt_m: float | None,
    duration_s: float,
    dt_s: float,
    limits: KinematicLimits,
    speed_m_s: float | None = None,
    acceptance_m: float | None = None,
    origin_m: tuple[float, float] | None = None,
) -> tuple[KinematicState, int]:
    """Fly toward ``waypoints_m[index]`` for ``duration_s`` in steps of ``dt_s``.

    With ``acceptance_m`` (AUTO) the next waypoint becomes the target as soon as the vehicle is
    within that distance of the current one; the returned index is then the waypoint being flown
    to (``len(waypoints_m)`` once the last one is reached, after which the vehicle stops on it).
    Without (GUIDED) the one target is kept. With ``origin_m`` (AUTO) the vehicle follows the
    line from ``origin_m`` to the first target, then from each waypoint to the next. Same
    arithmetic as repeated :func:`step_to_position` otherwise, on plain floats.
    """
    cruise = limits.speed_m_s if speed_m_s is None else min(speed_m_s, limits.speed_m_s)
    vmax = limits.speed_m_s
    accel = limits.accel_m_s2
    steps = max(1, round(duration_s / dt_s))
    h = duration_s / steps
    x, y, vx, vy = state.x_m, state.y_m, state.vx_m_s, state.vy_m_s
    alt, vz = state.alt_m, state.vz_m_s
    level = target_alt_m is None or (alt == target_alt_m and vz == 0.0)
    n = len(waypoints_m)
    if index >= n:
        return state, index
    tx, ty = waypoints_m[index]
    acc2 = -1.0 if acceptance_m is None else acceptance_m * acceptance_m
    for _ in range(steps):
        if not level:
            alt, vz = _vertical(alt, vz, target_alt_m, h, limits)
        x, y, vx, vy = _step_xy(x, y, vx, vy, tx, ty, h, cruise, vmax, accel, origin_m)
        if acc2 >= 0.0 and (x - tx) ** 2 + (y - ty) ** 2 <= acc2:
            index += 1
            if index >= n:
                break
            if origin_m is not None:
                origin_m = (tx, ty)
            tx, ty = waypoints_m[index]
    return KinematicState(x_m=x, y_m=y, alt_m=alt, vx_m_s=vx, vy_m_s=vy, vz_m_s=vz), index


def cruise_step(
    state: KinematicState,
    target_xy_m: tuple[float, float],
    target_alt_m: float | None,
    duration_s: float,
    dt_s: float,
    limits: KinematicLimits,
    speed_m_s: float | None = None,
) -> KinematicState | None:
    """The state after ``duration_s`` of uniform cruise, or None if the motion is not uniform.

    Uniform means: flying straight at the target at the cruise speed, at the wanted altitude, and
    staying outside the braking distance for the whole duration. Fine steps of
    :func:`step_to_position` would then each add exactly ``v * dt``, so one step is the same
    result (to rounding) at a fraction of the cost.
    """
    cruise = limits.speed_m_s if speed_m_s is None else min(speed_m_s, limits.speed_m_s)
    ex = target_xy_m[0] - state.x_m
    ey = target_xy_m[1] - state.y_m
    dist = math.hypot(ex, ey)
    if dist <= _EPS_M or (target_alt_m is not None and abs(target_alt_m - state.alt_m) > _EPS_M):
        return None
    ux = ex / dist
    uy = ey / dist
    if abs(state.vx_m_s - ux * cruise) > 1e-6 or abs(state.vy_m_s - uy * cruise) > 1e-6:
        return None
    travel = cruise * duration_s
    if braking_speed_m_s(dist - travel - cruise * dt_s, limits.accel_m_s2, dt_s) < cruise:
        return None
    return KinematicState(
        x_m=state.x_m + ux * travel, y_m=state.y_m + uy * travel,
        alt_m=state.alt_m if target_alt_m is None else target_alt_m,
        vx_m_s=ux * cruise, vy_m_s=uy * cruise, vz_m_s=0.0,
    )


def advance_to_position(
    state: KinematicState,
    target_xy_m: tuple[float, float],
    target_alt_m: float | None,
    duration_s: float,
    dt_s: float,
    limits: KinematicLimits,
    speed_m_s: float | None = None,
) -> KinematicState:
    """:func:`step_to_position` repeated over ``duration_s`` in steps of ``dt_s``, taking the
    :func:`cruise_step` shortcut when the motion is uniform."""
    fast = cruise_step(state, target_xy_m, target_alt_m, duration_s, dt_s, limits, speed_m_s)
    if fast is not None:
        return fast
    steps = max(1, round(duration_s / dt_s))
    h = duration_s / steps
    for _ in range(steps):
        state = step_to_position(state, target_xy_m, target_alt_m, h, limits, speed_m_s)
    return state


def step_velocity(
    state: KinematicState,
    v_cmd_xy: tuple[float, float],
    dt_s: float,
    limits: KinematicLimits,
    vz_cmd_m_s: float = 0.0,
) -> KinematicState:
    """One step of ``dt_s`` toward a commanded velocity (GUIDED velocity target).

    The horizontal velocity changes by at most ``accel * dt`` and is clipped to the speed limit;
    the vertical velocity command is clipped to the climb / descent limits.
    """
    cx, cy = v_cmd_xy
    sp = math.hypot(cx, cy)
    if sp > limits.speed_m_s:
        cx *= limits.speed_m_s / sp
        cy *= limits.speed_m_s / sp
    dvx = cx - state.vx_m_s
    dvy = cy - state.vy_m_s
    dv = math.hypot(dvx, dvy)
    lim = limits.accel_m_s2 * dt_s
    if dv > lim:
        dvx *= lim / dv
        dvy *= lim / dv
    vx = state.vx_m_s + dvx
    vy = state.vy_m_s + dvy
    vz_want = min(max(vz_cmd_m_s, -limits.descent_m_s), limits.climb_m_s)
    dvz = min(max(vz_want - state.vz_m_s, -lim), lim)
    vz = state.vz_m_s + dvz
    return KinematicState(x_m=state.x_m + vx * dt_s, y_m=state.y_m + vy * dt_s,
                          alt_m=state.alt_m + vz * dt_s, vx_m_s=vx, vy_m_s=vy, vz_m_s=vz)


def arrived(
    state: KinematicState,
    target: tuple[float, float] | tuple[float, float, float],
    acceptance_m: float,
) -> bool:
    """True when the vehicle is within ``acceptance_m`` of the target.

    A 2-tuple target is checked horizontally; a 3-tuple ``(x, y, alt)`` in 3-D.
    """
    dx = target[0] - state.x_m
    dy = target[1] - state.y_m
    if len(target) == 3:
        dz = target[2] - state.alt_m  # type: ignore[misc]
        return dx * dx + dy * dy + dz * dz <= acceptance_m * acceptance_m
    return dx * dx + dy * dy <= acceptance_m * acceptance_m
