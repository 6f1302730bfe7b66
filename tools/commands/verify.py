"""``sdins verify --bus SPEC --key FILE``: a consumer's check of the service's signed outputs
(:class:`sdins.protocol.secoc.OutputVerifier`): each ``ERECT_Estimate`` and ``ERECT_Status`` held until its
``ERECT_Authenticator``, counted passed or failed (forged, replayed, stale, never authenticated).

Ends after ``--duration`` s, ``--idle-exit`` s after the last frame, or Ctrl-C; prints the counts. Exit
status 0 when every signed frame passed (and one did), 1 when one failed or none came, 2 on bad input.
"""

from __future__ import annotations

import argparse
import sys
import time

from ..cliutil import add_bus_arguments, positive_float

EXIT_FAILED = 1


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    import can

    from sdins.protocol.secoc import OutputVerifier, freshness_path
    from sdins.protocol.secoc_keys import key_check_value, load_key
    from sdins.protocol.transport import open_bus

    key = load_key(args.key)
    path = Path(args.freshness) if args.freshness is not None else freshness_path(key, "output-rx")
    verifier = OutputVerifier(key, path)
    bus = open_bus(args.bus)
    print(f"[verify] key {key_check_value(key)} on {args.bus.text}; freshness in {path}", file=sys.stderr, flush=True)
    start, last = time.monotonic(), None
    try:
        while True:
            now = time.monotonic()
            if args.duration is not None and now - start >= args.duration:
                break
            if args.idle_exit is not None and last is not None and now - last >= args.idle_exit:
                break
            try:
                msg = bus.recv(timeout=0.1)
            except can.CanError as exc:  # the link ended (the bus's other side closed it): the stream's end
                print(f"[verify] {exc}", file=sys.stderr)
                break
            if msg is None or msg.is_extended_id or msg.is_error_frame:
                continue
            last = time.monotonic()
            verifier.feed(msg.arbitration_id, bytes(msg.data))
    except KeyboardInterrupt:
        pass
    finally:
        bus.shutdown()
    verifier.finish()
    c = verifier.counts
    print("verified: " + ", ".join(f"{k} {v}" for k, v in c.items()))
    return 0 if c["passed"] and not verifier.failed else EXIT_FAILED


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("verify", help="check the service's signed outputs (ERECT_Authenticator) on a bus")
    add_bus_arguments(p)
    p.add_argument("--key", required=True, metavar="FILE", help="the service's output key (sdins filter --output-key)")
    p.add_argument(
        "--freshness",
        default=None,
        metavar="FILE",
        help="the consumer's freshness file (default: ~/.local/state/sdins/<key check>-output-rx.fv)",
    )
    p.add_argument("--duration", type=positive_float, default=None, help="stop after this many seconds")
    p.add_argument("--idle-exit", type=positive_float, default=None, help="stop this many seconds after the last frame")
    p.set_defaults(func=run)
