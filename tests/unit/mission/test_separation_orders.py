"""The control center's separation holds: given to the drone that moves, kept until clear."""

from __future__ import annotations

from mission.config import AvoidanceConfig
from mission.separation import ALTITUDE_HOLD_M, DroneState, separation_orders
from mission.strategies import GoTo, SweepSearch
from mission.strategies.observation import Observation

ARGS = {"d_safe_m": 30.0, "clearance_m": 35.0, "vertical_separation_m": 15.0,
        "act_within_s": 10.0, "alt_m": 100.0}


def state(k, x, y, vx=0.0, vy=0.0, alt=100.0, phase="sweep"):
    return DroneState(drone=k, position_m=(x, y), velocity_m_s=(vx, vy), alt_m=alt,
                      near_home=False, phase=phase)


def test_a_loss_predicted_within_the_horizon_holds_the_moving_drone_a_layer_up():
    # drone 0 hovers on its spot, drone 1 flies at it: 60 m away, 10 m/s
    states = [state(0, 0.0, 0.0, phase="deployed"), state(1, 60.0, 5.0, vx=-10.0,
                                                           phase="deploying")]
    orders = separation_orders(states, {}, **ARGS)
    assert list(orders) == [1]
    assert orders[1].other == 0 and orders[1].position_m == (60.0, 5.0)
    assert orders[1].alt_m == 115.0 + ALTITUDE_HOLD_M
    # the same look again: the hold stays, not a new one
    assert separation_orders(states, orders, **ARGS) == orders


def test_no_hold_for_a_pass_predicted_wide_or_far_ahead_or_a_layer_apart():
    wide = [state(0, 0.0, 0.0), state(1, 60.0, 40.0, vx=-10.0)]
    far_ahead = [state(0, 0.0, 0.0), state(1, 300.0, 0.0, vx=-10.0)]  # 30 s away
    layered = [state(0, 0.0, 0.0), state(1, 60.0, 0.0, vx=-10.0, alt=116.0)]
    for states in (wide, far_ahead, layered):
        assert separation_orders(states, {}, **ARGS) == {}


def test_a_hold_ends_once_the_two_are_clear_and_not_closing():
    orders = separation_orders([state(0, 0.0, 0.0), state(1, 60.0, 0.0, vx=-10.0)], {}, **ARGS)
    assert list(orders) == [1]
    # 40 m apart (beyond the clearance) but drone 0 still flying at the held drone 1: held
    held = separation_orders([state(0, 20.0, 0.0, vx=10.0), state(1, 60.0, 0.0, alt=115.0)],
                             orders, **ARGS)
    assert held == orders
    # drone 0 passed beneath and is 40 m beyond, flying away: released
    clear = separation_orders([state(0, 100.0, 0.0, vx=10.0), state(1, 60.0, 0.0, alt=115.0)],
                              orders, **ARGS)
    assert clear == {}


def test_a_held_strategy_stops_and_climbs_then_goes_on_with_its_sweep():
    s = SweepSearch(drone=0, path_m=((0.0, 0.0), (1000.0, 0.0)), coverage_radius_m=500.0,
                    threshold_users=50, sample_period_s=1.0, speed_m_s=10.0,
                    avoidance=AvoidanceConfig())
    obs = Observation(t_s=1.0, position_m=(100.0, 0.0), velocity_m_s=(10.0, 0.0), users=0,
                      path_index=1)
    s.hold((100.0, 0.0), 115.0)
    assert s.step(obs).command == GoTo(position_m=(100.0, 0.0), speed_m_s=10.0, alt_m=115.0)
    s.release()
    assert not isinstance(s.step(obs).command, GoTo)  # back on its mission


def test_a_held_drone_on_a_guided_course_flies_on_at_the_hold_altitude():
    s = SweepSearch(drone=0, path_m=((0.0, 0.0), (1000.0, 0.0)), coverage_radius_m=500.0,
                    threshold_users=50, sample_period_s=1.0, speed_m_s=10.0,
                    avoidance=AvoidanceConfig())
    s.deploy((2000.0, 0.0), 130.0)  # its transit layer is 130 m
    obs = Observation(t_s=1.0, position_m=(100.0, 0.0), velocity_m_s=(10.0, 0.0), users=0,
                      path_index=2)
    s.hold((100.0, 0.0), 115.0)  # below its layer: the layer stays
    assert s.step(obs).command == GoTo(position_m=(2000.0, 0.0), speed_m_s=10.0, alt_m=130.0)
    s.hold((100.0, 0.0), 145.0)
    assert s.step(obs).command == GoTo(position_m=(2000.0, 0.0), speed_m_s=10.0, alt_m=145.0)
    s.release()
    assert s.step(obs).command == GoTo(position_m=(2000.0, 0.0), speed_m_s=10.0, alt_m=130.0)
