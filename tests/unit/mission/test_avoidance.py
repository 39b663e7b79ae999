"""Point of Closest Approach avoidance (seed eq. 12-23, corrected per DESIGN.md errata 1-5)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from mission.avoidance import (
    Track,
    avoidance_offsets,
    avoidance_velocity,
    closest_approach,
)

pytestmark = pytest.mark.unit

D_SAFE = 30.0
MARGIN = 10.0
HORIZON = 30.0


def _offsets(a: Track, b: Track, horizon_s: float = HORIZON):
    return avoidance_offsets(a, b, d_safe_m=D_SAFE, margin_m=MARGIN, horizon_s=horizon_s)


def _shifted(t: Track, offset) -> Track:
    p = t.position_m
    return Track(position_m=(p[0] + offset[0], p[1] + offset[1]), velocity_m_s=t.velocity_m_s)


def _min_distance_flying_commands(a: Track, b: Track, av, limit: float = 1e9) -> float:
    """Fly both commands for tau, then the original velocities; smallest distance seen."""
    va = avoidance_velocity(a.velocity_m_s, av.offset_a_m, av.tau_s, limit)
    vb = avoidance_velocity(b.velocity_m_s, av.offset_b_m, av.tau_s, limit)
    t = np.linspace(0.0, av.tau_s, 4001)[:, None]
    pa = np.asarray(a.position_m) + t * np.asarray(va)
    pb = np.asarray(b.position_m) + t * np.asarray(vb)
    during = np.linalg.norm(pa - pb, axis=1).min()
    after = closest_approach(
        Track(position_m=tuple(pa[-1]), velocity_m_s=a.velocity_m_s),
        Track(position_m=tuple(pb[-1]), velocity_m_s=b.velocity_m_s),
    )
    assert after.tau_s <= 1e-6  # from tau on they only separate
    return float(during)


def test_closest_approach_uses_the_corrected_sign_of_tau():
    # A 200 m west of B, both closing at 10 m/s: they meet at tau = +10 s (eq. 16 as printed
    # would give -10 s).
    a = Track(position_m=(0.0, 5.0), velocity_m_s=(10.0, 0.0))
    b = Track(position_m=(200.0, 0.0), velocity_m_s=(-10.0, 0.0))
    app = closest_approach(a, b)
    assert app.tau_s == pytest.approx(10.0)
    assert app.pass_vector_m == pytest.approx((0.0, 5.0))
    assert app.pass_distance_m == pytest.approx(5.0)


def test_crossing_conflict_offsets_open_the_pass_to_d_safe_plus_margin():
    a = Track(position_m=(-100.0, 0.0), velocity_m_s=(10.0, 0.0))
    b = Track(position_m=(0.0, -90.0), velocity_m_s=(0.0, 10.0))
    app = closest_approach(a, b)
    assert 0 < app.tau_s < HORIZON and app.pass_distance_m < D_SAFE
    av = _offsets(a, b)
    assert av is not None
    # d_VSA along +d_p, d_VSB along -d_p (erratum 2).
    u = np.asarray(app.pass_vector_m) / app.pass_distance_m
    assert np.dot(av.offset_a_m, u) > 0 and np.dot(av.offset_b_m, u) < 0
    for off in (av.offset_a_m, av.offset_b_m):
        assert abs(off[0] * u[1] - off[1] * u[0]) < 1e-9  # parallel to d_p
    # Together they add d_safe + margin - |d_p| (erratum 3).
    total = np.linalg.norm(av.offset_a_m) + np.linalg.norm(av.offset_b_m)
    assert total == pytest.approx(D_SAFE + MARGIN - app.pass_distance_m)
    # The offset tracks pass at d_safe + margin.
    after = closest_approach(_shifted(a, av.offset_a_m), _shifted(b, av.offset_b_m))
    assert after.pass_distance_m == pytest.approx(D_SAFE + MARGIN)
    assert after.pass_distance_m >= D_SAFE
    assert _min_distance_flying_commands(a, b, av) >= D_SAFE


def test_split_follows_the_other_drones_speed():
    # |V_A| = 4, |V_B| = 12: A takes 12/16 of the extra distance, B 4/16 (eq. 19-20).
    a = Track(position_m=(0.0, 0.0), velocity_m_s=(4.0, 0.0))
    b = Track(position_m=(320.0, 10.0), velocity_m_s=(-12.0, 0.0))
    av = _offsets(a, b)
    assert av is not None
    extra = D_SAFE + MARGIN - 10.0
    assert np.linalg.norm(av.offset_a_m) == pytest.approx(extra * 12 / 16)
    assert np.linalg.norm(av.offset_b_m) == pytest.approx(extra * 4 / 16)
    # d_p = A - B points south: A moves further south, B north.
    assert av.offset_a_m[1] < 0 < av.offset_b_m[1]


def test_head_on_both_turn_right():
    a = Track(position_m=(0.0, 0.0), velocity_m_s=(10.0, 0.0))  # flying east
    b = Track(position_m=(200.0, 0.0), velocity_m_s=(-10.0, 0.0))  # flying west
    av = _offsets(a, b)
    assert av is not None
    assert av.tau_s == pytest.approx(10.0)
    assert av.offset_a_m[1] < 0  # right of east is south
    assert av.offset_b_m[1] > 0  # right of west is north
    assert av.offset_a_m[0] == pytest.approx(0.0) and av.offset_b_m[0] == pytest.approx(0.0)
    assert np.linalg.norm(av.offset_a_m) == pytest.approx(20.0)  # equal speeds: equal shares
    after = closest_approach(_shifted(a, av.offset_a_m), _shifted(b, av.offset_b_m))
    assert after.pass_distance_m == pytest.approx(D_SAFE + MARGIN)
    assert _min_distance_flying_commands(a, b, av) >= D_SAFE


def test_same_velocity_is_no_conflict_even_when_close():
    a = Track(position_m=(0.0, 0.0), velocity_m_s=(10.0, 3.0))
    b = Track(position_m=(15.0, 0.0), velocity_m_s=(10.0, 3.0))
    app = closest_approach(a, b)
    assert app.tau_s == math.inf
    assert app.pass_distance_m == pytest.approx(15.0)
    assert app.pass_vector_m == pytest.approx((-15.0, 0.0))
    assert _offsets(a, b) is None


def test_both_hovering_is_no_conflict():
    a = Track(position_m=(0.0, 0.0), velocity_m_s=(0.0, 0.0))
    b = Track(position_m=(5.0, 0.0), velocity_m_s=(0.0, 0.0))
    assert closest_approach(a, b).tau_s == math.inf
    assert _offsets(a, b) is None


def test_diverging_is_no_conflict():
    a = Track(position_m=(0.0, 0.0), velocity_m_s=(-10.0, 0.0))
    b = Track(position_m=(20.0, 0.0), velocity_m_s=(10.0, 0.0))
    assert closest_approach(a, b).tau_s < 0
    assert _offsets(a, b) is None


def test_conflict_beyond_horizon_or_wide_pass_is_ignored():
    a = Track(position_m=(0.0, 0.0), velocity_m_s=(10.0, 0.0))
    far = Track(position_m=(1000.0, 0.0), velocity_m_s=(-10.0, 0.0))  # tau = 50 s
    assert _offsets(a, far) is None
    assert _offsets(a, far, horizon_s=60.0) is not None
    wide = Track(position_m=(200.0, D_SAFE), velocity_m_s=(-10.0, 0.0))  # passes at d_safe
    assert _offsets(a, wide) is None


def test_one_drone_hovering():
    # B hovers on A's lane; by the |V_B| : |V_A| split the hovering drone does all the moving.
    a = Track(position_m=(0.0, 0.0), velocity_m_s=(10.0, 0.0))
    b = Track(position_m=(150.0, 5.0), velocity_m_s=(0.0, 0.0))
    av = _offsets(a, b)
    assert av is not None
    assert av.tau_s == pytest.approx(15.0)
    assert av.offset_a_m == pytest.approx((0.0, 0.0))
    assert np.linalg.norm(av.offset_b_m) == pytest.approx(D_SAFE + MARGIN - 5.0)
    assert av.offset_b_m[1] > 0  # away from A's lane (B is north of it)
    assert _min_distance_flying_commands(a, b, av) >= D_SAFE


def test_avoidance_velocity_reaches_the_offset_by_tau_and_respects_the_limit():
    v = avoidance_velocity((10.0, 0.0), (0.0, -20.0), 10.0, 15.0)
    assert v == pytest.approx((10.0, -2.0))
    clipped = avoidance_velocity((10.0, 0.0), (0.0, -200.0), 10.0, 12.0)
    assert math.hypot(*clipped) == pytest.approx(12.0)
    assert clipped[0] / clipped[1] == pytest.approx(10.0 / -20.0)  # direction kept
    with pytest.raises(ValueError):
        avoidance_velocity((1.0, 0.0), (1.0, 0.0), 0.0, 10.0)


vec = st.tuples(st.floats(-15.0, 15.0), st.floats(-15.0, 15.0))


@settings(max_examples=150, deadline=None)
@given(pa=st.tuples(st.floats(-400, 400), st.floats(-400, 400)), va=vec, vb=vec,
       tau=st.floats(1.0, 29.0), miss=st.floats(0.0, 29.0), side=st.sampled_from([1.0, -1.0]))
def test_any_conflict_is_resolved(pa, va, vb, tau, miss, side):
    # Build B so that the pair meets at tau with pass distance `miss` (< d_safe).
    c = np.subtract(va, vb)
    speed = float(np.linalg.norm(c))
    assume(speed > 0.5)
    n = np.array([-c[1], c[0]]) / speed * side
    dp = miss * n
    pb = np.asarray(pa) - (dp - c * tau)  # d = d_p - c tau
    a = Track(position_m=pa, velocity_m_s=va)
    b = Track(position_m=tuple(pb), velocity_m_s=vb)
    app = closest_approach(a, b)
    assert app.tau_s == pytest.approx(tau, rel=1e-6, abs=1e-6)
    assert app.pass_distance_m == pytest.approx(miss, abs=1e-6)
    av = _offsets(a, b)
    assert av is not None
    after = closest_approach(_shifted(a, av.offset_a_m), _shifted(b, av.offset_b_m))
    assert after.pass_distance_m == pytest.approx(D_SAFE + MARGIN, rel=1e-6)
    # Flying the velocity commands keeps d_safe when the conflict is seen early enough:
    # |c| tau >= 1.134 (|d_VSA| + |d_VSB|) for d_safe 30 m, margin 10 m (avoidance_velocity doc).
    extra = D_SAFE + MARGIN - app.pass_distance_m
    if speed * tau >= 1.14 * extra:
        assert _min_distance_flying_commands(a, b, av) >= D_SAFE - 1e-6


@settings(max_examples=100, deadline=None)
@given(pa=st.tuples(st.floats(-300, 300), st.floats(-300, 300)), va=vec, vb=vec,
       tau=st.floats(1.0, 29.0), miss=st.sampled_from([0.0, 3.0, 17.5]))
def test_each_drone_computing_alone_gets_the_same_plan(pa, va, vb, tau, miss):
    # Agents decide independently: drone B, swapping the roles, must get the offset that A's
    # computation assigns to B (so the two moves add up), head-on included.
    c = np.subtract(va, vb)
    assume(np.linalg.norm(c) > 0.5)
    n = np.array([-c[1], c[0]]) / np.linalg.norm(c)
    pb = np.asarray(pa) - (miss * n - c * tau)
    a = Track(position_m=pa, velocity_m_s=va)
    b = Track(position_m=tuple(pb), velocity_m_s=vb)
    ab, ba = _offsets(a, b), _offsets(b, a)
    assert ab is not None and ba is not None
    assert ba.offset_a_m == pytest.approx(ab.offset_b_m, abs=1e-9)
    assert ba.offset_b_m == pytest.approx(ab.offset_a_m, abs=1e-9)
    assert ba.tau_s == pytest.approx(ab.tau_s)
