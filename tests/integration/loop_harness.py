"""Shared set-up of the closed-loop tests: a user field, the mock fleet as a ``sweepsearch sitl``
subprocess on free ports, the control center and agents in-process, and the checks read from
the run's own outputs (``flight.tlog``, ``result.json``).

The scenario is the embedded demo (3 km x 1.5 km, 3 drones, one lane each, R_d 250 m) with a
user field written here: one cluster on the border between strips 2 and 3, one on the border
between strips 1 and 2, one close to the east edge, and a sparse background.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import subprocess
import sys
import time
from collections.abc import Awaitable, Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import mavutil

from gcs.commands.demo import start_mock_fleet
from gcs.commands.run import fly
from gcs.config_io import default_config_text, default_scenario
from gcs.report import tracks_from_tlog
from gcs.result_io import write_users_csv
from mission.area import area_from_config
from mission.config import MavlinkConfig, ScenarioConfig
from mission.deployment import best_placement, served_users
from sitl_mock.user_field import UserField, load_users_csv

SPEEDUP = 30.0
CLUSTER_RADIUS_M = 100.0
CLUSTER_USERS = 900
BACKGROUND_USERS = 14
# Local metres in the demo area (x east in [-1500, 1500], y north in [-750, 750]); the strips
# are y in [-750, -250], [-250, 250], [250, 750].
CLUSTERS_M = ((-600.0, 250.0),   # on the border between the middle and the north strip
              (1370.0, -480.0),  # 30 m from the east edge
              (150.0, -250.0))   # on the border between the south and the middle strip
LOOP_MAVLINK = MavlinkConfig(link_lost_after_s=10.0, command_timeout_s=3.0)


def loop_config(**mavlink: Any) -> ScenarioConfig:
    config = default_scenario()
    return replace(config, mavlink=replace(LOOP_MAVLINK, **mavlink))


def make_field(config: ScenarioConfig, seed: int = 5) -> tuple[Any, UserField, np.ndarray]:
    """The area, the users (as loaded back from the CSV, exactly as the emulator sees them),
    and the true cluster centres."""
    area = area_from_config(config.area)
    rng = np.random.default_rng(seed)
    parts = []
    for cx, cy in CLUSTERS_M:
        r = CLUSTER_RADIUS_M * np.sqrt(rng.uniform(0, 1, CLUSTER_USERS))
        a = rng.uniform(0, 2 * math.pi, CLUSTER_USERS)
        parts.append(np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)]))
    minx, miny, maxx, maxy = area.polygon_m.bounds
    parts.append(np.column_stack([rng.uniform(minx + 1, maxx - 1, BACKGROUND_USERS),
                                  rng.uniform(miny + 1, maxy - 1, BACKGROUND_USERS)]))
    field = UserField(users_m=np.concatenate(parts), frame=area.frame,
                      cluster_radius_m=CLUSTER_RADIUS_M)
    return area, field, np.asarray(CLUSTERS_M)


@dataclass
class LoopRun:
    out: Path
    result: dict[str, Any]
    users: UserField
    clusters_m: np.ndarray
    area: Any
    config: ScenarioConfig


def write_inputs(tmp: Path, config: ScenarioConfig, seed: int = 5, *,
                 make: Callable[[ScenarioConfig, int], tuple[Any, UserField, np.ndarray]]
                 = make_field) -> tuple[Any, UserField, np.ndarray, Path, Path]:
    """The field (``make``: :func:`make_field` or another generator) written as users.csv and
    read back as the emulator reads it, and the scenario written as scenario.toml."""
    area, field, clusters = make(config, seed)
    users_csv = tmp / "users.csv"
    write_users_csv(users_csv, field)
    field = load_users_csv(users_csv.read_text(), area.frame, area,
                           cluster_radius_m=CLUSTER_RADIUS_M)
    config_path = tmp / "scenario.toml"
    config_path.write_text(default_config_text(), encoding="utf-8")
    return area, field, clusters, users_csv, config_path


async def run_loop(tmp: Path, *, autopilot: str = "px4", speedup: float = SPEEDUP,
                   sitl_args: list[str] | None = None, config: ScenarioConfig | None = None,
                   out: Path | None = None, time_limit_s: float | None = None,
                   during: Callable[[Path], Awaitable[None]] | None = None) -> LoopRun:
    """Mock fleet + emulator subprocess, control center and agents here; the whole mission.

    ``during(out)`` runs alongside the flight (a fault injected mid-run), cancelled at its end.
    """
    config = config or loop_config()
    area, field, clusters, users_csv, config_path = write_inputs(tmp, config)
    out = out or tmp / "out"
    fleet = start_mock_fleet(config_path=config_path, users_csv=users_csv,
                             drones=config.fleet.drones, autopilot=autopilot, speedup=speedup,
                             extra=sitl_args, log_path=tmp / "sitl.log")
    side = asyncio.create_task(during(out)) if during is not None else None
    try:
        result = await fly(config, area, fleet.connections, out, users=field, speedup=speedup,
                           connect_timeout_s=30.0, time_limit_s=time_limit_s, report=False)
    finally:
        fleet.stop()
        if side is not None:
            side.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await side
    return LoopRun(out=out, result=result, users=field, clusters_m=clusters, area=area,
                   config=config)


def local_tracks(run: LoopRun, *, min_alt_m: float) -> dict[int, np.ndarray]:
    """Per sysid: rows (t_boot_s, x_m, y_m) of airborne GLOBAL_POSITION_INT from the tlog."""
    out = {}
    for sysid, tr in tracks_from_tlog(run.out / "flight.tlog", min_alt_m=min_alt_m).items():
        x, y = run.area.frame.to_local(tr[:, 1], tr[:, 2])
        out[sysid] = np.column_stack([tr[:, 0], x, y])
    return out


def coverage_tolerance_m(config: ScenarioConfig) -> float:
    """How far beyond R_d a grid point may be from every track and still count as swept.

    Lanes are exactly 2 R_d apart (zero slack): a point on a strip border is R_d from both
    lanes. An autopilot accepts a waypoint within its acceptance radius and then aims at the
    next one, so after a corner it flies the lane up to about that far off the line (measured:
    3.1 m beyond R_d on a strip border after a takeover). :mod:`mission.takeover` states the
    same bound: with a reached-tolerance t the sweep covers within R_d + t.
    """
    return config.fleet.acceptance_radius_m


def coverage_fraction(run: LoopRun, *, grid_m: float = 25.0) -> tuple[float, np.ndarray]:
    """Share of a grid over the area within R_d (+ :func:`coverage_tolerance_m`) of an
    airborne track (the tlog's GLOBAL_POSITION_INT joined as polylines); the points missed."""
    import shapely

    radius = run.result["coverage_radius_m"] + coverage_tolerance_m(run.config)
    alt = run.config.fleet.altitude_m or 100.0
    tracks = local_tracks(run, min_alt_m=0.8 * alt)
    lines = shapely.MultiLineString([t[:, 1:3] for t in tracks.values() if len(t) > 1])
    minx, miny, maxx, maxy = run.area.polygon_m.bounds
    gx, gy = np.meshgrid(np.arange(minx, maxx + 1e-9, grid_m), np.arange(miny, maxy + 1e-9,
                                                                        grid_m))
    grid = np.column_stack([gx.ravel(), gy.ravel()])
    inside = shapely.contains_xy(run.area.polygon_m.buffer(1e-6), grid[:, 0], grid[:, 1])
    grid = grid[inside]
    dist = shapely.distance(shapely.points(grid), lines)
    miss = grid[dist > radius]
    return 1.0 - len(miss) / len(grid), miss


def min_separation_m(run: LoopRun, *, launch_zone_m: float) -> float:
    """Closest two drones came (tracks interpolated on a common clock), outside the launch zone.

    The mock fleet's homes are 5 m apart at one launch point, closer than d_safe by
    construction; separation is checked once both drones are beyond ``launch_zone_m`` of it.
    """
    tracks = local_tracks(run, min_alt_m=1.0)
    launch = run.area.frame.point_to_local(*run.config.fleet.launch_deg)
    best = math.inf
    for _, _, pa, pb in pairs_on_common_clock(tracks, step_s=0.1):
        away = (np.hypot(pa[:, 0] - launch[0], pa[:, 1] - launch[1]) > launch_zone_m) & (
            np.hypot(pb[:, 0] - launch[0], pb[:, 1] - launch[1]) > launch_zone_m)
        if away.any():
            d = np.hypot(pa[away, 0] - pb[away, 0], pa[away, 1] - pb[away, 1])
            best = min(best, float(d.min()))
    return best


def pairs_on_common_clock(tracks: dict[int, np.ndarray], *, step_s: float
                          ) -> Iterator[tuple[int, int, np.ndarray, np.ndarray]]:
    """Each pair of tracks (rows: time, then values) over the time both cover, every
    ``step_s``: (sysid a, sysid b, a's values, b's values), interpolated."""
    ids = sorted(tracks)
    for i, a in enumerate(ids):
        for b in ids[i + 1:]:
            ta, tb = tracks[a], tracks[b]
            t0, t1 = max(ta[0, 0], tb[0, 0]), min(ta[-1, 0], tb[-1, 0])
            if t1 <= t0:
                continue
            t = np.arange(t0, t1, step_s)
            cols = range(1, ta.shape[1])
            yield (a, b, np.column_stack([np.interp(t, ta[:, 0], ta[:, c]) for c in cols]),
                   np.column_stack([np.interp(t, tb[:, 0], tb[:, c]) for c in cols]))


def detected_local(run: LoopRun) -> np.ndarray:
    pts = [[s["lat"], s["lon"]] for s in run.result["detected"]]
    if not pts:
        return np.zeros((0, 2))
    arr = np.asarray(pts)
    x, y = run.area.frame.to_local(arr[:, 0], arr[:, 1])
    return np.column_stack([x, y])


def clusters_found_once(run: LoopRun) -> list[int]:
    """For each true cluster, how many detected spots lie within R_d of its centre."""
    det = detected_local(run)
    radius = run.result["coverage_radius_m"]
    return [int(np.sum(np.hypot(det[:, 0] - cx, det[:, 1] - cy) <= radius))
            for cx, cy in run.clusters_m]


def best_served(run: LoopRun) -> int:
    radius = run.result["coverage_radius_m"]
    placement = best_placement(run.users.users_m, run.result["drones"], radius)
    return served_users(run.users.users_m, placement, radius)


def run_cli(args: list[str], log: Any) -> subprocess.Popen[bytes]:
    """``sweepsearch ARGS`` as its own process (one that can be SIGKILLed), output to ``log``."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(Path(__file__).resolve().parents[2]) + os.pathsep + env.get(
        "PYTHONPATH", "")
    return subprocess.Popen([sys.executable, "-m", "gcs.cli", *args], stdout=log,
                            stderr=subprocess.STDOUT, env=env)


@dataclass
class CliLoop:
    """The mock fleet for a ``sweepsearch run`` process (one that can be killed and started
    again on the same ``--out``): the field, the fleet and the run's arguments."""

    config: ScenarioConfig
    area: Any
    users: UserField
    clusters_m: np.ndarray
    fleet: Any
    out: Path
    args: list[str]

    def loop_run(self) -> LoopRun:
        """The run as its ``result.json`` says it ended."""
        import json

        result = json.loads((self.out / "result.json").read_text())
        return LoopRun(out=self.out, result=result, users=self.users, clusters_m=self.clusters_m,
                       area=self.area, config=self.config)


def start_cli_loop(tmp: Path, *, speedup: float, time_limit_s: float) -> CliLoop:
    """The demo field and the mock fleet (PX4, 3 drones); ``args`` runs the control center on
    it with the tests' link supervision, written into the scenario so every process has it."""
    config = loop_config()
    area, users, clusters, users_csv, config_path = write_inputs(tmp, config)
    config_path.write_text(config_path.read_text() + "\n[mavlink]\nlink_lost_after_s = 10.0\n"
                           "command_timeout_s = 3.0\n", encoding="utf-8")
    fleet = start_mock_fleet(config_path=config_path, users_csv=users_csv, drones=3,
                             autopilot="px4", speedup=speedup, log_path=tmp / "sitl.log")
    out = tmp / "out"
    args = ["run", *(a for c in fleet.connections for a in ("--connect", c)),
            "--config", str(config_path), "--users", str(users_csv), "--out", str(out),
            "--speedup", f"{speedup:g}", "--connect-timeout", "30",
            "--time-limit", f"{time_limit_s:g}"]
    return CliLoop(config=config, area=area, users=users, clusters_m=clusters, fleet=fleet,
                   out=out, args=args)


def wait_for(predicate: Callable[[], bool], timeout_s: float, what: str, *,
             poll_s: float = 0.05) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} not seen within {timeout_s:g} s")
        time.sleep(poll_s)


