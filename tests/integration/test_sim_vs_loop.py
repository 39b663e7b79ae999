"""The fast simulator and the closed loop agree: same scenario, field and seed, the same
clusters found and final served users within 2 %, with the seed's half circle and with side
searches (``search.arc = "side"``).

Both run the same strategy objects; the loop adds MAVLink, the mock autopilot's kinematics and
the user-field emulator's sampling on the vehicle clock, so tracks differ by metres and
samples by fractions of T_s, not the outcome.
"""

from __future__ import annotations

import numpy as np
import pytest

from sitl_mock.simulator import simulate
from tests.integration.loop_harness import coverage_fraction, detected_local, loop_config, run_loop

pytestmark = pytest.mark.integration


def _found(spots_m: np.ndarray, clusters_m: np.ndarray, radius_m: float) -> list[bool]:
    if len(spots_m) == 0:
        return [False] * len(clusters_m)
    return [bool(np.any(np.hypot(spots_m[:, 0] - cx, spots_m[:, 1] - cy) <= radius_m))
            for cx, cy in clusters_m]


@pytest.mark.parametrize("arc", ["half", "side"])
async def test_simulator_and_closed_loop_find_the_same_clusters_and_serve_alike(tmp_path, arc):
    config = loop_config().with_overrides(search={"arc": arc})
    run = await run_loop(tmp_path, autopilot="px4", config=config)
    sim = simulate(run.config, run.area, run.users, seed=run.config.seed,
                   time_limit_s=run.config.time_limit_s)
    radius = run.result["coverage_radius_m"]
    sim_spots = np.asarray([s.position_m for s in sim.spots]).reshape(-1, 2)
    loop_found = _found(detected_local(run), run.clusters_m, radius)
    sim_found = _found(sim_spots, run.clusters_m, radius)
    assert loop_found == sim_found == [True, True, True]
    sim_served = sim.timeline[-1].served
    loop_served = run.result["served"]
    assert abs(loop_served - sim_served) <= 0.02 * sim_served, (loop_served, sim_served)
    if arc == "side":
        # The outer drones' lanes lie R_d inside the area's edge, so their searches look
        # inward only: the sweep ends sooner than with the half circle, and still covers all.
        half = simulate(run.config.with_overrides(search={"arc": "half"}), run.area, run.users,
                        seed=run.config.seed, time_limit_s=run.config.time_limit_s)
        assert sim.sweep_done_s is not None and half.sweep_done_s is not None
        assert sim.sweep_done_s < half.sweep_done_s - 60.0, (sim.sweep_done_s, half.sweep_done_s)
        covered, miss = coverage_fraction(run)
        assert covered == 1.0, f"{len(miss)} grid points unswept, e.g. {miss[:3].tolist()}"
