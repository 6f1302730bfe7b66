"""CRC-8, table driven, the one implementation for the contract (AUTOSAR E2E) and the feed profiles.

A CRC-8 here is MSB first (not reflected), given by its polynomial, initial value and final XOR, as
in the catalogue of parametrised CRC algorithms (R. Williams; G. Cook's "CRC RevEng"). The contract's
E2E profile 1 is CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xorout 0xFF); a feed profile names its own.

>>> hex(crc8(b"123456789", 0x1D, 0xFF, 0xFF))  # CRC-8/SAE-J1850's check value
'0x4b'
>>> hex(crc8(b"123456789", 0x07, 0x00, 0x00))  # CRC-8/SMBUS's
'0xf4'
"""

from __future__ import annotations

import zlib
from functools import lru_cache

import numpy as np

SAE_J1850 = (0x1D, 0xFF, 0xFF)  # (poly, init, xorout): the contract's E2E CRC


def crc8_table(poly: int) -> tuple[int, ...]:
    """The 256 entries of an MSB-first CRC-8 of polynomial ``poly`` (without its x^8 term)."""
    if not 0 < poly <= 0xFF:
        raise ValueError(f"a CRC-8 polynomial is 0x01..0xFF (without x^8), got {poly!r}")
    return _table(8, poly, False)


def crc8_run(table: tuple[int, ...], crc: int, data: bytes | bytearray | memoryview | tuple[int, ...]) -> int:
    """An MSB-first CRC-8's register after ``data``, from ``crc`` (no final XOR): the one loop every
    CRC-8 here runs (:func:`crc8`, the E2E CRC over an ID and a payload)."""
    for b in data:
        crc = table[crc ^ b]
    return crc


def crc8(data: bytes | bytearray | memoryview, poly: int, init: int, xorout: int) -> int:
    """The CRC-8 of ``data`` (MSB first) of polynomial ``poly``, initial value ``init`` and final XOR
    ``xorout``."""
    return crc8_run(crc8_table(poly), init & 0xFF, data) ^ (xorout & 0xFF)


def crc8_many(rows: np.ndarray, poly: int, init: int | np.ndarray, xorout: int) -> np.ndarray:
    """:func:`crc8` of every row of ``rows`` (m, n) uint8 at once, (m,) uint8; ``init`` one value or
    a register per row (a prefix already run: :func:`crc8_run`)."""
    table = np.array(crc8_table(poly), dtype=np.uint8)
    crc = np.broadcast_to(np.asarray(init, dtype=np.uint8), rows.shape[:1]).copy()
    for b in range(rows.shape[1]):
        crc = table[crc ^ rows[:, b]]
    out: np.ndarray = crc ^ np.uint8(xorout & 0xFF)
    return out


ZLIB_POLY = 0x04C11DB7  # the polynomial zlib's crc32 (CRC-32/ISO-HDLC) computes in C, reflected
_REV8 = bytes(int(f"{b:08b}"[::-1], 2) for b in range(256))  # each byte's bits reversed


def _reflect32(value: int) -> int:
    return int.from_bytes(value.to_bytes(4, "big").translate(_REV8), "little")


def _reflect(value: int, width: int) -> int:
    out = 0
    for _ in range(width):
        out = (out << 1) | (value & 1)
        value >>= 1
    return out


@lru_cache(maxsize=32)
def _table(width: int, poly: int, refin: bool) -> tuple[int, ...]:
    """The 256 entries of a table-driven CRC of ``width`` bits: MSB first, or for a reflected input
    the reflected algorithm's (poly reflected, shifting right)."""
    mask = (1 << width) - 1
    table = []
    if refin:
        rpoly = _reflect(poly, width)
        for byte in range(256):
            crc = byte
            for _ in range(8):
                crc = (crc >> 1) ^ rpoly if crc & 1 else crc >> 1
            table.append(crc & mask)
    else:
        top = 1 << (width - 1)
        for byte in range(256):
            crc = byte << (width - 8)
            for _ in range(8):
                crc = ((crc << 1) ^ poly) & mask if crc & top else (crc << 1) & mask
            table.append(crc)
    return tuple(table)


class Crc:
    """A CRC of 8, 16 or 32 bits by the catalogue's parameters (Williams' model, as RevEng names them).

    Parameters
    ----------
    width : int
        8, 16 or 32.
    poly : int
        The polynomial without its top term.
    init, xorout : int
        The register's initial value and the final XOR.
    refin, refout : bool
        Bytes taken LSB first; the register reflected before the final XOR.

    >>> hex(Crc(32, 0x04C11DB7, 0xFFFFFFFF, 0).compute(b"123456789"))  # CRC-32/MPEG-2
    '0x376e6e7'
    >>> hex(Crc(32, 0x04C11DB7, 0xFFFFFFFF, 0xFFFFFFFF, True, True).compute(b"123456789"))  # CRC-32/ISO-HDLC
    '0xcbf43926'
    >>> hex(Crc(16, 0x1021, 0xFFFF, 0).compute(b"123456789"))  # CRC-16/IBM-3740 (CCITT-FALSE)
    '0x29b1'
    """

    def __init__(
        self, width: int, poly: int, init: int, xorout: int, refin: bool = False, refout: bool = False
    ) -> None:
        if width not in (8, 16, 32):
            raise ValueError(f"a CRC's width is 8, 16 or 32 bits, got {width!r}")
        mask = (1 << width) - 1
        for name, v in (("poly", poly), ("init", init), ("xorout", xorout)):
            if not 0 <= v <= mask:
                raise ValueError(f"CRC-{width} {name} must be 0..{mask:#x}, got {v!r}")
        if poly & 1 == 0:
            raise ValueError(f"a CRC polynomial has its x^0 term (an odd value), got {poly:#x}")
        self.width, self.poly, self.init, self.xorout = width, poly, init, xorout
        self.refin, self.refout = refin, refout
        self._table = _table(width, poly, refin)

    def compute(self, data: bytes | bytearray | memoryview) -> int:
        """The CRC of ``data``. A 32-bit CRC of zlib's polynomial is zlib's, in C: reflected input is
        its own, an MSB-first one is the reflected CRC of the bytes bit-reversed, read back reversed."""
        if self.width == 32 and self.poly == ZLIB_POLY:
            if self.refin:
                reg = zlib.crc32(data, _reflect32(self.init) ^ 0xFFFFFFFF) ^ 0xFFFFFFFF
                return (reg if self.refout else _reflect32(reg)) ^ self.xorout
            reg = zlib.crc32(bytes(data).translate(_REV8), _reflect32(self.init) ^ 0xFFFFFFFF) ^ 0xFFFFFFFF
            return (_reflect32(reg) if not self.refout else reg) ^ self.xorout
        return self._compute_table(data)

    def _compute_table(self, data: bytes | bytearray | memoryview) -> int:
        """The CRC of ``data`` by the table, byte by byte (any width and polynomial)."""
        table, w = self._table, self.width
        mask = (1 << w) - 1
        if self.refin:
            crc = _reflect(self.init, w)
            for b in data:
                crc = table[(crc ^ b) & 0xFF] ^ (crc >> 8)
            if not self.refout:
                crc = _reflect(crc, w)
        else:
            crc, shift = self.init, w - 8
            for b in data:
                crc = table[((crc >> shift) ^ b) & 0xFF] ^ ((crc << 8) & mask)
            if self.refout:
                crc = _reflect(crc, w)
        return crc ^ self.xorout
