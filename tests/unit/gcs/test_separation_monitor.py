"""The separation monitor: losses and predicted losses, once per episode, and the closest pair."""

from __future__ import annotations

from gcs.agent import DroneTrack
from gcs.separation_monitor import SeparationMonitor
from mission.separation import ALTITUDE_HOLD_M, DroneState, pair_separations

HOMES = {0: (0.0, 0.0), 1: (10.0, 0.0), 2: (20.0, 0.0)}


def track(x, y, vx=0.0, vy=0.0, t=1.0, alt=40.0):
    return DroneTrack(position_m=(x, y), velocity_m_s=(vx, vy), t_s=t, alt_m=alt)


def monitor():
    events = []
    m = SeparationMonitor(d_safe_m=30.0, vertical_separation_m=15.0, home_zone_m=10.0,
                          notify=events.append)
    return m, events


def test_a_pair_closing_head_on_is_warned_of_then_counted_once_when_lost():
    m, events = monitor()
    phases = {0: "sweep", 1: "arc"}
    m.update(1.0, {0: track(500.0, 0.0, 10.0), 1: track(600.0, 0.0, -10.0)}, HOMES, phases)
    assert m.warnings == 1 and m.losses == 0
    assert "drones 1 and 2 predicted 0 m apart in 5 s (sweep, arc)" in events[-1]
    m.update(1.5, {0: track(540.0, 0.0, 10.0, t=1.5), 1: track(560.0, 0.0, -10.0, t=1.5)},
             HOMES, phases)
    m.update(2.0, {0: track(545.0, 0.0, 10.0, t=2.0), 1: track(556.0, 0.0, -10.0, t=2.0)},
             HOMES, phases)
    assert m.losses == 1 and m.warnings == 1
    closest = m.summary()["closest"]
    assert closest["horizontal_m"] == 11.0 and closest["drones"] == [1, 2]
    assert closest["phases"] == ["sweep", "arc"]


def test_vertically_separated_or_near_home_pairs_are_not_judged():
    m, _ = monitor()
    phases = {0: "sweep", 1: "sweep", 2: "sweep"}
    tracks = {0: track(500.0, 0.0, alt=40.0), 1: track(505.0, 0.0, alt=55.0),
              2: track(25.0, 0.0, alt=40.0)}
    m.update(1.0, {**tracks, 2: track(24.0, 3.0, alt=40.0)}, {**HOMES, 2: (20.0, 0.0)}, phases)
    assert m.losses == 0 and m.summary()["closest"] is None


def test_pair_separations_unknown_altitude_counts_as_the_same():
    a = DroneState(drone=0, position_m=(100.0, 0.0), velocity_m_s=(0.0, 0.0), alt_m=None,
                   near_home=False)
    b = DroneState(drone=1, position_m=(120.0, 0.0), velocity_m_s=(0.0, 0.0), alt_m=80.0,
                   near_home=False)
    (p,) = pair_separations([a, b], d_safe_m=30.0, vertical_separation_m=15.0, horizon_s=10.0)
    assert p.lost and p.horizontal_m == 20.0 and p.vertical_m is None


def test_the_report_names_the_losses_and_the_closest_pair():
    from gcs.report import report_markdown

    m, _ = monitor()
    m.update(1.0, {0: track(540.0, 0.0), 1: track(560.0, 0.0)}, HOMES, {0: "arc", 1: "sweep"})
    result = {"outcome": "deployed", "ended_s": 1.0, "drones": 2, "coverage_radius_m": 250.0,
              "detected": [], "served": 0, "sweep_done_s": None, "served_from": "users file",
              "separation": m.summary()}
    assert ("- separation (d_safe 30 m): 1 lost, 0 predicted, 0 hold(s) given; closest drones "
            "1 and 2, 20 m apart at t = 1 s (arc, sweep)") in report_markdown(result)


def test_a_predicted_loss_gets_a_hold_for_the_moving_drone_released_once_clear():
    acts, events = [], []
    m = SeparationMonitor(d_safe_m=30.0, vertical_separation_m=15.0, home_zone_m=10.0,
                          notify=events.append, clearance_m=35.0, alt_m=40.0,
                          act=lambda k, order: acts.append((k, order)))
    phases = {0: "deployed", 1: "deploying"}
    m.update(1.0, {0: track(500.0, 0.0), 1: track(580.0, 2.0, -10.0)}, HOMES, phases)
    assert len(acts) == 1 and acts[0][0] == 1  # drone 2 moves: it climbs a layer above drone 1
    assert acts[0][1].position_m == (580.0, 2.0) and acts[0][1].alt_m == 55.0 + ALTITUDE_HOLD_M
    climb = f"drone 2 holds and climbs to {55 + ALTITUDE_HOLD_M:.0f} m, clear of drone 1"
    assert climb in events[-1]
    # flying on above drone 1: still closing, the hold stays
    m.update(2.0, {0: track(500.0, 0.0, t=2.0), 1: track(540.0, 2.0, -10.0, alt=55.0, t=2.0)},
             HOMES, phases)
    assert len(acts) == 1
    # past it and 80 m beyond, flying away: released
    m.update(3.0, {0: track(500.0, 0.0, t=3.0), 1: track(420.0, 2.0, -10.0, alt=55.0, t=3.0)},
             HOMES, phases)
    assert acts[-1] == (1, None) and m.summary()["holds"] == 1
