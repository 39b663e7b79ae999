"""The closed loop against real PX4 SITL (SIH quadcopters): what a field user relies on, and
its faults.

Runs when ``PX4_SITL`` names the ``px4-sitl`` launcher (skipped with the reason otherwise).
Every test starts its own instances (temporary working directories, free instance numbers)
and stops them, failed or not. Fields come from :func:`tests.sitl.real_loop.generated_field`:
a cluster on every strip border and one near the far edge. The user-field emulator sits on
each instance's onboard payload link; the control center on the API links (UDP 14540+i).
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from tests.integration.loop_harness import clusters_found_once, coverage_fraction
from tests.sitl.real_loop import (
    check_agrees_with_simulator,
    check_deployed,
    check_resumed,
    crash_and_restart,
    fly_balanced,
    real_config,
    saved_state,
    start_loop,
    when,
)

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(1500)]

SPEEDUP = 4.0
"""PX4's speed factor: four SIH instances at 4 fit the 2 cores of the test machines; above
that a busy machine starves PX4's MAVLink threads (late ACKs, seconds without telemetry)."""
FAST_DRAIN = {"SIM_BAT_DRAIN": 300, "SIM_BAT_MIN_PCT": 2, "BAT_LOW_THR": 0.45,
              "BAT_CRIT_THR": 0.35, "BAT_EMERGEN_THR": 0.05, "COM_LOW_BAT_ACT": 3}
"""SIH's simulated pack drains in 300 vehicle s of armed time (battery_simulator), down to
2 % instead of its default floor of 50 %; at 35 % (critical) PX4's own failsafe holds for
COM_FAIL_ACT_T, then returns the drone (COM_LOW_BAT_ACT 3: RTL at critical, land at
emergency); the control center gives the drone up on that critical state, before its own
15 % limit."""


@pytest.mark.parametrize("drones, proportions", [
    (3, None),
    (4, (0.4, 0.3, 0.2, 0.1)),
], ids=["3-drones-side-searches", "4-drones-unequal-and-return"])
def test_real_px4_finds_every_cluster_and_deploys(px4_launcher, real_fleet, tmp_path, drones,
                                                  proportions):
    config = real_config(drones=drones, proportions=proportions)
    if drones == 4:  # the whole cycle: after the deployment, home in layers and land in turn
        config = replace(config, fleet=replace(config.fleet, return_after_s=10.0))
    else:  # side searches: the outer drones' lanes lie R_d inside the area's edge
        config = config.with_overrides(search={"arc": "side"})
    loop = start_loop(tmp_path, real_fleet, "px4", px4_launcher, config, speedup=SPEEDUP,
                      seed=drones)
    try:
        run = loop.fly()
    finally:
        loop.close()
    check_agrees_with_simulator(run)
    check_deployed(run, drones_deployed=drones)


def test_killed_instance_is_taken_over_on_lossy_links(px4_launcher, real_fleet, tmp_path,
                                                     fault_runs):
    """20 % loss each way on every link; drone 2 SIGKILLed once its lane is under way."""
    config = real_config(drones=3)
    loop = start_loop(tmp_path, real_fleet, "px4", px4_launcher, config, speedup=SPEEDUP,
                      seed=7, loss=0.2)

    def lane_under_way() -> bool:
        state = saved_state(loop.out)
        d = state.get("drones", [{}, {}])[1] if state else {}
        return bool(d.get("launched")) and d.get("path_index", 0) >= 1

    when(lane_under_way, lambda: loop.fleet.kill(2))
    try:
        run = loop.fly()
    finally:
        loop.close()
    r = run.result
    assert [f["drone"] for f in r["failed"]] == [2]
    assert [t["failed"] for t in r["takeovers"]] == [2]
    assert r["outcome"] == "deployed"
    covered, miss = coverage_fraction(run)
    assert covered == 1.0, f"{len(miss)} grid points unswept, e.g. {miss[:3].tolist()}"
    assert clusters_found_once(run) == [1] * len(run.clusters_m), r["detected"]
    down = min(relay.downlink.drop_fraction for relay in loop.relays)
    assert down > 0.1  # the loss was real


def test_battery_failsafe_returns_and_is_taken_over_and_a_restart_resumes(
        px4_launcher, real_fleet, tmp_path, fault_runs):
    """Drone 3's pack drains fast (PX4's own failsafe flies it home); the control center is
    SIGKILLed after the first cluster and started again on the same --out: every drone goes
    on where it was, no lane is flown twice, and the clusters found before the crash are kept."""
    config = real_config(drones=3)
    params = [{}, {}, FAST_DRAIN]
    loop = start_loop(tmp_path, real_fleet, "px4", px4_launcher, config, speedup=SPEEDUP,
                      seed=11, params=params)
    saved, result = crash_and_restart(loop, detect_timeout_s=900.0)
    check_resumed(loop, saved, result, failed=3)
    error = result["failed"][0]["error"].lower()
    assert any(w in error for w in ("battery", "rtl", "failsafe")), result["failed"]


def test_real_px4_hands_the_end_of_a_slow_drones_path_to_a_finished_one(
        px4_launcher, real_fleet, tmp_path):
    """Balanced sweeps (issue 10), as on ArduCopter: drone 1 has 70 % of the area; a drone
    done with its lane takes over the end of drone 1's path, both missions replaced in flight
    (PX4 goes on at its current index after an upload in Mission mode)."""
    fly_balanced(tmp_path, real_fleet, "px4", px4_launcher, speedup=SPEEDUP)
