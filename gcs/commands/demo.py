"""``sweepsearch demo``: the whole closed loop on one machine, on the embedded default scenario.

    sweepsearch demo [--out DIR] [--autopilot px4|ardupilot|ardupilot-sitl|px4-sitl]
                     [--sitl PATH] [--speedup S]

Draws the scenario's user field (written to ``DIR/users.csv``), starts the mock autopilot
fleet and the user-field emulator as a ``sweepsearch sitl`` subprocess on free ports, then
the control center and the onboard agents (``sweepsearch run``'s machinery) with live progress
in the terminal. With ``ardupilot-sitl`` or ``px4-sitl`` the fleet is real SITL autopilots
(:class:`sitl_mock.real_sitl.RealFleet`: the binary from ``--sitl``, else ``ARDUPILOT_SITL`` /
``PX4_SITL``) and the emulator runs in threads on each instance's payload link. It ends when
the drones hover over the best spots found, and writes
``result.json``, ``flight.tlog``, ``run_state.json`` and the report (``report.md``,
``report.html``, the map and the served-users plot) into ``DIR``.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gcs.config_io import default_config_text, default_scenario, parse_speedup
from gcs.output_dir import check_target
from gcs.signing import add_signing_flag, signing_key_from_args
from mission.config import ScenarioConfig
from mission.errors import InvalidInput

log = logging.getLogger(__name__)

DEFAULT_SPEEDUP = 5.0
SITL_READY_TIMEOUT_S = 30.0
PAYLOAD_WAIT_S = 600.0  # wall seconds an emulator thread waits for ArduPilot's SERIAL1


@dataclass(frozen=True)
class RealAutopilot:
    fleet: str  # RealFleet's autopilot name
    env: str  # the variable naming the binary
    what: str


REAL_AUTOPILOTS = {
    "ardupilot-sitl": RealAutopilot("ardupilot", "ARDUPILOT_SITL", "ArduCopter SITL binary"),
    "px4-sitl": RealAutopilot("px4", "PX4_SITL", "px4-sitl launcher"),
}


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser("demo", help="the full closed loop on the embedded scenario "
                              "(mock fleet, emulator, control center, agents)",
                              description=__doc__.splitlines()[0])
    p.add_argument("--out", default="runs/demo", metavar="DIR",
                   help="output folder (default runs/demo)")
    p.add_argument("--autopilot", choices=("px4", "ardupilot") + tuple(REAL_AUTOPILOTS),
                   default="px4",
                   help="px4 / ardupilot: the mock fleet imitating that autopilot (default "
                        "px4); ardupilot-sitl / px4-sitl: real SITL autopilots")
    p.add_argument("--sitl", metavar="PATH",
                   help="the ArduCopter SITL binary or the px4-sitl launcher (default: "
                        "$ARDUPILOT_SITL / $PX4_SITL)")
    p.add_argument("--speedup", default=str(DEFAULT_SPEEDUP), metavar="S",
                   help=f"vehicle clock / wall clock (default {DEFAULT_SPEEDUP:g})")
    p.add_argument("--return-after", metavar="S", dest="return_after",
                   help="stay deployed S seconds, then fly home in altitude layers and land "
                        "one drone at a time (default: stay deployed)")
    p.add_argument("--no-fly", metavar="FILE", dest="no_fly", action="append",
                   help="no-fly zones in the embedded area: GeoJSON polygons (a Feature's "
                        "buffer_m grows its zone) or a .plan's exclusion fences")
    add_signing_flag(p, keyed="the mock vehicles are keyed with it at boot, real SITL ones "
                     "with SETUP_SIGNING")
    p.set_defaults(run=run)


def demo_scenario(args: argparse.Namespace) -> ScenarioConfig:
    """The embedded scenario, with ``--return-after`` applied."""
    from dataclasses import replace

    from gcs.config_io import parse_float

    config = default_scenario()
    if getattr(args, "return_after", None) is None:
        return config
    after = parse_float(args.return_after, "--return-after", unit="seconds", positive=False)
    return replace(config, fleet=replace(config.fleet, return_after_s=after))


@dataclass
class MockFleetProcess:
    """A ``sweepsearch sitl`` subprocess; drone i (0-based) on ``udpin:127.0.0.1:api_base+i``."""

    proc: subprocess.Popen[bytes]
    api_port_base: int
    gcs_port: int
    drones: int

    @property
    def connections(self) -> list[str]:
        return [f"udpin:127.0.0.1:{self.api_port_base + i}" for i in range(self.drones)]

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def start_mock_fleet(*, config_path: Path, users_csv: Path | None, drones: int,
                     autopilot: str, speedup: float, extra: list[str] | None = None,
                     log_path: Path | None = None) -> MockFleetProcess:
    """Start ``sweepsearch sitl`` for ``drones`` drones on free ports (not waiting for it)."""
    from sitl_mock.mock.fleet import free_udp_ports  # numpy, pyproj: not for --help

    try:
        base = free_udp_ports(drones + 1)
    except OSError as exc:
        raise InvalidInput("ports", "no block of free UDP ports on 127.0.0.1",
                           "close other simulators and try again") from exc
    cmd = [sys.executable, "-m", "gcs.cli", "sitl", "--config", str(config_path),
           "--drones", str(drones), "--autopilot", autopilot, "--speedup", f"{speedup:g}",
           "--api-port-base", str(base), "--gcs-port", str(base + drones)]
    if users_csv is not None:
        cmd += ["--users", str(users_csv)]
    cmd += extra or []
    out = open(log_path, "ab") if log_path is not None else subprocess.DEVNULL  # noqa: SIM115
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=env)
    return MockFleetProcess(proc=proc, api_port_base=base, gcs_port=base + drones,
                            drones=drones)


def demo_inputs(out: Path, config: ScenarioConfig, no_fly: Sequence[str] = ()
                ) -> tuple[Any, Any, Path, Path]:
    """The area (with the ``--no-fly`` files' zones), the user field, and the config and users
    files the mock fleet reads."""
    from gcs.config_io import with_no_fly_files
    from gcs.result_io import write_users_csv
    from mission.area import area_from_config
    from sitl_mock.user_field import generate_user_field

    area = with_no_fly_files(area_from_config(config.area), no_fly)
    users = generate_user_field(area, config.users, config.seed)
    out.mkdir(parents=True, exist_ok=True)
    users_csv = out / "users.csv"
    write_users_csv(users_csv, users)
    config_path = out / "scenario.toml"
    config_path.write_text(default_config_text(), encoding="utf-8")
    return area, users, config_path, users_csv


def set_aside_old_state(out: Path) -> None:
    """The demo starts a new mock fleet, so it never resumes: an old state is kept aside."""
    from gcs.run_state import STATE_FILE

    old = out / STATE_FILE
    if old.exists():
        k = 1
        while (out / f"run_state-{k}.json").exists():
            k += 1
        old.rename(out / f"run_state-{k}.json")


def sitl_binary(autopilot: str, flag: str | None) -> Path:
    """The real autopilot's binary: ``--sitl``, else its environment variable."""
    real = REAL_AUTOPILOTS[autopilot]
    value = flag or os.environ.get(real.env)
    if not value:
        raise InvalidInput("--sitl", f"no {real.what} given for --autopilot {autopilot}",
                           f"pass --sitl PATH or set {real.env} to the {real.what}")
    return Path(value)


class PayloadEmulators:
    """The user-field emulator on each real instance's payload link, one thread per drone
    (ArduPilot's SERIAL1 listens only once the control center is on SERIAL0)."""

    def __init__(self, field: Any, connections: list[str], *, radius_m: float,
                 period_s: float, signing_key: bytes | None = None) -> None:
        self.field = field
        self.radius_m = radius_m
        self.period_s = period_s
        self.signing_key = signing_key
        self.stop_event = threading.Event()
        self.threads = [threading.Thread(target=self._run, args=(conn,), daemon=True,
                                         name=f"emulator-{k + 1}")
                        for k, conn in enumerate(connections)]

    def start(self) -> None:
        for t in self.threads:
            t.start()

    def _run(self, conn: str) -> None:
        from sitl_mock.emulator import run_mavutil
        from sitl_mock.real_sitl import wait_listening

        if not wait_listening(conn, PAYLOAD_WAIT_S, stop=self.stop_event):
            return
        try:
            run_mavutil(self.field, [conn], radius_m=self.radius_m, period_s=self.period_s,
                        stop=self.stop_event, signing_key=self.signing_key)
        except Exception as exc:  # noqa: BLE001 - one drone's payload gone, the run goes on
            log.warning("emulator on %s stopped: %s", conn, exc)

    def stop(self) -> None:
        self.stop_event.set()
        for t in self.threads:
            t.join(5.0)


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def run_real(args: argparse.Namespace, out: Path, speedup: float,
             signing_key: bytes | None = None) -> int:
    """The demo on real SITL autopilots (``--autopilot ardupilot-sitl|px4-sitl``)."""
    from gcs.commands.run import exit_code, fly, summary_line
    from gcs.commands.sitl import _launch
    from sitl_mock.emulator import radius_of
    from sitl_mock.real_sitl import RealFleet

    real = REAL_AUTOPILOTS[args.autopilot]
    binary = sitl_binary(args.autopilot, args.sitl)
    config = demo_scenario(args)
    set_aside_old_state(out)
    area, users, _, _ = demo_inputs(out, config, getattr(args, "no_fly", None) or ())
    fleet = RealFleet(real.fleet, binary, config.fleet.drones, speedup=speedup,
                      launch_deg=_launch(config, area), log_dir=out / "sitl")
    from gcs.live_view import LiveView

    view = LiveView(title=f"sweepsearch demo ({args.autopilot}, x{speedup:g}) -> {out}")
    emulators = None
    old_sigterm = signal.signal(signal.SIGTERM, _interrupt)  # SIGTERM stops the fleet too
    try:
        instances = fleet.start()
        view.event(f"{args.autopilot}: {len(instances)} instances up ("
                   + ", ".join(i.gcs_connect for i in instances) + f"); logs in {out / 'sitl'}; "
                   f"{users.size} users in {len(users.clusters_m)} clusters")
        emulators = PayloadEmulators(users, [i.payload_connect for i in instances],
                                     radius_m=radius_of(config),
                                     period_s=config.search.sample_period_s,
                                     signing_key=signing_key)
        emulators.start()
        result = asyncio.run(fly(config, area, [i.gcs_connect for i in instances], out,
                                 users=users, speedup=speedup, view=view,
                                 connect_timeout_s=SITL_READY_TIMEOUT_S,
                                 signing_key=signing_key))
    finally:
        if emulators is not None:
            emulators.stop()
        fleet.stop()
        signal.signal(signal.SIGTERM, old_sigterm)
    view.console.print(summary_line(result, out))
    view.console.print(f"report: {out / 'report.md'}")
    return exit_code(result)


def run(args: argparse.Namespace) -> int:
    from gcs.commands.run import exit_code, fly, summary_line

    out = check_target(Path(args.out))
    speedup = parse_speedup(args.speedup)
    signing_key = signing_key_from_args(args)
    if args.autopilot in REAL_AUTOPILOTS:
        return run_real(args, out, speedup, signing_key)
    if args.sitl:
        raise InvalidInput("--sitl", f"a binary for the mock fleet ({args.autopilot})",
                           "use --autopilot ardupilot-sitl or px4-sitl with --sitl")
    config = demo_scenario(args)
    set_aside_old_state(out)
    area, users, config_path, users_csv = demo_inputs(out, config,
                                                      getattr(args, "no_fly", None) or ())
    # A field loaded back from the CSV (as the emulator sees it), with the drawn clusters.
    fleet = start_mock_fleet(config_path=config_path, users_csv=users_csv,
                             drones=config.fleet.drones, autopilot=args.autopilot,
                             speedup=speedup, log_path=out / "sitl.log",
                             extra=None if signing_key is None
                             else ["--signing-key", str(Path(args.signing_key).resolve())])
    from gcs.live_view import LiveView

    view = LiveView(title=f"sweepsearch demo ({args.autopilot}, x{speedup:g}) -> {out}")
    view.event(f"mock fleet: {config.fleet.drones} x {args.autopilot} on udp "
               f"{fleet.api_port_base}..{fleet.api_port_base + config.fleet.drones - 1}; "
               f"{users.size} users in {len(users.clusters_m)} clusters")
    try:
        result = asyncio.run(fly(config, area, fleet.connections, out, users=users,
                                 speedup=speedup, view=view,
                                 connect_timeout_s=SITL_READY_TIMEOUT_S,
                                 signing_key=signing_key))
    finally:
        with contextlib.suppress(Exception):
            fleet.stop()
    view.console.print(summary_line(result, out))
    view.console.print(f"report: {out / 'report.md'}")
    return exit_code(result)
