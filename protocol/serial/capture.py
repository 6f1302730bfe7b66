"""A serial line's bytes recorded with their times, and replayed: what ``--record-input`` writes and
``--replay`` reads for a serial IMU.

Two forms:

- ``.sdser``: this package's, the bytes of each read with the time it was read (so a replay sees the
  arrivals a live run saw: the arrival clock's input). The file is a header line
  ``SDINS-SERIAL 1 <baud>\\n``, then records of ``<d I`` (time, s since the epoch, float64 little-endian;
  length, uint32) followed by that many bytes. A record cut short at the end (a recorder killed
  mid-write) is dropped, and said so (:attr:`CaptureReader.cut_short`).
- ``.bin`` (or ``.raw``): the bytes only, as ``cat /dev/ttyUSB0 > file`` or a logic analyser keeps
  them. Their times are the stream's: an IMU sends ``bytes_per_s`` on average (its datagram's
  length times its rate), so byte ``i`` is taken to arrive ``(i + 1) / bytes_per_s`` s after the
  start (without it, at the line's rate: ``(i + 1) * 10 / baud``, 8N1), read in chunks of
  :data:`RAW_CHUNK` bytes.

>>> import tempfile, os
>>> path = os.path.join(tempfile.mkdtemp(), "x.sdser")
>>> with CaptureWriter(path, 115200) as w:
...     w.write(b"\\x93abc", 10.0)
...     w.write(b"de", 10.5)
>>> [(t, d) for t, d in read_capture(path, 115200)]
[(10.0, b'\\x93abc'), (10.5, b'de')]
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path
from types import TracebackType

from .port import Chunk
from .profile import BITS_PER_BYTE_ON_THE_LINE

MAGIC = b"SDINS-SERIAL 1"
RECORD = struct.Struct("<dI")
TIMED_SUFFIXES = (".sdser",)
RAW_SUFFIXES = (".bin", ".raw")
SUFFIXES = TIMED_SUFFIXES + RAW_SUFFIXES
RAW_CHUNK = 64  # a raw capture's bytes are replayed in reads of this many (a UART's FIFO-sized reads)
MAX_RECORD = 1 << 24  # a longer record is not one (a file that is not a capture)


def check_capture_suffix(path: str | Path, what: str) -> None:
    """ValueError unless ``path`` ends in one of :data:`SUFFIXES`."""
    suffix = Path(path).suffix.lower()
    if suffix not in SUFFIXES:
        raise ValueError(
            f"{what} {path}: a serial IMU's recording is a .sdser, .bin or .raw file (.log, .asc and .blf are "
            f"CAN recordings), got {suffix or 'no suffix'!r}"
        )


class CaptureWriter:
    """Writes ``.sdser`` records (module docstring); flushes each read (a killed recorder keeps them)."""

    def __init__(self, path: str | Path, baud: int) -> None:
        if Path(path).suffix.lower() not in TIMED_SUFFIXES:
            raise ValueError(f"{path}: a recording of a serial line's reads is a .sdser file")
        self.path = Path(path)
        self._f = open(self.path, "wb")  # (closed by close(), or the context manager)
        self._f.write(MAGIC + f" {int(baud)}\n".encode("ascii"))
        self.records = 0
        self.bytes = 0

    def write(self, data: bytes, t: float) -> None:
        """One read: its bytes, read at ``t`` (s since the epoch)."""
        if not data:
            return
        self._f.write(RECORD.pack(t, len(data)))
        self._f.write(data)
        self._f.flush()
        self.records += 1
        self.bytes += len(data)

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> CaptureWriter:
        return self

    def __exit__(self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


class CaptureReader:
    """The reads of a capture, in order: ``(t, bytes)`` (module docstring).

    Parameters
    ----------
    path : path
    baud : int, bit/s
        A raw capture's line rate; a ``.sdser`` file says its own.
    bytes_per_s : float, optional
        A raw capture's bytes a second as the IMU sends them (its times; module docstring).

    Raises
    ------
    ValueError
        A missing file, another suffix, or a ``.sdser`` file without its header (named, one line).
    """

    def __init__(self, path: str | Path, baud: int, bytes_per_s: float | None = None) -> None:
        self.path = Path(path)
        self.bytes_per_s = bytes_per_s if bytes_per_s is not None else baud / BITS_PER_BYTE_ON_THE_LINE
        check_capture_suffix(path, "--replay")
        if not self.path.is_file():
            raise ValueError(f"--replay {path}: no such file")
        self.timed = self.path.suffix.lower() in TIMED_SUFFIXES
        self.baud = baud
        self.cut_short = 0  # a last record cut short (dropped)
        if self.timed:
            with open(self.path, "rb") as f:
                head = f.readline(64)
            parts = head.split()
            if not head.startswith(MAGIC) or len(parts) != 3 or not parts[2].isdigit():
                raise ValueError(
                    f"--replay {path}: not a serial recording (its first line is not '{MAGIC.decode()} <baud>')"
                )
            self.baud = int(parts[2])
            self._start = len(head)

    def __iter__(self) -> Iterator[Chunk]:
        with open(self.path, "rb") as f:
            if not self.timed:
                byte_s = 1.0 / self.bytes_per_s
                n = 0
                while chunk := f.read(RAW_CHUNK):
                    n += len(chunk)
                    yield Chunk(n * byte_s, chunk)
                return
            f.seek(self._start)
            while head := f.read(RECORD.size):
                if len(head) < RECORD.size:
                    self.cut_short += 1
                    return
                t, n = RECORD.unpack(head)
                if n > MAX_RECORD:
                    raise ValueError(f"--replay {self.path}: a record of {n} bytes at offset {f.tell() - RECORD.size}")
                data = f.read(n)
                if len(data) < n:
                    self.cut_short += 1
                    return
                yield Chunk(t, data)


def read_capture(path: str | Path, baud: int, bytes_per_s: float | None = None) -> Iterator[tuple[float, bytes]]:
    """The reads of a capture (:class:`CaptureReader`)."""
    return iter(CaptureReader(path, baud, bytes_per_s))
