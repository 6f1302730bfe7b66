"""Every transport through ``can.Bus``, named the same way on every CLI by one ``--bus`` spec.

=============================  ==================================================================
spec                           bus
=============================  ==================================================================
``virtual:<channel>``          python-can's in-process virtual bus
``socketcan:<iface>``          Linux kernel CAN (``vcan0``, ``can0``); ``tools/setup_vcan.sh``
``slcan:<port>[@bitrate]``     an SLCAN (Lawicel) serial adapter or pty, through
                               :class:`protocol.slcan.SlcanBus` (noise-proof, link loss reported);
                               ``@bitrate``: CAN bit rate in bit/s, sent as ``S<n>``
``pty[:<link>][@bitrate]``     this package's SLCAN device on a new pseudo-terminal; its path is
                               printed for the other process to open with ``slcan:<path>``;
                               ``<link>``: also a symlink to it there (a stable name);
                               ``@bitrate``: refuse a peer that sets another rate
``<interface>:<channel>``      anything else python-can has (``pcan:PCAN_USBBUS1``, ``kvaser:0``)
=============================  ==================================================================

>>> spec = parse_bus_spec("slcan:/dev/ttyACM0@500000")
>>> spec.interface, spec.channel, spec.kwargs
('sdins_slcan', '/dev/ttyACM0', {'bitrate': 500000})
>>> parse_bus_spec("pty:/tmp/imu@500000").kwargs
{'link': '/tmp/imu', 'bitrate': 500000}
>>> parse_bus_spec("vcan0")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
ValueError: bus spec 'vcan0': expected virtual:<channel>, socketcan:<iface>, ...
"""

from __future__ import annotations

import errno
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import can

PTY_INTERFACE = "sdins_pty"
SLCAN_INTERFACE = "sdins_slcan"
BUS_FORMS = "virtual:<channel>, socketcan:<iface>, slcan:<port>[@bitrate], pty[:<link>], or <interface>:<channel>"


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
    if text == "pty" or text.startswith(("pty:", "pty@")):
        body, at, rate = text[3:].rpartition("@") if "@" in text else (text[3:], "", "")
        link = body[1:]  # body is "" or ":<link>"
        if body and not link:
            raise ValueError(f"bus spec {text!r}: expected pty or pty:<link>")
        kwargs: dict[str, Any] = {}
        if link:
            if Path(link).is_dir() and not Path(link).is_symlink():
                raise ValueError(f"bus spec {text!r}: the link {link} is a directory (give a file path for it)")
            if not Path(link).parent.is_dir():
                raise ValueError(f"bus spec {text!r}: the link's folder {Path(link).parent} does not exist")
            kwargs["link"] = link
        if at:
            kwargs["bitrate"] = _bitrate(text, rate)
        return BusSpec(PTY_INTERFACE, None, kwargs, text)
    interface, sep, channel = text.partition(":")
    if not sep or not interface or not channel:
        raise ValueError(f"bus spec {text!r}: expected {BUS_FORMS}")
    if interface == "slcan":
        port, at, rate = channel.rpartition("@") if "@" in channel else (channel, "", "")
        kwargs = {"bitrate": _bitrate(text, rate)} if at else {}
        return BusSpec(SLCAN_INTERFACE, port, kwargs, text)
    import can  # (here, not at import: the command line's help does not need python-can)

    if interface not in can.VALID_INTERFACES:
        known = ", ".join(sorted(i for i in can.VALID_INTERFACES if i != PTY_INTERFACE))
        raise ValueError(f"bus spec {text!r}: unknown interface {interface!r}; python-can has {known}")
    return BusSpec(interface, channel, {}, text)


def _bitrate(text: str, rate: str) -> int:
    from .slcan import BITRATE_CODES

    try:
        v = int(rate)
    except ValueError:
        raise ValueError(f"bus spec {text!r}: bitrate {rate!r} is not a number of bit/s") from None
    if v not in BITRATE_CODES:
        known = ", ".join(map(str, BITRATE_CODES))
        raise ValueError(f"bus spec {text!r}: bitrate {v} bit/s is not an SLCAN rate ({known})")
    return v


def open_bus(spec: BusSpec | str, **kwargs: Any) -> can.BusABC:
    """Open the bus of a spec with ``can.Bus(interface=..., channel=...)``.

    Raises
    ------
    ValueError
        For a bad spec, or a bus python-can cannot open, in one line: which bus and why (a driver
        that is not installed, a machine without kernel CAN, a port that is not there).
    """
    import can

    if isinstance(spec, str):
        spec = parse_bus_spec(spec)
    name = spec.text or spec.interface
    try:
        return can.Bus(interface=spec.interface, channel=spec.channel, **{**spec.kwargs, **kwargs})
    except OSError as exc:
        if spec.interface == "socketcan" and exc.errno == errno.EAFNOSUPPORT:
            raise ValueError(
                f"cannot open bus {name!r}: this machine has no kernel CAN (the socket family AF_CAN is not "
                "supported); use --bus pty and slcan:<port> across processes, or load vcan where the kernel "
                "has it (tools/setup_vcan.sh)"
            ) from None
        raise ValueError(f"cannot open bus {name!r}: {exc}") from None
    except (can.CanError, NotImplementedError, ImportError) as exc:
        raise ValueError(f"cannot open bus {name!r}: {exc}") from None
    except Exception as exc:  # a vendor driver that is missing fails inside python-can in its own way
        raise ValueError(
            f"cannot open bus {name!r}: the {spec.interface} driver is not usable on this machine "
            f"({type(exc).__name__}: {exc}); is the vendor's library installed?"
        ) from None
