"""``sweepsearch agent``: one drone's onboard agent as its own process (a companion computer).

    sweepsearch agent --connect AUTOPILOT --gcs GCS_LINK --drone K [--config C] [--area A]
        [--sysid S] [--speedup X] [common flags]

Connects to drone K's autopilot (system id S, default K), waits until the control center
(``sweepsearch run --remote-agents LINK``) has uploaded the mission, taken off and put it in
AUTO, downloads that mission and rebuilds the sweep path in the area's local frame (the same
config and area give the same frame), then runs the same sweep-and-search strategy as an
in-process agent. It talks to the control center over GCS_LINK with the bus of
:mod:`gcs.remote_agent` (system id S, component 191). It ends once its drone is deployed (or
when the autopilot stops answering, or when the control center, having not heard from it
for the link-lost time, runs this drone's agent itself).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
from typing import Any

from gcs.config_io import (
    add_area_flag,
    add_common_flags,
    load_area,
    parse_speedup,
    scenario_from_args,
)
from gcs.signing import add_signing_flag, signing_key_from_args
from mission.errors import InvalidInput
from mission.mission_items import NAV_WAYPOINT

log = logging.getLogger(__name__)

LAUNCH_WAIT_S = 600.0
"""Wall seconds to wait for the control center to launch the drone."""
DEPLOYED_LINGER_S = 3.0
"""Wall seconds the agent keeps reporting once deployed (the control center sees it)."""


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser("agent", help="one drone's onboard agent as its own process "
                              "(companion computer)", description=__doc__.splitlines()[0])
    p.add_argument("--connect", required=True, metavar="AUTOPILOT",
                   help="connection string of the drone's autopilot")
    p.add_argument("--gcs", required=True, metavar="GCS_LINK",
                   help="connection string reaching the control center's --remote-agents link")
    p.add_argument("--drone", required=True, metavar="K", help="drone number, 1-based")
    p.add_argument("--sysid", metavar="S", help="the autopilot's system id (default K)")
    add_area_flag(p, default="the config's")
    p.add_argument("--convex-hull", dest="convex_hull", action="store_true",
                   help="sweep the convex hull of a non-convex area instead of the area "
                        "itself (holes and no-fly zones are still kept out of)")
    p.add_argument("--speedup", default="1", metavar="S",
                   help="the vehicle's clock runs S times real time (default 1)")
    add_signing_flag(p, keyed="both links, to the autopilot and to the control center")
    add_common_flags(p)
    p.set_defaults(run=run)


def _int(text: str, field: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise InvalidInput(field, f"{text!r} is not a whole number",
                           f"give {field} as 1, 2, ...") from None
    if value < 1:
        raise InvalidInput(field, f"{value} is below 1", f"give {field} as 1, 2, ...")
    return value


async def run_agent(args: argparse.Namespace) -> int:
    # The agent's stack (pymavlink, numpy, scipy) is imported here, not for --help.
    from gcs.agent import Agent, cancel_and_wait
    from gcs.commands.run import floor_timeouts
    from gcs.control_center import LAUNCH_ZONE_FACTOR
    from gcs.link import GCS_SYSTEM_ID, open_link, parse_connection
    from gcs.remote_agent import MAV_COMP_ID_ONBOARD_COMPUTER, RemoteBus
    from gcs.vehicle import connect_vehicle
    from mission.spot_refinement import spot_refinements
    from mission.strategies import SweepSearch
    from sitl_mock.simulator import fleet_plan

    config = scenario_from_args(args)
    area = load_area(args, config)
    plan = fleet_plan(config, area)
    k = _int(args.drone, "--drone") - 1
    if k >= len(plan.drones):
        raise InvalidInput("--drone", f"drone {k + 1} of a {len(plan.drones)}-drone plan",
                           f"give --drone 1..{len(plan.drones)}")
    sysid = _int(args.sysid, "--sysid") if args.sysid else k + 1
    speedup = parse_speedup(args.speedup)
    signing_key = signing_key_from_args(args)
    parse_connection(args.connect)
    parse_connection(args.gcs)
    frame = plan.area.frame
    loop = asyncio.get_running_loop()
    mav = floor_timeouts(config.mavlink, speedup)
    ap_link = await open_link(args.connect, source_system=GCS_SYSTEM_ID,
                              source_component=MAV_COMP_ID_ONBOARD_COMPUTER,
                              heartbeat_period_s=mav.heartbeat_period_s,
                              signing_key=signing_key,
                              # every agent speaks as 255/191 to its autopilot, which routes it
                              # on: a link id of its own keeps the signed streams apart
                              link_id=100 + k)
    gcs_link = await open_link(args.gcs, source_system=sysid,
                               source_component=MAV_COMP_ID_ONBOARD_COMPUTER,
                               heartbeat_period_s=mav.heartbeat_period_s,
                               signing_key=signing_key)
    for link in (ap_link, gcs_link):  # the control center keys the autopilot, not its agent
        link.stop_provisioning()
    bus = RemoteBus(gcs_link, drone=k, dedupe_m=plan.coverage_radius_m).start()
    try:
        v = await connect_vehicle(args.connect, config=mav, sysid=sysid, link=ap_link,
                                  timeout_s=60.0, clock_rate=speedup)
        with contextlib.suppress(Exception):
            await v.request_streams()
        log.info("drone %d: waiting for the control center to launch it", k + 1)
        await v.wait_until(lambda t: t.armed and t.mode == "AUTO" and t.position is not None
                           and t.position.alt_rel_m > 1.0,
                           timeout_s=LAUNCH_WAIT_S * max(speedup, 1.0), what="the launch")
        items = await v.download_mission()
        path_m = [tuple(map(float, frame.point_to_local(it.lat_deg, it.lon_deg)))
                  for it in items if it.command == NAV_WAYPOINT]
        s = config.search
        av = config.avoidance
        speed = config.fleet.speed_m_s
        strategy = SweepSearch(drone=k, path_m=path_m, coverage_radius_m=plan.coverage_radius_m,
                               threshold_users=s.threshold_users,
                               sample_period_s=s.sample_period_s, speed_m_s=speed,
                               avoidance=av, acceptance_m=config.fleet.acceptance_radius_m,
                               no_fly=plan.area.nofly, arc=s.arc,
                               outline_m=plan.area.outline_m)
        agent = Agent(drone=k, vehicle=v, strategy=strategy, frame=frame, items=items,
                      path_m=path_m, alt_m=plan.altitude_m, cruise_speed_m_s=speed,
                      sample_period_s=s.sample_period_s, bus=bus,
                      neighbour_range_m=av.d_safe_m + av.margin_m + 2.0 * speed * av.horizon_s,
                      launch_zone_m=LAUNCH_ZONE_FACTOR * (av.d_safe_m + av.margin_m),
                      vertical_separation_m=av.vertical_separation_m)
        launch = plan.drones[k].launch_m
        if launch is not None:
            agent.launch_m = (float(launch[0]), float(launch[1]))
        agent.on_step = lambda a, _d: bus.send_state(a)

        def deploy(target: tuple[float, float], alt: float | None,
                   spots: tuple[tuple[float, float] | None, ...] | None) -> None:
            # the same cell the control center would build for an in-process agent
            refinement = None if spots is None or k >= len(spots) or spots[k] is None else (
                spot_refinements(spots, plan.coverage_radius_m, plan.area)[k])
            agent.strategy.deploy(target, alt, refinement)

        bus.on_deploy = deploy
        bus.on_hold = lambda hold: (agent.strategy.release() if hold is None
                                    else agent.strategy.hold(*hold))
        task = asyncio.create_task(agent.run(), name=f"agent drone {k + 1}")
        log.info("drone %d: agent running on %d waypoints", k + 1, len(path_m))
        deployed_at: float | None = None
        try:
            while not task.done():
                await asyncio.sleep(0.1)
                if v.is_lost or ap_link.error is not None:
                    log.warning("drone %d: the autopilot stopped answering", k + 1)
                    break
                if bus.grounded:
                    log.warning("drone %d: stopping; the control center flies its agent",
                                k + 1)
                    break
                if agent.phase == "deployed":
                    deployed_at = deployed_at or loop.time()
                    if loop.time() - deployed_at > DEPLOYED_LINGER_S:
                        break
        finally:
            agent.stop()
            await cancel_and_wait([task])
        return 0 if agent.phase == "deployed" or bus.grounded else 1
    finally:
        await bus.close()
        await gcs_link.close()
        await ap_link.close()


def run(args: argparse.Namespace) -> int:
    return asyncio.run(run_agent(args))
