"""Balanced sweeps in the closed loop (issue 10): a drone whose path is flown takes over the end
of a slower drone's path, over MAVLink, as the simulator does.

The embedded demo with unequal shares (0.5 / 0.25 / 0.25: drone 1 has two lanes, the others
one): the control center cuts drone 1's mission and uploads the rest to a drone that has
finished. Checked from the run's own outputs: the handover in result.json, the whole area
still swept (every point of a 25 m grid within R_d plus the acceptance radius of a track),
every cluster found; and in the simulator on the same field the sweep ending over a minute
before the unbalanced one's.
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from sitl_mock.simulator import simulate
from tests.integration.loop_harness import (
    clusters_found_once,
    coverage_fraction,
    loop_config,
    make_field,
    run_loop,
)

pytestmark = pytest.mark.integration


def _config(balance: bool):
    c = loop_config()
    return replace(c, fleet=replace(c.fleet, proportions=(0.5, 0.25, 0.25)),
                   search=replace(c.search, balance=balance))


async def test_a_finished_drone_takes_over_the_end_of_a_slower_ones_path(tmp_path):
    config = _config(True)
    run = await run_loop(tmp_path, autopilot="px4", config=config)
    assert run.result["outcome"] == "deployed"
    handovers = run.result["handovers"]
    assert handovers and all(h["donor"] == 1 for h in handovers), handovers
    share, missed = coverage_fraction(run)
    assert share == 1.0, missed[:10]
    assert clusters_found_once(run) == [1, 1, 1]
    area, field, _ = make_field(config)
    unbalanced = simulate(_config(False), area, field, seed=config.seed)
    balanced = simulate(config, area, field, seed=config.seed)
    assert balanced.handovers and balanced.sweep_done_s < unbalanced.sweep_done_s - 60.0
    # The loop's own gain is not asserted: at 30x a second of wall time the mission upload
    # takes on a loaded machine is half a minute of vehicle time.
