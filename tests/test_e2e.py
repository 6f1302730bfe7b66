"""protocol.e2e: CRC-8/SAE-J1850 vectors and every E2E profile-1 receiver class."""

from __future__ import annotations

import pytest
from crccheck.crc import Crc8SaeJ1850

from sdins.protocol.e2e import COUNTER_MODULO, E2EReceiver, E2ESender, E2EStatus, crc8_sae_j1850, e2e_crc


def _crc_bitwise(data: bytes) -> int:
    """The CRC computed bit by bit from its definition (poly 0x1D, init 0xFF, xorout 0xFF)."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


# AUTOSAR SWS CRC Library, CRC8 SAE-J1850 example results.
AUTOSAR_VECTORS = [
    (bytes.fromhex("00000000"), 0x59),
    (bytes.fromhex("F20183"), 0x37),
    (bytes.fromhex("0FAA0055"), 0x79),
    (bytes.fromhex("00FF5511"), 0xB8),
    (bytes.fromhex("332255AABBCCDDEEFF"), 0xCB),
    (bytes.fromhex("926B55"), 0x8C),
    (bytes.fromhex("FFFFFFFF"), 0x74),
]


def test_check_value() -> None:
    assert crc8_sae_j1850(b"123456789") == 0x4B


@pytest.mark.parametrize(("data", "crc"), AUTOSAR_VECTORS)
def test_autosar_vectors(data: bytes, crc: int) -> None:
    assert crc8_sae_j1850(data) == crc
    assert _crc_bitwise(data) == crc
    assert Crc8SaeJ1850.calc(data) == crc


def test_frame_crc_worked_by_hand() -> None:
    # IMU_DeltaVelocity 0x100, counter 1, tag 1, DV = (1, 0, -490) counts: bytes 1..7 = 11 01 00 00 00 16 FE.
    # The CRC runs over ID low, ID high (00 01), then bytes 1..7; cantools decode of this very frame
    # printed CRC 89 = 0x59 in a recording.
    payload = bytes.fromhex("0011010000 0016FE".replace(" ", ""))
    assert e2e_crc(0x100, payload) == _crc_bitwise(bytes.fromhex("0001") + payload[1:]) == 0x59
    # ERECT_Status 0x203: data ID bytes 03 02
    payload = bytes.fromhex("00212D0000960000")
    assert e2e_crc(0x203, payload) == _crc_bitwise(bytes.fromhex("0302") + payload[1:]) == 0xE3
    # byte 0 never enters its own CRC
    assert e2e_crc(0x203, b"\xff" + payload[1:]) == e2e_crc(0x203, payload)


def test_sender_counts_0_to_14_then_wraps_per_message() -> None:
    s = E2ESender()
    seq = [s.next(0x100) for _ in range(31)]
    assert seq[:15] == list(range(15)) and seq[15] == 0 and seq[30] == 0
    assert 15 not in seq
    assert s.next(0x101) == 0  # independent per message
    s.reset()
    assert s.next(0x100) == 0


@pytest.mark.parametrize(
    ("counters", "expected"),
    [
        ([0, 1, 2], ["OK", "OK", "OK"]),
        ([13, 14, 0, 1], ["OK", "OK", "OK", "OK"]),  # wrap 14 -> 0 is a step of one
        ([5, 5], ["OK", "REPEATED"]),
        ([14, 14, 0], ["OK", "REPEATED", "OK"]),  # a repeat does not move the reference
        ([3, 5], ["OK", "OK_SOME_LOST"]),
        ([13, 1], ["OK", "OK_SOME_LOST"]),  # 13 -> 1 across the wrap: delta 3
        ([0, 7], ["OK", "OK_SOME_LOST"]),  # delta 7 = max_delta_counter
        ([0, 8], ["OK", "WRONG_SEQUENCE"]),  # delta 8 > 7
        ([0, 8, 9], ["OK", "WRONG_SEQUENCE", "OK"]),  # resynchronised on the wrong frame
        ([10, 2], ["OK", "OK_SOME_LOST"]),  # 10 -> 2 across the wrap: (2 - 10) mod 15 = 7
        ([10, 3], ["OK", "WRONG_SEQUENCE"]),  # (3 - 10) mod 15 = 8
        ([2, 15], ["OK", "WRONG_SEQUENCE"]),  # 15 is never a valid counter
    ],
)
def test_receiver_classes(counters: list[int], expected: list[str]) -> None:
    r = E2EReceiver(max_delta_counter=7)
    assert [r.check(0x100, c).name for c in counters] == expected


def test_wrong_crc_is_counted_and_does_not_move_the_reference() -> None:
    r = E2EReceiver()
    assert r.check(0x100, 0) is E2EStatus.OK
    assert r.check(0x100, 1, crc_ok=False) is E2EStatus.WRONG_CRC
    assert r.check(0x100, 1) is E2EStatus.OK
    assert r.counts[E2EStatus.WRONG_CRC] == 1 and r.counts[E2EStatus.OK] == 2


def test_lost_frames_are_counted_and_messages_are_independent() -> None:
    r = E2EReceiver(max_delta_counter=7)
    for c in (0, 4, 5):  # 3 frames lost between 0 and 4
        r.check(0x100, c)
    assert r.lost == 3
    assert r.check(0x101, 9) is E2EStatus.OK  # first frame of another message
    r.reset(0x100)
    assert r.check(0x100, 11) is E2EStatus.OK


def test_max_delta_counter_is_validated() -> None:
    with pytest.raises(ValueError, match="max_delta_counter"):
        E2EReceiver(max_delta_counter=COUNTER_MODULO)
