"""The closed loop end to end over real UDP sockets, in both autopilot flavours.

Mock fleet and user-field emulator (``sweepsearch sitl`` subprocess), control center and
onboard agents (in this process), the whole mission at a high speedup. The user field has a
cluster on each of the two strip borders and one 30 m from the area's east edge. Checked from
the run's own outputs: every cluster is detected exactly once, the final deployment serves at
least 99 % of the full-knowledge best placement, the tlog shows 100 % sweep coverage (every
point of a 25 m grid over the area within R_d, plus the 5 m waypoint acceptance radius, of an
airborne GLOBAL_POSITION_INT track) and no two drones closer than d_safe once they left the
shared launch point.
"""

from __future__ import annotations

import json

import pytest

from tests.integration.loop_harness import (
    best_served,
    clusters_found_once,
    coverage_fraction,
    loop_config,
    min_separation_m,
    run_loop,
)

pytestmark = pytest.mark.integration


def assert_swept_and_separated(run) -> None:
    """Every grid point swept, no two drones closer than d_safe past the launch point, and
    the control center's own monitor saw the same."""
    covered, miss = coverage_fraction(run)
    assert covered == 1.0, f"{len(miss)} grid points unswept, e.g. {miss[:3].tolist()}"
    av = run.config.avoidance
    assert min_separation_m(run, launch_zone_m=1.5 * (av.d_safe_m + av.margin_m)) \
        >= av.d_safe_m
    separation = run.result["separation"]
    assert separation["losses"] == 0, separation
    assert separation["closest"] is None or (
        separation["closest"]["horizontal_m"] >= av.d_safe_m)


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_closed_loop_finds_every_cluster_once_and_deploys(tmp_path, autopilot):
    run = await run_loop(tmp_path, autopilot=autopilot)
    r = run.result
    assert r["outcome"] == "deployed", r.get("failed")
    assert clusters_found_once(run) == [1, 1, 1]
    assert len(r["detected"]) == 3
    best = best_served(run)
    assert r["served"] >= 0.99 * best, (r["served"], best)

    assert_swept_and_separated(run)

    # result.json on disk is what the run returned; the timeline has a point every <= 10 s.
    on_disk = json.loads((run.out / "result.json").read_text())
    assert on_disk["served"] == r["served"]
    ts = [p["t"] for p in on_disk["timeline"]]
    assert ts[0] == 0.0 and all(b - a <= 10.0 for a, b in zip(ts, ts[1:], strict=False))
    assert all(len(p["deployment"]) <= r["drones"] for p in on_disk["timeline"])
    assert (run.out / "run_state.json").exists()


async def test_closed_loop_flies_a_zigzag_cut_between_the_drones(tmp_path):
    # fleet.split = "lanes": the demo area's one zigzag of 3 lanes cut into 3 pieces of equal
    # length, the cuts on the legs between lanes; uploaded as missions like any sweep
    config = loop_config().with_overrides(fleet={"split": "lanes"})
    run = await run_loop(tmp_path, autopilot="px4", config=config)
    r = run.result
    assert r["outcome"] == "deployed", r.get("failed")
    assert clusters_found_once(run) == [1, 1, 1]
    assert_swept_and_separated(run)
