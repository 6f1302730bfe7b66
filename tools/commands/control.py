"""``sdins control {start,reset,stop} --bus SPEC [--control-id ID] [--counter N] [--dry-run]``: send one
``ERECT_Control`` (:func:`sdins.protocol.control.command_frame`) to the erection service; with
``--key FILE`` an ``ERECT_ControlSecured`` signed at the next freshness value
(:func:`sdins.protocol.secoc.control_frame`; ``--dry-run`` prints it, and its value is used up).
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import can

from ..cliutil import add_bus_arguments, control_id

CONTROL_ID = 0x080  # the service's default control ID (sdins.protocol.control.CONTROL_ID)


def run(args: argparse.Namespace) -> int:
    from sdins.protocol.control import command_frame
    from sdins.protocol.transport import BusSpec, open_bus

    msg = (
        _signed(args)
        if args.key is not None
        else command_frame(args.action, counter=args.counter, control_id=args.control_id)
    )
    if args.dry_run:
        print(f"{msg.arbitration_id:03X}#{bytes(msg.data).hex().upper()}")
        return 0
    if args.bus is None:
        raise ValueError("--bus SPEC is needed to send (or --dry-run to print the frame)")
    spec: BusSpec = args.bus
    bus = open_bus(spec, announce=False) if spec.is_pty else open_bus(spec)
    try:
        if spec.is_pty:
            print(f"pty: {bus.channel_info}", flush=True)
            if not bus.wait_open(timeout=args.wait):  # type: ignore[attr-defined]
                raise ValueError(f"no peer opened {bus.channel_info} within {args.wait:g} s")
        bus.send(msg, timeout=1.0)
        if spec.is_pty:
            bus.drain(1.0, settle_s=0.1)  # type: ignore[attr-defined]
        else:
            time.sleep(0.05)  # let the frame leave before the bus closes
    finally:
        bus.shutdown()
    print(
        f"sent {args.action.upper()} ({msg.arbitration_id:03X}#{bytes(msg.data).hex().upper()}) on {spec.text}",
        file=sys.stderr,
    )
    return 0


def _signed(args: argparse.Namespace) -> can.Message:
    """The secured frame of ``args.action``, signed at the sender's next freshness value (kept in
    ``--freshness``, by default the key's ``control-tx`` file)."""
    from pathlib import Path

    import can

    from sdins.protocol.control import commands
    from sdins.protocol.secoc import ERECT_CONTROL_SECURED_ID, FreshnessCounter, control_frame, freshness_path
    from sdins.protocol.secoc_keys import load_key

    if args.control_id != CONTROL_ID:
        raise ValueError(
            f"--control-id applies to ERECT_Control; a signed command goes on 0x{ERECT_CONTROL_SECURED_ID:03X}"
        )
    key = load_key(args.key)
    path = Path(args.freshness) if args.freshness is not None else freshness_path(key, "control-tx")
    fv = FreshnessCounter(path).take()
    data = control_frame(key, commands()[args.action], fv)
    return can.Message(arbitration_id=ERECT_CONTROL_SECURED_ID, data=data, is_extended_id=False)


def _counter(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        v = -1
    if not 0 <= v <= 14:
        raise argparse.ArgumentTypeError(f"expected an alive counter 0..14, got {text!r}")
    return v


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("control", help="send START, RESET or STOP to the erection service (ERECT_Control)")
    p.add_argument("action", metavar="command", choices=["start", "reset", "stop"], help="start, reset or stop")
    add_bus_arguments(p, required=False)
    p.add_argument("--control-id", type=control_id, default=CONTROL_ID, help="the service's control ID (0x080)")
    p.add_argument("--counter", type=_counter, default=0, help="E2E alive counter 0..14 (default: 0)")
    p.add_argument("--dry-run", action="store_true", help="print the frame (ID#DATA, for cansend) and send nothing")
    p.add_argument(
        "--key", default=None, metavar="FILE", help="sign it (ERECT_ControlSecured): the service's control key"
    )
    p.add_argument(
        "--freshness",
        default=None,
        metavar="FILE",
        help="with --key: the sender's freshness file (default: ~/.local/state/sdins/<key check>-control-tx.fv)",
    )
    p.add_argument("--wait", type=float, default=10.0, help="with --bus pty: seconds to wait for a peer (default: 10)")
    p.set_defaults(func=run)
