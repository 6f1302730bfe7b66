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

:class:`MtData2Layout` is a profile's MTData2 message (the items the unit is configured to send, in
any order on the line): its components are fields as a fixed :class:`~.layout.Layout`'s are.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ..errors import DecodeError
from .layout import Checksum, Field, RawValues

PREAMBLE = 0xFA
BID_MASTER = 0xFF
EXTENDED = 0xFF  # LEN: an extended length follows
MAX_EXTENDED = 2048  # the longest data an MTi sends (its buffer; a longer LEN is a false preamble)
MID_MTDATA2 = 0x36
MAX_OTHER = 32  # the most data bytes a message other than MTData2 carries in measurement mode (errors, acks)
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
#: a real-valued item's precision: (XDI bits, the component's field type); a fixed 12.20 value is an
#: int32 of 2^-20 units (a profile's per_count); fixed 16.32 (48 bits) is not read
PRECISIONS = {"float32": (0x0, "float32"), "fp1220": (0x1, "int32"), "float64": (0x3, "float64")}
#: each item's components (the profile's field names) and, for an integer item, its type
COMPONENTS: dict[str, tuple[tuple[str, ...], str | None]] = {
    "PacketCounter": (("packet_counter",), "uint16"),
    "SampleTimeFine": (("sample_time_fine",), "uint32"),
    "StatusWord": (("status_word",), "uint32"),
    "DeltaV": (("dv_x", "dv_y", "dv_z"), None),
    "Acceleration": (("acc_x", "acc_y", "acc_z"), None),
    "RateOfTurn": (("gyr_x", "gyr_y", "gyr_z"), None),
    "DeltaQ": (("dq_w", "dq_x", "dq_y", "dq_z"), None),
}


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
        if buf[i + 2] != MID_MTDATA2 and buf[i + 3] > MAX_OTHER:
            return 0  # (only MTData2 is long in measurement mode)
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


@dataclass(frozen=True)
class Item:
    """One MTData2 data item a profile reads: its name (:data:`COMPONENTS`), precision (a real-valued
    item's, :data:`PRECISIONS`) and coordinate frame (:data:`FRAMES`)."""

    name: str
    precision: str = "float32"
    frame: str = "ENU"

    def __post_init__(self) -> None:
        if self.name not in COMPONENTS:
            raise ValueError(f"MTData2 item must be one of {', '.join(COMPONENTS)}, got {self.name!r}")
        if COMPONENTS[self.name][1] is None and self.precision not in PRECISIONS:
            raise ValueError(
                f"item {self.name}: precision must be one of {', '.join(PRECISIONS)}, got {self.precision!r}"
            )
        if self.frame not in FRAMES:
            raise ValueError(f"item {self.name}: frame must be one of {', '.join(FRAMES)}, got {self.frame!r}")

    @property
    def type(self) -> str:
        """Each component's field type."""
        fixed = COMPONENTS[self.name][1]
        return fixed if fixed is not None else PRECISIONS[self.precision][1]

    @property
    def xdi(self) -> int:
        """The data identifier this item comes with (precision and frame bits of a real-valued one set)."""
        base = XDI[self.name]
        if COMPONENTS[self.name][1] is not None:
            return base
        return base | PRECISIONS[self.precision][0] | FRAMES[self.frame]

    @property
    def fields(self) -> tuple[Field, ...]:
        return tuple(Field(c, self.type) for c in COMPONENTS[self.name][0])


