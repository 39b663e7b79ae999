"""The closed loop against real PX4 SITL (SIH quadcopters), three instances.

The field of the closed-loop tests (tests/integration/loop_harness.py: one cluster on each of
two strip borders, one 30 m from the east edge) over the demo scenario; the user-field emulator
(``sweepsearch emulate``, a subprocess) on each instance's onboard payload link, as a payload
would sit there; the control center and agents in this process on the API links. Runs when
``PX4_SITL`` names the ``px4-sitl`` launcher; skipped with the reason otherwise.

What it checks is what a field user relies on: the run ends "deployed", every cluster of the
field was found (once), every drone hovers at the spot it was sent to, and the deployment
serves at least 99 % of the full-knowledge placement.
"""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gcs.commands.run import fly
from tests.integration.loop_harness import (
    LoopRun,
    best_served,
    clusters_found_once,
    local_tracks,
    loop_config,
    write_inputs,
)

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(1200)]

SPEED_FACTOR = 5.0
"""PX4's speed factor: three SIH instances at 5 take about 1.4 of the 2 cores; above that a
busy machine starves PX4's MAVLink threads (late ACKs, seconds without telemetry)."""
DRONES = 3
HOVER_TOLERANCE_M = 15.0  # the last airborne position from the spot sent to
EMULATOR_STOP_S = 10.0


def start_emulator(tmp: Path, config_path: Path, users_csv: Path, payloads: list[str]
                   ) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "gcs.cli", "emulate", "--config", str(config_path),
           "--users", str(users_csv)]
    for conn in payloads:
        cmd += ["--connect", conn.replace("udpin:127.0.0.1", "udpin:0.0.0.0")]
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    log = open(tmp / "emulator.log", "wb")  # noqa: SIM115 - closed with the process
    try:
        return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env,
                                start_new_session=True)
    finally:
        log.close()


def stop_emulator(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(EMULATOR_STOP_S)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def test_px4_closed_loop_deploys_on_every_cluster(px4_launcher, real_fleet, tmp_path):
    config = loop_config(link_lost_after_s=15.0)
    config = replace(config, time_limit_s=1500.0)
    area, field, clusters, users_csv, config_path = write_inputs(tmp_path, config)
    fleet = real_fleet("px4", px4_launcher, DRONES, speedup=SPEED_FACTOR,
                       launch_deg=config.fleet.launch_deg, home_alt_m=0.0)
    emulator = start_emulator(tmp_path, config_path, users_csv,
                              [i.payload_connect for i in fleet.instances])
    out = tmp_path / "out"
    try:
        result = asyncio.run(fly(config, area, [i.gcs_connect for i in fleet.instances], out,
                                 users=field, speedup=SPEED_FACTOR, connect_timeout_s=60.0,
                                 report=False))
    finally:
        stop_emulator(emulator)
    run = LoopRun(out=out, result=result, users=field, clusters_m=clusters, area=area,
                  config=config)
    assert result["outcome"] == "deployed", (result["outcome"], result["failed"])
    assert clusters_found_once(run) == [1] * len(clusters), result["detected"]
    # every drone hovers at its spot: its last airborne position (the tlog) is there
    spots = np.column_stack(area.frame.to_local(
        *np.asarray(result["final_deployment"], dtype=float).T))
    tracks = local_tracks(run, min_alt_m=config.fleet.altitude_m / 2)
    assert sorted(tracks) == list(range(1, DRONES + 1))
    for sysid, tr in tracks.items():
        gap = float(np.min(np.hypot(spots[:, 0] - tr[-1, 1], spots[:, 1] - tr[-1, 2])))
        assert gap < HOVER_TOLERANCE_M, f"drone {sysid} ends {gap:.0f} m from every spot"
    best = best_served(run)
    assert result["served"] >= 0.99 * best, (result["served"], best)
    assert result["full_knowledge_served"] == best
