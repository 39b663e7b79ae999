"""Onboard agents as their own processes (companion computers), over real UDP sockets.

The closed loop of ``test_closed_loop`` (mock PX4 fleet and user-field emulator as a
``sweepsearch sitl`` subprocess, 3 drones, 3 clusters), with agents run as
``python -m gcs.cli agent``: each connects to its drone's autopilot, downloads the mission the
control center uploaded and talks to the control center over MAVLink (:mod:`gcs.remote_agent`).

- one remote: drone 1's agent (the south strip, alone with the cluster by the east edge and
  sharing one on its border) on the mock's ground-station port; the control center on the
  API ports with in-process agents for drones 2 and 3;
- all remote: every agent on its drone's API port; the control center on the shared
  ground-station link, with no agent of its own.

Every cluster must still be found exactly once, by a remote agent among others, each remote
agent must refine its deployment spot, and the final deployment serve at least 99 % of the
best placement. And when a remote agent dies mid-sweep,
the control center notices its silence and runs that drone's agent itself: the sweep stays
complete and every cluster is still found once.
"""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavutil

from gcs.commands.demo import start_mock_fleet
from gcs.commands.run import fly
from gcs.signing import is_signed, load_signing_key
from sitl_mock.mock.fleet import free_udp_ports
from tests.integration.loop_harness import (
    LoopRun,
    best_served,
    clusters_found_once,
    coverage_fraction,
    loop_config,
    write_inputs,
)

pytestmark = pytest.mark.integration
# Slower than the in-process loop's 30x: with every agent its own process, five Python
# processes share this machine's two cores, and at 30x a starved agent misses USERS samples.
SPEEDUP = 20.0


async def fly_with_remote_agents(tmp_path: Path, remote: tuple[int, ...], *,
                                 kill_after_s: float | None = None,
                                 sitl_args: list[str] | None = None,
                                 time_limit_s: float | None = None, signed: bool = False):
    """The closed loop with agents ``remote`` (1-based) as subprocesses.

    ``kill_after_s``: SIGKILL the first remote agent that many wall seconds after it starts
    flying its drone; ``sitl_args``: the mock fleet's faults. Returns the run, each agent's
    exit code and the tail of its log. ``signed``: one key file for the mock fleet, the
    emulator, the agents and the control center (MAVLink 2 signing on every link).
    """
    config = loop_config()
    area, field, clusters, users_csv, config_path = write_inputs(tmp_path, config)
    key_args: list[str] = []
    if signed:
        (tmp_path / "signing.key").write_text("remote-agents-key\n", encoding="utf-8")
        key_args = ["--signing-key", str(tmp_path / "signing.key")]
    fleet = start_mock_fleet(config_path=config_path, users_csv=users_csv,
                             drones=config.fleet.drones, autopilot="px4", speedup=SPEEDUP,
                             extra=(sitl_args or []) + key_args, log_path=tmp_path / "sitl.log")
    all_remote = len(remote) == config.fleet.drones
    shared = f"udpin:127.0.0.1:{fleet.gcs_port}"
    if all_remote:  # agents on the API ports, the control center on the shared GCS link
        agent_links = {d: fleet.connections[d - 1] for d in remote}
        center_links = [shared]
    else:  # the one remote agent on the GCS link, the control center on the API ports
        agent_links = {remote[0]: shared}
        center_links = fleet.connections
    bus_port = free_udp_ports(1)
    env = dict(os.environ)
    env["PYTHONPATH"] = str(Path(__file__).resolve().parents[2]) + os.pathsep + env.get(
        "PYTHONPATH", "")
    procs: dict[int, subprocess.Popen[bytes]] = {}
    for d, conn in agent_links.items():
        with open(tmp_path / f"agent{d}.log", "wb") as log_file:
            procs[d] = subprocess.Popen(
                [sys.executable, "-m", "gcs.cli", "agent", "--connect", conn,
                 "--gcs", f"udpout:127.0.0.1:{bus_port}", "--drone", str(d),
                 "--config", str(config_path), "--speedup", f"{SPEEDUP:g}", *key_args],
                stdout=log_file, stderr=subprocess.STDOUT, env=env)

    async def kill_when_flying(d: int, after_s: float) -> None:
        log_path = tmp_path / f"agent{d}.log"
        while b"agent running" not in log_path.read_bytes():
            await asyncio.sleep(0.05)
        await asyncio.sleep(after_s)
        procs[d].send_signal(signal.SIGKILL)

    killer = (asyncio.create_task(kill_when_flying(remote[0], kill_after_s))
              if kill_after_s is not None else None)
    out = tmp_path / "out"
    try:
        result = await fly(config, area, center_links, out, users=field, speedup=SPEEDUP,
                           connect_timeout_s=30.0, report=False, time_limit_s=time_limit_s,
                           agents_connection=f"udpin:127.0.0.1:{bus_port}",
                           remote_agents=[d - 1 for d in remote],
                           signing_key=load_signing_key(tmp_path / "signing.key")
                           if signed else None)
        rcs = {d: p.wait(timeout=30) for d, p in procs.items()}
    finally:
        if killer is not None:
            killer.cancel()
        for p in procs.values():
            if p.poll() is None:
                p.terminate()
                p.wait(timeout=10)
        fleet.stop()
    run = LoopRun(out=out, result=result, users=field, clusters_m=clusters, area=area,
                  config=config)
    logs = {d: (tmp_path / f"agent{d}.log").read_text(errors="replace")[-1500:] for d in procs}
    return run, rcs, logs


