"""``sdins``: one command line, one module per subcommand (each has ``add_subparser``)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import can

from sdins.emulator import emulate
from sdins.filter_service import cli as filter_cli
from sdins.protocol import control, record
from sdins.protocol.cliutil import OneLineArgumentParser

from . import bench, demo, reproduce


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineArgumentParser(
        prog="sdins",
        description="SDINS initial axes erection: CAN emulator, erection Kalman filter, and tools.",
    )
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in (demo, emulate, filter_cli, record, control, reproduce, bench):
        module.add_subparser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; exit status 0 on success, 2 on bad input, 3 on a lost link (filter), 130 on Ctrl-C."""
    _quiet_driver_logs()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print(f"sdins {args.command}: interrupted", file=sys.stderr)
        return 130
    except (ValueError, OSError, can.CanError) as exc:  # bad input, a missing file, a bus that won't open
        print(f"sdins {args.command}: error: {exc}", file=sys.stderr)
        return 2


def _quiet_driver_logs() -> None:
    """python-can's drivers log at import ("Kvaser canlib is unavailable."): with no handler Python
    prints them bare, beside our one-line error. They go to stderr prefixed, from ERROR up;
    ``SDINS_LOG=warning`` (or info, debug) shows more."""
    import logging
    import os

    log = logging.getLogger("can")
    if log.handlers:
        return
    handler = logging.StreamHandler()
    handler.setFormatter(logging.Formatter("[python-can %(name)s] %(levelname)s: %(message)s"))
    log.addHandler(handler)
    level = os.environ.get("SDINS_LOG", "").upper()
    log.setLevel(getattr(logging, level, logging.ERROR) if level else logging.ERROR)
    log.propagate = False


if __name__ == "__main__":
    sys.exit(main())
