"""Point-mass kinematics: limits respected, targets reached without overshoot."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from sitl_mock.kinematics import (
    KinematicLimits,
    KinematicState,
    advance_to_position,
    arrived,
    step_to_position,
    step_velocity,
)

LIMITS = KinematicLimits(speed_m_s=10.0, accel_m_s2=2.5, climb_m_s=3.0, descent_m_s=2.0)


def fly(state, target, dt=0.1, steps=5000, alt=None, speed=None):
    states = [state]
    for _ in range(steps):
        state = step_to_position(state, target, alt, dt, LIMITS, speed)
        states.append(state)
        if state.position_m == target and state.ground_speed_m_s == 0.0 and (
            alt is None or state.alt_m == alt
        ):
            break
    return states


def test_reaches_target_and_stops_there():
    states = fly(KinematicState(x_m=0.0, y_m=0.0), (300.0, 400.0))
    last = states[-1]
    assert last.position_m == (300.0, 400.0)
    assert last.ground_speed_m_s == 0.0
    # 500 m at 10 m/s plus ~4 s to accelerate and brake: about 54 s, not much more.
    assert 50.0 <= 0.1 * (len(states) - 1) <= 58.0


@settings(max_examples=100, deadline=None)
@given(
    tx=st.floats(-300, 300), ty=st.floats(-300, 300),
    vx=st.floats(-10, 10), vy=st.floats(-10, 10),
    speed=st.one_of(st.none(), st.floats(2.0, 20.0)),
)
def test_never_exceeds_speed_or_accel_and_never_overshoots(tx, ty, vx, vy, speed):
    s = math.hypot(vx, vy)
    if s > 10.0:
        vx, vy = vx * 10.0 / s, vy * 10.0 / s
    start = KinematicState(x_m=0.0, y_m=0.0, vx_m_s=vx, vy_m_s=vy)
    states = fly(start, (tx, ty), speed=speed, steps=3000)
    cap = LIMITS.speed_m_s if speed is None else min(speed, LIMITS.speed_m_s)
    for a, b in zip(states, states[1:], strict=False):
        assert b.ground_speed_m_s <= LIMITS.speed_m_s + 1e-9
        dv = math.hypot(b.vx_m_s - a.vx_m_s, b.vy_m_s - a.vy_m_s)
        if b.ground_speed_m_s > 0:  # the final snap onto the target is the only exception
            assert dv <= LIMITS.accel_m_s2 * 0.1 + 1e-9
    assert states[-1].position_m == (tx, ty)
    # Starting at rest toward the target, the speed never exceeds the commanded cruise.
    if vx == vy == 0.0:
        assert max(st_.ground_speed_m_s for st_ in states) <= cap + 1e-9
        # and the vehicle never goes beyond the target along the line of flight.
        d = math.hypot(tx, ty)
        if d > 0:
            assert max((p.x_m * tx + p.y_m * ty) / d for p in states) <= d + 1e-6


def test_climb_and_descent_limits():
    states = fly(KinematicState(x_m=0.0, y_m=0.0, alt_m=0.0), (0.0, 0.0), alt=60.0)
    assert states[-1].alt_m == 60.0
    assert max(s.vz_m_s for s in states) <= LIMITS.climb_m_s + 1e-9
    states = fly(states[-1], (0.0, 0.0), alt=0.0)
    assert states[-1].alt_m == 0.0
    assert min(s.vz_m_s for s in states) >= -LIMITS.descent_m_s - 1e-9


def test_cruise_fast_path_matches_fine_integration():
    start = KinematicState(x_m=0.0, y_m=0.0, alt_m=50.0, vx_m_s=10.0, vy_m_s=0.0)
    fast = advance_to_position(start, (1000.0, 0.0), 50.0, 0.5, 0.1, LIMITS)
    fine = start
    for _ in range(5):
        fine = step_to_position(fine, (1000.0, 0.0), 50.0, 0.1, LIMITS)
    assert math.isclose(fast.x_m, fine.x_m, abs_tol=1e-9) and fast.vx_m_s == fine.vx_m_s
    # Near the target the fast path is not taken and braking starts on time.
    near = KinematicState(x_m=990.0, y_m=0.0, alt_m=50.0, vx_m_s=10.0)
    s = advance_to_position(near, (1000.0, 0.0), 50.0, 0.5, 0.1, LIMITS)
    assert s.x_m < 1000.0 and s.vx_m_s < 10.0


def test_step_velocity_limits():
    s = KinematicState(x_m=0.0, y_m=0.0)
    for _ in range(100):
        s = step_velocity(s, (30.0, 0.0), 0.1, LIMITS)
    assert math.isclose(s.ground_speed_m_s, 10.0)
    s1 = step_velocity(s, (-10.0, 0.0), 0.1, LIMITS)
    assert math.isclose(s.vx_m_s - s1.vx_m_s, 0.25)


def test_arrived_inside_and_outside_acceptance():
    s = KinematicState(x_m=0.0, y_m=0.0, alt_m=10.0)
    assert arrived(s, (4.9, 0.0), 5.0)
    assert not arrived(s, (5.1, 0.0), 5.0)
    assert not arrived(s, (4.0, 0.0, 14.0), 5.0)
    assert arrived(s, (3.0, 0.0, 13.0), 5.0)


def test_auto_follows_the_leg_not_the_straight_line_from_where_it_is():
    """5 m off the lane at its start: back on it within ~100 m, then on it to the end."""
    from sitl_mock.kinematics import fly

    s = KinematicState(x_m=5.0, y_m=0.0, alt_m=50.0, vx_m_s=0.0, vy_m_s=10.0)
    lane = [(0.0, 1000.0), (1000.0, 1000.0)]
    worst_after_100 = 0.0
    index = 0
    for _ in range(500):
        s, index = fly(s, lane, index, 50.0, 0.5, 0.1, LIMITS, None, 5.0, origin_m=(0.0, 0.0))
        if index == 0 and 100.0 < s.y_m < 990.0:
            worst_after_100 = max(worst_after_100, abs(s.x_m))
        assert s.ground_speed_m_s <= LIMITS.speed_m_s + 1e-9
    assert worst_after_100 < 0.01
    assert index == 2  # both waypoints accepted within 5 m
    # Without an origin (GUIDED) it flies straight at the target instead.
    g = KinematicState(x_m=5.0, y_m=0.0, alt_m=50.0, vx_m_s=0.0, vy_m_s=10.0)
    g, _ = fly(g, [(0.0, 1000.0)], 0, 50.0, 50.0, 0.1, LIMITS)
    assert 2.0 < g.x_m < 3.0  # halfway along the slanted line
