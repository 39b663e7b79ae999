"""The whole cycle on the mock fleet: launch, sweep, deploy, then home in layers and land.

Four drones set down 5 m apart (one launch site) with ``fleet.return_after_s``: after the
deployment they fly home, each in its own altitude layer, and land one at a time. Checked from
the tlog: every drone ends disarmed on the ground within the acceptance radius of its home, no
two drones closer than d_safe at less than the vertical separation once either is two
acceptance radii from home (issue 13's rule), and over the site, while both are airborne, two
drones are always a vertical separation apart (the landing order).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tests.integration.loop_harness import (
    best_served,
    closest_approach_m,
    clusters_found_once,
    loop_config,
    run_loop,
    tlog_positions,
)

pytestmark = pytest.mark.integration

HEIGHT_TOLERANCE_M = 1.0  # the mock's altitude control settles to within this


async def test_after_the_deployment_the_fleet_flies_home_in_layers_and_lands_in_turn(tmp_path):
    base = loop_config()
    config = replace(base, fleet=replace(base.fleet, drones=4, proportions=(0.4, 0.3, 0.2, 0.1),
                                         return_after_s=20.0))
    run = await run_loop(tmp_path, autopilot="ardupilot", config=config, time_limit_s=3000.0)
    r = run.result
    assert r["outcome"] == "landed", r.get("failed")
    assert clusters_found_once(run) == [1, 1, 1]
    assert r["served"] >= 0.99 * best_served(run)
    av, acceptance = config.avoidance, config.fleet.acceptance_radius_m
    closest = closest_approach_m(run)
    assert closest >= av.d_safe_m, (closest, r["separation"])
    assert r["separation"]["losses"] == 0, r["separation"]

    tracks, armed = tlog_positions(run)
    assert len(tracks) == 4 and not any(armed.values()), armed
    airborne_high = {k: tr[tr[:, 3] > 1.0] for k, tr in tracks.items()}
    homes = {k: tr[0, 1:3] for k, tr in airborne_high.items()}
    for k, tr in tracks.items():
        assert np.hypot(*(tr[-1, 1:3] - homes[k])) <= 2 * acceptance, k
        assert tr[-1, 3] < HEIGHT_TOLERANCE_M, k
    # Over the site, both airborne: a vertical separation apart (waiting in layers, landing
    # one at a time), from the first drone's return on.
    back = min(tr[np.argmax(tr[:, 0] > tr[0, 0] + 60.0), 0] for tr in airborne_high.values())
    ids = sorted(tracks)
    t = np.arange(back, max(tr[-1, 0] for tr in tracks.values()), 0.05)
    at = {k: np.column_stack([np.interp(t, tr[:, 0], tr[:, c]) for c in (1, 2, 3)])
          for k, tr in tracks.items()}
    site_m = av.d_safe_m
    for i, a in enumerate(ids):
        for b in ids[i + 1:]:
            pa, pb = at[a], at[b]
            over = (np.hypot(*(pa[:, :2] - homes[a]).T) < site_m) & (
                np.hypot(*(pb[:, :2] - homes[b]).T) < site_m) & (pa[:, 2] > 2.0) & (
                pb[:, 2] > 2.0)
            if over.any():
                gap = float(np.abs(pa[over, 2] - pb[over, 2]).min())
                assert gap >= av.vertical_separation_m - HEIGHT_TOLERANCE_M, (a, b, gap)
