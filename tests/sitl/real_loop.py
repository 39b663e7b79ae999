"""The closed loop against real SITL autopilots: fields, faults and the checks.

A field is generated from the fleet's own plan: one cluster on every border between two strips
(at different places along it), one 30 m inside the far edge, a sparse background. The
user-field emulator (``sweepsearch emulate``, its own process) sits on each instance's payload
port, as a base-station payload would; the control center and the agents run in this process
on the GCS links (one per drone, or one shared link), optionally through a lossy relay.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import mavutil

from gcs.commands.run import fly
from gcs.signing import load_signing_key
from mission.area import area_from_config
from mission.config import ScenarioConfig
from sitl_mock.lossy_relay import LossyRelay
from sitl_mock.real_sitl import RealFleet
from sitl_mock.simulator import fleet_plan
from sitl_mock.user_field import UserField
from tests.integration.loop_harness import (
    LoopRun,
    best_served,
    closest_approach_m,
    clusters_found_once,
    coverage_fraction,
    local_tracks,
    loop_config,
    run_cli,
    tlog_positions,
    wait_for,
    write_inputs,
)

CLUSTER_RADIUS_M = 100.0
CLUSTER_USERS = 900
BACKGROUND_USERS = 14
EDGE_INSET_M = 30.0
EMULATOR_STOP_S = 10.0
HOVER_TOLERANCE_M = 15.0


def real_config(*, drones: int, proportions: Sequence[float] | None = None,
                speed_m_s: float = 10.0, time_limit_s: float = 3000.0) -> ScenarioConfig:
    """The demo scenario for ``drones`` drones. 10 m/s: ArduCopter's WPNAV_SPEED caps the
    speed a mission or DO_CHANGE_SPEED can ask for (measured on SITL), and PX4's SIH model
    tops out near 9.9 m/s."""
    config = loop_config(link_lost_after_s=15.0)
    fleet = replace(config.fleet, drones=drones, speed_m_s=speed_m_s,
                    proportions=tuple(proportions) if proportions else None)
    return replace(config, fleet=fleet, time_limit_s=time_limit_s)


def balanced_config() -> ScenarioConfig:
    """Balanced sweeps (issue 10): three drones, drone 1 with 70 % of the area (five lanes, the
    others one each), so a drone done with its lane takes over the end of drone 1's path."""
    config = real_config(drones=3, proportions=(0.7, 0.15, 0.15))
    return replace(config, search=replace(config.search, balance=True))


def fly_balanced(tmp: Path, real_fleet: Callable[..., RealFleet], autopilot: str, binary: Path,
                 *, speedup: float) -> None:
    """The :func:`balanced_config` loop on real autopilots, then its checks: drone 1's path
    handed over in flight, and still deployed, every cluster once, 100 % coverage, agreeing
    with the simulator."""
    loop = start_loop(tmp, real_fleet, autopilot, binary, balanced_config(), speedup=speedup,
                      seed=3)
    try:
        run = loop.fly()
    finally:
        loop.close()
    handovers = run.result["handovers"]
    assert handovers and all(h["donor"] == 1 for h in handovers), handovers
    check_deployed(run, drones_deployed=3)
    check_agrees_with_simulator(run)


def generated_field(config: ScenarioConfig, seed: int) -> tuple[Any, UserField, np.ndarray]:
    """Clusters on every strip border and near the far edge, from the config's own plan."""
    area = area_from_config(config.area)
    plan = fleet_plan(config, area)
    rng = np.random.default_rng(seed)
    polys = [d.sub_area.polygon_m for d in plan.drones]
    centres = []
    for k in range(len(polys) - 1):
        border = polys[k].intersection(polys[k + 1])
        if border.length > 0:
            # along the border, away from its ends (a different place on each border)
            f = 0.25 + 0.5 * ((k * 0.37 + rng.uniform(0, 0.2)) % 1.0)
            p = border.interpolate(f, normalized=True)
            centres.append((p.x, p.y))
    minx, miny, maxx, maxy = area.polygon_m.bounds
    centres.append((maxx - EDGE_INSET_M, rng.uniform(miny + 200, maxy - 200)))
    parts = []
    for cx, cy in centres:
        r = CLUSTER_RADIUS_M * np.sqrt(rng.uniform(0, 1, CLUSTER_USERS))
        a = rng.uniform(0, 2 * math.pi, CLUSTER_USERS)
        pts = np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)])
        parts.append(pts[(pts[:, 0] > minx) & (pts[:, 0] < maxx)
                         & (pts[:, 1] > miny) & (pts[:, 1] < maxy)])
    parts.append(np.column_stack([rng.uniform(minx + 1, maxx - 1, BACKGROUND_USERS),
                                  rng.uniform(miny + 1, maxy - 1, BACKGROUND_USERS)]))
    field = UserField(users_m=np.concatenate(parts), frame=area.frame,
                      cluster_radius_m=CLUSTER_RADIUS_M)
    return area, field, np.asarray(centres)


