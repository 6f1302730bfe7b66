"""``sdins``: one command line, one module per subcommand (each has ``add_subparser``)."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from typing import Any

from .cliutil import OneLineArgumentParser
from .commands import COMMANDS


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineArgumentParser(
        prog="sdins",
        description="SDINS initial axes erection: CAN emulator, erection Kalman filter, and tools.",
    )
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f".commands.{name}", __package__).add_subparser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; exit status 0 on success, 2 on bad input (refused before the run starts), 3 on a
    lost link (filter), 4 on a run without a level, 5 when the filter failed during the run, 70 on an
    internal error (:mod:`sdins.protocol.errors`), 130 on Ctrl-C or SIGTERM."""
    _quiet_driver_logs()
    _show_library_logs()
    _interruptible()
    parser = build_parser()
    args = parser.parse_args(argv)
    import can  # (after parsing: --help needs no python-can)

    from sdins.protocol.errors import FilterError, SdinsError

    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print(f"sdins {args.command}: interrupted", file=sys.stderr)
        return 130
    except FilterError as exc:  # during the run: what was written before it stays
        print(f"sdins {args.command}: the filter failed during the run: {exc}", file=sys.stderr)
        return exc.exit_status
    except SdinsError as exc:
        kind = "error" if exc.exit_status == 2 else type(exc).__name__
        print(f"sdins {args.command}: {kind}: {exc}", file=sys.stderr)
        return exc.exit_status
    except (ValueError, OSError, can.CanError) as exc:  # bad input, a missing file, a bus that won't open
        print(f"sdins {args.command}: error: {exc}", file=sys.stderr)
        return 2


class _TagFormatter:
    """A library log record as the CLI's one line: ``[filter] FAULT link_lost: ...`` (the component from
    the logger's name: the library logs, the CLI decides how it is shown)."""

    TAGS = (("sdins.filter_service", "filter"), ("sdins.tools.campaign", "campaign"), ("sdins.protocol", "link"),
            ("sdins.emulator", "emulate"))  # fmt: skip

    def format(self, record: Any) -> str:
        tag = next((t for prefix, t in self.TAGS if record.name.startswith(prefix)), "sdins")
        return f"[{tag}] {record.getMessage()}"


def _stderr_handler() -> Any:
    """A log handler that writes to ``sys.stderr`` as it is at each line: ``main()`` called in a process
    that swaps stderr afterwards (a test's capture, a caller's redirect) logs where stderr is then, never
    to a stream closed since."""
    import logging

    class CurrentStderr(logging.StreamHandler):
        @property
        def stream(self) -> Any:
            return sys.stderr

        @stream.setter
        def stream(self, _value: object) -> None:
            pass

    return CurrentStderr()


def _show_library_logs() -> None:
    """The sdins library's log lines on stderr, tagged (:class:`_TagFormatter`), from INFO up;
    ``SDINS_LOG=warning`` (or debug) sets the level."""
    import logging
    import os

    log = logging.getLogger("sdins")
    if log.handlers:
        return
    handler = _stderr_handler()
    handler.setFormatter(_TagFormatter())
    log.addHandler(handler)
    level = os.environ.get("SDINS_LOG", "").upper()
    log.setLevel(getattr(logging, level, logging.INFO) if level else logging.INFO)
    log.propagate = False


def _interruptible() -> None:
    """SIGINT and SIGTERM raise KeyboardInterrupt: every command ends on either as on Ctrl-C, its files
    complete, with status 130 (a command that runs a loop sets its own handler that stops it the same
    way). Also when the process started with SIGINT ignored: a non-interactive shell starts its
    background jobs so, and Python then keeps it ignored (``sdins demo &`` would run on through
    ``kill -INT``)."""
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.default_int_handler)


def _quiet_driver_logs() -> None:
    """python-can's drivers log at import ("Kvaser canlib is unavailable."): with no handler Python
    prints them bare, beside our one-line error. They go to stderr prefixed, from ERROR up;
    ``SDINS_LOG=warning`` (or info, debug) shows more."""
    import logging
    import os

    log = logging.getLogger("can")
    if log.handlers:
        return
    handler = _stderr_handler()
    handler.setFormatter(logging.Formatter("[python-can %(name)s] %(levelname)s: %(message)s"))
    log.addHandler(handler)
    level = os.environ.get("SDINS_LOG", "").upper()
    log.setLevel(getattr(logging, level, logging.ERROR) if level else logging.ERROR)
    log.propagate = False


if __name__ == "__main__":
    sys.exit(main())
