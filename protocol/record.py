"""Record a bus to candump ``.log``, ``.asc`` or ``.blf`` (python-can's writers), and replay a file.

:func:`record` records through a ``Notifier`` until the duration, the count, a stop request or a lost
link (``sdins record`` is its command line, :mod:`sdins.tools.commands.record`); :func:`replay` yields
a file's frames with their original timing or as fast as possible.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path

import can

from .progress import Progress
from .slcan import LinkLostError

SUFFIXES = (".log", ".asc", ".blf")
FLUSH_S = 0.5  # a text recording's lines are flushed this often


def _check_suffix(path: Path) -> None:
    if path.suffix.lower() not in SUFFIXES:
        raise ValueError(f"{path}: expected a {', '.join(SUFFIXES)} file, got {path.suffix or 'no suffix'!r}")


class _Counter(can.Listener):
    """Counts frames, ends the recording at ``limit``, and on a lost link (python-can's Notifier
    ends its thread on an error no listener handles, with a traceback, and the recording would hang)."""

    def __init__(self, limit: int | None, end_id: int | None = None) -> None:
        self.count = 0
        self.limit = limit
        self.end_id = end_id
        self.end_of_stream = False
        self.done = threading.Event()
        self.link_lost: str | None = None
        self.errors = 0

    def on_message_received(self, msg: can.Message) -> None:
        self.count += 1
        self.errors = 0
        if self.limit is not None and self.count >= self.limit:
            self.done.set()
        if self.end_id is not None and msg.arbitration_id == self.end_id and not msg.is_extended_id:
            self.end_of_stream = True  # the emulator's last frame: the run is whole (its link closes next)
            self.done.set()

    def on_error(self, exc: Exception) -> None:
        self.errors += 1
        if isinstance(exc, LinkLostError) or self.errors >= 20:  # 20 in a row: 0.2 s of a dead reader
            self.link_lost = str(exc)
            self.done.set()
        time.sleep(0.01)


def _flush(writer: can.Listener) -> None:
    """A text writer's lines onto the disk (a killed recorder keeps what it had; a reader sees them)."""
    f = getattr(writer, "file", None)
    if f is not None and not isinstance(writer, can.BLFWriter):  # (a BLF container is written whole)
        f.flush()


def record(
    bus: can.BusABC,
    out: str | Path,
    *,
    duration_s: float | None = None,
    count: int | None = None,
    progress: Progress | None = None,
    stop: threading.Event | None = None,
    link: list[str] | None = None,
    until_end_of_stream: bool = False,
    ended: list[str] | None = None,
) -> int:
    """Record frames from ``bus`` into ``out`` until ``duration_s``, ``count``, ``stop``, Ctrl-C, a
    lost link (its reason appended to ``link`` when given) or, with ``until_end_of_stream``, the
    emulator's ``EMU_EndOfStream`` (recorded; ``"end_of_stream"`` appended to ``ended``).

    Returns
    -------
    int
        Frames written.
    """
    out = Path(out)
    _check_suffix(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    end_id = None
    if until_end_of_stream:
        from .codec import Codec

        end_id = Codec.load()["EMU_EndOfStream"].frame_id
    counter = _Counter(count, end_id)
    writer = can.Logger(str(out))
    notifier = can.Notifier(bus, [writer, counter], timeout=0.05)
    start = time.monotonic()
    flushed = start
    try:
        while not counter.done.wait(0.05):
            if time.monotonic() - flushed >= FLUSH_S:  # a text recording is on disk within FLUSH_S
                flushed = time.monotonic()
                _flush(writer)
            if duration_s is not None and time.monotonic() - start >= duration_s:
                break
            if stop is not None and stop.is_set():
                break
            if progress is not None:
                progress.show(f"recording {out.name}: {counter.count} frames, {time.monotonic() - start:.0f} s")
    finally:
        notifier.stop(timeout=1.0)  # stops its listeners too: the writer is flushed and closed
        if progress is not None:
            progress.show(f"recorded {counter.count} frames into {out}" + " " * 10)
            progress.end()
    if counter.end_of_stream and ended is not None:
        ended.append("end_of_stream")
    elif counter.link_lost is not None and link is not None:
        link.append(counter.link_lost)
    return counter.count


def replay(path: str | Path, *, realtime: bool = False) -> Iterator[can.Message]:
    """The frames of a recording, in order; with ``realtime`` paced by their original timestamps."""
    path = Path(path)
    _check_suffix(path)
    if not path.exists():
        raise ValueError(f"{path}: no such recording")
    reader = can.LogReader(str(path))
    frames: Iterator[can.Message] = (
        iter(can.MessageSync(reader, timestamps=True, skip=3600.0)) if realtime else iter(reader)
    )
    n = 0
    while True:
        try:
            msg = next(frames)
        except StopIteration:
            return
        except (ValueError, IndexError, KeyError, TypeError) as exc:  # python-can's parsers on a bad line
            raise ValueError(f"{path}: not a valid {path.suffix} recording after frame {n} ({exc})") from None
        n += 1
        yield msg
