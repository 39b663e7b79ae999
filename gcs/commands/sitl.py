"""``sweepsearch sitl``: the mock autopilot fleet and the user-field emulator in one process.

Drone i listens on its own ports and sends to 127.0.0.1:14540+i (API clients such as MAVSDK)
and 127.0.0.1:14550 (a ground station); it answers whoever talks to it. Stops cleanly on
Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal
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
from gcs.signing import add_signing_flag, signing_key_from_args
from mission.errors import InvalidInput, InvalidUsers
from sitl_mock.mock.flavours import FLAVOURS

if TYPE_CHECKING:  # the mock fleet pulls numpy and pyproj: imported in run (a fast --help)
    from sitl_mock.mock.fleet import FleetFaults, FleetPorts

log = logging.getLogger(__name__)


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser("sitl", help="run the mock autopilot fleet and user emulator",
                              description=__doc__)
    add_common_flags(p)
    p.add_argument("--autopilot", choices=sorted(FLAVOURS), default="px4",
                   help="which autopilot to imitate (default px4, strict spec)")
    p.add_argument("--users", metavar="U.csv",
                   help="users CSV (header lat,lon); without --area the area is the users' "
                        "extent")
    add_area_flag(p, default="the config's; without --users, users are drawn from the "
                          "config's generator")
    p.add_argument("--speedup", default="1", metavar="S", help="vehicle clock / wall clock")
    p.add_argument("--gcs-port", type=int, default=14550, help="ground-station port (14550)")
    p.add_argument("--api-port-base", type=int, default=14540,
                   help="drone i sends to this port + i (14540)")
    p.add_argument("--payload-port-base", type=int, default=None,
                   help="drone i's payload (emulator) link listens on this port + i "
                        "(default: ephemeral)")
    p.add_argument("--bind-port-base", type=int, default=None,
                   help="drone i binds its API/GCS sockets on this port + 2i, +2i+1 "
                        "(default: ephemeral)")
    p.add_argument("--no-emulator", action="store_true", help="do not run the user emulator")
    faults = p.add_argument_group("faults (API and GCS links, each direction)")
    faults.add_argument("--loss", default="0", metavar="P", help="packet loss probability")
    faults.add_argument("--duplicate", nargs="?", const="0.1", default="0", metavar="P",
                        help="duplication probability (0.1 when given without a value)")
    faults.add_argument("--reorder", nargs="?", const="0.1", default="0", metavar="P",
                        help="reordering probability (0.1 when given without a value)")
    faults.add_argument("--latency-ms", default="0", metavar="MS", help="one-way delay")
    faults.add_argument("--outage", metavar="START,END", help="no traffic in this window (s)")
    faults.add_argument("--kill", action="append", default=[], metavar="DRONE@T",
                        help="drone number DRONE (1-based) dies at T s of vehicle time")
    faults.add_argument("--disarm", action="append", default=[], metavar="DRONE@T",
                        help="drone DRONE's autopilot disarms it at T s of vehicle time (its "
                             "failsafe: it falls, its heartbeats go on)")
    faults.add_argument("--stall", action="append", default=[], metavar="DRONE@START,END",
                        help="drone DRONE sends and hears nothing from START to END s of "
                             "vehicle time, flying its mission on; then it answers again")
    faults.add_argument("--gps-noise-m", default="0", metavar="M", help="GPS noise, 1 sigma")
    p.add_argument("--seed", type=int, default=None, help="fault and user-field seed")
    add_signing_flag(p, keyed="the vehicles are keyed with it at boot and the emulator signs")
    p.set_defaults(run=run)


def _probability(text: str, flag: str) -> float:
    v = parse_float(text, flag, unit="a probability", positive=False)
    if v > 1:
        raise InvalidInput(flag, f"must be at most 1, got {text}", "give a value in [0, 1]")
    return v


def parse_outage(text: str) -> tuple[float, float]:
    parts = text.split(",")
    if len(parts) != 2:
        raise InvalidInput("--outage", f"{text!r} is not START,END", "write --outage 30,45")
    a = parse_float(parts[0], "--outage", unit="seconds", positive=False)
    b = parse_float(parts[1], "--outage", unit="seconds", positive=False)
    if b < a:
        raise InvalidInput("--outage", f"end {b:g} is before start {a:g}", "write START,END")
    return (a, b)


def parse_kill(text: str, drones: int, flag: str = "--kill") -> tuple[int, float]:
    drone, sep, t = text.partition("@")
    if not sep:
        raise InvalidInput(flag, f"{text!r} is not DRONE@T", f"write e.g. {flag} 2@120")
    try:
        n = int(drone)
    except ValueError:
        raise InvalidInput(flag, f"{drone!r} is not a drone number",
                           f"write e.g. {flag} 2@120") from None
    if not 1 <= n <= drones:
        raise InvalidInput(flag, f"drone {n} does not exist", f"give 1..{drones}")
    return n, parse_float(t, flag, unit="seconds", positive=False)


def parse_stall(text: str, drones: int) -> tuple[int, tuple[float, float]]:
    drone, sep, window = text.partition("@")
    if not sep:
        raise InvalidInput("--stall", f"{text!r} is not DRONE@START,END",
                           "write e.g. --stall 2@150,250")
    n, _ = parse_kill(f"{drone}@0", drones, "--stall")
    parts = window.split(",")
    if len(parts) != 2:
        raise InvalidInput("--stall", f"{window!r} is not START,END",
                           "write e.g. --stall 2@150,250")
    start, end = (parse_float(x, "--stall", unit="seconds", positive=False) for x in parts)
    if end < start:
        raise InvalidInput("--stall", f"end {end:g} is before start {start:g}",
                           "write DRONE@START,END")
    return n, (start, end)


MAX_PORT = 65535


def check_port(value: int | None, flag: str, *, span: int = 1) -> None:
    """A UDP port (or the first of ``span`` consecutive ones) that exists."""
    if value is None:
        return
    top = MAX_PORT - span + 1
    if not 1 <= value <= top:
        what = "port" if span == 1 else f"first of {span} ports"
        raise InvalidInput(flag, f"{value} is not a usable {what}", f"give a port in 1..{top}")


def faults_from_args(args: argparse.Namespace, drones: int) -> FleetFaults:
    from sitl_mock.mock.faults import LinkFaults
    from sitl_mock.mock.fleet import FleetFaults

    link = LinkFaults(loss=_probability(args.loss, "--loss"),
                      duplicate=_probability(args.duplicate, "--duplicate"),
                      reorder=_probability(args.reorder, "--reorder"),
                      latency_s=parse_float(args.latency_ms, "--latency-ms", unit="ms",
                                            positive=False) / 1e3,
                      outage_s=parse_outage(args.outage) if args.outage else None)
    kills = dict(parse_kill(k, drones) for k in args.kill)
    disarms = dict(parse_kill(k, drones, "--disarm") for k in args.disarm)
    stalls = dict(parse_stall(k, drones) for k in args.stall)
    return FleetFaults(link=link, kill_s=kills, disarm_s=disarms, stall_s=stalls,
                       gps_noise_m=parse_float(args.gps_noise_m, "--gps-noise-m", unit="metres",
                                               positive=False))


def _launch(config: Any, area: Any) -> tuple[float, float]:
    if config.fleet.launch_deg is not None:
        return config.fleet.launch_deg
    lats = [v[0] for v in area.vertices_deg]
    lons = [v[1] for v in area.vertices_deg]
    return (min(lats), min(lons))  # the area's south-west corner, as the config says


def load_field(users_text: str | None, config: Any, area: Any, seed: int, *,
               source: str | None = None) -> Any:
    """The user field: the CSV's users, or drawn from the config's generator with ``seed``."""
    from sitl_mock.user_field import generate_user_field, load_users_csv

    if users_text is not None:
        return load_users_csv(users_text, area.frame, area,
                              cluster_radius_m=config.users.cluster_radius_m,
                              source=source or "--users")
    return generate_user_field(area, config.users, seed)


def _read_users(args: argparse.Namespace) -> str | None:
    if not getattr(args, "users", None):
        return None
    path = Path(args.users).expanduser()
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InvalidUsers("--users", f"cannot read {path} ({exc.strerror})",
                           "give the path of a lat,lon CSV") from exc


def area_for(args: argparse.Namespace, config: Any, users_text: str | None) -> Any:
    """--area, else the users' extent (with --users), else the config's area."""
    if users_text is not None and not getattr(args, "area", None) and config.area.file is None \
            and config.area.vertices_deg is None and config.area.centre_deg is None:
        from sitl_mock.emulator import radius_of, users_extent_area

        return users_extent_area(users_text, margin_m=radius_of(config), source="--users")
    return load_area(args, config)


def run(args: argparse.Namespace) -> int:
    from sitl_mock.mock.fleet import FleetPorts, fleet_configs
    from sitl_mock.mock.mission_server import MissionTiming

    config = scenario_from_args(args)
    users_text = _read_users(args)
    area = area_for(args, config, users_text)
    seed = config.seed if args.seed is None else args.seed
    speedup = parse_speedup(args.speedup)
    drones = config.fleet.drones
    flavour = FLAVOURS[args.autopilot]
    faults = faults_from_args(args, drones)
    signing_key = signing_key_from_args(args)
    m = config.mavlink
    timing = MissionTiming(timeout_s=m.mission_timeout_s, item_timeout_s=m.mission_item_timeout_s,
                           retries=m.mission_retries)
    launch = _launch(config, area)
    configs = fleet_configs(drones=drones, flavour=flavour, launch_deg=launch, seed=seed,
                            cruise_speed_m_s=config.fleet.speed_m_s,
                            max_speed_m_s=max(15.0, 1.5 * config.fleet.speed_m_s),
                            accel_m_s2=config.fleet.max_accel_m_s2,
                            acceptance_radius_m=config.fleet.acceptance_radius_m,
                            battery_capacity_s=config.fleet.battery_capacity_s, timing=timing,
                            signing_key=signing_key)
    check_port(args.gcs_port, "--gcs-port")
    check_port(args.api_port_base, "--api-port-base", span=drones)  # drone i: base + i
    check_port(args.payload_port_base, "--payload-port-base", span=drones)
    check_port(args.bind_port_base, "--bind-port-base", span=2 * drones)  # two per drone
    ports = FleetPorts(api_port_base=args.api_port_base, gcs_port=args.gcs_port,
                       payload_port_base=args.payload_port_base,
                       bind_port_base=args.bind_port_base)
    field = None if args.no_emulator else load_field(users_text, config, area, seed,
                                                     source=args.users)
    return asyncio.run(_serve(configs, ports, faults, speedup, field, config, signing_key))


async def _serve(configs: Any, ports: FleetPorts, faults: FleetFaults, speedup: float,
                 field: Any, config: Any, signing_key: bytes | None) -> int:
    from sitl_mock.mock.clock import ScaledClock
    from sitl_mock.mock.fleet import MockFleet

    fleet = MockFleet(configs, ports=ports, faults=faults, clock=ScaledClock(speedup))
    await fleet.start()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, fleet.stop)
    emulator = None
    if field is not None:
        from sitl_mock.emulator import UserEmulator, radius_of

        emulator = UserEmulator(field, radius_m=radius_of(config),
                                period_s=config.search.sample_period_s,
                                signing_key=signing_key)
        for ep in fleet.endpoints:
            host, port = ep["payload_local"]
            await emulator.add_udp_link(host, port)
    print(f"sweepsearch sitl: {len(configs)} x {configs[0].flavour.name} at speedup "
          f"{speedup:g}, Ctrl-C to stop", flush=True)
    for v, ep in zip(fleet.vehicles, fleet.endpoints, strict=True):
        lat, lon = v.home_deg
        print(f"  drone {v.sysid}: sysid {v.sysid}, home {lat:.7f},{lon:.7f}; sends to "
              f"udp {ep['api_send_to'][0]}:{ep['api_send_to'][1]} (API) and "
              f"{ep['gcs_send_to'][0]}:{ep['gcs_send_to'][1]} (GCS); listens on "
              f"{ep['api_local'][1]} (API), {ep['gcs_local'][1]} (GCS), "
              f"{ep['payload_local'][1]} (payload)", flush=True)
    if emulator is not None:
        print(f"  user emulator: {emulator.field.size} users, R_d {emulator.radius_m:g} m, "
              f"USERS every {emulator.period_s:g} s of vehicle time", flush=True)
    try:
        runs = [fleet.run()]
        if emulator is not None:
            runs.append(emulator.run(fleet.stop_event))
        await asyncio.gather(*runs)
    finally:
        if emulator is not None:
            emulator.close()
        fleet.close()
    print("sweepsearch sitl: stopped", flush=True)
    return 0
