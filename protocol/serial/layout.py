"""A serial datagram's layout: its header, fields in order, checksum and terminator (the bit packing
only; what a field means and its scale are the profile's).

>>> lay = Layout(
...     header=b"\\x93",
...     fields=(Field("x", "int24"), Field("status", "uint8")),
...     checksum=Checksum("crc32", poly=0x04C11DB7, init=0xFFFFFFFF, pad_to=4),
... )
>>> raw = lay.pack({"x": -2, "status": 0})
>>> raw.hex(), lay.length
('93fffffe001657224f', 9)
>>> lay.unpack(raw)
{'x': -2, 'status': 0}
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from ..crc import Crc
from ..errors import DecodeError

#: A datagram's fields' raw values by name: an int, or a float for a float type
RawValues = dict[str, int | float]

#: type name: (size in bytes, struct code or None for 24-bit integers, signed)
FIELD_TYPES: dict[str, tuple[int, str | None, bool]] = {
    "int8": (1, "b", True),
    "uint8": (1, "B", False),
    "int16": (2, "h", True),
    "uint16": (2, "H", False),
    "int24": (3, None, True),
    "uint24": (3, None, False),
    "int32": (4, "i", True),
    "uint32": (4, "I", False),
    "float32": (4, "f", True),
    "float64": (8, "d", True),
}
CHECKSUM_KINDS = ("crc32", "crc16", "sum8", "xor8")
ByteOrder = Literal["big", "little"]


@dataclass(frozen=True)
class Field:
    """One field of a datagram: its name, type (:data:`FIELD_TYPES`) and byte order."""

    name: str
    type: str
    order: ByteOrder = "big"

    def __post_init__(self) -> None:
        if self.type not in FIELD_TYPES:
            raise ValueError(f"field {self.name!r}: type must be one of {sorted(FIELD_TYPES)}, got {self.type!r}")
        if self.order not in ("big", "little"):
            raise ValueError(f"field {self.name!r}: order must be 'big' or 'little', got {self.order!r}")

    @property
    def size(self) -> int:
        return FIELD_TYPES[self.type][0]


@dataclass(frozen=True)
class Checksum:
    """A datagram's check: ``kind`` (:data:`CHECKSUM_KINDS`), over the header and the fields (from byte
    ``start``), padded with zero bytes to a multiple of ``pad_to`` (a STIM300's dummy bytes), and
    stored after the fields in ``order``. ``sum8``: the byte that makes the sum of the covered bytes
    and itself zero modulo 256 (Xbus); ``xor8``: their XOR."""

    kind: str
    poly: int = 0
    init: int = 0
    xorout: int = 0
    reflect: bool = False
    start: int = 0
    pad_to: int = 1
    order: ByteOrder = "big"

    def __post_init__(self) -> None:
        if self.kind not in CHECKSUM_KINDS:
            raise ValueError(f"checksum kind must be one of {list(CHECKSUM_KINDS)}, got {self.kind!r}")
        if self.pad_to < 1 or self.start < 0:
            raise ValueError(f"checksum pad_to must be >= 1 and start >= 0, got {self.pad_to!r}, {self.start!r}")
        if self.order not in ("big", "little"):
            raise ValueError(f"checksum order must be 'big' or 'little', got {self.order!r}")

    @property
    def size(self) -> int:
        return {"crc32": 4, "crc16": 2}.get(self.kind, 1)

    def crc(self) -> Crc | None:
        if self.kind in ("crc32", "crc16"):
            return Crc(self.size * 8, self.poly, self.init, self.xorout, self.reflect, self.reflect)
        return None


#: a field's reading plan: (name, offset, size, struct or None for a 24-bit integer, signed, byte order)
FieldPlan = tuple[str, int, int, struct.Struct | None, bool, ByteOrder]
_DTYPES = {"b": "i1", "B": "u1", "h": "i2", "H": "u2", "i": "i4", "I": "u4", "f": "f4", "d": "f8"}


class FieldReader:
    """Fields of a fixed layout's checked datagrams, read one datagram at a time or many at once:
    :meth:`Layout.reader` gives one for the fields a decoder uses (the others are not read).

    Parameters
    ----------
    plan : tuple of FieldPlan
        The fields, each with its offset, size, struct and byte order (:class:`Layout`'s).
    """

    def __init__(self, plan: tuple[FieldPlan, ...]) -> None:
        self._plan = plan

    @property
    def names(self) -> tuple[str, ...]:
        """The fields read, in the datagram's order."""
        return tuple(x[0] for x in self._plan)

    def one(self, datagram: bytes | bytearray | memoryview) -> RawValues:
        """The fields' raw values of one datagram (an int, or a float for a float type)."""
        out: RawValues = {}
        for name, at, size, fmt, signed, order in self._plan:
            if fmt is None:
                out[name] = int.from_bytes(datagram[at : at + size], order, signed=signed)
            else:
                out[name] = fmt.unpack_from(datagram, at)[0]
        return out

    def many(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        """The fields' raw values of datagrams at once: ``rows`` (m, length) uint8, one datagram a row;
        each field's (m,) int64 (float64 for a float type), as :meth:`one` gives them."""
        m = rows.shape[0]
        out: dict[str, np.ndarray] = {}
        for name, at, size, fmt, signed, order in self._plan:
            part = np.ascontiguousarray(rows[:, at : at + size])
            end = ">" if order == "big" else "<"
            if fmt is not None:
                code = fmt.format[-1]
                v = part.view(end + _DTYPES[code]).reshape(m)
                out[name] = v.astype(np.float64 if code in "fd" else np.int64)
            else:  # a 24-bit integer: widened to 32 bits, sign-extended
                wide = np.zeros((m, 4), dtype=np.uint8)
                if order == "big":
                    wide[:, 1:] = part
                    v = wide.view(">i4").reshape(m).astype(np.int64)
                else:
                    wide[:, :3] = part
                    v = wide.view("<i4").reshape(m).astype(np.int64)
                out[name] = np.where(v >= 1 << 23, v - (1 << 24), v) if signed else v
        return out


@dataclass(frozen=True)
class Layout:
    """A fixed-length datagram: ``header`` bytes, ``fields`` in order, the ``checksum``, then the
    ``terminator`` (b"" for none).

    ``unpack`` checks the header and the checksum (:class:`~sdins.protocol.errors.DecodeError` with
    what was expected and what came) and gives each field's raw value (an int, or a float for a float
    type); ``pack`` is its inverse."""

    header: bytes
    fields: tuple[Field, ...]
    checksum: Checksum | None = None
    terminator: bytes = b""
    _offsets: tuple[int, ...] = field(init=False, repr=False, compare=False)
    body_length: int = field(init=False, compare=False)  # bytes the checksum follows: the header and the fields
    length: int = field(init=False, compare=False)  # the whole datagram's bytes, its terminator included
    _crc: Crc | None = field(init=False, repr=False, compare=False)
    _plan: tuple[FieldPlan, ...] = field(init=False, repr=False, compare=False)
    _all: FieldReader = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.header:
            raise ValueError("a datagram layout needs header bytes to find datagrams by")
        names = [f.name for f in self.fields]
        if len(set(names)) != len(names):
            raise ValueError(f"field names must be unique, got {names}")
        offsets, at = [], len(self.header)
        for f in self.fields:
            offsets.append(at)
            at += f.size
        object.__setattr__(self, "_offsets", tuple(offsets))
        if self.checksum is not None and self.checksum.start >= at:
            raise ValueError(f"checksum start {self.checksum.start} is past the fields (they end at byte {at})")
        crc = self.checksum.crc() if self.checksum is not None else None
        object.__setattr__(self, "_crc", crc)
        object.__setattr__(self, "body_length", at)
        object.__setattr__(self, "length", at + (self.checksum.size if self.checksum else 0) + len(self.terminator))
        # per field: (name, offset, size, struct format or None for a 24-bit integer, signed, order)
        plan: list[FieldPlan] = []
        for f, o in zip(self.fields, offsets, strict=True):
            size, code, signed = FIELD_TYPES[f.type]
            fmt = None if code is None else struct.Struct((">" if f.order == "big" else "<") + code)
            plan.append((f.name, o, size, fmt, signed, f.order))
        object.__setattr__(self, "_plan", tuple(plan))
        object.__setattr__(self, "_all", FieldReader(self._plan))

    def reader(self, names: Iterable[str]) -> FieldReader:
        """A reader of the fields ``names`` only (a decoder's: what it does not use is not read).

        Raises
        ------
        ValueError
            For a name that is no field of the layout.
        """
        wanted = set(names)
        unknown = wanted - {f.name for f in self.fields}
        if unknown:
            known = [f.name for f in self.fields]
            raise ValueError(f"no field {sorted(unknown)} in this layout; expected one of {known}")
        return FieldReader(tuple(x for x in self._plan if x[0] in wanted))

    def length_at(self, buf: bytes | bytearray, i: int) -> int:
        """A fixed layout's datagram is :attr:`length` bytes wherever it starts (a framer's question)."""
        return self.length

    def check_value(self, body: bytes | bytearray | memoryview) -> int:
        """The checksum of ``body`` (the header and the fields)."""
        c = self.checksum
        if c is None:
            raise ValueError("this layout has no checksum")
        covered = bytes(body[c.start :])
        if c.pad_to > 1:
            covered += bytes(-len(covered) % c.pad_to)
        crc = self._crc
        if crc is not None:
            return crc.compute(covered)
        if c.kind == "sum8":
            return -sum(covered) & 0xFF
        x = 0
        for b in covered:
            x ^= b
        return x

    def checks(self, datagram: bytes | bytearray | memoryview) -> bool:
        """True when ``datagram`` (:attr:`length` bytes) has the header, a right checksum and the terminator."""
        n = self.body_length
        if len(datagram) != self.length or bytes(datagram[: len(self.header)]) != self.header:
            return False
        c = self.checksum
        if c is not None and int.from_bytes(datagram[n : n + c.size], c.order) != self.check_value(datagram[:n]):
            return False
        return not self.terminator or bytes(datagram[self.length - len(self.terminator) :]) == self.terminator

    def unpack(self, datagram: bytes | bytearray | memoryview) -> RawValues:
        """The fields' raw values of one whole datagram."""
        if len(datagram) != self.length:
            raise DecodeError(f"expected a datagram of {self.length} bytes, got {len(datagram)}")
        head = bytes(datagram[: len(self.header)])
        if head != self.header:
            raise DecodeError(f"expected header {self.header.hex()}, got {head.hex()}")
        c = self.checksum
        if c is not None:
            n = self.body_length
            got, want = int.from_bytes(datagram[n : n + c.size], c.order), self.check_value(datagram[:n])
            if got != want:
                raise DecodeError(f"expected {c.kind} {want:#0{2 + 2 * c.size}x}, got {got:#0{2 + 2 * c.size}x}")
        return self.unpack_unchecked(datagram)

    def unpack_unchecked(self, datagram: bytes | bytearray | memoryview) -> RawValues:
        """The fields' raw values of a datagram already checked (a framer's): no header or checksum check."""
        return self._all.one(datagram)

    def pack(self, values: Mapping[str, float]) -> bytes:
        """A whole datagram of the fields' raw ``values`` (every field named; integers in range)."""
        missing = [f.name for f in self.fields if f.name not in values]
        if missing:
            raise ValueError(f"no value for field(s) {missing}")
        body = bytearray(self.header)
        for f in self.fields:
            body += _put(f, values[f.name])
        if self.checksum is not None:
            body += self.check_value(body).to_bytes(self.checksum.size, self.checksum.order)
        return bytes(body + self.terminator)

    def pack_many(self, columns: Mapping[str, ArrayLike], m: int) -> list[bytes]:
        """``m`` whole datagrams at once: ``columns`` maps every field to its ``m`` raw values (an array,
        or one value for all); the same bytes as ``m`` calls of :meth:`pack` (ValueError naming the
        field for a value out of range)."""
        missing = [f.name for f in self.fields if f.name not in columns]
        if missing:
            raise ValueError(f"no value for field(s) {missing}")
        buf = np.empty((m, self.body_length), dtype=np.uint8)
        buf[:, : len(self.header)] = np.frombuffer(self.header, dtype=np.uint8)
        for name, at, size, fmt, signed, order in self._plan:
            col = np.broadcast_to(np.asarray(columns[name]), (m,))
            end = ">" if order == "big" else "<"
            if fmt is not None and fmt.format[-1] in "fd":
                raw = col.astype(end + fmt.format[-1]).view(np.uint8).reshape(m, size)
            else:
                v = col.astype(np.int64)
                bits = 8 * size
                lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
                if m and not (v.min() >= lo and v.max() <= hi):
                    bad = int(v[(v < lo) | (v > hi)][0])
                    raise ValueError(f"field {name!r}: {bad} is outside {lo}..{hi}")
                wide = v.astype(end + ("i8" if signed else "u8")).view(np.uint8).reshape(m, 8)
                raw = wide[:, 8 - size :] if order == "big" else wide[:, :size]  # (two's complement: the low bytes)
            buf[:, at : at + size] = raw
        out = []
        c, term = self.checksum, self.terminator
        for row in buf:
            body = row.tobytes()
            if c is not None:
                body += self.check_value(body).to_bytes(c.size, c.order)
            out.append(body + term)
        return out


def _put(f: Field, value: Any) -> bytes:
    size, code, signed = FIELD_TYPES[f.type]
    if code in ("f", "d"):
        return struct.pack((">" if f.order == "big" else "<") + code, float(value))
    v = int(value)
    lo, hi = (-(1 << (8 * size - 1)), (1 << (8 * size - 1)) - 1) if signed else (0, (1 << (8 * size)) - 1)
    if not lo <= v <= hi:
        raise ValueError(f"field {f.name!r} ({f.type}): {v} is outside {lo}..{hi}")
    return v.to_bytes(size, f.order, signed=signed)
