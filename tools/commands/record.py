"""``sdins record --bus SPEC --out FILE.{log,asc,blf} [--duration S] [--count N]``: record a bus until
the duration, the count, the emulator's end of stream (``EMU_EndOfStream``, recorded: exit status 0;
``--through-end`` records on), Ctrl-C (130) or a lost link (one line, exit status 3; what was received
is in the file). The loop is :func:`sdins.protocol.record.record`.

``sdins record --bus serial:PORT[@BAUD] --out FILE.sdser``: a serial IMU's line, every read with the
time it was read (:mod:`sdins.protocol.serial.capture`, what ``sdins filter --replay`` reads), until the
duration, ``--count`` bytes, Ctrl-C or the port's end (status 3, as above). The baud rate is the spec's
``@BAUD`` or ``--feed``'s profile's.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from ..cliutil import StderrProgress, add_bus_arguments, check_output_path, positive_float, positive_int

EXIT_LINK_LOST = 3
SUFFIXES = (".log", ".asc", ".blf")  # python-can's writers (the same as sdins.protocol.record.SUFFIXES)


def run(args: argparse.Namespace) -> int:
    import can

    from sdins.protocol.record import record
    from sdins.protocol.transport import BusSpec, open_bus

    spec: BusSpec = args.bus
    if spec.is_serial:
        return _record_serial(args, spec)
    if args.feed is not None:
        raise ValueError("--feed: only a serial line's recording needs it (for its baud rate)")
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
            progress=None if args.quiet else StderrProgress(),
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


def _record_serial(args: argparse.Namespace, spec: Any) -> int:
    import time

    from sdins.protocol.serial.capture import CaptureWriter
    from sdins.protocol.serial.port import SerialReader
    from sdins.protocol.slcan import LinkLostError

    if spec.interface != "sdins_serial":
        raise ValueError(f"--bus {spec.text}: record a serial line as serial:<port>[@baud]")
    check_output_path(args.out, "--out", suffixes=(".sdser",))
    baud = spec.kwargs.get("baud")
    if baud is None and args.feed is not None:
        from sdins.protocol.feeds.load import load_feed_profile

        baud = getattr(load_feed_profile(args.feed), "baud", None)
        if baud is None:
            raise ValueError(f"--feed {args.feed}: not a serial profile (give serial:<port>@<baud>)")
    if baud is None:
        raise ValueError(f"--bus {spec.text}: give the line's baud rate, serial:<port>@<baud> (or --feed PROFILE)")
    reader = SerialReader(spec.channel, int(baud))
    writer = CaptureWriter(args.out, int(baud))
    lost = None
    start = last_status = time.monotonic()
    status = None if args.quiet else StderrProgress()
    try:
        while True:
            now = time.monotonic()
            if args.duration is not None and now - start >= args.duration:
                break
            if args.count is not None and writer.bytes >= args.count:
                break
            try:
                data, t = reader.read()
            except LinkLostError as exc:
                lost = str(exc)
                break
            writer.write(data, t)
            if status is not None and now - last_status > 0.5:
                last_status = now
                status.show(f"[record] {writer.bytes} bytes in {writer.records} reads")
    except KeyboardInterrupt:
        return 130
    finally:
        writer.close()
        reader.close()
        if status is not None:
            status.end()
    print(f"wrote {writer.bytes} bytes in {writer.records} reads to {args.out}")
    if lost:
        print(f"sdins record: link lost: {lost}", file=sys.stderr)
        return EXIT_LINK_LOST
    return 0


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("record", help="record a bus to a candump .log, .asc or .blf file")
    add_bus_arguments(p)
    p.add_argument("--out", required=True, help="output file: .log (candump), .asc or .blf; a serial line's: .sdser")
    p.add_argument("--duration", type=positive_float, default=None, help="stop after this many seconds")
    p.add_argument(
        "--count", type=positive_int, default=None, help="stop after this many frames (a serial line: bytes)"
    )
    p.add_argument("--feed", default=None, help="a serial line: the profile whose baud rate it runs at")
    p.add_argument(
        "--through-end",
        action="store_true",
        help="record on past the emulator's EMU_EndOfStream (default: it ends the recording, status 0)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=run)
