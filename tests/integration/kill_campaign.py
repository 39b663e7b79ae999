"""One mock run whose control center is SIGKILLed again and again, restarted each time on the
same ``--out``, and the checks of issue 9 read from its outputs.

:func:`kill_campaign` starts ``sweepsearch sitl`` (the mock fleet, the demo field of
:mod:`tests.integration.loop_harness`) and ``sweepsearch run``, kills the run at seeded random
moments spread over take-off, sweep, search and deployment (each moment a state of
``run_state.json`` to wait for, then a random delay), restarts it, and lets the last run end.
:func:`sent_back_m` is the "no lane flown twice" check: after each restart, how far behind the
point its saved state put it each sweeping drone went along its path (the reported bug sent
a drone back to its lane's first waypoint: the whole lane flown again).
"""

from __future__ import annotations

import json
import math
import random
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import mavutil

from mission.strategies.sweep_search import path_progress_m
from tests.integration.loop_harness import LoopRun, run_cli, start_cli_loop

KILL_MOMENTS = ("take-off", "restart", "sweep", "search", "deployment")
""""restart": while the restarted control center connects and prepares (no agent yet); the
others once it has resumed a drone, in that part of the flight."""
STATE_WAIT_S = 90.0
"""Wall seconds to wait for a kill's moment before killing anyway (a loaded machine)."""
LANE_TOLERANCE_M = 40.0
"""A position this close to a drone's path counts as on it (arcs and transits do not)."""


@dataclass
class Restart:
    """One kill: its moment, wall times, and every drone's saved record the restart read."""

    moment: str
    killed_wall_s: float
    restarted_wall_s: float
    drones: list[dict[str, Any]]


@dataclass
class Campaign:
    run: LoopRun
    rc: int
    restarts: list[Restart] = field(default_factory=list)
    deploying_wall_s: float | None = None  # when the state first said "deploying"
    wall_s: float = 0.0


