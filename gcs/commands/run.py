"""``sweepsearch run``: the control center and onboard agents against MAVLink autopilots.

    sweepsearch run --connect A [--connect B ...] [--config C.toml] [--area AREA]
        [--users U.csv] --out DIR [common flags]

One ``--connect`` per drone in drone order (``udpin:0.0.0.0:14540``, ``tcp:127.0.0.1:5760``,
``/dev/ttyUSB0,57600``), or one shared link carrying every drone's system id (drones in
system-id order). ``--users`` only scores served users in ``result.json``; the drones never
see it. The output folder gets ``flight.tlog`` (every MAVLink message seen), ``result.json``,
``run_state.json`` and the report; run again on the same ``--out`` after a crash and the run
resumes where it was, with every cluster already detected.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from gcs.config_io import (
    add_area_flag,
    add_common_flags,
    load_area,
    parse_float,
    parse_speedup,
    scenario_from_args,
)
from gcs.output_dir import check_target
from gcs.signing import add_signing_flag, signing_key_from_args
from mission.config import MavlinkConfig, ScenarioConfig
from mission.errors import InvalidInput, LinkError, SweepSearchError

if TYPE_CHECKING:  # the control center, pymavlink, numpy: imported where used (a fast --help)
    from gcs.control_center import ControlCenter
    from gcs.link import MavLink
    from gcs.live_view import LiveView
    from gcs.tlog import TlogWriter
    from gcs.vehicle import Vehicle
    from mission.area import OperatingArea

log = logging.getLogger(__name__)

CONNECT_TIMEOUT_S = 10.0
TLOG_FILE = "flight.tlog"


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser("run", help="fly sweep-and-search over MAVLink: control center "
                              "and onboard agents", description=__doc__.splitlines()[0])
    p.add_argument("--connect", action="append", required=True, metavar="CONN",
                   help="pymavlink connection string; once per drone, or once for a shared "
                        "link carrying every system id")
    add_area_flag(p, default="the config's")
    p.add_argument("--convex-hull", dest="convex_hull", action="store_true",
                   help="sweep the convex hull of a non-convex area instead of the area "
                        "itself (holes and no-fly zones are still kept out of)")
    p.add_argument("--users", metavar="U.csv",
                   help="users CSV (lat,lon), only to score served users in result.json")
    p.add_argument("--out", metavar="DIR", required=True, help="output folder")
    p.add_argument("--time-limit", dest="time_limit", metavar="T",
                   help="mission seconds before the run stops (default: the config's)")
    p.add_argument("--connect-timeout", dest="connect_timeout", default=str(CONNECT_TIMEOUT_S),
                   metavar="S", help="seconds to wait for each vehicle's heartbeat (10)")
    p.add_argument("--speedup", default="1", metavar="S",
                   help="the vehicles' clock runs S times real time (a sped-up simulator); "
                        "protocol timeouts then run in vehicle seconds (default 1)")
    p.add_argument("--remote-agents", dest="remote_agents", metavar="LINK",
                   help="listen on LINK (e.g. udpin:0.0.0.0:14600) for agents running as their "
                        "own process (sweepsearch agent); those drones get no in-process agent")
    p.add_argument("--remote", metavar="K1,K2,..",
                   help="with --remote-agents: the drones (1-based) whose agent is remote "
                        "(default: every drone)")
    add_signing_flag(p)
    add_common_flags(p)
    p.set_defaults(run=run)


def parse_remote(text: str | None, drones: int) -> list[int]:
    """0-based drones of ``--remote`` (every drone when not given)."""
    if text is None:
        return list(range(drones))
    out = []
    for part in text.split(","):
        try:
            k = int(part)
        except ValueError:
            raise InvalidInput("--remote", f"{part!r} is not a drone number",
                               "give drone numbers like --remote 1,3") from None
        if not 1 <= k <= drones:
            raise InvalidInput("--remote", f"drone {k} of {drones}",
                               f"give numbers in 1..{drones}")
        out.append(k - 1)
    return out


async def connect_fleet(connections: Sequence[str], drones: int, *, config: ScenarioConfig,
                        tlog: TlogWriter | None, speedup: float = 1.0,
                        timeout_s: float = CONNECT_TIMEOUT_S, signing_key: bytes | None = None
                        ) -> tuple[list[Vehicle | None], list[str | None], list[MavLink]]:
    """One vehicle (or None and a message) per drone; links to close at the end.

    With ``signing_key``, a vehicle heard unsigned while connecting is sent the key
    (SETUP_SIGNING); once connected, no link sends it again."""
    links = await _connect_fleet(connections, drones, config=config, tlog=tlog,
                                 speedup=speedup, timeout_s=timeout_s, signing_key=signing_key)
    for link in links[2]:
        link.stop_provisioning()
    return links


async def _connect_fleet(connections: Sequence[str], drones: int, *, config: ScenarioConfig,
                         tlog: TlogWriter | None, speedup: float, timeout_s: float,
                         signing_key: bytes | None
                         ) -> tuple[list[Vehicle | None], list[str | None], list[MavLink]]:
    from gcs.link import open_link
    from gcs.vehicle import Vehicle, connect_vehicle

    loop = asyncio.get_running_loop()
    mav = floor_timeouts(config.mavlink, speedup)
    if len(connections) == drones:
        async def one(conn: str) -> Vehicle:
            return await connect_vehicle(conn, config=mav, tlog=tlog, timeout_s=timeout_s,
                                         clock_rate=speedup, signing_key=signing_key)

        got = await asyncio.gather(*(one(c) for c in connections), return_exceptions=True)
        vehicles: list[Vehicle | None] = []
        errors: list[str | None] = []
        for conn, g in zip(connections, got, strict=True):
            if isinstance(g, SweepSearchError):
                vehicles.append(None)
                errors.append(f"unreachable ({conn}: {g.problem}); the others go on")
            elif isinstance(g, BaseException):
                raise g
            else:
                vehicles.append(g)
                errors.append(None)
        return vehicles, errors, [v.link for v in vehicles if v is not None]
    if len(connections) == 1:
        link = await open_link(connections[0], tlog=tlog,
                               heartbeat_period_s=mav.heartbeat_period_s,
                               signing_key=signing_key)
        deadline = loop.time() + timeout_s
        while len(link.systems_seen) < drones and loop.time() < deadline:
            await asyncio.sleep(0.05)
        sysids = sorted(link.systems_seen)[:drones]
        vehicles = []
        errors = []
        for k in range(drones):
            if k < len(sysids):
                v = Vehicle(link, sysids[k], config=mav, clock_rate=speedup,
                            name=f"vehicle {sysids[k]} ({connections[0]})")
                v._on_message(link.systems_seen[sysids[k]])  # noqa: SLF001 - its first heartbeat
                vehicles.append(v)
                errors.append(None)
            else:
                vehicles.append(None)
                errors.append(f"no autopilot heard on {connections[0]} (heard "
                              f"{len(sysids)} of {drones}); the others go on")
        return vehicles, errors, [link]
    raise InvalidInput("--connect", f"{len(connections)} connections for {drones} drones",
                       f"give one --connect per drone ({drones}) or one shared link")


MIN_WALL_TIMEOUT_S = 0.15
"""Against a sped-up simulator, protocol timeouts run on its clock, but the round trip through
the sockets and this process takes wall time: no timeout is shorter than this in wall time."""
MIN_WALL_LINK_LOST_S = 3.0


def floor_timeouts(mav: MavlinkConfig, speedup: float) -> MavlinkConfig:
    """``mav`` with every timeout at least :data:`MIN_WALL_TIMEOUT_S` of wall time."""
    if speedup <= 1.0:
        return mav
    floor = MIN_WALL_TIMEOUT_S * speedup
    return replace(mav, mission_timeout_s=max(mav.mission_timeout_s, floor),
                   mission_item_timeout_s=max(mav.mission_item_timeout_s, floor),
                   command_timeout_s=max(mav.command_timeout_s, floor),
                   link_lost_after_s=max(mav.link_lost_after_s,
                                         MIN_WALL_LINK_LOST_S * speedup))


def _load_users(path: str | None, config: ScenarioConfig, area: OperatingArea) -> Any:
    if path is None:
        return None
    from gcs.commands.simulate import load_users

    return load_users(path, config, area, config.seed)


async def fly(config: ScenarioConfig, area: OperatingArea, connections: Sequence[str],
              out: Path, *, users: Any = None, speedup: float = 1.0,
              view: LiveView | None = None, time_limit_s: float | None = None,
              connect_timeout_s: float = CONNECT_TIMEOUT_S, report: bool = True,
              agents_connection: str | None = None, remote_agents: Sequence[int] | None = None,
              signing_key: bytes | None = None) -> dict[str, Any]:
    """Connect, fly the whole mission, write result.json, the tlog and the report."""
    from gcs.control_center import ControlCenter
    from gcs.link import open_link
    from gcs.run_outputs import RunOutputs
    from gcs.run_state import load_state
    from gcs.tlog import TlogWriter
    from sitl_mock.simulator import fleet_plan

    plan = fleet_plan(config, area)
    n = len(plan.drones)
    if len(connections) not in (1, n):
        raise InvalidInput("--connect", f"{len(connections)} connections for {n} drones",
                           f"give one --connect per drone ({n}) or one shared link")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # before take-off a folder that fails is refused, not flown with
        raise InvalidInput("--out", f"cannot create {out} ({exc.strerror})",
                           "give a folder you can write to") from exc
    state = load_state(out)
    notify = view.event if view is not None else (lambda text: log.info("%s", text))
    if state is not None and state.finished:
        notify(f"{out} holds a finished run; starting a new one (the tlog is appended)")
        state = None
    elif state is not None:
        if len(state.drones) != len(plan.drones):
            raise InvalidInput("--out", f"the saved run has {len(state.drones)} drones, this "
                               f"one {len(plan.drones)}", "give a fresh --out folder")
        notify(f"resuming the run saved in {out} ({len(state.detected)} cluster(s) detected)")
    tlog_path = out / TLOG_FILE
    if state is None and tlog_path.exists():  # a new run: keep the old log, start a new one
        k = 1
        while (out / f"flight-{k}.tlog").exists():
            k += 1
        try:
            tlog_path.rename(out / f"flight-{k}.tlog")
        except OSError as exc:
            raise InvalidInput("--out", f"cannot rename the previous run's {tlog_path} "
                               f"({exc.strerror})", "give a folder you can write to") from exc
        notify(f"the previous run's tlog is now flight-{k}.tlog")
    # From here on, a folder that fails (disk full, read-only) never stops the flight.
    outputs = RunOutputs(out)
    tlog = TlogWriter(tlog_path, outputs=outputs)  # appended to when resuming
    links: list[MavLink] = []
    center: ControlCenter | None = None
    try:
        vehicles, errors, links = await connect_fleet(
            connections, len(plan.drones), config=config, tlog=tlog, speedup=speedup,
            timeout_s=connect_timeout_s, signing_key=signing_key)
        agents_link = None
        if agents_connection is not None:  # agents on companion computers (gcs.remote_agent)
            agents_link = await open_link(agents_connection, tlog=tlog,
                                          signing_key=signing_key)
            agents_link.stop_provisioning()  # agents are keyed with --signing-key, never sent it
            links.append(agents_link)
        remote = (list(range(n)) if remote_agents is None else list(remote_agents)) \
            if agents_link is not None else []
        center = ControlCenter(config=config, plan=plan, vehicles=vehicles, out=out,
                               users=users, errors=errors, state=state, notify=notify,
                               time_limit_s=time_limit_s, remote_agents=remote,
                               agents_link=agents_link, outputs=outputs)
        if view is not None:
            view.start(center)
        result = await center.run()
    finally:
        if view is not None:
            await view.stop()
        for link in links:
            with contextlib.suppress(Exception):
                await link.close()
        tlog.close()
    assert center is not None
    if result["outputs"] != outputs.summary():  # the tlog's last records, and a last retry
        center.write_result()
        result = center.result_dict()
    if report:
        from gcs.report import write_report

        try:
            write_report(out, plan=plan, result=result, users=users)
        except OSError as exc:
            outputs.give_up("report", exc)
            result = {**result, "outputs": outputs.summary()}
    for line in outputs.end_lines():
        log.warning("%s", line)
    return result


def run(args: argparse.Namespace) -> int:
    out = check_target(Path(args.out))
    config = scenario_from_args(args)
    if args.time_limit is not None:
        config = replace(config, time_limit_s=parse_float(args.time_limit, "--time-limit",
                                                          unit="seconds"))
    area = load_area(args, config)
    users = _load_users(args.users, config, area)
    speedup = parse_speedup(args.speedup)
    from gcs.link import parse_connection
    from gcs.live_view import LiveView

    timeout = parse_float(args.connect_timeout, "--connect-timeout", unit="seconds")
    for conn in args.connect:  # a typo is bad input (exit 2), not an unreachable drone
        parse_connection(conn)
    remote = None
    if args.remote_agents is not None:
        parse_connection(args.remote_agents)
        remote = parse_remote(args.remote, config.fleet.drones)
    signing_key = signing_key_from_args(args)
    view = LiveView(title=f"sweepsearch run -> {out}")
    try:
        result = asyncio.run(fly(config, area, args.connect, out, users=users,
                                 speedup=speedup, view=view, connect_timeout_s=timeout,
                                 agents_connection=args.remote_agents,
                                 remote_agents=remote, signing_key=signing_key))
    except LinkError:
        raise
    view.console.print(summary_line(result, out))
    return exit_code(result)


EXIT_OUTPUTS_INCOMPLETE = 3
"""The flight ended as asked but some output could not be written (a full or read-only
folder): not 0, so a script does not take a gap in the tlog or a stale result.json for a
whole record; not 1, which says the flight itself failed."""


def exit_code(result: dict[str, Any]) -> int:
    """0: flown and recorded; 1: the flight did not end as asked (whatever its outputs);
    :data:`EXIT_OUTPUTS_INCOMPLETE`: flown, but the outputs are incomplete."""
    if not succeeded(result):
        return 1
    return 0 if result.get("outputs", {}).get("complete", True) else EXIT_OUTPUTS_INCOMPLETE


def succeeded(result: dict[str, Any]) -> bool:
    """The run ended as asked: the fleet deployed (or, with a return time, home and landed)."""
    return result.get("outcome") in ("deployed", "landed")


def summary_line(result: dict[str, Any], out: Path) -> str:
    failed = ", ".join(f"drone {f['drone']}: {f['error']}" for f in result.get("failed", []))
    text = (f"{result['outcome']}: {len(result['detected'])} cluster(s) found, "
            f"{result['served']} users served at t = {result['ended_s']:.0f} s; "
            f"outputs in {out}")
    if "full_knowledge_served" in result:
        text += f" (full-knowledge placement: {result['full_knowledge_served']})"
    if failed:
        text += f"\nfailed: {failed}"
    outputs = result.get("outputs", {})
    if not outputs.get("complete", True):
        lost = [*outputs.get("unwritten", []), *outputs.get("dropped_records", {}),
                *outputs.get("lost", {})]
        text += (f"\noutputs incomplete ({outputs.get('error')}): not written: "
                 f"{', '.join(sorted(set(lost))) or 'see the log'}")
    return text
