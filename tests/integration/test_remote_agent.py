"""An onboard agent as its own process (a companion computer), over real UDP sockets.

The closed loop of ``test_closed_loop`` (mock PX4 fleet and user-field emulator as a
``sweepsearch sitl`` subprocess, 3 drones, 3 clusters), with drone 1's agent — the south
strip, alone with the cluster by the east edge and sharing one on its border — run as
``python -m gcs.cli agent`` on the mock's ground-station port: it downloads the mission the
control center uploaded and talks to the control center over MAVLink
(:mod:`gcs.remote_agent`). Every cluster must still be found exactly once, one of them by the
remote agent, and the final deployment serve at least 99 % of the best placement.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from gcs.commands.demo import start_mock_fleet
from gcs.commands.run import fly
from sitl_mock.mock.fleet import free_udp_ports
from tests.integration.loop_harness import (
    SPEEDUP,
    LoopRun,
    best_served,
    clusters_found_once,
    loop_config,
    write_inputs,
)

pytestmark = pytest.mark.integration
REMOTE_DRONE = 1  # 1-based


async def test_a_remote_agent_process_finds_its_clusters_once(tmp_path):
    config = loop_config()
    area, field, clusters, users_csv, config_path = write_inputs(tmp_path, config)
    fleet = start_mock_fleet(config_path=config_path, users_csv=users_csv,
                             drones=config.fleet.drones, autopilot="px4", speedup=SPEEDUP,
                             log_path=tmp_path / "sitl.log")
    bus_port = free_udp_ports(1)
    env = dict(os.environ)
    env["PYTHONPATH"] = str(Path(__file__).resolve().parents[2]) + os.pathsep + env.get(
        "PYTHONPATH", "")
    agent_log = tmp_path / "agent.log"
    with open(agent_log, "wb") as log_file:
        agent = subprocess.Popen(
            [sys.executable, "-m", "gcs.cli", "agent",
             "--connect", f"udpin:127.0.0.1:{fleet.gcs_port}",
             "--gcs", f"udpout:127.0.0.1:{bus_port}", "--drone", str(REMOTE_DRONE),
             "--config", str(config_path), "--speedup", f"{SPEEDUP:g}"],
            stdout=log_file, stderr=subprocess.STDOUT, env=env)
    out = tmp_path / "out"
    try:
        result = await fly(config, area, fleet.connections, out, users=field, speedup=SPEEDUP,
                           connect_timeout_s=30.0, report=False,
                           agents_connection=f"udpin:127.0.0.1:{bus_port}",
                           remote_agents=[REMOTE_DRONE - 1])
        agent_rc = agent.wait(timeout=30)
    finally:
        if agent.poll() is None:
            agent.terminate()
            agent.wait(timeout=10)
        fleet.stop()
    run = LoopRun(out=out, result=result, users=field, clusters_m=clusters, area=area,
                  config=config)
    text = agent_log.read_text(errors="replace")
    assert result["outcome"] == "deployed", (result.get("failed"), text[-2000:])
    assert agent_rc == 0, text[-2000:]  # the remote agent saw its drone deployed
    assert clusters_found_once(run) == [1, 1, 1]
    assert len(result["detected"]) == 3
    # the remote drone did its part: its steps and its report reached the control center
    assert result["agents"][str(REMOTE_DRONE)]["steps"] > 100
    assert any(d["drone"] == REMOTE_DRONE for d in result["detected"]), result["detected"]
    best = best_served(run)
    assert result["served"] >= 0.99 * best, (result["served"], best)
