"""Control-center helpers that need no vehicle."""

from __future__ import annotations

import pytest

from gcs.control_center import swept_fraction

PATH = [(0.0, 0.0), (1000.0, 0.0), (1000.0, 500.0), (0.0, 500.0)]  # 2500 m


@pytest.mark.parametrize("index, position, expected", [
    (0, (0.0, -40.0), 0.0),          # still flying to the first waypoint
    (1, (250.0, 3.0), 0.1),          # a quarter of the first lane
    (2, (1000.0, 250.0), 0.5),       # half-way along the turn leg
    (3, (-50.0, 500.0), 1.0),        # beyond the last waypoint along its leg
    (4, None, 1.0),                  # mission complete
    (2, (1400.0, -100.0), 0.4),      # off the leg: projected and clipped to its start
])
def test_swept_share_is_the_path_length_flown(index, position, expected):
    assert swept_fraction(PATH, index, position) == pytest.approx(expected)


def test_a_remainder_taken_over_before_a_restart_is_still_swept_if_its_successor_fails(tmp_path):
    """Drone 2 failed, drone 1 took its strip over; the control center restarts; drone 1 then
    fails too: the strip it inherited must be handed on again, so it has to survive the restart."""
    from dataclasses import replace

    from gcs.config_io import default_scenario
    from gcs.control_center import ControlCenter
    from gcs.run_state import DroneRecord, RunState, TakeoverRecord, load_state, save_state
    from mission.area import area_from_config
    from sitl_mock.simulator import fleet_plan

    config = default_scenario()
    plan = fleet_plan(config, area_from_config(config.area))
    frame = plan.area.frame
    strip = plan.drones[1].sub_area.polygon_m
    outline = tuple(tuple(map(float, frame.point_to_geodetic(x, y)))
                    for x, y in strip.exterior.coords[:-1])
    own_end = plan.drones[0].path_m[-1]
    drones = [DroneRecord(drone=k, path_deg=tuple(map(tuple, plan.path_deg(k))))
              for k in range(len(plan.drones))]
    drones[0] = replace(drones[0], launched=True, phase="sweep", inherited=(1,),
                        path_index=len(plan.drones[0].path_m),
                        position_deg=tuple(map(float, frame.point_to_geodetic(*own_end))))
    drones[1] = replace(drones[1], launched=True, phase="lost")
    save_state(tmp_path, RunState(scenario=config.name, drones=tuple(drones), takeovers=(
        TakeoverRecord(failed=1, successor=0, t_s=100.0, remainder_m2=round(strip.area, 1),
                       remainder_deg=outline),)))
    center = ControlCenter(config=config, plan=plan, vehicles=[None] * len(plan.drones),
                           out=tmp_path, state=load_state(tmp_path))
    remainder = center._remainder(0)
    assert remainder is not None
    assert remainder.area == pytest.approx(strip.area, rel=1e-6)
