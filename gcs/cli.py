"""`sweepsearch` command line: one entry point, one module per subcommand.

Each module in :mod:`gcs.commands` exposes ``add_parser(subparsers)`` and ``run(args) -> int``.
Every :class:`SweepSearchError` becomes one line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from mission.errors import SweepSearchError

SUBCOMMANDS = ("plan", "simulate", "campaign", "sitl", "emulate", "run", "demo", "agent")
EXIT_BAD_INPUT = 2


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse's own errors already exit 2
        self.exit(EXIT_BAD_INPUT, f"sweepsearch: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="sweepsearch", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in SUBCOMMANDS:
        try:
            module = importlib.import_module(f"gcs.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"gcs.commands.{name}":
                raise
            continue  # not built yet
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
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
