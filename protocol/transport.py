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
``serial:<port>[@baud]``      a serial IMU's line (``--feed stim300``, ...): a UART/RS-422 port,
                               a pty or a pyserial URL, read or written through pyserial;
                               ``@baud``: the line's bit/s (default: the profile's)
``serial-pty[:<link>]``        the emulator's serial IMU on a new pseudo-terminal (``<link>``: a
                               symlink to it); the reader opens it with ``serial:<path>``
``can-serial:<port>``          python-can's own ``serial`` interface (CAN frames over a serial
                               line, its framing), which ``serial:`` no longer names
``<interface>:<channel>``      anything else python-can has (``pcan:PCAN_USBBUS1``, ``kvaser:0``)
=============================  ==================================================================

>>> spec = parse_bus_spec("slcan:/dev/ttyACM0@500000")
>>> spec.interface, spec.channel, spec.kwargs
('sdins_slcan', '/dev/ttyACM0', {'bitrate': 500000})
>>> parse_bus_spec("pty:/tmp/imu@500000").kwargs
{'link': '/tmp/imu', 'bitrate': 500000}
>>> s = parse_bus_spec("serial:/dev/ttyUSB0@921600")
>>> s.interface, s.channel, s.kwargs
('sdins_serial', '/dev/ttyUSB0', {'baud': 921600})
>>> parse_bus_spec("vcan0")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
ValueError: bus spec 'vcan0': expected a CAN bus (virtual:<channel>, socketcan:<iface>, ...
"""

from __future__ import annotations

import errno
import socket
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import LinkError

if TYPE_CHECKING:
    import can

PTY_INTERFACE = "sdins_pty"
SLCAN_INTERFACE = "sdins_slcan"
SERIAL_INTERFACE = "sdins_serial"  # a serial IMU's line (not CAN)
SERIAL_PTY_INTERFACE = "sdins_serial_pty"
CAN_BUS_FORMS = (
    "virtual:<channel>",
    "socketcan:<iface>",
    "slcan:<port>[@bitrate]",
    "pty[:<link>]",
    "<interface>:<channel> (any python-can interface)",
)  # the --bus forms parse_bus_spec reads as a CAN bus ...
SERIAL_BUS_FORMS = ("serial:<port>[@baud]", "serial-pty[:<link>]")  # ... and as a serial IMU's line
BUS_FORMS = f"a CAN bus ({', '.join(CAN_BUS_FORMS)}) or a serial IMU's line ({', '.join(SERIAL_BUS_FORMS)})"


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

    @property
    def is_serial(self) -> bool:
        """A serial IMU's line (``serial:`` or ``serial-pty``), not a CAN bus."""
        return self.interface in (SERIAL_INTERFACE, SERIAL_PTY_INTERFACE)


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
    if text == "serial-pty" or text.startswith("serial-pty:"):
        link = text[len("serial-pty:") :] if ":" in text else ""
        if text.endswith(":") or (link and not Path(link).parent.is_dir()):
            raise ValueError(f"bus spec {text!r}: expected serial-pty or serial-pty:<link> in a folder that exists")
        return BusSpec(SERIAL_PTY_INTERFACE, None, {"link": link} if link else {}, text)
    interface, sep, channel = text.partition(":")
    if not sep or not interface or not channel:
        raise ValueError(f"bus spec {text!r}: expected {BUS_FORMS}")
    if interface == "serial":
        port, at, rate = channel.rpartition("@") if "@" in channel else (channel, "", "")
        if not port:
            raise ValueError(f"bus spec {text!r}: expected serial:<port>[@baud]")
        if at and not (rate.isdigit() and int(rate) > 0):
            raise ValueError(f"bus spec {text!r}: baud {rate!r} is not a number of bit/s")
        return BusSpec(SERIAL_INTERFACE, port, {"baud": int(rate)} if at else {}, text)
    if interface == "can-serial":
        interface = "serial"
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


SYS_CLASS_NET = Path("/sys/class/net")  # Linux's network interfaces (a SocketCAN interface is one)
IFF_UP = 0x1  # an interface's flags: administratively up (linux/if.h)


def interface_down(name: str, net: Path | None = None) -> bool:
    """True when network interface ``name`` exists and is down (``ip link set NAME down``): a SocketCAN
    socket binds to it, and reads nothing, without a word. False when it is up or not there (the open
    says why). ``net``: the interfaces' folder (:data:`SYS_CLASS_NET`)."""
    try:
        flags = int(((SYS_CLASS_NET if net is None else net) / name / "flags").read_text(encoding="ascii").strip(), 16)
    except (OSError, ValueError):
        return False
    return not flags & IFF_UP


def open_bus(spec: BusSpec | str, **kwargs: object) -> can.BusABC:
    """Open the bus of a spec with ``can.Bus(interface=..., channel=...)``.

    Raises
    ------
    ValueError
        For a bad spec.
    LinkError
        For a bus python-can cannot open, in one line: which bus and why (a driver that is not
        installed, a machine without kernel CAN, a port that is not there, a SocketCAN interface that
        is down).
    """
    import can

    if isinstance(spec, str):
        spec = parse_bus_spec(spec)
    name = spec.text or spec.interface
    if spec.interface == "socketcan" and spec.channel and interface_down(spec.channel):
        raise LinkError(f"cannot open bus {name!r}: {spec.channel} is down (ip link set {spec.channel} up)")
    try:
        return can.Bus(interface=spec.interface, channel=spec.channel, **{**spec.kwargs, **kwargs})
    except OSError as exc:
        if spec.interface == "socketcan" and exc.errno == errno.EAFNOSUPPORT:
            raise LinkError(
                f"cannot open bus {name!r}: this machine has no kernel CAN (the socket family AF_CAN is not "
                "supported); use --bus pty and slcan:<port> across processes, or load vcan where the kernel "
                "has it (tools/setup_vcan.sh)"
            ) from None
        raise LinkError(f"cannot open bus {name!r}: {exc}") from None
    except (can.CanError, NotImplementedError, ImportError, ValueError) as exc:  # (the driver's own words)
        raise LinkError(f"cannot open bus {name!r}: {exc}") from None
    except Exception as exc:  # a vendor driver that is missing fails inside python-can in its own way
        raise LinkError(
            f"cannot open bus {name!r}: the {spec.interface} driver is not usable on this machine "
            f"({type(exc).__name__}: {exc}); is the vendor's library installed?"
        ) from None


RECEIVE_BUFFER_BYTES = 8 * 1024 * 1024  # a SocketCAN socket's receive buffer asked for (a 2-core VM's
# Python falls behind a burst; the kernel's default, about 200 kB, then drops 7-32 % of a 10,000-frame run)
SO_RCVBUFFORCE = 33  # linux/asm-generic/socket.h: SO_RCVBUF past net.core.rmem_max (CAP_NET_ADMIN)
SO_MEMINFO = 55  # ... the socket's memory counters (Linux 4.6+), u32 each
SK_MEMINFO_DROPS = 8  # linux/sock_diag.h: the index of the frames the socket dropped (its buffer full)
SK_MEMINFO_VARS = 9


def _raw_socket(bus: object) -> socket.socket | None:
    """A SocketCAN bus's raw socket (python-can's ``SocketcanBus.socket``), or None for another bus."""
    sock = getattr(bus, "socket", None)
    return sock if isinstance(sock, socket.socket) and sock.family == getattr(socket, "AF_CAN", -1) else None


def set_receive_buffer(bus: object, nbytes: int = RECEIVE_BUFFER_BYTES) -> int | None:
    """Ask for a receive buffer of ``nbytes`` on a SocketCAN bus's socket: past ``net.core.rmem_max``
    where the process may (``SO_RCVBUFFORCE``), else up to it. Returns what the kernel granted, bytes
    (it doubles the request for its own bookkeeping), or None for a bus that is no SocketCAN socket."""
    if nbytes <= 0:
        raise ValueError(f"a receive buffer is a positive number of bytes, got {nbytes!r}")
    sock = _raw_socket(bus)
    if sock is None:
        return None
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, nbytes)
    except PermissionError:  # (no CAP_NET_ADMIN: what net.core.rmem_max allows)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, nbytes)
    return int(sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))


def receive_buffer(bus: object) -> int | None:
    """A SocketCAN bus's receive buffer, bytes (None for another bus)."""
    sock = _raw_socket(bus)
    return None if sock is None else int(sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))


def kernel_drops(bus: object) -> int | None:
    """The frames the kernel dropped at a SocketCAN bus's socket, its receive buffer being full
    (``SO_MEMINFO``'s drops: python-can reads only the timestamp beside each frame, so it cannot tell);
    None for another bus, or a kernel without the counter."""
    sock = _raw_socket(bus)
    if sock is None:
        return None
    try:
        raw = sock.getsockopt(socket.SOL_SOCKET, SO_MEMINFO, 4 * SK_MEMINFO_VARS)
    except OSError:
        return None
    if len(raw) <= 4 * SK_MEMINFO_DROPS:  # (a kernel older than the drops counter)
        return None
    return int(struct.unpack_from(f"{len(raw) // 4}I", raw)[SK_MEMINFO_DROPS])