@pytest.mark.parametrize("remote", [(1,), (1, 2, 3)], ids=["one-remote", "all-remote-signed"])
async def test_remote_agent_processes_find_every_cluster_once(tmp_path, remote):
    """All remote: MAVLink 2 signing on every link (fleet, emulator, agents, control center),
    every frame in the tlog signed."""
    signed = len(remote) == 3
    run, rcs, logs = await fly_with_remote_agents(tmp_path, remote, signed=signed)
    result = run.result
    if signed:
        rejected = result["rejected_frames"]
        assert {"unsigned", "bad_signature", "replayed"} <= set(rejected), rejected
        assert rejected["bad_signature"] == rejected["replayed"] == 0, rejected
        tlog = mavutil.mavlink_connection(str(run.out / "flight.tlog"))
        frames = []
        while (m := tlog.recv_msg()) is not None:
            frames.append(bytes(m.get_msgbuf()))
        assert len(frames) > 1000 and all(is_signed(f) for f in frames)
    assert result["outcome"] == "deployed", (result.get("failed"), logs)
    assert rcs == {d: 0 for d in remote}, logs  # every remote agent saw its drone deployed
    assert clusters_found_once(run) == [1, 1, 1]
    assert len(result["detected"]) == 3
    assert result["agent_failovers"] == []
    # the remote drones did their part: their steps and reports reached the control center
    assert all(result["agents"][str(d)]["steps"] > 100 for d in remote)
    assert any(s["drone"] in remote for s in result["detected"]), result["detected"]
    # each remote agent climbed the user count at its spot, in the cell built from every spot
    assert all("refining it" in (tmp_path / f"agent{d}.log").read_text(errors="replace")
               for d in remote), logs
    best = best_served(run)
    assert result["served"] >= 0.99 * best, (result["served"], best)


async def test_a_killed_remote_agent_is_run_from_the_ground(tmp_path):
    """Drone 1's companion computer dies mid-sweep: the control center runs its agent."""
    run, rcs, logs = await fly_with_remote_agents(tmp_path, (1,), kill_after_s=1.5)
    result = run.result
    assert rcs == {1: -signal.SIGKILL}, logs
    assert result["outcome"] == "deployed", (result.get("failed"), logs)
    assert [(f["drone"], f["reason"]) for f in result["agent_failovers"]] == [(1, "silent")]
    assert result["failed"] == []  # the drone flew on; only its agent moved
    assert clusters_found_once(run) == [1, 1, 1]
    covered, miss = coverage_fraction(run)
    assert covered == 1.0, miss[:10]
    best = best_served(run)
    assert result["served"] >= 0.99 * best, (result["served"], best)


async def test_a_remote_drone_takes_over_a_dead_drones_strip_with_its_agent_grounded(tmp_path):
    """Every agent remote; drone 2 dies mid-sweep. The bus cannot hand a remote agent a new
    mission, so the successor's agent is run from the ground, which then hands it the strip."""
    run, rcs, logs = await fly_with_remote_agents(tmp_path, (1, 2, 3),
                                                  sitl_args=["--kill", "2@150"],
                                                  time_limit_s=1500.0)
    result = run.result
    assert result["outcome"] == "deployed", (result.get("failed"), logs)
    assert [f["drone"] for f in result["failed"]] == [2]
    [takeover] = result["takeovers"]
    assert takeover["failed"] == 2 and takeover["successor"] in (1, 3)
    assert [(f["drone"], f["reason"]) for f in result["agent_failovers"]] == [
        (takeover["successor"], "takeover")]
    assert rcs[takeover["successor"]] == 0, logs  # stood down when told, not failed
    assert clusters_found_once(run) == [1, 1, 1]
    covered, miss = coverage_fraction(run)
    assert covered == 1.0, miss[:10]
