"""``sdins record --bus SPEC --out FILE.{log,asc,blf} [--duration S] [--count N]``: record a bus until
the duration, the count, the emulator's end of stream (``EMU_EndOfStream``, recorded: exit status 0;
``--through-end`` records on), Ctrl-C (130) or a lost link (one line, exit status 3; what was received
is in the file). The loop is :func:`sdins.protocol.record.record`.
"""

from __future__ import annotations

import argparse
import sys

from ..cliutil import add_bus_arguments, check_output_path, positive_float, positive_int

EXIT_LINK_LOST = 3
SUFFIXES = (".log", ".asc", ".blf")  # python-can's writers (the same as sdins.protocol.record.SUFFIXES)


def run(args: argparse.Namespace) -> int:
    import can

    from sdins.protocol.record import record
    from sdins.protocol.transport import BusSpec, open_bus

    spec: BusSpec = args.bus
    check_output_path(args.out, "--out", suffixes=SUFFIXES)  # refuse before anything starts
    bus = open_bus(spec, announce=False) if spec.is_pty else open_bus(spec)
    lost: list[str] = []
    ended: list[str] = []
    try:
        if spec.is_pty:
            print(f"pty: {bus.channel_info}", flush=True)
        n = record(
            bus,
            args.out,
            duration_s=args.duration,
            count=args.count,
            progress=not args.quiet,
            link=lost,
            until_end_of_stream=not args.through_end,
            ended=ended,
        )
    except KeyboardInterrupt:
        return 130
    finally:
        try:
            bus.shutdown()
        except (can.CanError, OSError):
            pass  # the link is gone already
    print(f"wrote {n} frames to {args.out}" + (" (the emulator's end of stream)" if ended else ""))
    if lost:
        print(f"sdins record: link lost: {lost[0]}", file=sys.stderr)
        return EXIT_LINK_LOST
    return 0


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("record", help="record a bus to a candump .log, .asc or .blf file")
    add_bus_arguments(p)
    p.add_argument("--out", required=True, help="output file: .log (candump), .asc or .blf")
    p.add_argument("--duration", type=positive_float, default=None, help="stop after this many seconds")
    p.add_argument("--count", type=positive_int, default=None, help="stop after this many frames")
    p.add_argument(
        "--through-end",
        action="store_true",
        help="record on past the emulator's EMU_EndOfStream (default: it ends the recording, status 0)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=run)
