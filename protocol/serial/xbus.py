"""Xsens Xbus messages on a UART (the MTi's low-level protocol, Xsens document MT0101P, "MT Low Level
Communication Protocol Documentation"): the framing and MTData2's data items.

A message is ``FA`` (preamble), ``BID`` (``FF`` from the master device), ``MID``, ``LEN`` (``FF``:
a 2-byte extended length follows, most significant byte first), ``LEN`` data bytes and a checksum
byte that makes the sum of every byte after the preamble zero modulo 256. ``MTData2`` (MID ``0x36``)
data is a run of items: a 2-byte data identifier (XDI, MSB first; its low nibble says the precision
and the coordinate frame), a 1-byte size, then that many bytes, big-endian.

>>> message(0x30, b"").hex()  # GoToConfig: the protocol document's own example
'faff3000d1'
>>> XbusFraming().checks(bytes.fromhex("faff3000d1"))
True
>>> items(bytes.fromhex("102002002a"))
[(4128, b'\\x00*')]
"""

from __future__ import annotations

PREAMBLE = 0xFA
BID_MASTER = 0xFF
EXTENDED = 0xFF  # LEN: an extended length follows
MAX_EXTENDED = 2048  # the longest data an MTi sends (its buffer; a longer LEN is a false preamble)
MID_MTDATA2 = 0x36
MID_GOTO_CONFIG = 0x30
MID_GOTO_MEASUREMENT = 0x10

#: The data identifiers (XDI) the profiles read, with their precision and frame bits clear
#: (Xsens' xsdataidentifier.h, the constants beside MT0101P's MTData2 tables).
XDI = {
    "PacketCounter": 0x1020,
    "SampleTimeFine": 0x1060,
    "DeltaV": 0x4010,
    "Acceleration": 0x4020,
    "RateOfTurn": 0x8020,
    "DeltaQ": 0x8030,
    "StatusWord": 0xE020,
}
XDI_PRECISION_MASK = 0x0003  # 0 float32, 1 fixed 12.20, 2 fixed 16.32, 3 float64
XDI_FRAME_MASK = 0x000C  # 0 ENU, 4 NED, 8 NWU
FRAMES = {"ENU": 0x0, "NED": 0x4, "NWU": 0x8}


def message(mid: int, data: bytes, bid: int = BID_MASTER) -> bytes:
    """One whole Xbus message of ``data`` (an extended length beyond 254 bytes)."""
    if not (0 <= mid <= 0xFF and 0 <= bid <= 0xFF):
        raise ValueError(f"MID and BID are bytes, got {mid!r}, {bid!r}")
    n = len(data)
    if n > 0xFFFF:
        raise ValueError(f"an Xbus message carries at most 65535 data bytes, got {n}")
    head = bytes([bid, mid, n]) if n < EXTENDED else bytes([bid, mid, EXTENDED, n >> 8, n & 0xFF])
    body = head + data
    return bytes([PREAMBLE]) + body + bytes([-sum(body) & 0xFF])


def items(data: bytes | bytearray | memoryview) -> list[tuple[int, bytes]]:
    """MTData2's items in order: ``(xdi, payload)``. Raises ValueError when an item runs past the data."""
    out, i, n = [], 0, len(data)
    while i < n:
        if i + 3 > n:
            raise ValueError(f"expected an item header (3 bytes) at byte {i} of {n}, got {n - i}")
        xdi, size = (data[i] << 8) | data[i + 1], data[i + 2]
        if i + 3 + size > n:
            raise ValueError(f"item {xdi:#06x} of {size} bytes at byte {i} runs past the {n} bytes of data")
        out.append((xdi, bytes(data[i + 3 : i + 3 + size])))
        i += 3 + size
    return out


def mtdata2(entries: list[tuple[int, bytes]]) -> bytes:
    """MTData2 data of ``(xdi, payload)`` items (the inverse of :func:`items`)."""
    out = bytearray()
    for xdi, payload in entries:
        if not 0 <= xdi <= 0xFFFF or len(payload) > 0xFF:
            raise ValueError(f"an item is a 16-bit XDI and at most 255 bytes, got {xdi!r}, {len(payload)}")
        out += bytes([xdi >> 8, xdi & 0xFF, len(payload)]) + payload
    return bytes(out)


class XbusFraming:
    """Xbus messages for :class:`~.framer.DatagramFramer`: found by ``FA FF``, as long as their length
    says (at most :data:`MAX_EXTENDED` data bytes), checked by their checksum."""

    header = bytes([PREAMBLE, BID_MASTER])

    def length_at(self, buf: bytes | bytearray, i: int) -> int | None:
        n = len(buf) - i
        if n < 4:
            return None
        if buf[i + 3] != EXTENDED:
            return 5 + buf[i + 3]
        if n < 6:
            return None
        ext = (buf[i + 4] << 8) | buf[i + 5]
        return 0 if ext > MAX_EXTENDED else 7 + ext

    def checks(self, datagram: bytes | bytearray | memoryview) -> bool:
        return len(datagram) >= 5 and datagram[0] == PREAMBLE and sum(datagram[1:]) & 0xFF == 0


def data_of(datagram: bytes) -> tuple[int, bytes]:
    """A checked message's ``(MID, data)``."""
    if datagram[3] == EXTENDED:
        return datagram[2], datagram[6:-1]
    return datagram[2], datagram[4:-1]
