"""The closed loop under faults, over real UDP sockets.

- 20 % packet loss on every link of every drone (each direction): the mission still flies,
  finds every cluster and deploys;
- a drone killed mid-sweep (``sitl --kill``): its neighbour takes over the unswept remainder
  and the tlog still shows 100 % sweep coverage;
- the control center killed (SIGKILL) mid-run and restarted on the same ``--out``: it resumes
  and the clusters found are the same, each once;
- the whole mock fleet stalled (SIGSTOP, 10 s wall, then SIGCONT) mid-sweep: every drone is
  declared lost, comes back, is adopted again, and the run ends deployed with the area swept;
- one drone stalled long enough to be lost and its strip handed over, then back: adopted
  again, the takeover undone (it flies less), the area swept;
- bad peers: an unreachable connection, a vehicle that refuses to arm, one that rejects the
  mission: one clear line for that drone, the others go on, the failure is in result.json.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import os
import signal
from dataclasses import replace
from functools import partial
from pathlib import Path

import pytest
from pymavlink import mavutil

from gcs.commands.demo import start_mock_fleet
from gcs.tlog import read_tlog
from tests.integration.loop_harness import (
    SPEEDUP,
    LoopRun,
    best_served,
    clusters_found_once,
    coverage_fraction,
    detected_local,
    loop_config,
    run_cli,
    run_loop,
    start_cli_loop,
    wait_for,
    write_inputs,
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


@pytest.mark.parametrize(("fault", "error"), [
    # Drone 2 (the middle strip) dies 150 s into its vehicle clock, part-way along its lane.
    ("--kill", "stopped answering"),
    # Real PX4 SIH, loaded, disarmed one drone by its preflight checks right after take-off
    # while its heartbeats went on; the control center waited for it until the time limit.
    ("--disarm", "disarmed by the autopilot"),
], ids=["killed", "disarmed"])
async def test_a_lost_drone_is_taken_over_and_coverage_stays_complete(tmp_path, fault, error):
    run = await run_loop(tmp_path, autopilot="px4", sitl_args=[fault, "2@150"],
                         time_limit_s=1500.0)
    r = run.result
    assert [f["drone"] for f in r["failed"]] == [2]
    assert error in r["failed"][0]["error"]
    assert [(t["failed"], t["successor"] in (1, 3)) for t in r["takeovers"]] == [(2, True)]
    assert r["outcome"] == "deployed"
    covered, miss = coverage_fraction(run)
    assert covered == 1.0, f"{len(miss)} grid points unswept, e.g. {miss[:3].tolist()}"
    if fault == "--kill":
        assert clusters_found_once(run) == [1, 1, 1]


def _mission_t_s(out: Path) -> float:
    """The latest timeline point of the run's result.json (0 before the first)."""
    try:
        timeline = json.loads((out / "result.json").read_text())["timeline"]
    except (FileNotFoundError, json.JSONDecodeError, KeyError):
        return 0.0
    return float(timeline[-1]["t"]) if timeline else 0.0


async def _stall_process(pid: int, out: Path, *, after_t_s: float, wall_s: float) -> None:
    """SIGSTOP the process once the run's mission time passed ``after_t_s``, SIGCONT it
    ``wall_s`` wall seconds later."""
    while _mission_t_s(out) < after_t_s:
        await asyncio.sleep(0.1)
    os.kill(pid, signal.SIGSTOP)
    try:
        await asyncio.sleep(wall_s)
    finally:
        with contextlib.suppress(ProcessLookupError):  # the test may have ended meanwhile
            os.kill(pid, signal.SIGCONT)


