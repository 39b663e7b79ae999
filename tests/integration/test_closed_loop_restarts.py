"""Issue 9: the control center SIGKILLed at random moments of one mock run, restarted each time
on the same ``--out`` (:mod:`tests.integration.kill_campaign`): every drone is put back where
it was. The full twenty kills are ``benchmarks/bench_restarts.py``; here five (take-off, sweep,
search, deployment), about a minute and a half of wall time on the shared 2-core machine.
"""

from __future__ import annotations

import json
import math

import pytest

from tests.integration.kill_campaign import kill_campaign, sent_back_m, tlog_messages
from tests.integration.loop_harness import best_served, clusters_found_once, detected_local

pytestmark = pytest.mark.integration

KILLS = 5
SENT_BACK_TOLERANCE_M = 30.0
"""How far behind its saved point a resumed drone may go along its lane: stopping on the point
(the return's acceptance), the autopilot's overshoot; the bug sent one a lane back (~3 km)."""


def check_campaign(campaign, kills: int) -> None:
    """Every assertion of issue 9 on a finished campaign."""
    run = campaign.run
    r = run.result
    log = (run.out.parent / "run.log").read_text(errors="replace")[-3000:]
    assert len(campaign.restarts) == kills, log
    assert campaign.rc == 0 and r["outcome"] == "deployed", log
    # a run killed while it still connected never saved its start
    assert 1 <= r["restarts"] <= kills
    # no cluster lost: every spot saved before a kill is in the final registry, and every true
    # cluster is detected, once
    final = detected_local(run)
    state = json.loads((run.out / "run_state.json").read_text())
    for s in state["detected"]:
        x, y = run.area.frame.point_to_local(s["lat_deg"], s["lon_deg"])
        assert min(math.hypot(x - fx, y - fy) for fx, fy in final) < 1.0
    assert clusters_found_once(run) == [1] * len(run.clusters_m), r["detected"]
    assert r["served"] >= 0.95 * best_served(run)
    # no lane flown twice: no resumed drone went back along its lane behind its saved point
    back = sent_back_m(campaign)
    worst = max(back, key=lambda b: b["back_m"], default=None)
    assert worst is None or worst["back_m"] <= SENT_BACK_TOLERANCE_M, worst
    # the tlog, appended to by every run, is read by pymavlink to its end
    assert tlog_messages(run.out) > 10_000


def test_five_kills_of_one_run_each_resume_every_drone_where_it_was(tmp_path):
    campaign = kill_campaign(tmp_path, kills=KILLS, seed=9, speedup=30.0)
    check_campaign(campaign, KILLS)