@dataclass(frozen=True)
class MtData2Layout(XbusFraming):
    """A profile's MTData2 message: the ``items`` it reads, found by their data identifiers wherever
    they are in the message (other items are passed over). Framed as every Xbus message is (found by
    ``FA FF``, checked by its checksum); :meth:`unpack_unchecked` gives the components' raw values, as
    a fixed :class:`~.layout.Layout`'s does, and raises :class:`UnreadableMessageError` for a message that
    is not such an MTData2 (another message, an item missing, of another precision, frame or size).

    >>> lay = MtData2Layout((Item("PacketCounter"), Item("DeltaV")))
    >>> raw = lay.pack({"packet_counter": 7, "dv_x": 0.5, "dv_y": 0.0, "dv_z": -0.25})
    >>> raw[:4].hex(), lay.length, lay.checks(raw)
    ('faff3614', 25, True)
    >>> lay.unpack_unchecked(raw)
    {'packet_counter': 7, 'dv_x': 0.5, 'dv_y': 0.0, 'dv_z': -0.25}
    """

    items_read: tuple[Item, ...]
    fields: tuple[Field, ...] = field(init=False, compare=False)
    length: int = field(init=False, compare=False)  # the message of these items alone
    body_length: int = field(init=False, compare=False)
    checksum: Checksum = field(init=False, compare=False)
    terminator: bytes = field(default=b"", init=False, compare=False)
    _plan: tuple[tuple[Item, int, struct.Struct], ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.items_read:
            raise ValueError("an MTData2 layout reads at least one item")
        names = [i.name for i in self.items_read]
        if len(set(names)) != len(names):
            raise ValueError(f"each MTData2 item once, got {names}")
        flds = tuple(f for i in self.items_read for f in i.fields)
        object.__setattr__(self, "fields", flds)
        data = sum(3 + len(i.fields) * i.fields[0].size for i in self.items_read)
        if data > MAX_EXTENDED:
            raise ValueError(f"an MTData2 message carries at most {MAX_EXTENDED} bytes of data, got {data}")
        head = 4 if data < EXTENDED else 6
        object.__setattr__(self, "length", head + data + 1)
        object.__setattr__(self, "body_length", head + data)
        object.__setattr__(self, "checksum", Checksum("sum8", start=1))
        plan = []
        for i in self.items_read:
            f = i.fields[0]
            code = {"uint16": "H", "uint32": "I", "int32": "i", "float32": "f", "float64": "d"}[f.type]
            plan.append((i, len(i.fields) * f.size, struct.Struct(f">{len(i.fields)}{code}")))
        object.__setattr__(self, "_plan", tuple(plan))

    def checks(self, datagram: bytes | bytearray | memoryview) -> bool:
        """A whole Xbus message with a zero byte sum that also holds together: an MTData2's items fill
        its data exactly, another message is short (:data:`MAX_OTHER`: acknowledgements, errors). An
        8-bit sum passes 1 in 256 corrupted messages; this refuses most of those a framer tries."""
        if not super().checks(datagram):
            return False
        mid, n = datagram[2], len(datagram)
        if mid != MID_MTDATA2:
            return n - 5 <= MAX_OTHER
        i, end = (6 if datagram[3] == EXTENDED else 4), n - 1
        while i + 3 <= end:
            i += 3 + datagram[i + 2]
        return i == end

    def unpack_unchecked(self, datagram: bytes | bytearray | memoryview) -> RawValues:
        """The components' raw values of a checked Xbus message (raises :class:`UnreadableMessageError`)."""
        mid, data = data_of(bytes(datagram))
        if mid != MID_MTDATA2:
            raise UnreadableMessageError(
                "other_message", f"expected MTData2 (MID {MID_MTDATA2:#04x}), got MID {mid:#04x}"
            )
        try:
            got = dict(items(data))
        except ValueError as e:
            raise UnreadableMessageError("bad_items", str(e)) from None
        out: RawValues = {}
        for item, size, fmt in self._plan:
            payload = got.get(item.xdi)
            if payload is None:
                seen = [x for x in got if x & ~(XDI_PRECISION_MASK | XDI_FRAME_MASK) == XDI[item.name]]
                what = f"it came as {seen[0]:#06x}" if seen else "it is not in the message"
                raise UnreadableMessageError(
                    "missing_item",
                    f"expected item {item.name} as XDI {item.xdi:#06x} ({item.precision}, {item.frame}), {what}",
                )
            if len(payload) != size:
                raise UnreadableMessageError(
                    "missing_item", f"expected item {item.name} of {size} bytes, got {len(payload)}"
                )
            out.update(zip(COMPONENTS[item.name][0], fmt.unpack(payload), strict=True))
        return out

    def unpack(self, datagram: bytes | bytearray | memoryview) -> RawValues:
        """:meth:`unpack_unchecked` of a message whose framing and checksum are checked first."""
        raw = bytes(datagram)
        if not raw.startswith(self.header):
            raise DecodeError(f"expected preamble and bus identifier {self.header.hex()}, got {raw[:2].hex()}")
        if self.length_at(raw, 0) != len(raw) or not self.checks(raw):
            raise DecodeError(f"expected a whole Xbus message with a zero byte sum, got {raw.hex()}")
        return self.unpack_unchecked(raw)

    def pack(self, values: Mapping[str, float]) -> bytes:
        """One MTData2 message of the items' components (every component named)."""
        missing = [f.name for f in self.fields if f.name not in values]
        if missing:
            raise ValueError(f"no value for field(s) {missing}")
        entries = []
        for item, _, fmt in self._plan:
            comps = [values[c] for c in COMPONENTS[item.name][0]]
            try:
                entries.append(
                    (item.xdi, fmt.pack(*(float(v) if item.type.startswith("float") else int(v) for v in comps)))
                )
            except struct.error as e:
                raise ValueError(f"item {item.name}: {comps} do not fit {item.type}: {e}") from None
        return message(MID_MTDATA2, mtdata2(entries))

    def pack_many(self, columns: Mapping[str, ArrayLike], m: int) -> list[bytes]:
        """``m`` messages: :meth:`pack` of each row of ``columns`` (arrays of ``m``, or one value for all)."""
        cols = {k: np.broadcast_to(np.asarray(v), (m,)) for k, v in columns.items()}
        return [self.pack({k: v[i] for k, v in cols.items()}) for i in range(m)]


class UnreadableMessageError(DecodeError):
    """A whole, checked Xbus message that is not the MTData2 a profile reads; ``kind`` is what to count
    it as (``other_message``, ``bad_items``, ``missing_item``)."""

    def __init__(self, kind: str, text: str) -> None:
        super().__init__(text)
        self.kind = kind