def start_emulator(tmp: Path, config_path: Path, users_csv: Path, payloads: Sequence[str],
                   key_file: Path | None = None) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "gcs.cli", "emulate", "--config", str(config_path),
           "--users", str(users_csv)]
    if key_file is not None:
        cmd += ["--signing-key", str(key_file)]
    for conn in payloads:
        cmd += ["--connect", conn.replace("udpin:127.0.0.1", "udpin:0.0.0.0")]
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    with open(tmp / "emulator.log", "ab") as log:
        return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env,
                                start_new_session=True)


def stop_emulator(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(EMULATOR_STOP_S)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def start_mavproxy(tmp: Path, masters: Sequence[str]) -> tuple[subprocess.Popen[bytes], str]:
    """MAVProxy joining every autopilot link into one UDP link (it routes what the control
    center sends by target system id): the shared-link layout of a field station."""
    from sitl_mock.mock.fleet import free_udp_ports

    port = free_udp_ports(1)
    cmd = [str(Path(sys.executable).with_name("mavproxy.py")), "--daemon", "--non-interactive",
           "--nowait", "--default-modules=link", f"--state-basedir={tmp}",
           f"--out=udp:127.0.0.1:{port}"]
    cmd += [f"--master={m}" for m in masters]
    with open(tmp / "mavproxy.log", "ab") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=tmp,
                                start_new_session=True)
    return proc, f"udpin:127.0.0.1:{port}"


@dataclass
class RealLoop:
    """A field, a fleet of real instances and its emulator; :meth:`fly` runs the control
    center (again, for a restart) on the same output folder."""

    tmp: Path
    config: ScenarioConfig
    area: Any
    field: UserField
    clusters_m: np.ndarray
    fleet: RealFleet
    emulator: subprocess.Popen[bytes]
    connections: list[str]
    relays: list[LossyRelay]
    router: subprocess.Popen[bytes] | None = None
    signing_key: bytes | None = None

    @property
    def out(self) -> Path:
        return self.tmp / "out"

    def fly(self, *, time_limit_s: float | None = None) -> LoopRun:
        result = asyncio.run(fly(self.config, self.area, self.connections, self.out,
                                 users=self.field, speedup=self.fleet.speedup,
                                 connect_timeout_s=90.0, time_limit_s=time_limit_s,
                                 report=False, signing_key=self.signing_key))
        return self.run(result)

    def run(self, result: dict[str, Any]) -> LoopRun:
        return LoopRun(out=self.out, result=result, users=self.field,
                       clusters_m=self.clusters_m, area=self.area, config=self.config)

    def close(self) -> None:
        stop_emulator(self.emulator)
        if self.router is not None:
            stop_emulator(self.router)
        for relay in self.relays:
            relay.stop()


def start_loop(tmp: Path, real_fleet: Callable[..., RealFleet], autopilot: str, binary: Path,
               config: ScenarioConfig, *, speedup: float, seed: int = 1, loss: float = 0.0,
               params: Sequence[dict[str, float]] | None = None,
               shared_link: bool = False, signing_passphrase: str | None = None) -> RealLoop:
    """``signing_passphrase``: the control center keys the instances (booted without a key)
    with SETUP_SIGNING, and the emulator signs with the same key file."""
    area, field, clusters, users_csv, config_path = write_inputs(tmp, config, seed,
                                                                 make=generated_field)
    key_file = None
    if signing_passphrase is not None:
        key_file = tmp / "signing.key"
        key_file.write_text(signing_passphrase + "\n", encoding="utf-8")
    fleet = real_fleet(autopilot, binary, config.fleet.drones, speedup=speedup,
                       launch_deg=config.fleet.launch_deg, home_alt_m=0.0, params=params)
    emulator = start_emulator(tmp, config_path, users_csv,
                              [i.payload_connect for i in fleet.instances], key_file)
    relays = []
    connections = [i.gcs_connect for i in fleet.instances]
    if loss > 0:
        relays = [LossyRelay(c, loss=loss, seed=k).start() for k, c in enumerate(connections)]
        connections = [r.connect for r in relays]
    router = None
    if shared_link:
        router, shared = start_mavproxy(tmp, connections)
        connections = [shared]
    return RealLoop(tmp=tmp, config=config, area=area, field=field, clusters_m=clusters,
                    fleet=fleet, emulator=emulator, connections=connections, relays=relays,
                    router=router,
                    signing_key=None if key_file is None else load_signing_key(key_file))


