"""``sdins filter``: the real-time erection service on a bus, or a replay of a recording.

``sdins filter --bus SPEC [--preset NAME | --config FILE.toml] [--out FILE.jsonl] [--rerun FILE.rrd|web|serve|spawn]
[--metrics [HOST:]PORT] [--reconnect]``; ``sdins filter --replay FILE.{log,asc,blf,sdser} --out FILE.jsonl``
(as fast as possible, deterministic). This module is the parser; :mod:`.filter_setup` makes and checks
the service, :mod:`.filter_run` runs it, :mod:`.feed_args` and :mod:`.watch_args` hold the options it shares; the
run loops are :mod:`sdins.filter_service.live` (heavy imports inside the functions, so that ``--help``
answers at once).

Exit status: 0 after a clean end (the emulator's end of stream, ``--epochs``, ``--idle-exit``, the end
of a replay), 2 for input refused before the run starts (a serial line at a baud rate that cannot carry
the feed among them), 3 when the link was lost (without ``--reconnect``), 4 when the run ended without a
level (the feed never matched, or a serial line carried none of its datagrams in the first second or
came at another rate: FAULT ``no_feed_frames``; the mounting never levelled: FAULT ``coarse_level``; one
line says which), 5 when the filter failed during the run, 130 on Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import argparse

from sdins.filter_service.config import PRESETS

from ..cliutil import add_bus_arguments, control_id, positive_float, positive_int
from .control import CONTROL_ID
from .feed_args import add_feed_arguments
from .filter_run import run
from .filter_setup import check as check  # (what sdins demo asks of every command module first)
from .watch_args import add_watch_arguments


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("filter", help="the erection service: live on a bus, or a replay")
    src = p.add_argument_group("source (one of)")
    add_bus_arguments(src, required=False)
    src.add_argument(
        "--replay",
        default=None,
        help="a recording (.log, .asc, .blf; a serial line's .sdser, .bin or .raw), as fast as possible",
    )
    src.add_argument(
        "--as-socketcan",
        action="store_true",
        help="--replay of a shared SocketCAN bus's recording (candump -L): only the frames the service's "
        "receive filters pass, as its socket there was given them (docs/vcan.md)",
    )
    cfg = p.add_mutually_exclusive_group()
    cfg.add_argument("--preset", default="baseline", choices=list(PRESETS), help="filter preset (default: %(default)s)")
    cfg.add_argument("--config", default=None, help="filter configuration TOML")
    p.add_argument("--dt", type=positive_float, default=None, help="epoch, s (default: the config's, 1 s)")
    p.add_argument("--out", default=None, help="JSON lines, one object per epoch")
    add_watch_arguments(p)
    p.add_argument(
        "--record-input", default=None, help="also record every received frame (.log/.asc/.blf; a serial line: .sdser)"
    )
    p.add_argument("--epochs", type=positive_int, default=None, help="stop after this many epochs")
    p.add_argument("--idle-exit", type=positive_float, default=None, help="stop after this many seconds without frames")
    p.add_argument("--converged-arcsec", type=positive_float, default=10.0, help="CONVERGED threshold (default: 10)")
    p.add_argument("--control-id", type=control_id, default=CONTROL_ID, help="ID obeyed for ERECT_Control (0x080)")
    p.add_argument("--wait-start", action="store_true", help="wait for a START command (sdins control start)")
    p.add_argument(
        "--control-key",
        default=None,
        metavar="FILE",
        help="obey only control frames signed with this key (ERECT_ControlSecured; sdins keygen makes one)",
    )
    p.add_argument(
        "--output-key",
        default=None,
        metavar="FILE",
        help="sign ERECT_Estimate and ERECT_Status with this key (an ERECT_Authenticator after each; sdins verify)",
    )
    p.add_argument(
        "--output-freshness",
        default=None,
        metavar="FILE",
        help="the outputs' freshness file (default: ~/.local/state/sdins/<key check>-output-tx.fv)",
    )
    p.add_argument(
        "--control-freshness",
        default=None,
        metavar="FILE",
        help="where the last obeyed freshness value is kept (default: ~/.local/state/sdins/<key check>-control-rx.fv)",
    )
    p.add_argument(
        "--reconnect",
        action="store_true",
        help="on a lost link keep the state and reopen the port with back-off (default: end, status 3)",
    )
    p.add_argument("--quiet", action="store_true", help="no live status line")
    p.add_argument(
        "--truth",
        default=None,
        metavar="udp:[HOST:]PORT",
        help="a serial IMU's side channel: the emulator's truth (to score the level) and its end of run, "
        "CAN frames over UDP on loopback (sdins emulate --truth sends them)",
    )
    add_feed_arguments(p, receiver=True)
    p.set_defaults(func=run)
