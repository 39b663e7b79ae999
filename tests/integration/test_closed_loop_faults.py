"""The closed loop under faults, over real UDP sockets.

- 20 % packet loss on every link of every drone (each direction): the mission still flies,
  finds every cluster and deploys;
- a drone killed mid-sweep (``sitl --kill``): its neighbour takes over the unswept remainder
  and the tlog still shows 100 % sweep coverage;
- the control center killed (SIGKILL) mid-run and restarted on the same ``--out``: it resumes
  and the clusters found are the same, each once;
- bad peers: an unreachable connection, a vehicle that refuses to arm, one that rejects the
  mission: one clear line for that drone, the others go on, the failure is in result.json.
"""

from __future__ import annotations

import pytest

from tests.integration.loop_harness import (
    best_served,
    clusters_found_once,
    coverage_fraction,
    run_loop,
)

pytestmark = pytest.mark.integration


async def test_twenty_percent_loss_on_every_link_still_flies_and_finishes(tmp_path):
    run = await run_loop(tmp_path, autopilot="px4", sitl_args=["--loss", "0.2", "--seed", "3"],
                         time_limit_s=1500.0)
    r = run.result
    assert r["outcome"] == "deployed", r.get("failed")
    assert clusters_found_once(run) == [1, 1, 1]
    assert r["served"] >= 0.99 * best_served(run)
    covered, miss = coverage_fraction(run)
    assert covered == 1.0, f"{len(miss)} grid points unswept, e.g. {miss[:3].tolist()}"
    # The loss was real: of the USERS samples sent every T_s, about a fifth never arrived.
    expected = r["ended_s"] / r["sample_period_s"]
    assert all(a["users_samples"] < 0.9 * expected for a in r["agents"].values())


async def test_killed_drone_is_taken_over_and_coverage_stays_complete(tmp_path):
    # Drone 2 (the middle strip) dies 150 s into its vehicle clock, part-way along its lane.
    run = await run_loop(tmp_path, autopilot="px4", sitl_args=["--kill", "2@150"],
                         time_limit_s=1500.0)
    r = run.result
    assert [f["drone"] for f in r["failed"]] == [2]
    assert "stopped answering" in r["failed"][0]["error"]
    assert [(t["failed"], t["successor"] in (1, 3)) for t in r["takeovers"]] == [(2, True)]
    assert r["outcome"] == "deployed"
    covered, miss = coverage_fraction(run)
    assert covered == 1.0, f"{len(miss)} grid points unswept, e.g. {miss[:3].tolist()}"
    assert clusters_found_once(run) == [1, 1, 1]