def when(predicate: Callable[[], bool], action: Callable[[], None], *, poll_s: float = 0.5
         ) -> threading.Thread:
    """Run ``action`` once ``predicate`` holds (a fault injected mid-run), from a thread."""
    def watch() -> None:
        while not predicate():
            threading.Event().wait(poll_s)
        action()

    t = threading.Thread(target=watch, daemon=True)
    t.start()
    return t


def check_deployed(run: LoopRun, *, drones_deployed: int) -> None:
    """Deployed, every cluster once, 100 % coverage, >= 99 % of the best placement, every
    drone at its spot, and d_safe kept (issue 13's rule, :func:`closest_approach_m`); with
    ``fleet.return_after_s``, every spot reached and then every drone home, landed, disarmed."""
    r = run.result
    budget = time_budget(run)
    (run.out / "time_budget.json").write_text(json.dumps(budget, indent=1))
    print("time budget:", json.dumps(budget))  # shown with -rA / on failure
    returned = run.config.fleet.return_after_s is not None
    assert r["outcome"] == ("landed" if returned else "deployed"), (r["outcome"], r["failed"])
    assert clusters_found_once(run) == [1] * len(run.clusters_m), r["detected"]
    covered, miss = coverage_fraction(run)
    assert covered == 1.0, f"{len(miss)} grid points unswept, e.g. {miss[:3].tolist()}"
    best = best_served(run)
    assert r["served"] >= 0.99 * best, (r["served"], best)
    spots = np.column_stack(run.area.frame.to_local(
        *np.asarray(r["final_deployment"], dtype=float).T))
    tracks = local_tracks(run, min_alt_m=run.config.fleet.altitude_m / 2)
    if returned:  # each spot reached by a drone, then all home
        reached = sum(any(float(np.min(np.hypot(tr[:, 1] - x, tr[:, 2] - y)))
                          < HOVER_TOLERANCE_M for tr in tracks.values()) for x, y in spots)
        # The deployment may hold fewer spots than drones (a spot that would add no user is
        # not placed, mission.coverage.MIN_GAIN_USERS), never fewer than the clusters.
        assert len(run.clusters_m) <= len(spots) <= drones_deployed, r["final_deployment"]
        assert reached == len(spots), f"{reached} of {len(spots)} spots reached"
        check_landed_home(run)
    else:
        assert len(run.clusters_m) <= len(spots) <= drones_deployed, r["final_deployment"]
        held = sum(any(math.hypot(tr[-1, 1] - x, tr[-1, 2] - y) < HOVER_TOLERANCE_M
                       for tr in tracks.values()) for x, y in spots)
        assert held == len(spots), f"{held} of {len(spots)} spots held at the end"
    d_safe = run.config.avoidance.d_safe_m
    closest = closest_approach_m(run)
    print(f"closest two drones at the same altitude: {closest:.1f} m; the control center's "
          f"monitor: {json.dumps(r['separation'])}")
    assert closest >= d_safe, f"two drones {closest:.1f} m apart at the same altitude"


def check_all_signed(run: LoopRun) -> None:
    """Every frame in the tlog signed, none of the autopilots' refused: they were keyed."""
    from pymavlink import mavutil

    from gcs.signing import is_signed

    tlog = mavutil.mavlink_connection(str(run.out / "flight.tlog"))
    frames = []
    while (m := tlog.recv_msg()) is not None:
        frames.append(bytes(m.get_msgbuf()))
    assert len(frames) > 1000 and all(is_signed(f) for f in frames)
    rejected = run.result["rejected_frames"]
    assert rejected["bad_signature"] == rejected["replayed"] == 0, rejected