def tlog_positions(run: LoopRun) -> tuple[dict[int, np.ndarray], dict[int, bool]]:
    """Per autopilot sysid: rows (tlog receive time, x_m, y_m, alt_rel_m) of every position
    with a fix, and whether its last heartbeat said armed.

    Instances may boot at different times (real SITL), so their clocks differ: the receive
    time is the one clock they share."""
    m = mavutil.mavlink_connection(str(run.out / "flight.tlog"))
    rows: dict[int, list[tuple[float, float, float, float]]] = {}
    armed: dict[int, bool] = {}
    while (msg := m.recv_match(type=["GLOBAL_POSITION_INT", "HEARTBEAT"])) is not None:
        if msg.get_srcComponent() != 1:
            continue
        if msg.get_type() == "HEARTBEAT":
            if msg.type != 6:  # not a GCS
                armed[msg.get_srcSystem()] = bool(msg.base_mode & 128)
            continue
        if msg.lat == 0 and msg.lon == 0:
            continue  # no fix yet (ArduPilot reports 0, 0 before one)
        x, y = run.area.frame.point_to_local(msg.lat / 1e7, msg.lon / 1e7)
        rows.setdefault(msg.get_srcSystem(), []).append(
            (msg._timestamp, float(x), float(y), msg.relative_alt / 1000.0))
    return {k: np.asarray(v) for k, v in rows.items()}, armed


