"""Collision avoidance by the Point of Closest Approach (seed section 3.3, eq. 12-23).

Implemented in the corrected form of DESIGN.md errata 1-5:

1. c = V_A - V_B, d = p_A - p_B, tau = -(d . c) / (c . c), d_p = d + c tau (d_p is orthogonal
   to c). Only tau > 0 is a future conflict.
2. d_VSB points along -d_p.
3. The two offsets together add d_safe + d*_margin - |d_p| to the pass distance, shared in the
   ratio |V_B| : |V_A| (A takes the share proportional to B's speed, as in eq. 19/20).
4. The offsets are positions to be reached by tau; the velocity command is V + d_VS / tau,
   clipped to the speed limit U.
5. c = 0: no future approach. d_p = 0 (head-on): a fixed side, both turn right.

Frame: local metres, x east and y north; velocities in m/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Vec = tuple[float, float]

_HEAD_ON_M = 1e-6
"""A pass distance below this is treated as exactly head-on (d_p = 0)."""


@dataclass(frozen=True, kw_only=True)
class Track:
    """A drone's shared state: position (m) and velocity (m/s) in the local frame."""

    position_m: Vec
    velocity_m_s: Vec


@dataclass(frozen=True, kw_only=True)
class Approach:
    """Closest approach of A relative to B (eq. 13-16, erratum 1).

    ``tau_s`` is the time to it (inf without relative motion, negative if it is past),
    ``pass_vector_m`` is d_p = d + c tau (A minus B at that time), ``pass_distance_m`` its norm.
    """

    tau_s: float
    pass_vector_m: Vec
    pass_distance_m: float


@dataclass(frozen=True, kw_only=True)
class Avoidance:
    """Position offsets d_VSA, d_VSB (m) to be reached by ``tau_s`` (eq. 19-20, errata 2-3)."""

    tau_s: float
    offset_a_m: Vec
    offset_b_m: Vec
    pass_distance_m: float  # predicted without avoidance
    target_pass_distance_m: float  # d_safe + margin, predicted with the offsets


def _dot(u: Vec, v: Vec) -> float:
    return u[0] * v[0] + u[1] * v[1]


def closest_approach(a: Track, b: Track) -> Approach:
    """Time and vector of the closest approach of two constant-velocity tracks.

    tau = -(d . c) / (c . c) and d_p = d + c tau with c = V_A - V_B, d = p_A - p_B (eq. 15-16,
    erratum 1). With c = 0 the distance never changes: tau = inf and d_p = d.
    """
    d = (a.position_m[0] - b.position_m[0], a.position_m[1] - b.position_m[1])
    c = (a.velocity_m_s[0] - b.velocity_m_s[0], a.velocity_m_s[1] - b.velocity_m_s[1])
    cc = _dot(c, c)
    if cc == 0.0:
        return Approach(tau_s=math.inf, pass_vector_m=d, pass_distance_m=math.hypot(*d))
    tau = -_dot(d, c) / cc
    dp = (d[0] + c[0] * tau, d[1] + c[1] * tau)
    return Approach(tau_s=tau, pass_vector_m=dp, pass_distance_m=math.hypot(*dp))


def avoidance_offsets(
    a: Track, b: Track, *, d_safe_m: float, margin_m: float, horizon_s: float
) -> Avoidance | None:
    """Offsets that open the pass distance to d_safe + margin, or None if there is no conflict.

    None when tau <= 0 (diverging or at the closest point now), tau > ``horizon_s`` (including
    no relative motion) or the pass distance is already >= ``d_safe_m`` (eq. 17).

    Otherwise d_VSA = k_A u and d_VSB = -k_B u with u = d_p / |d_p|,
    k_A + k_B = d_safe + margin - |d_p| and k_A : k_B = |V_B| : |V_A| (equal if both are 0)
    (eq. 18-20 with errata 2-3). Head-on (d_p = 0), u is the right-hand normal of c, so A moves
    to the right of its velocity and B to the right of its own when they meet nose to nose.
    """
    app = closest_approach(a, b)
    tau = app.tau_s
    if not (tau > 0.0) or tau > horizon_s or app.pass_distance_m >= d_safe_m:
        return None
    if app.pass_distance_m > _HEAD_ON_M:
        ux = app.pass_vector_m[0] / app.pass_distance_m
        uy = app.pass_vector_m[1] / app.pass_distance_m
    else:
        cx = a.velocity_m_s[0] - b.velocity_m_s[0]
        cy = a.velocity_m_s[1] - b.velocity_m_s[1]
        norm = math.hypot(cx, cy)
        ux, uy = cy / norm, -cx / norm  # c rotated clockwise: right of A's relative motion
    extra_m = d_safe_m + margin_m - app.pass_distance_m
    speed_a = math.hypot(*a.velocity_m_s)
    speed_b = math.hypot(*b.velocity_m_s)
    total_speed = speed_a + speed_b
    share_a = 0.5 if total_speed == 0.0 else speed_b / total_speed
    k_a = extra_m * share_a
    k_b = extra_m - k_a
    return Avoidance(
        tau_s=tau,
        offset_a_m=(k_a * ux, k_a * uy),
        offset_b_m=(-k_b * ux, -k_b * uy),
        pass_distance_m=app.pass_distance_m,
        target_pass_distance_m=d_safe_m + margin_m,
    )


def avoidance_velocity(
    v_m_s: Vec, offset_m: Vec, tau_s: float, speed_limit_m_s: float
) -> Vec:
    """Velocity command V + d_VS / tau, scaled down to at most ``speed_limit_m_s`` (eq. 21-23,
    erratum 4).

    Held for tau seconds it moves the drone by ``offset_m`` relative to its original track.
    Both drones doing so for tau, then resuming V, pass at
    (d_safe + margin) * D / sqrt(T^2 + D^2) where T = |d_VSA| + |d_VSB| and D = |c| tau, the
    relative distance still to close: at least d_safe when D >= T * d_safe / sqrt(margin *
    (2 d_safe + margin)) (e.g. D >= 1.13 T for d_safe 30 m, margin 10 m), i.e. when the conflict is
    acted on early enough. Clipping to the speed limit shortens the offset reached.
    """
    if not tau_s > 0:
        raise ValueError(f"tau_s must be > 0, got {tau_s}")
    if not speed_limit_m_s > 0:
        raise ValueError(f"speed_limit_m_s must be > 0, got {speed_limit_m_s}")
    vx = v_m_s[0] + offset_m[0] / tau_s
    vy = v_m_s[1] + offset_m[1] / tau_s
    speed = math.hypot(vx, vy)
    if speed > speed_limit_m_s:
        scale = speed_limit_m_s / speed
        vx, vy = vx * scale, vy * scale
    return (vx, vy)
