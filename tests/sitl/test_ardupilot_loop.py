"""The closed loop against real ArduCopter SITL: what a field user relies on, and its faults.

Runs when ``ARDUPILOT_SITL`` names an ArduCopter SITL binary (skipped with the reason
otherwise). Every test starts its own instances (temporary working directories, free ports)
and stops them, failed or not. Fields come from :func:`tests.sitl.real_loop.generated_field`:
a cluster on every strip border and one near the far edge.
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from tests.integration.loop_harness import clusters_found_once, coverage_fraction
from tests.sitl.real_loop import (
    check_agrees_with_simulator,
    check_all_signed,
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

SPEEDUP = 10.0
SMALL_BATTERY = {"SIM_BATT_CAP_AH": 1.2, "BATT_CAPACITY": 1200, "BATT_FS_LOW_ACT": 2,
                 "BATT_LOW_MAH": 300, "BATT_FS_CRT_ACT": 2, "BATT_CRT_MAH": 100}
"""A pack that lasts about three minutes of flight; at 25 % left (above the control
center's own 15 % check) the autopilot's failsafe flies it home (BATT_FS_LOW_ACT 2: RTL)."""


@pytest.mark.parametrize("drones, proportions, shared", [
    (3, None, False),  # signed
    (4, (0.4, 0.3, 0.2, 0.1), True),
], ids=["3-drones-tcp-each-signed-side-searches", "4-drones-unequal-shared-link-and-return"])
def test_real_ardupilot_finds_every_cluster_and_deploys(ardupilot_binary, real_fleet, tmp_path,
                                                         drones, proportions, shared):
    config = real_config(drones=drones, proportions=proportions)
    if drones == 4:  # the whole cycle: after the deployment, home in layers and land in turn
        config = replace(config, fleet=replace(config.fleet, return_after_s=10.0))
    else:  # side searches: the outer drones' lanes lie R_d inside the area's edge
        config = config.with_overrides(search={"arc": "side"})
    # one link per instance: MAVLink 2 signing, the instances keyed with SETUP_SIGNING
    loop = start_loop(tmp_path, real_fleet, "ardupilot", ardupilot_binary, config,
                      speedup=SPEEDUP, seed=drones, shared_link=shared,
                      signing_passphrase=None if shared else "real-loop-key")
    try:
        run = loop.fly()
    finally:
        loop.close()
    check_agrees_with_simulator(run)
    check_deployed(run, drones_deployed=drones)
    if not shared:
        check_all_signed(run)


def test_killed_instance_is_taken_over_on_lossy_links(ardupilot_binary, real_fleet, tmp_path,
                                                     fault_runs):
    """20 % loss each way on every link; drone 2 SIGKILLed once its lane is under way."""
    config = real_config(drones=3)
    loop = start_loop(tmp_path, real_fleet, "ardupilot", ardupilot_binary, config,
                      speedup=SPEEDUP, seed=7, loss=0.2)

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
        ardupilot_binary, real_fleet, tmp_path, fault_runs):
    """Drone 3 has a small pack (its failsafe flies it home); the control center is SIGKILLed
    after the first cluster and started again on the same --out: every drone goes on where it
    was, no lane is flown twice, and the clusters found before the crash are kept."""
    config = real_config(drones=3)
    params = [{}, {}, SMALL_BATTERY]
    loop = start_loop(tmp_path, real_fleet, "ardupilot", ardupilot_binary, config,
                      speedup=SPEEDUP, seed=11, params=params)
    saved, result = crash_and_restart(loop, detect_timeout_s=600.0)
    check_resumed(loop, saved, result, failed=3)
    # given up for its failsafe's RTL, or for its charge below 15 % that arrived a moment
    # before the mode change (measured: "battery at 14 %" with "Battery Failsafe" in the same
    # 2 ms): returned home either way
    error = result["failed"][0]["error"]
    assert "RTL" in error or "returning to launch" in error, result["failed"]


def test_real_ardupilot_hands_the_end_of_a_slow_drones_path_to_a_finished_one(
        ardupilot_binary, real_fleet, tmp_path):
    """Balanced sweeps (issue 10): drone 1 has 70 % of the area (five lanes, the others one
    each); a drone done with its lane takes over the end of drone 1's path (its mission cut,
    the rest uploaded to the helper while both fly). Everything is still swept, every cluster
    found once."""
    fly_balanced(tmp_path, real_fleet, "ardupilot", ardupilot_binary, speedup=SPEEDUP)