async def test_the_whole_fleet_stalled_comes_back_and_the_run_ends_deployed(tmp_path, caplog):
    """The tester's case: ``sweepsearch sitl`` SIGSTOPped 10 s mid-sweep, then SIGCONT."""
    from gcs.commands.run import fly, succeeded

    speedup = 10.0
    config = loop_config()
    area, users, clusters, users_csv, config_path = write_inputs(tmp_path, config)
    fleet = start_mock_fleet(config_path=config_path, users_csv=users_csv, drones=3,
                             autopilot="px4", speedup=speedup, log_path=tmp_path / "sitl.log")
    out = tmp_path / "out"
    stall = asyncio.create_task(_stall_process(fleet.proc.pid, out, after_t_s=60.0,
                                               wall_s=10.0))
    try:
        with caplog.at_level(logging.INFO):
            result = await fly(config, area, fleet.connections, out, users=users,
                               speedup=speedup, connect_timeout_s=30.0, time_limit_s=1500.0,
                               report=False)
        assert stall.done() and stall.exception() is None, "the stall never happened"
    finally:
        stall.cancel()
        with contextlib.suppress(ProcessLookupError):
            os.kill(fleet.proc.pid, signal.SIGCONT)
        fleet.stop()
    assert result["outcome"] == "deployed", (result["outcome"], result["failed"])
    assert succeeded(result)
    assert result["failed"] == []
    # every drone was given up for its silence, then adopted again: reported, not hidden
    assert sorted(r["drone"] for r in result["returns"]) == [1, 2, 3], result["returns"]
    assert all(r["silent_s"] >= 50.0 for r in result["returns"]), result["returns"]
    text = caplog.text
    for k in (1, 2, 3):
        assert f"drone {k}: stopped answering" in text
        assert f"drone {k} is back after" in text
    run = LoopRun(out=out, result=result, users=users, clusters_m=clusters, area=area,
                  config=config)
    covered, miss = coverage_fraction(run)
    assert covered == 1.0, f"{len(miss)} grid points unswept, e.g. {miss[:3].tolist()}"


async def test_a_stalled_drone_taken_over_is_adopted_again_when_it_answers(tmp_path, caplog):
    """Drone 2 silent from 150 s to 400 s of its clock (flying its mission on): lost, its
    strip handed to a neighbour; back, it is adopted again, and the takeover undone or kept,
    whichever flies less (both sides of that rule: tests/unit/mission/test_takeover.py)."""
    with caplog.at_level(logging.INFO):
        run = await run_loop(tmp_path, autopilot="px4", speedup=20.0,
                             sitl_args=["--stall", "2@150,400"], time_limit_s=1500.0)
    r = run.result
    assert r["outcome"] == "deployed", (r["outcome"], r["failed"])
    assert r["failed"] == []  # given up for a while, not for good
    [takeover] = r["takeovers"]
    assert takeover["failed"] == 2 and takeover["successor"] in (1, 3)
    [back] = r["returns"]
    assert back["drone"] == 2 and back["silent_s"] >= 150.0, back
    assert back["action"] in ("takeover undone", "takeover kept"), back
    assert takeover["undone"] == (back["action"] == "takeover undone")
    text = caplog.text
    assert "drone 2: stopped answering" in text and "drone 2 is back after" in text
    state = json.loads((run.out / "run_state.json").read_text())
    assert state["drones"][1]["phase"] == "deployed"  # adopted again, then deployed
    inherited = [d["inherited"] for d in state["drones"]]
    successor = takeover["successor"] - 1
    assert inherited[successor] == ([] if takeover["undone"] else [1]), inherited
    covered, miss = coverage_fraction(run)
    assert covered == 1.0, f"{len(miss)} grid points unswept, e.g. {miss[:3].tolist()}"


def _detected(out: Path) -> int:
    try:
        return len(json.loads((out / "run_state.json").read_text())["detected"])
    except (FileNotFoundError, json.JSONDecodeError, KeyError):
        return 0


async def test_control_center_killed_and_restarted_resumes_with_the_same_clusters(tmp_path):
    loop = start_cli_loop(tmp_path, speedup=SPEEDUP, time_limit_s=1500.0)
    out, args, area = loop.out, loop.args, loop.area
    log = open(tmp_path / "run.log", "ab")  # noqa: SIM115
    try:
        first = run_cli(args, log)
        wait_for(lambda: _detected(out) >= 1, 120.0, "a detected cluster")
        first.send_signal(signal.SIGKILL)  # a crash: nothing gets to clean up
        first.wait()
        saved = json.loads((out / "run_state.json").read_text())
        assert len(saved["detected"]) >= 1 and not saved["finished"]
        second = run_cli(args, log)
        rc = await asyncio.to_thread(second.wait, 180)
    finally:
        loop.fleet.stop()
        log.close()
    assert rc == 0, (tmp_path / "run.log").read_text()[-2000:]
    run = loop.loop_run()
    result = run.result
    assert result["restarts"] == 1 and result["outcome"] == "deployed"
    # nothing detected before the crash was lost, and each cluster is there once
    final = detected_local(run)
    for s in saved["detected"]:
        x, y = area.frame.point_to_local(s["lat_deg"], s["lon_deg"])
        assert min(math.hypot(x - fx, y - fy) for fx, fy in final) < 1.0
    assert clusters_found_once(run) == [1, 1, 1]
    assert result["served"] >= 0.99 * best_served(run)
    assert (out / "report.md").exists()