def closest_approach_m(run: LoopRun) -> float:
    """The closest two drones came horizontally while less than the vertical separation apart
    in altitude, once each was more than two acceptance radii from its home (issue 13's rule),
    on the tlog's receive time (interpolated every 50 ms of it)."""
    positions, _ = tlog_positions(run)
    tracks = {k: tr[tr[:, 3] > 1.0] for k, tr in positions.items()}
    tracks = {k: tr for k, tr in tracks.items() if len(tr) > 1}
    away_m = 2 * run.config.fleet.acceptance_radius_m
    vsep = run.config.avoidance.vertical_separation_m
    best = math.inf
    for a, b, pa, pb in pairs_on_common_clock(tracks, step_s=0.05):
        ha, hb = tracks[a][0, 1:3], tracks[b][0, 1:3]
        out_a = np.hypot(pa[:, 0] - ha[0], pa[:, 1] - ha[1]) > away_m
        out_b = np.hypot(pb[:, 0] - hb[0], pb[:, 1] - hb[1]) > away_m
        both = out_a & out_b & (np.abs(pa[:, 2] - pb[:, 2]) < vsep)
        if both.any():
            d = np.hypot(pa[both, 0] - pb[both, 0], pa[both, 1] - pb[both, 1])
            best = min(best, float(d.min()))
    return best
