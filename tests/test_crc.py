"""protocol/crc.py: the one CRC-8 against the catalogue's check values and a bit-at-a-time reference."""

from __future__ import annotations

import numpy as np
import pytest

from sdins.protocol.crc import SAE_J1850, crc8, crc8_table
from sdins.protocol.e2e import crc8_sae_j1850

CHECK = b"123456789"  # the catalogue's check input


def _bitwise(data: bytes, poly: int, init: int, xorout: int) -> int:
    """The CRC as its definition reads: each message bit shifted through the register (MSB first)."""
    reg = init
    for byte in data:
        for i in range(7, -1, -1):
            top = ((reg >> 7) ^ (byte >> i)) & 1
            reg = ((reg << 1) & 0xFF) ^ (poly if top else 0)
    return reg ^ xorout


@pytest.mark.parametrize(
    ("name", "params", "check"),
    [  # check values of the catalogue of parametrised CRC algorithms (CRC RevEng)
        ("CRC-8/SAE-J1850", (0x1D, 0xFF, 0xFF), 0x4B),
        ("CRC-8/SMBUS", (0x07, 0x00, 0x00), 0xF4),
        ("CRC-8/AUTOSAR", (0x2F, 0xFF, 0xFF), 0xDF),
        ("CRC-8/I-432-1", (0x07, 0x00, 0x55), 0xA1),
    ],
)
def test_catalogue_check_values(name: str, params: tuple[int, int, int], check: int) -> None:
    assert crc8(CHECK, *params) == check, name
    assert _bitwise(CHECK, *params) == check, name  # the reference agrees with the catalogue too


def test_the_table_gives_the_bitwise_crc_for_random_data_and_parameters() -> None:
    rng = np.random.default_rng(7)
    for _ in range(300):
        data = rng.integers(0, 256, int(rng.integers(0, 12))).astype(np.uint8).tobytes()
        poly, init, xorout = (int(v) for v in rng.integers(0, 256, 3))
        poly = poly or 1
        assert crc8(data, poly, init, xorout) == _bitwise(data, poly, init, xorout), (data.hex(), poly, init, xorout)


def test_the_contracts_crc_is_sae_j1850() -> None:
    assert SAE_J1850 == (0x1D, 0xFF, 0xFF)
    assert crc8_sae_j1850(CHECK) == crc8(CHECK, *SAE_J1850) == 0x4B


def test_a_polynomial_that_is_no_byte_is_refused() -> None:
    for poly in (0, 0x100, -1):
        with pytest.raises(ValueError, match="CRC-8 polynomial"):
            crc8_table(poly)
