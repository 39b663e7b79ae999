"""`sweepsearch` command line: one entry point, one module per subcommand.

Each module in :mod:`gcs.commands` exposes ``add_parser(subparsers)`` and ``run(args) -> int``.
Every :class:`SweepSearchError` becomes one line on stderr and exit code 2, never a traceback.

Only the chosen subcommand's module is imported (the others appear in ``--help`` by their
one-line summary below), and the modules import numpy, shapely, matplotlib, scipy and the
MAVLink stacks where they are used, so ``--help`` and argument errors cost a Python start and
not the seconds those imports take.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Iterable, Sequence

from mission.errors import SweepSearchError

# name -> the summary ``sweepsearch --help`` shows; each module's add_parser gives the same one.
SUBCOMMANDS = {
    "plan": "split an area among drones and write QGC/WPL/KML/GeoJSON plans",
    "simulate": "run the fast simulator once: result.json, tracks.csv and report.html",
    "campaign": "many seeds x algorithms x scenarios: table and served-users-vs-time figure",
    "sitl": "run the mock autopilot fleet and user emulator",
    "emulate": "run the user-field emulator against autopilots",
    "run": "fly sweep-and-search over MAVLink: control center and onboard agents",
    "demo": "the full closed loop on the embedded scenario (mock fleet, emulator, control "
            "center, agents)",
    "agent": "one drone's onboard agent as its own process (companion computer)",
}
EXIT_BAD_INPUT = 2


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse's own errors already exit 2
        self.exit(EXIT_BAD_INPUT, f"sweepsearch: error: {message}\n")


def build_parser(commands: Iterable[str] = tuple(SUBCOMMANDS)) -> argparse.ArgumentParser:
    """The parser, with full sub-parsers for ``commands`` and summaries for the others."""
    parser = _Parser(prog="sweepsearch", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    wanted = set(commands)
    for name, summary in SUBCOMMANDS.items():
        if name not in wanted:
            sub.add_parser(name, help=summary)  # never parsed: main builds the chosen one
            continue
        importlib.import_module(f"gcs.commands.{name}").add_parser(sub)
    return parser


def _chosen(argv: Sequence[str]) -> list[str]:
    """The subcommand named in ``argv`` (its first positional argument), if any."""
    for arg in argv:
        if not arg.startswith("-"):
            return [arg] if arg in SUBCOMMANDS else []
    return []


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(_chosen(argv))
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args.run(args) or 0)
    except SweepSearchError as exc:
        sys.stderr.write(f"sweepsearch {args.command}: error: {exc}\n")
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        sys.stderr.write(f"sweepsearch {args.command}: interrupted\n")
        return 130


if __name__ == "__main__":
    sys.exit(main())
