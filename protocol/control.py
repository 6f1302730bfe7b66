"""``sdins control {start,reset,stop} --bus SPEC``: command the erection service with ``ERECT_Control``.

A controller sends one ``ERECT_Control`` frame (ID 0x080 by default, the service obeys only its
``--control-id``) with the E2E profile-1 CRC and alive counter, ``Command`` from the DBC's value table
(START releases a service started with ``--wait-start``; RESET returns the filter to its prior;
STOP holds it in WAITING). From any other tool send the same 8 bytes: byte 0 the CRC-8 of
:func:`protocol.e2e.e2e_crc`, byte 1 the counter (low nibble) and the command (high nibble). START with
counter 0 is ``cansend can0 080#3510000000000000``; ``sdins control start --dry-run`` prints any.

>>> bytes(command_frame("start", counter=0).data).hex()
'3510000000000000'
>>> bytes(command_frame("reset", counter=1).data).hex()[2:4]
'21'
"""

from __future__ import annotations

import argparse
import sys
import time

import can

from .codec import Codec
from .transport import BusSpec, add_bus_arguments, open_bus

CONTROL_ID = 0x080


def commands(codec: Codec | None = None) -> dict[str, int]:
    """The DBC's commands, lower-case name -> value (NONE left out)."""
    codec = codec if codec is not None else Codec.load()
    choices = codec["ERECT_Control"].spec.signal("Command").choices
    return {name.lower(): value for value, name in choices.items() if name != "NONE"}


def command_frame(
    name: str, *, counter: int = 0, control_id: int = CONTROL_ID, codec: Codec | None = None
) -> can.Message:
    """The ``ERECT_Control`` frame of a command, CRC and counter set."""
    codec = codec if codec is not None else Codec.load()
    table = commands(codec)
    if name not in table:
        raise ValueError(f"command {name!r}: expected one of {', '.join(table)}")
    data = codec["ERECT_Control"].encode({"Command": table[name]}, counter=counter)
    if control_id != codec["ERECT_Control"].frame_id:  # the CRC covers the ID: recompute it for another one
        from .e2e import e2e_crc

        b = bytearray(data)
        b[0] = e2e_crc(control_id, bytes(b))
        data = bytes(b)
    return can.Message(arbitration_id=control_id, data=data, is_extended_id=False)


def run(args: argparse.Namespace) -> int:
    msg = command_frame(args.action, counter=args.counter, control_id=args.control_id)
    if args.dry_run:
        print(f"{msg.arbitration_id:03X}#{bytes(msg.data).hex().upper()}")
        return 0
    if args.bus is None:
        raise ValueError("--bus SPEC is needed to send (or --dry-run to print the frame)")
    spec: BusSpec = args.bus
    bus = open_bus(spec)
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
    print(f"sent {args.action.upper()} ({msg.arbitration_id:03X}#{bytes(msg.data).hex().upper()}) on {spec.text}",
          file=sys.stderr)  # fmt: skip
    return 0


def control_id_type(text: str) -> int:
    """argparse type: an 11-bit CAN ID (``0x080``)."""
    try:
        v = int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an 11-bit CAN ID like 0x080, got {text!r}") from None
    if not 0 <= v < 0x800:
        raise argparse.ArgumentTypeError(f"expected an 11-bit CAN ID (0..0x7FF), got {text!r}")
    return v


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
    p.add_argument("--control-id", type=control_id_type, default=CONTROL_ID, help="the service's control ID (0x080)")
    p.add_argument("--counter", type=_counter, default=0, help="E2E alive counter 0..14 (default: 0)")
    p.add_argument("--dry-run", action="store_true", help="print the frame (ID#DATA, for cansend) and send nothing")
    p.add_argument("--wait", type=float, default=10.0, help="with --bus pty: seconds to wait for a peer (default: 10)")
    p.set_defaults(func=run)
