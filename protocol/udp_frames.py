"""CAN frames in UDP datagrams on loopback: the side channel beside a serial IMU's line.

A serial IMU's line carries its datagrams and nothing else; the emulator's truth (``EMU_Truth``, its
azimuth and drift) and its end of run (``EMU_EndOfStream``) go beside it, as the contract's CAN frames,
one SLCAN line (:mod:`.slcan_lines`) a datagram, to ``udp:[HOST:]PORT`` (``sdins emulate --truth``),
where the service listens (``sdins filter --truth``). Loopback only (``127.0.0.1`` by default; another
host is refused): the truth is the test bench's, not a network's. A sender with no listener loses
nothing of its own run (a UDP datagram to a closed port is dropped).

>>> rx = UdpFrameBus("127.0.0.1:0", listen=True)
>>> tx = UdpFrameBus(f"127.0.0.1:{rx.port}")
>>> tx.send(can.Message(arbitration_id=0x7E0, data=bytes([1, 2, 3]), is_extended_id=False))
>>> msg = rx.recv(1.0)
>>> hex(msg.arbitration_id), bytes(msg.data)
('0x7e0', b'\\x01\\x02\\x03')
>>> tx.shutdown(); rx.shutdown()
"""

from __future__ import annotations

import ipaddress
import socket
import time
from typing import Any

import can

from .slcan_lines import frame_to_line, parse_line

SPEC_PREFIX = "udp:"
MAX_DATAGRAM = 256  # an SLCAN line is at most 148 bytes (a CAN FD frame's)


def parse_udp(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` (or ``udp:[HOST:]PORT``) as (host, port); ValueError naming what is wrong.

    >>> parse_udp("udp:47000"), parse_udp("127.0.0.1:0")
    (('127.0.0.1', 47000), ('127.0.0.1', 0))
    """
    body = text.removeprefix(SPEC_PREFIX)
    host, _, port = body.rpartition(":")
    host = host.strip("[]") or "127.0.0.1"
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"{text!r}: expected udp:[HOST:]PORT, a port 0..65535")
    try:
        loopback = ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = host == "localhost"
    if not loopback:
        raise ValueError(f"{text!r}: the truth's side channel is on loopback only (127.0.0.1, ::1), got {host!r}")
    return host, int(port)


class UdpFrameBus(can.BusABC):
    """A python-can bus of CAN frames as SLCAN lines in UDP datagrams (module docstring).

    Parameters
    ----------
    channel : str
        ``[HOST:]PORT`` (or ``udp:...``): where to send, or with ``listen`` where to bind (port 0: any).
    listen : bool
        Bind and receive (the service's side); else send (the emulator's).
    """

    def __init__(self, channel: Any = None, listen: bool = False, **kwargs: Any) -> None:
        host, port = parse_udp(str(channel))
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self.listen = listen
        self.noise = 0  # datagrams that held no frame
        try:
            if listen:
                self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                self._sock.bind((host, port))
                port = int(self._sock.getsockname()[1])
        except OSError as exc:
            self._sock.close()
            raise ValueError(f"udp:{host}:{port}: cannot listen there ({exc.strerror or exc})") from None
        self.address = (host, port)
        self.port = port
        self.channel_info = f"udp:{host}:{port}"
        super().__init__(channel=self.channel_info, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        try:
            self._sock.sendto(frame_to_line(msg), self.address)
        except OSError as exc:  # (a closed port on loopback is silent; anything else is the bus's)
            raise can.CanOperationError(f"{self.channel_info}: {exc}") from exc

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self._sock.settimeout(timeout)
        try:
            data = self._sock.recv(MAX_DATAGRAM)
        except (TimeoutError, BlockingIOError):
            return None, False
        except OSError as exc:
            raise can.CanOperationError(f"{self.channel_info}: {exc}") from exc
        r = parse_line(data.rstrip(b"\r"), time.time())
        if not isinstance(r, can.Message):
            self.noise += 1
            return None, False
        r.channel = self.channel_info
        return r, False

    def shutdown(self) -> None:
        super().shutdown()
        self._sock.close()
