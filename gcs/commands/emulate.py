"""``sweepsearch emulate``: the user-field emulator alone, against autopilots already running.

One ``--connect`` per drone, in drone order, as pymavlink writes them (``udpout:127.0.0.1:14560``,
``udpin:0.0.0.0:14551``, ``tcp:127.0.0.1:5762``, ``/dev/ttyUSB0,57600``). Each drone gets
NAMED_VALUE_INT ``USERS`` (its own sysid, component 25) every T_s of its own clock, counted
within R_d of its GLOBAL_POSITION_INT. Stops on Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import argparse
import signal
import threading
from typing import Any

from gcs.config_io import add_area_flag, add_common_flags, scenario_from_args
from gcs.signing import add_signing_flag, signing_key_from_args
from mission.errors import InvalidInput


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser("emulate", help="run the user-field emulator against autopilots",
                              description=__doc__)
    add_common_flags(p, fleet=False)
    p.add_argument("--users", metavar="U.csv", help="users CSV (header lat,lon)")
    add_area_flag(p, default="the users' extent; without --users, users are drawn from "
                          "the config's generator in this area")
    p.add_argument("--connect", action="append", default=[], metavar="CONN",
                   help="pymavlink connection string of one drone; repeat in drone order")
    p.add_argument("--seed", type=int, default=None, help="user-field seed")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S wall seconds (default: run until Ctrl-C)")
    add_signing_flag(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from gcs.commands.sitl import _read_users, area_for, load_field
    from sitl_mock.emulator import radius_of, run_mavutil

    if not args.connect:
        raise InvalidInput("--connect", "no autopilot given",
                           "give one --connect per drone, e.g. --connect udpout:127.0.0.1:14560")
    config = scenario_from_args(args)
    signing_key = signing_key_from_args(args)
    users_text = _read_users(args)
    area = area_for(args, config, users_text)
    seed = config.seed if args.seed is None else args.seed
    field = load_field(users_text, config, area, seed, source=args.users)
    radius = radius_of(config)
    period = config.search.sample_period_s
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    print(f"sweepsearch emulate: {field.size} users, R_d {radius:g} m, USERS every {period:g} s "
          f"of vehicle time, {len(args.connect)} link(s); Ctrl-C to stop", flush=True)
    counters = run_mavutil(field, args.connect, radius_m=radius, period_s=period,
                           duration_s=args.duration, stop=stop, signing_key=signing_key)
    for conn, c in zip(args.connect, counters, strict=True):
        print(f"  {conn}: drone sysid {c.sysid}, {c.positions} positions heard, {c.sent} USERS "
              f"sent, last count {c.last_count}", flush=True)
    return 0