@pytest.mark.parametrize("fault", ["unreachable", "refuses-arm", "rejects-mission"])
async def test_a_bad_peer_gets_one_clear_line_and_the_others_go_on(tmp_path, fault):
    """Drone 2 is bad; drones 1 and 3 fly, drone 2's strip is handed to a neighbour."""
    from gcs.commands.run import fly
    from sitl_mock.emulator import UserEmulator
    from sitl_mock.mock.clock import ScaledClock
    from sitl_mock.mock.flavours import PX4
    from sitl_mock.mock.fleet import FleetPorts, MockFleet, fleet_configs, free_udp_ports

    speedup = 20.0
    config = replace(loop_config(arm_attempts=2, arm_retry_s=0.5), time_limit_s=150.0)
    area, users, _, _, _ = write_inputs(tmp_path, config)
    configs = fleet_configs(drones=3, flavour=PX4, launch_deg=config.fleet.launch_deg,
                            cruise_speed_m_s=config.fleet.speed_m_s)
    bad = {"refuses-arm": replace(PX4, arm_refused_in=frozenset(PX4.modes)),
           "rejects-mission": replace(PX4, mission_capacity=0)}.get(fault)
    if bad is not None:
        configs[1] = replace(configs[1], flavour=bad)
    base = free_udp_ports(4)
    fleet = MockFleet(configs, ports=FleetPorts(api_port_base=base, gcs_port=base + 3),
                      clock=ScaledClock(speedup))
    await fleet.start()
    emulator = UserEmulator(users, radius_m=250.0, period_s=config.search.sample_period_s)
    for ep in fleet.endpoints:
        await emulator.add_udp_link(*ep["payload_local"])
    tasks = [asyncio.create_task(fleet.run()), asyncio.create_task(emulator.run(fleet._stop))]
    connections = [f"udpin:127.0.0.1:{base + i}" for i in range(3)]
    if fault == "unreachable":
        connections[1] = f"udpin:127.0.0.1:{free_udp_ports(1)}"  # nobody there
    out = tmp_path / "out"
    (out).mkdir()
    (out / "keep.txt").write_text("written before the run")
    try:
        result = await fly(config, area, connections, out, users=users, speedup=speedup,
                           connect_timeout_s=3.0, report=False)
    finally:
        fleet.stop()
        await asyncio.gather(*tasks)
        emulator.close()
        fleet.close()
    failed = result["failed"]
    assert [f["drone"] for f in failed] == [2]
    expected = {"unreachable": "unreachable", "refuses-arm": "refused",
                "rejects-mission": "NO_SPACE"}[fault]
    assert expected in failed[0]["error"] and "\n" not in failed[0]["error"]
    assert "the others go on" in failed[0]["error"]
    state = json.loads((out / "run_state.json").read_text())
    phases = [d["phase"] for d in state["drones"]]
    assert phases[1] == "failed" and phases[0] not in ("failed", "lost", "pending") \
        and phases[2] not in ("failed", "lost", "pending")
    # The strip of drone 2 was handed to a neighbour (re-uploaded as its path's extension).
    assert [(t["failed"], t["successor"]) for t in result["takeovers"]] in ([(2, 1)], [(2, 3)])
    assert (out / "keep.txt").read_text() == "written before the run"
    assert (out / "flight.tlog").stat().st_size > 0


async def test_a_run_without_any_user_count_says_so_and_does_not_succeed(tmp_path):
    """The payload never answers (no emulator): every drone's silence is warned of and
    recorded, and the run ends ``no user counts`` (a non-zero exit), not ``deployed``."""
    from gcs.commands.run import succeeded

    run = await run_loop(tmp_path, autopilot="ardupilot", sitl_args=["--no-emulator"])
    r = run.result
    assert r["outcome"] == "no user counts", r["outcome"]
    assert not succeeded(r)
    counts = r["user_counts"]
    assert counts["samples"] == 0
    assert sorted(g["drone"] for g in counts["gaps"]) == [1, 2, 3], counts


