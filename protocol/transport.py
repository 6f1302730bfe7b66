"""Every transport through ``can.Bus``, named the same way on every CLI by one ``--bus`` spec.

=============================  ==================================================================
spec                           bus
=============================  ==================================================================
``virtual:<channel>``          python-can's in-process virtual bus
``socketcan:<iface>``          Linux kernel CAN (``vcan0``, ``can0``); ``tools/setup_vcan.sh``
``slcan:<port>[@bitrate]``     an SLCAN (Lawicel) serial adapter or pty; ``@bitrate``: CAN bit
                               rate in bit/s (a ``/dev/pts/`` port opens without the adapter's
                               2 s reset wait)
``pty``                        this package's SLCAN device on a new pseudo-terminal; its path is
                               printed for the other process to open with ``slcan:<path>``
``<interface>:<channel>``      anything else python-can has (``pcan:PCAN_USBBUS1``, ``kvaser:0``)
=============================  ==================================================================

>>> spec = parse_bus_spec("slcan:/dev/ttyACM0@500000")
>>> spec.interface, spec.channel, spec.kwargs
('slcan', '/dev/ttyACM0', {'bitrate': 500000})
>>> parse_bus_spec("vcan0")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
ValueError: bus spec 'vcan0': expected virtual:<channel>, socketcan:<iface>, ...
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from typing import Any

import can

PTY_INTERFACE = "sdins_pty"
_FORMS = "virtual:<channel>, socketcan:<iface>, slcan:<port>[@bitrate], pty, or <interface>:<channel>"


@dataclass(frozen=True)
class BusSpec:
    """A parsed ``--bus`` spec: what to pass to ``can.Bus``."""

    interface: str
    channel: str | None
    kwargs: dict[str, Any] = field(default_factory=dict)
    text: str = ""

    @property
    def is_pty(self) -> bool:
        return self.interface == PTY_INTERFACE


def parse_bus_spec(text: str) -> BusSpec:
    """Parse a ``--bus`` spec; ``ValueError`` naming the accepted forms otherwise."""
    text = text.strip()
    if text == "pty":
        return BusSpec(PTY_INTERFACE, None, {}, text)
    interface, sep, channel = text.partition(":")
    if not sep or not interface or not channel:
        raise ValueError(f"bus spec {text!r}: expected {_FORMS}")
    if interface == "slcan":
        port, at, rate = channel.rpartition("@") if "@" in channel else (channel, "", "")
        kwargs: dict[str, Any] = {}
        if at:
            try:
                kwargs["bitrate"] = int(rate)
            except ValueError:
                raise ValueError(f"bus spec {text!r}: bitrate {rate!r} is not a number of bit/s") from None
            if kwargs["bitrate"] <= 0:
                raise ValueError(f"bus spec {text!r}: bitrate must be > 0 bit/s")
        if port.startswith("/dev/pts/"):
            kwargs["sleep_after_open"] = 0.0
        return BusSpec("slcan", port, kwargs, text)
    if interface not in can.VALID_INTERFACES:
        known = ", ".join(sorted(i for i in can.VALID_INTERFACES if i != PTY_INTERFACE))
        raise ValueError(f"bus spec {text!r}: unknown interface {interface!r}; python-can has {known}")
    return BusSpec(interface, channel, {}, text)


def open_bus(spec: BusSpec | str, **kwargs: Any) -> can.BusABC:
    """Open the bus of a spec with ``can.Bus(interface=..., channel=...)``.

    Raises
    ------
    ValueError
        For a bad spec, or a bus python-can cannot open (the message says which and why).
    """
    if isinstance(spec, str):
        spec = parse_bus_spec(spec)
    try:
        return can.Bus(interface=spec.interface, channel=spec.channel, **{**spec.kwargs, **kwargs})
    except (can.CanError, OSError, NotImplementedError, ImportError) as exc:
        raise ValueError(f"cannot open bus {spec.text or spec.interface!r}: {exc}") from exc


def _spec_type(text: str) -> BusSpec:
    try:
        return parse_bus_spec(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_bus_arguments(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    *,
    default: str | None = None,
    required: bool | None = None,
    help_text: str | None = None,
) -> None:
    """The one ``--bus SPEC`` option every sdins CLI shares (required unless a default is given)."""
    parser.add_argument(
        "--bus",
        type=_spec_type,
        default=None if default is None else parse_bus_spec(default),
        required=(default is None) if required is None else required,
        metavar="SPEC",
        help=help_text or f"CAN bus: {_FORMS}" + (f" (default: {default})" if default else ""),
    )
