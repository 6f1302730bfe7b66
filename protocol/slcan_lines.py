"""SLCAN (Lawicel) lines, the format alone: a frame to its ASCII line and back, strictly, and bytes
split into lines with bounded memory. Both sides use it: the host's bus (:mod:`protocol.slcan`) and
the adapter's (:mod:`protocol.pty_slcan`).

>>> parse_line(b"t1002AB01")
can.Message(timestamp=0.0, arbitration_id=0x100, is_extended_id=False, dlc=2, data=[0xab, 0x1])
>>> [str(parse_line(x)) for x in (b"t1002AB0", b"t10\\xff2AB01", b"z")]
['bad_length', 'non_ascii', 'ack']
>>> frame_to_line(parse_line(b"T1234567881122334455667788"))
b'T1234567881122334455667788\\r'
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from can import Message
from can.util import dlc2len, len2dlc

#: SLCAN bit-rate commands (``S0`` .. ``S8``), bit/s -> digit
BITRATE_CODES = {
    10_000: "0",
    20_000: "1",
    50_000: "2",
    100_000: "3",
    125_000: "4",
    250_000: "5",
    500_000: "6",
    800_000: "7",
    1_000_000: "8",
}
MAX_LINE = 1 + 8 + 1 + 2 * 64 + 4  # the longest line: an extended FD frame of 64 bytes with a timestamp
_HEX = frozenset(b"0123456789abcdefABCDEF")
_STD = {
    ord("t"): (False, False, False),
    ord("r"): (False, True, False),
    ord("d"): (False, False, True),
    ord("b"): (False, False, True),
}  # kind -> (extended, remote, fd)
_EXT = {
    ord("T"): (True, False, False),
    ord("R"): (True, True, False),
    ord("D"): (True, False, True),
    ord("B"): (True, False, True),
}
_REPLIES = frozenset(b"VvNFI")  # version, serial number, status flags, info: replies to commands


def frame_to_line(msg: Message) -> bytes:
    """One frame as an SLCAN line, ``\\r`` terminated (``t``/``T`` data, ``r``/``R`` remote,
    ``d``/``D``/``b``/``B`` CAN FD).

    >>> frame_to_line(Message(arbitration_id=0x100, data=b"\\x01\\xab", is_extended_id=False))
    b't100201AB\\r'
    """
    ext = msg.is_extended_id
    head = f"{msg.arbitration_id:08X}" if ext else f"{msg.arbitration_id:03X}"
    if msg.is_remote_frame:
        return f"{'R' if ext else 'r'}{head}{msg.dlc:d}\r".encode()
    if msg.is_fd:
        kind = ("B" if ext else "b") if msg.bitrate_switch else ("D" if ext else "d")
        return f"{kind}{head}{len2dlc(len(msg.data)):X}{bytes(msg.data).hex().upper()}\r".encode()
    return f"{'T' if ext else 't'}{head}{len(msg.data):d}{bytes(msg.data).hex().upper()}\r".encode()


class LineKind(StrEnum):
    """What an SLCAN line is when it is not a frame (a ``str``: ``LineKind.ACK == "ack"``)."""

    ACK = "ack"  # an empty line, z/Z: the device's OK
    NAK = "nak"  # BEL: the device refused a command
    REPLY = "reply"  # V/N/F/I answers
    NON_ASCII = "non_ascii"  # noise, by kind
    OVERLONG = "overlong"
    BAD_HEX = "bad_hex"
    BAD_LENGTH = "bad_length"
    BAD_ID = "bad_id"
    BAD_DLC = "bad_dlc"
    UNKNOWN = "unknown"


def parse_line(line: bytes, timestamp: float = 0.0) -> Message | LineKind:
    """One SLCAN line (without its ``\\r``): a frame, or the :class:`LineKind` of what it is instead.

    Returns
    -------
    Message or LineKind
        The frame; or ``ACK``, ``NAK``, ``REPLY``; or a kind of noise (``NON_ASCII``, ``OVERLONG``,
        ``BAD_HEX``, ``BAD_LENGTH``, ``BAD_ID``, ``BAD_DLC``, ``UNKNOWN``).
    """
    n = len(line)
    if n == 0:
        return LineKind.ACK
    if n > MAX_LINE:
        return LineKind.OVERLONG
    if not line.isascii():
        return LineKind.NON_ASCII
    kind = line[0]
    spec = _STD.get(kind)
    if spec is not None:
        id_len = 3
    else:
        spec = _EXT.get(kind)
        if spec is None:
            if kind == 7:  # BEL
                return LineKind.NAK if n == 1 else LineKind.UNKNOWN
            if kind in (ord("z"), ord("Z")) and n == 1:
                return LineKind.ACK
            if kind in _REPLIES and (n == 1 or line[1:].isalnum()):
                return LineKind.REPLY
            return LineKind.UNKNOWN
        id_len = 8
    ext, remote, fd = spec
    head = 1 + id_len + 1
    if n < head or not _HEX.issuperset(line[1:]):
        return LineKind.BAD_LENGTH if n < head else LineKind.BAD_HEX
    can_id = int(line[1 : 1 + id_len], 16)
    if can_id > (0x1FFFFFFF if ext else 0x7FF):
        return LineKind.BAD_ID
    code = int(line[head - 1 : head], 16)
    if fd:
        size = dlc2len(code)
    elif code > 8:
        return LineKind.BAD_DLC
    else:
        size = 0 if remote else code
    body = n - head
    if body not in (2 * size, 2 * size + 4):  # optional 16-bit timestamp (Z1 mode) after the data
        return LineKind.BAD_LENGTH
    if remote:
        return Message(
            timestamp=timestamp, arbitration_id=can_id, is_extended_id=ext, is_remote_frame=True, dlc=code, check=False
        )
    return Message(
        timestamp=timestamp,
        arbitration_id=can_id,
        is_extended_id=ext,
        is_fd=fd,
        bitrate_switch=kind in (ord("b"), ord("B")),
        dlc=size,
        data=bytes.fromhex(line[head : head + 2 * size].decode("ascii")),
        check=False,
    )


@dataclass
class LineSplitter:
    """Bytes in, SLCAN lines out: split on ``\\r``, a stray ``\\n`` dropped. A run of more than
    :data:`MAX_LINE` bytes without ``\\r`` is one ``overlong`` noise line: dropped as it comes, up to the
    next ``\\r`` (memory stays bounded whatever the line delivers, however the port cuts it into reads).

    >>> s = LineSplitter()
    >>> s.feed(b"A" * 200), s.feed(b"AAAA\\rt1000\\r"), s.overlong
    ([], [b't1000'], 1)
    """

    buffer: bytearray = field(default_factory=bytearray)
    overlong: int = 0
    discarding: bool = False

    def feed(self, chunk: bytes) -> list[bytes]:
        if self.discarding:  # the rest of an overlong run, up to its \r
            end = chunk.find(b"\r")
            if end < 0:
                return []
            chunk = chunk[end + 1 :]
            self.discarding = False
        buf = self.buffer
        buf += chunk
        if b"\r" not in chunk:
            if len(buf) > MAX_LINE:
                self.overlong += 1
                self.discarding = True
                buf.clear()
            return []
        *lines, rest = bytes(buf).split(b"\r")
        if len(rest) > MAX_LINE:
            self.overlong += 1
            self.discarding = True
            rest = b""
        buf[:] = rest
        return [ln.replace(b"\n", b"") if b"\n" in ln else ln for ln in lines]