def _fd_of(path: Path) -> int:
    for name in os.listdir("/proc/self/fd"):
        with contextlib.suppress(OSError):
            if os.readlink(f"/proc/self/fd/{name}") == str(path):
                return int(name)
    raise AssertionError(f"{path} is not open")


def _phases(out: Path) -> list[str]:
    try:
        return [d["phase"] for d in json.loads((out / "run_state.json").read_text())["drones"]]
    except (FileNotFoundError, json.JSONDecodeError, KeyError):
        return []


async def _outputs_fail_for_a_while(out: Path, *, fail_s: float) -> None:
    """Once a drone sweeps, the tlog's disk is full (its descriptor now writes to /dev/full:
    a real ENOSPC) and run_state.json cannot be saved (its temporary file's name is taken by
    a folder: a real EISDIR), for ``fail_s`` wall seconds; then both come back."""
    while "sweep" not in _phases(out):
        await asyncio.sleep(0.05)
    tlog_fd = _fd_of(out / "flight.tlog")
    saved, full = os.dup(tlog_fd), os.open("/dev/full", os.O_WRONLY)
    blocker = out / f".run_state.json.tmp-{os.getpid()}"
    blocker.mkdir()
    os.dup2(full, tlog_fd)
    try:
        await asyncio.sleep(fail_s)
    finally:
        if os.readlink(f"/proc/self/fd/{tlog_fd}") == "/dev/full":  # still the tlog's
            os.dup2(saved, tlog_fd)
        os.close(saved)
        os.close(full)
        blocker.rmdir()


async def test_an_output_folder_that_fails_mid_run_does_not_stop_the_flight(
        tmp_path, monkeypatch, caplog):
    """Disk full under the tlog and the run state mid-sweep, then room again: the flight goes
    on to its deployment, one warning, the latest state written once it can be, the tlog's
    records beyond its (here small) buffer dropped and counted, the end says so, and the tlog
    reads to its end."""
    import gcs.tlog

    monkeypatch.setattr(gcs.tlog, "TLOG_BUFFER_BYTES", 4096,  # overflows in the failure
                        raising=False)
    with caplog.at_level(logging.INFO):
        run = await run_loop(tmp_path, autopilot="px4", time_limit_s=1500.0,
                             during=partial(_outputs_fail_for_a_while, fail_s=3.0))
    r = run.result
    assert r["outcome"] == "deployed" and r["failed"] == [], r.get("failed")
    assert clusters_found_once(run) == [1, 1, 1]
    out = r["outputs"]
    assert set(out["failed_writes"]) == {"flight.tlog", "run_state.json"}, out
    assert out["unwritten"] == [] and out["dropped_records"]["flight.tlog"] > 0
    assert not out["complete"] and "ENOSPC" in out["error"]
    # one warning for the episode, naming the folder; then it recovered
    msgs = [r for r in caplog.records if r.name == "gcs.run_outputs"]
    warned = [m.getMessage() for m in msgs if m.levelno == logging.WARNING]
    assert len(warned) == 1 and str(run.out) in warned[0], warned
    assert any("accepts writes again" in m.getMessage() for m in msgs)
    # the end says what could not be written
    (end,) = [m.getMessage() for m in caplog.records
              if m.name == "gcs.commands.run" and m.levelno == logging.WARNING]
    assert "flight.tlog (" in end and "record(s) dropped" in end
    # the latest state reached the disk once it could; no temporary file left behind
    assert json.loads((run.out / "run_state.json").read_text())["finished"]
    assert json.loads((run.out / "result.json").read_text())["outputs"] == out
    assert [p.name for p in run.out.iterdir() if ".tmp-" in p.name] == []
    # the tlog is whole: every record readable by pymavlink, to its last byte
    tlog = run.out / "flight.tlog"
    records = list(read_tlog(tlog))
    assert sum(8 + len(rec.packet) for rec in records) == tlog.stat().st_size
    conn = mavutil.mavlink_connection(str(tlog))
    count = 0
    while conn.recv_match() is not None:
        count += 1
    conn.close()
    assert count == len(records) > 1000
