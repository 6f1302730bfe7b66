"""AUTOSAR E2E profile 1, data-ID mode "both": CRC-8/SAE-J1850 and a 4-bit alive counter.

The CRC (poly 0x1D, init 0xFF, xorout 0xFF, not reflected) runs over the 11-bit CAN ID as two bytes,
little-endian, then the payload bytes without the CRC byte (byte 0). The counter counts 0..14 and then
0 again (15 is never sent).

>>> hex(crc8_sae_j1850(b"123456789"))
'0x4b'
>>> r = E2EReceiver(max_delta_counter=3)
>>> [r.check(0x100, c).name for c in (0, 1, 1, 3, 14)]
['OK', 'OK', 'REPEATED', 'OK_SOME_LOST', 'WRONG_SEQUENCE']
"""

from __future__ import annotations

import enum
from collections import Counter as _Tally

from .contract import COUNTER_MODULO  # alive counter 0..14 (the DBC's Counter range)
from .crc import SAE_J1850, crc8, crc8_run, crc8_table

CRC_POLY, CRC_INIT, CRC_XOROUT = SAE_J1850
CRC_TABLE = crc8_table(CRC_POLY)


def crc8_sae_j1850(data: bytes | bytearray | memoryview, init: int = CRC_INIT) -> int:
    """CRC-8/SAE-J1850 of ``data`` (:func:`sdins.protocol.crc.crc8`; with ``init`` to continue a running CRC)."""
    return crc8(data, CRC_POLY, init, CRC_XOROUT)


def e2e_crc(frame_id: int, payload: bytes | bytearray | memoryview) -> int:
    """The profile-1 CRC of a frame: over ID low byte, ID high byte, then ``payload[1:]``.

    Parameters
    ----------
    frame_id : int
        11-bit CAN identifier (the data ID).
    payload : bytes
        The whole frame payload; byte 0 (the CRC itself) is skipped.
    """
    crc = id_register(frame_id)
    return crc8_run(CRC_TABLE, crc, memoryview(payload)[1:]) ^ CRC_XOROUT


def id_register(frame_id: int) -> int:
    """The CRC's register after the data ID's two bytes (low, high): where a frame's payload starts."""
    return crc8_run(CRC_TABLE, CRC_INIT, (frame_id & 0xFF, (frame_id >> 8) & 0xFF))


class E2EStatus(enum.IntEnum):
    """Receiver classification of one protected frame (after AUTOSAR E2E_P01CheckStatusType)."""

    OK = 0
    REPEATED = 1
    OK_SOME_LOST = 2
    WRONG_SEQUENCE = 3
    WRONG_CRC = 4


class E2ESender:
    """Per-message alive counters of a sender.

    >>> s = E2ESender()
    >>> [s.next(0x100) for _ in range(16)][-2:]
    [14, 0]
    """

    def __init__(self) -> None:
        self._next: dict[int, int] = {}

    def next(self, frame_id: int) -> int:
        """The counter for the next frame of ``frame_id``."""
        c = self._next.get(frame_id, 0)
        self._next[frame_id] = (c + 1) % COUNTER_MODULO
        return c

    def reset(self) -> None:
        """Counters back to 0 (an IMU restart)."""
        self._next.clear()


class E2EReceiver:
    """Per-message counter check and class counts.

    Parameters
    ----------
    max_delta_counter : int
        Largest counter jump (modulo 15) still taken as OK_SOME_LOST; larger is WRONG_SEQUENCE.
        After a WRONG_SEQUENCE the receiver resynchronises on the frame's counter.
    """

    def __init__(self, max_delta_counter: int = 7) -> None:
        if not 1 <= max_delta_counter <= COUNTER_MODULO - 1:
            raise ValueError(f"max_delta_counter must be in 1..14, got {max_delta_counter!r}")
        self.max_delta_counter = max_delta_counter
        self._last: dict[int, int] = {}
        self.counts: _Tally[E2EStatus] = _Tally()
        self.lost = 0  # frames missed, from OK_SOME_LOST jumps

    def check(self, frame_id: int, counter: int, crc_ok: bool = True) -> E2EStatus:
        """Classify one frame of ``frame_id`` with alive ``counter``; counts it."""
        if not crc_ok:
            status = E2EStatus.WRONG_CRC
        elif not 0 <= counter < COUNTER_MODULO:
            status = E2EStatus.WRONG_SEQUENCE  # 15 is never sent
        else:
            last = self._last.get(frame_id)
            if last is None:
                status = E2EStatus.OK
            else:
                delta = (counter - last) % COUNTER_MODULO
                if delta == 0:
                    status = E2EStatus.REPEATED
                elif delta == 1:
                    status = E2EStatus.OK
                elif delta <= self.max_delta_counter:
                    status = E2EStatus.OK_SOME_LOST
                    self.lost += delta - 1
                else:
                    status = E2EStatus.WRONG_SEQUENCE
            if status is not E2EStatus.REPEATED:
                self._last[frame_id] = counter
        self.counts[status] += 1
        return status

    def reset(self, frame_id: int | None = None) -> None:
        """Forget the last counter (of one message, or of all): the next frame is OK."""
        if frame_id is None:
            self._last.clear()
        else:
            self._last.pop(frame_id, None)