def check_landed_home(run: LoopRun) -> None:
    """Every drone's last position within two acceptance radii of where it took off, on the
    ground and disarmed (its last heartbeat), from the tlog."""
    positions, armed = tlog_positions(run)
    first = {k: tuple(tr[0, 1:3]) for k, tr in positions.items()}
    last = {k: tuple(tr[-1, 1:4]) for k, tr in positions.items()}
    print("landed:", {k: (round(math.dist(first[k], last[k][:2]), 1), round(last[k][2], 1),
                          armed.get(k)) for k in sorted(last)})
    for k in sorted(last):
        assert math.dist(first[k], last[k][:2]) <= 2 * run.config.fleet.acceptance_radius_m, k
        # on the ground: PX4 SIH's estimate has shown 1.1 m there
        assert last[k][2] < 2.0 and armed.get(k) is False, (k, last[k], armed.get(k))


def saved_state(out: Path) -> dict:
    try:
        return json.loads((out / "run_state.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return {}


def time_budget(run: LoopRun) -> dict[str, Any]:
    """Where a real run's time went, per drone, in vehicle seconds from the tlog: boot to
    armed, the climb, time off the mission (search arcs and holds: any mode but the
    mission's), and the sweep's end against the lower bound A / (n 2 R_d v)."""
    from gcs.autopilot import Autopilot, flavour_from_heartbeat

    m = mavutil.mavlink_connection(str(run.out / "flight.tlog"))
    alt = run.config.fleet.altitude_m or 100.0
    per: dict[int, dict[str, Any]] = {}
    while (msg := m.recv_match(type=["HEARTBEAT", "GLOBAL_POSITION_INT"])) is not None:
        sysid = msg.get_srcSystem()
        if msg.get_srcComponent() != 1:
            continue
        d = per.setdefault(sysid, {"boot_s": None, "armed_s": None, "climbed_s": None,
                                   "off_mission_s": 0.0, "_mode": None, "_since": None})
        if msg.get_type() == "GLOBAL_POSITION_INT":
            d["boot_s"] = msg.time_boot_ms / 1000.0
            if d["armed_s"] is not None and d["climbed_s"] is None and (
                    msg.relative_alt / 1000.0 > 0.95 * alt):
                d["climbed_s"] = d["boot_s"]
            continue
        if msg.type == 6 or d["boot_s"] is None:  # a GCS, or no clock yet
            continue
        mode = Autopilot(flavour_from_heartbeat(msg)).mode_name(msg.custom_mode)
        if msg.base_mode & 128 and d["armed_s"] is None:
            d["armed_s"] = d["boot_s"]
        if mode != d["_mode"]:
            if d["_mode"] not in (None, "AUTO") and d["climbed_s"] is not None:
                d["off_mission_s"] += d["boot_s"] - d["_since"]
            d["_mode"], d["_since"] = mode, d["boot_s"]
    area_m2 = run.area.polygon_m.area
    cfg = run.config
    bound = area_m2 / (cfg.fleet.drones * 2 * run.result["coverage_radius_m"]
                       * cfg.fleet.speed_m_s)
    drones = {k: {"armed_s": d["armed_s"], "climb_s": None if d["climbed_s"] is None
                  or d["armed_s"] is None else round(d["climbed_s"] - d["armed_s"], 1),
                  "off_mission_s": round(d["off_mission_s"], 1)} for k, d in per.items()}
    sweep = run.result["sweep_done_s"]
    return {"sweep_done_s": sweep, "lower_bound_s": round(bound, 1),
            "sweep_over_bound": None if sweep is None else round(sweep / bound, 2),
            "drones": drones}


def check_agrees_with_simulator(run: LoopRun) -> None:
    """The fast simulator on the same field, config and seed finds the same clusters and its
    deployment serves within 2 % of the real loop's."""
    from sitl_mock.simulator import simulate
    from tests.integration.loop_harness import detected_local

    sim = simulate(run.config, run.area, run.users, seed=run.config.seed,
                   time_limit_s=run.config.time_limit_s)
    radius = run.result["coverage_radius_m"]
    sim_spots = np.asarray([s.position_m for s in sim.spots]).reshape(-1, 2)

    def found(spots: np.ndarray) -> list[bool]:
        return [bool(len(spots)) and bool(np.any(np.hypot(spots[:, 0] - cx, spots[:, 1] - cy)
                                                 <= radius)) for cx, cy in run.clusters_m]

    assert found(detected_local(run)) == found(sim_spots)
    sim_served, loop_served = sim.timeline[-1].served, run.result["served"]
    assert abs(loop_served - sim_served) <= 0.02 * sim_served, (loop_served, sim_served)


def crash_and_restart(loop: RealLoop, *, detect_timeout_s: float
                      ) -> tuple[dict[str, Any], dict[str, Any]]:
    """``sweepsearch run`` on the loop, SIGKILLed once a cluster is detected and started again
    on the same ``--out``: the state saved at the crash and the final result.json."""
    tmp, config = loop.tmp, loop.config
    conf = tmp / "scenario.toml"
    conf.write_text(conf.read_text() + f"\n[mavlink]\nlink_lost_after_s = "
                    f"{config.mavlink.link_lost_after_s:g}\ncommand_timeout_s = "
                    f"{config.mavlink.command_timeout_s:g}\n", encoding="utf-8")
    args = ["run", *(a for c in loop.connections for a in ("--connect", c)),
            "--config", str(conf), "--users", str(tmp / "users.csv"),
            "--out", str(loop.out), "--speedup", f"{loop.fleet.speedup:g}",
            "--connect-timeout", "90", "--time-limit", f"{config.time_limit_s:g}",
            "--drones", str(config.fleet.drones), "--speed", f"{config.fleet.speed_m_s:g}"]
    with open(tmp / "run.log", "ab") as log:
        try:
            first = run_cli(args, log)
            wait_for(lambda: len(saved_state(loop.out).get("detected", [])) >= 1,
                     detect_timeout_s, "a detected cluster", poll_s=0.2)
            first.send_signal(signal.SIGKILL)
            first.wait()
            saved = saved_state(loop.out)
            rc = run_cli(args, log).wait(1200)
        finally:
            loop.close()
    assert rc == 0, (tmp / "run.log").read_text()[-3000:]
    return saved, json.loads((loop.out / "result.json").read_text())


def check_resumed(loop: RealLoop, saved: dict[str, Any], result: dict[str, Any], *,
                  failed: int) -> None:
    """After a restart: drone ``failed`` given up and taken over, deployed, 100 % coverage,
    every cluster once, nothing detected before the crash lost, no lane flown twice."""
    run = loop.run(result)
    assert result["restarts"] == 1
    assert [f["drone"] for f in result["failed"]] == [failed], result["failed"]
    assert [t["failed"] for t in result["takeovers"]] == [failed]
    assert result["outcome"] == "deployed"
    covered, miss = coverage_fraction(run)
    assert covered == 1.0, f"{len(miss)} grid points unswept, e.g. {miss[:3].tolist()}"
    assert clusters_found_once(run) == [1] * len(run.clusters_m), result["detected"]
    kept = {(round(s["lat_deg"], 6), round(s["lon_deg"], 6)) for s in saved["detected"]}
    final = {(round(s["lat"], 6), round(s["lon"], 6)) for s in result["detected"]}
    assert kept <= final
    assert mission_current_went_back(loop.out / "flight.tlog") == {}


def mission_current_went_back(tlog: Path) -> dict[int, list[tuple[int, int]]]:
    """Per sysid, each time MISSION_CURRENT went back to an earlier item while the mission
    stayed the same: a lane flown twice.

    A new mission (an upload to that vehicle) numbers its items afresh, and its start is the
    first MISSION_SET_CURRENT after it: ArduCopter in AUTO reports its old index until that
    set-current has taken effect."""
    m = mavutil.mavlink_connection(str(tlog))
    last: dict[int, int] = {}
    uploaded: set[int] = set()  # vehicles whose new mission has no start set yet
    starting: dict[int, int] = {}  # vehicle -> the start set, not yet reported
    back: dict[int, list[tuple[int, int]]] = {}
    kinds = ["MISSION_CURRENT", "MISSION_COUNT", "MISSION_SET_CURRENT"]
    while (msg := m.recv_match(type=kinds)) is not None:
        kind = msg.get_type()
        if kind == "MISSION_COUNT":
            last.pop(msg.target_system, None)
            uploaded.add(msg.target_system)
            continue
        if kind == "MISSION_SET_CURRENT":
            if msg.target_system in uploaded:
                uploaded.discard(msg.target_system)
                last.pop(msg.target_system, None)
                starting[msg.target_system] = msg.seq
            continue
        sysid = msg.get_srcSystem()
        if sysid in uploaded or starting.get(sysid, msg.seq) != msg.seq:
            continue  # the old index, until the start set after the upload is reported
        starting.pop(sysid, None)
        if sysid in last and msg.seq < last[sysid] and msg.seq > 0:
            back.setdefault(sysid, []).append((last[sysid], msg.seq))
        last[sysid] = msg.seq
    return back
