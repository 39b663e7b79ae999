"""The deployment's second round in the closed loop (mission.verification): once every drone
has refined its spot, the control center chooses again from what they counted and, when that
is better, flies the fleet there; the drones refine the new spots and the run ends deployed.

What to choose is tested on its own (tests/unit/mission/test_verification.py); here the choice
is forced, to check the control center flies it over MAVLink and resumes it from its state.
"""

from __future__ import annotations

import json
import math

import pytest

import gcs.control_center as control_center
from tests.integration.loop_harness import local_tracks, loop_config, run_loop

pytestmark = pytest.mark.integration

MOVE_M = 100.0


async def test_the_control_center_flies_the_second_round_it_chooses(tmp_path, monkeypatch):
    seen: list[list[tuple[tuple[float, float], int]]] = []
    moved: list[tuple[float, float]] = []

    def second_round(deployed, reported, samples_m, sample_users, radius_m, *, area):
        seen.append(list(deployed))
        if moved:  # the run chooses once only
            return None
        # each spot MOVE_M toward the area's centre: where no drone has hovered yet
        for (x, y), _ in deployed:
            d = math.hypot(x, y)
            moved.append((x - MOVE_M * x / d, y - MOVE_M * y / d))
        return tuple(moved), 1e6, float(sum(u for _, u in deployed))

    monkeypatch.setattr(control_center, "second_round", second_round)
    run = await run_loop(tmp_path, config=loop_config())
    r = run.result
    assert r["outcome"] == "deployed", r.get("failed")
    assert len(seen) == 1 and len(moved) == run.config.fleet.drones
    assert all(u is not None and u > 0 for _, u in seen[0])  # every drone counted its spot
    # every drone flew to its new spot after the first round's
    tracks = local_tracks(run, min_alt_m=0.5 * run.config.fleet.altitude_m)
    reach_m = run.config.fleet.acceptance_radius_m + 5.0
    for spot in moved:
        assert any(min(math.dist(spot, (x, y)) for _, x, y in tr) <= reach_m
                   for tr in tracks.values()), spot
    state = json.loads((run.out / "run_state.json").read_text())
    assert state["verified"] is True
    # deployed: each drone within its refinement's leash (R_d) of its new spot
    final = [run.area.frame.point_to_local(lat, lon) for lat, lon in r["final_deployment"]]
    radius = r["coverage_radius_m"]
    assert all(min(math.dist(p, q) for q in moved) <= radius + 1.0 for p in final)
