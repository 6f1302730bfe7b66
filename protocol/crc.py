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

from functools import lru_cache

SAE_J1850 = (0x1D, 0xFF, 0xFF)  # (poly, init, xorout): the contract's E2E CRC


@lru_cache(maxsize=16)
def crc8_table(poly: int) -> tuple[int, ...]:
    """The 256 entries of an MSB-first CRC-8 of polynomial ``poly`` (without its x^8 term)."""
    if not 0 < poly <= 0xFF:
        raise ValueError(f"a CRC-8 polynomial is 0x01..0xFF (without x^8), got {poly!r}")
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


def crc8(data: bytes | bytearray | memoryview, poly: int, init: int, xorout: int) -> int:
    """The CRC-8 of ``data`` (MSB first) of polynomial ``poly``, initial value ``init`` and final XOR
    ``xorout``."""
    table = crc8_table(poly)
    crc = init & 0xFF
    for b in data:
        crc = table[crc ^ b]
    return crc ^ (xorout & 0xFF)
