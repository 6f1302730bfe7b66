"""A serial line in the live loop and the replay: its reader on a thread (:class:`ByteNotifier`, as a
python-can ``Notifier`` gives frames), ``--record-input`` of its reads, and its recordings read back."""

from __future__ import annotations

import threading
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import can

from sdins.protocol.serial.port import Chunk

if TYPE_CHECKING:
    from .service import ErectionService


class ByteNotifier:
    """A serial line's reader on its own thread: each read's ``(time, bytes)`` to the listeners, as a
    python-can ``Notifier`` gives frames (one way); a read that fails goes to their ``on_error``.

    Parameters
    ----------
    reader : SerialReader
        What :meth:`~sdins.protocol.serial.port.SerialReader.read` returns the bytes of.
    listeners : list of can.Listener
    """

    def __init__(self, reader: Any, listeners: list[can.Listener]) -> None:
        self.reader = reader
        self.listeners = listeners
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="serial-reader", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, t = self.reader.read()
            except Exception as exc:  # (the listeners count it, notice a lost link, back off)
                for listener in self.listeners:
                    if type(listener).on_error is not can.Listener.on_error:  # (its own: the base raises)
                        listener.on_error(exc)
                continue
            if data:
                for listener in self.listeners:
                    listener.on_message_received(Chunk(t, data))  # type: ignore[arg-type]

    def stop(self, timeout: float = 1.0) -> None:
        self._stop.set()
        self._thread.join(timeout)


class CaptureListener(can.Listener):
    """``--record-input`` of a serial line: each read to a ``.sdser`` file."""

    def __init__(self, path: str, baud: int) -> None:
        from sdins.protocol.serial.capture import CaptureWriter

        self.writer = CaptureWriter(path, baud)

    def on_message_received(self, msg: tuple[float, bytes]) -> None:  # type: ignore[override]
        t, data = msg
        self.writer.write(data, t)

    def stop(self) -> None:
        self.writer.close()


def is_serial_link(bus: object) -> bool:
    from sdins.protocol.serial.port import SerialReader

    return isinstance(bus, SerialReader)


def is_serial_capture(path: str | Path) -> bool:
    """True for a serial line's recording (``.sdser``, ``.bin``, ``.raw``: :mod:`sdins.protocol.serial.capture`)."""
    from sdins.protocol.serial.capture import SUFFIXES as SERIAL_SUFFIXES

    return Path(path).suffix.lower() in SERIAL_SUFFIXES


def serial_capture(service: ErectionService, path: str | Path) -> Iterable[tuple[float, bytes]]:
    """A serial recording's reads, for ``service``'s serial feed (a raw one timed as the profile's
    datagrams at its rate come).

    Raises
    ------
    ValueError
        When the service's feed is not a serial profile, or the file is not a recording.
    """
    from sdins.protocol.serial.capture import CaptureReader
    from sdins.protocol.serial.profile import SerialProfile

    p = service.feed.profile if service.feed is not None else None
    if not isinstance(p, SerialProfile):
        raise ValueError(f"--replay {path}: a serial line's recording needs a serial --feed (stim300, ...)")
    return CaptureReader(path, p.baud, bytes_per_s=p.layout.length * p.rate_hz)