def _state(out: Path) -> dict[str, Any] | None:
    try:
        return json.loads((out / "run_state.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def _moment_reached(moment: str, state: dict[str, Any] | None, log: Path,
                    resumed: int) -> bool:
    """Whether the run is at ``moment``; ``resumed``: the log's "resumed" lines before this
    run started (a moment after take-off waits for this run to resume a drone)."""
    if moment == "restart":
        return True
    if state is None:
        return False
    drones = state["drones"]
    if moment != "take-off" and state["restarts"] > 0 and log.read_text(
            errors="replace").count("resumed") <= resumed:
        return False
    if moment == "take-off":
        return any(d["launched"] for d in drones)
    if moment == "search":
        return any(d["phase"] == "arc" for d in drones) or state["deploying"]
    if moment == "deployment":
        return bool(state["deploying"])
    return any(d["launched"] and d["path_index"] >= 1 for d in drones) or state["deploying"]


def schedule(kills: int, rng: random.Random) -> list[str]:
    """The kills' moments in flight order: about a tenth at take-off, a fifth in searches,
    a fifth while restarting, a tenth in the deployment, the rest in the sweep."""
    takeoff = max(1, kills // 10)
    deploy = max(1, kills // 10)
    search = max(1, kills // 5)
    restart = kills // 5
    sweep = max(0, kills - takeoff - deploy - search - restart)
    middle = ["sweep"] * sweep + ["search"] * search + ["restart"] * restart
    rng.shuffle(middle)
    return (["take-off"] * takeoff + middle + ["deployment"] * deploy)[:kills]


def kill_campaign(tmp: Path, *, kills: int, seed: int, speedup: float,
                  time_limit_s: float = 3000.0, final_timeout_s: float = 300.0) -> Campaign:
    """The mock run killed ``kills`` times (see the module docstring); the final run's exit
    code and outputs."""
    rng = random.Random(seed)
    loop = start_cli_loop(tmp, speedup=speedup, time_limit_s=time_limit_s)
    out, args = loop.out, loop.args
    moments = schedule(kills, rng)
    restarts: list[Restart] = []
    deploying_wall_s: float | None = None
    started = time.monotonic()
    log = open(tmp / "run.log", "ab")  # noqa: SIM115
    proc: subprocess.Popen[bytes] | None = None
    try:
        proc = run_cli(args, log)
        for moment in moments:
            deadline = time.monotonic() + STATE_WAIT_S
            state = _state(out)
            resumed = (tmp / "run.log").read_text(errors="replace").count("resumed")
            while not _moment_reached(moment, state, tmp / "run.log", resumed) and (
                    time.monotonic() < deadline):
                if proc.poll() is not None:
                    break
                time.sleep(0.02)
                state = _state(out)
                if deploying_wall_s is None and state is not None and state["deploying"]:
                    deploying_wall_s = time.time()
            time.sleep(rng.uniform(0.0, 0.4 if moment in ("search", "deployment") else 1.5))
            if proc.poll() is not None:
                break  # the run ended before this moment: the campaign has its kills so far
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            killed = time.time()
            saved = _state(out)
            if deploying_wall_s is None and saved is not None and saved["deploying"]:
                deploying_wall_s = killed
            proc = run_cli(args, log)
            restarts.append(Restart(moment=moment, killed_wall_s=killed,
                                    restarted_wall_s=time.time(),
                                    drones=list(saved["drones"]) if saved else []))
        end = time.monotonic() + final_timeout_s
        while proc.poll() is None and time.monotonic() < end:
            time.sleep(0.05)
            state = _state(out)
            if deploying_wall_s is None and state is not None and state["deploying"]:
                deploying_wall_s = time.time()
        if proc.poll() is None:
            proc.kill()
        rc = proc.wait()
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()
        loop.fleet.stop()
        log.close()
    return Campaign(run=loop.loop_run(), rc=rc, restarts=restarts,
                    deploying_wall_s=deploying_wall_s,
                    wall_s=time.monotonic() - started)


def tlog_messages(out: Path) -> int:
    """Messages pymavlink's own reader gets from ``flight.tlog``, read to its end."""
    m = mavutil.mavlink_connection(str(out / "flight.tlog"))
    n = 0
    while m.recv_match() is not None:
        n += 1
    return n


def _on_path(path_m: list[tuple[float, float]], point: tuple[float, float]
             ) -> float | None:
    """Progress along ``path_m`` of a point within :data:`LANE_TOLERANCE_M` of one of its legs
    (the furthest such leg), else None."""
    best = None
    for i in range(1, len(path_m)):
        (ax, ay), (bx, by) = path_m[i - 1], path_m[i]
        lx, ly = bx - ax, by - ay
        seg2 = lx * lx + ly * ly
        u = 0.0 if seg2 == 0 else min(1.0, max(0.0, ((point[0] - ax) * lx
                                                     + (point[1] - ay) * ly) / seg2))
        if math.dist(point, (ax + u * lx, ay + u * ly)) <= LANE_TOLERANCE_M:
            best = path_progress_m(path_m, i, point)
    return best


def sent_back_m(campaign: Campaign) -> list[dict[str, Any]]:
    """Per restart and drone that was sweeping (saved phase "sweep", on its path): how far
    behind its saved point along its path it went before the next kill (or the sweep's end),
    from the tlog's positions. With the fix: about 0; sent back to the lane's first
    waypoint: that point's progress along the lane."""
    run = campaign.run
    frame = run.area.frame
    m = mavutil.mavlink_connection(str(run.out / "flight.tlog"))
    rows: dict[int, list[tuple[float, float, float]]] = {}
    alt = 0.8 * (run.config.fleet.altitude_m or 100.0)
    while (msg := m.recv_match(type="GLOBAL_POSITION_INT")) is not None:
        if msg.get_srcComponent() != 1 or msg.relative_alt / 1000.0 < alt:
            continue
        x, y = frame.point_to_local(msg.lat / 1e7, msg.lon / 1e7)
        rows.setdefault(msg.get_srcSystem(), []).append((msg._timestamp, float(x), float(y)))
    tracks = {k: np.asarray(v) for k, v in rows.items()}
    end_s = campaign.deploying_wall_s if campaign.deploying_wall_s is not None else math.inf
    out = []
    for r, restart in enumerate(campaign.restarts):
        until = campaign.restarts[r + 1].killed_wall_s if r + 1 < len(campaign.restarts) \
            else math.inf
        until = min(until, end_s)
        for rec in restart.drones:
            if rec["phase"] != "sweep" or not rec["launched"] or rec["position_deg"] is None:
                continue
            if rec["breakpoint_deg"] is not None or rec["deploy_deg"] is not None:
                continue
            k = rec["drone"]
            path_m = [tuple(map(float, frame.point_to_local(a, b))) for a, b in rec["path_deg"]]
            saved_m = tuple(map(float, frame.point_to_local(*rec["position_deg"])))
            if rec["path_index"] < 1 or rec["path_index"] >= len(path_m):
                continue
            saved_s = path_progress_m(path_m, rec["path_index"], saved_m)  # type: ignore[arg-type]
            track = tracks.get(rec["sysid"] or k + 1)
            if track is None:
                continue
            window = track[(track[:, 0] >= restart.restarted_wall_s) & (track[:, 0] < until)]
            progress = [s for s in (_on_path(path_m, (float(x), float(y)))  # type: ignore[arg-type]
                                    for _, x, y in window) if s is not None]
            if progress:
                out.append({"restart": r + 1, "moment": restart.moment, "drone": k + 1,
                            "saved_m": round(saved_s), "min_m": round(min(progress)),
                            "back_m": round(max(0.0, saved_s - min(progress)))})
    return out
