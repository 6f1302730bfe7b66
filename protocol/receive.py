"""The receive classifier: every frame, whatever it is, lands in exactly one counted class.

>>> from sdins.protocol.codec import Codec
>>> rx = ReceiveClassifier(Codec.load())
>>> frame = rx.codec.encode_frame("IMU_Status", {"Fault": 0, "GyroSaturated": 0, "AccelSaturated": 0,
...     "Restarted": 0, "SampleIndex": 7, "SamplePeriod": 0.01}, counter=0)
>>> rx.classify(frame).frame_class.name
'OK'
>>> rx.classify(can.Message(arbitration_id=0x7FF, data=bytes(8), is_extended_id=False)).frame_class.name
'UNKNOWN_ID'
>>> rx.total, rx.counts[FrameClass.OK]
(2, 1)
"""

from __future__ import annotations

import enum
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass

import can

from .codec import Codec, Value
from .e2e import E2EReceiver, E2EStatus
from .errors import UnknownIdError, WrongDlcError, WrongFrameTypeError


class FrameClass(enum.IntEnum):
    """The class of a received frame. The first five are E2E profile-1 classes of protected frames
    (same values as :class:`protocol.e2e.E2EStatus`)."""

    OK = 0
    REPEATED = 1
    OK_SOME_LOST = 2
    WRONG_SEQUENCE = 3
    WRONG_CRC = 4
    UNPROTECTED = 5  # a valid frame of a message without E2E (the EMU_* side channel)
    UNKNOWN_ID = 6
    WRONG_DLC = 7
    WRONG_FRAME_TYPE = 8  # remote, error, CAN FD, or extended-ID frame
    MALFORMED = 9  # anything else that could not be read (never expected)

    @property
    def accepted(self) -> bool:
        """Whether the frame's values are usable (OK, OK_SOME_LOST, UNPROTECTED)."""
        return self in _ACCEPTED


_ACCEPTED = frozenset({FrameClass.OK, FrameClass.OK_SOME_LOST, FrameClass.UNPROTECTED})
_FROM_E2E = {s: FrameClass[s.name] for s in E2EStatus}
_FROM_ERROR = {
    UnknownIdError: FrameClass.UNKNOWN_ID,
    WrongDlcError: FrameClass.WRONG_DLC,
    WrongFrameTypeError: FrameClass.WRONG_FRAME_TYPE,
}


@dataclass(frozen=True, slots=True)
class Received:
    """One classified frame; ``values`` only when the class is accepted."""

    frame_class: FrameClass
    message: str | None
    values: dict[str, Value] | None
    timestamp: float
    error: str | None = None


class ReceiveClassifier:
    """Strict decode plus E2E classification, with counts per class and per message.

    Parameters
    ----------
    codec : Codec
    max_delta_counter : int
        See :class:`protocol.e2e.E2EReceiver`.
    """

    def __init__(self, codec: Codec | None = None, max_delta_counter: int = 7) -> None:
        self.codec = codec if codec is not None else Codec.load()
        self.e2e = E2EReceiver(max_delta_counter)
        self.counts: Counter[FrameClass] = Counter()
        self.per_message: dict[str, Counter[FrameClass]] = {}
        self.last_error: str | None = None

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    @property
    def rejected(self) -> int:
        """Frames whose values were not used (everything but OK, OK_SOME_LOST, UNPROTECTED)."""
        return self.total - sum(self.counts[c] for c in _ACCEPTED)

    def classify(self, msg: can.Message) -> Received:
        """Classify and count one frame. Never raises for any frame content."""
        name: str | None = None
        try:
            codec = self.codec.check_frame(msg)
            name = codec.name
            data = bytes(msg.data)
            values = codec._decode(data)
            if codec.e2e:
                status = self.e2e.check(codec.frame_id, int(values["Counter"]), codec.crc_ok(data))
                cls = _FROM_E2E[status]
            else:
                cls = FrameClass.UNPROTECTED
            result = Received(cls, name, values if cls.accepted else None, msg.timestamp)
        except (UnknownIdError, WrongDlcError, WrongFrameTypeError) as exc:
            cls = _FROM_ERROR[type(exc)]
            if cls is FrameClass.WRONG_DLC:  # a known message with a bad length: count it there too
                name = self.codec.by_id[msg.arbitration_id].name
            result = Received(cls, name, None, getattr(msg, "timestamp", 0.0), str(exc))
        except Exception as exc:  # a frame object python-can itself could not have made; still counted
            cls = FrameClass.MALFORMED
            result = Received(cls, name, None, 0.0, f"{type(exc).__name__}: {exc}")
        self.counts[cls] += 1
        if name is not None:
            self.per_message.setdefault(name, Counter())[cls] += 1
        if result.error is not None:
            self.last_error = result.error
        return result

    def reset_sequence(self) -> None:
        """Forget every alive counter (after an IMU restart the next frames are OK)."""
        self.e2e.reset()

    def summary(self) -> dict[str, int]:
        """Counts by class name, every class present (zeros included)."""
        return {c.name: self.counts[c] for c in FrameClass}

    def counters(self, also_rejected: int = 0) -> tuple[int, int, int, int]:
        """What ``ERECT_Status`` and ``ERECT_Counters`` report: (rejected, plus ``also_rejected`` that
        the receiver refused before classifying; wrong CRC; wrong sequence; lost by the alive counters)."""
        c = self.counts
        return self.rejected + also_rejected, c[FrameClass.WRONG_CRC], c[FrameClass.WRONG_SEQUENCE], self.e2e.lost


def rejected_of(summary: Mapping[str, int]) -> int:
    """The frames refused, of a :meth:`ReceiveClassifier.summary` (its counts by class name): every
    class but OK, OK_SOME_LOST and UNPROTECTED.

    >>> rejected_of({"OK": 10, "WRONG_CRC": 2, "UNPROTECTED": 1, "REPEATED": 1})
    3
    """
    accepted = {c.name for c in _ACCEPTED}
    return sum(n for name, n in summary.items() if name not in accepted)


def format_counts(counts: Mapping[str, object]) -> str:
    """Non-zero counts as ``OK 9601, UNPROTECTED 900`` (or ``none``).

    >>> format_counts({"OK": 3, "WRONG_CRC": 0, "UNPROTECTED": 1})
    'OK 3, UNPROTECTED 1'
    """
    text = ", ".join(f"{k} {v}" for k, v in counts.items() if v)
    return text or "none"
