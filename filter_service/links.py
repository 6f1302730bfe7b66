"""The links a live run reads, behind one interface: each pushes its items, with their times, to
:class:`ItemListener` s on a reader thread of its own, one way (as python-can's ``Notifier`` pushes frames
to its ``Listener`` s).

- :class:`CanLink`: a python-can bus (SocketCAN, SLCAN, the ``virtual`` bus, a UDP side channel). Its
  items are ``can.Message`` s, timed by the bus; python-can's ``Notifier`` reads it.
- :class:`SerialLink`: a serial line (:class:`~sdins.protocol.serial.port.SerialReader`). Its items are
  the line's reads, :class:`~sdins.protocol.serial.port.Chunk` s (the host's time, the bytes).

The run loops (:mod:`.live`) know only :class:`Link`; :func:`link_of` gives the one of a bus or a
reader. A link of a user's own needs ``start``, ``close``, ``recorder``, ``stats`` and ``kernel_drops``.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from typing import Protocol, TypeAlias

import can

from sdins.protocol.json_types import JsonObject
from sdins.protocol.serial.port import Chunk, SerialReader
from sdins.protocol.transport import kernel_drops, receive_buffer


class ItemListener(Protocol):
    """Pushed to by a link's reader, on its thread: each item, and each error of the reader."""

    def on_item(self, item: object) -> None:
        """One item of the link, with its time (a frame's ``timestamp``, a read's ``time_s``)."""
        ...

    def on_error(self, exc: Exception) -> None:
        """The reader failed (it reads on afterwards): count it, notice a lost link."""
        ...


class Reader(Protocol):
    """A link's reader, running."""

    def stop(self, timeout: float = 1.0) -> None:
        """Stop reading (the listeners stay: a recording is kept across reopened links)."""
        ...


class Recorder(ItemListener, Protocol):
    """A listener that writes what the link delivered to a file (``--record-input``)."""

    def close(self) -> None:
        """The file ended."""
        ...


class Link(Protocol):
    """What the run loops read: a link's items pushed to listeners, its counts, its end."""

    def start(self, listeners: Sequence[ItemListener]) -> Reader:
        """Read on a thread of the link's own, each item to ``listeners`` in order, until stopped."""
        ...

    def recorder(self, path: str) -> Recorder:
        """A listener that records the link's items to ``path`` in the link's own format."""
        ...

    def stats(self) -> JsonObject:
        """The link's own counts (an SLCAN or serial link's; a SocketCAN socket's kernel drops and
        receive buffer), empty when it keeps none."""
        ...

    def kernel_drops(self) -> int | None:
        """Frames the kernel dropped at a SocketCAN socket (None: not a socket)."""
        ...

    def close(self) -> None:
        """The link closed (a python-can bus shut down, a port closed)."""
        ...


def _own_stats(reader: object) -> JsonObject:
    as_dict = getattr(getattr(reader, "stats", None), "as_dict", None)
    return dict(as_dict()) if callable(as_dict) else {}


class _ToListener(can.Listener):
    """python-can's side of an :class:`ItemListener`: its frames and its reader's errors, passed on.
    Its ``stop`` (the Notifier's, at each stop) leaves the listener be."""

    def __init__(self, inner: ItemListener) -> None:
        self.inner = inner

    def on_message_received(self, msg: can.Message) -> None:
        self.inner.on_item(msg)

    def on_error(self, exc: Exception) -> None:
        self.inner.on_error(exc)

    def stop(self) -> None:
        pass


class _CanRecorder:
    """``--record-input`` of a CAN bus: python-can's ``Logger`` (the file's suffix picks its format)."""

    def __init__(self, path: str) -> None:
        self.logger = can.Logger(path)

    def on_item(self, item: object) -> None:
        if isinstance(item, can.Message):
            self.logger.on_message_received(item)

    def on_error(self, exc: Exception) -> None:
        pass

    def close(self) -> None:
        self.logger.stop()


class CanLink:
    """A python-can bus as a :class:`Link` (read by python-can's ``Notifier``)."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus

    def start(self, listeners: Sequence[ItemListener]) -> Reader:
        return can.Notifier(self.bus, [_ToListener(x) for x in listeners], timeout=0.05)

    def recorder(self, path: str) -> Recorder:
        return _CanRecorder(path)

    def stats(self) -> JsonObject:
        out = _own_stats(self.bus)
        drops = kernel_drops(self.bus)
        if drops is not None:
            out.update(kernel_drops=drops, receive_buffer_bytes=receive_buffer(self.bus))
        return out

    def kernel_drops(self) -> int | None:
        return kernel_drops(self.bus)

    def close(self) -> None:
        self.bus.shutdown()


class _LineReader:
    """A serial line's reader on its own thread: each read, a :class:`Chunk`, to the listeners; a read
    that fails to their ``on_error``."""

    def __init__(self, reader: SerialReader, listeners: Sequence[ItemListener]) -> None:
        self.reader = reader
        self.listeners = list(listeners)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="serial-reader", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, t = self.reader.read()
            except Exception as exc:  # (the listeners count it, notice a lost link, back off)
                for listener in self.listeners:
                    listener.on_error(exc)
                continue
            if data:
                chunk = Chunk(t, data)
                for listener in self.listeners:
                    listener.on_item(chunk)

    def stop(self, timeout: float = 1.0) -> None:
        self._stop.set()
        self._thread.join(timeout)


class _LineRecorder:
    """``--record-input`` of a serial line: each read to a ``.sdser`` file."""

    def __init__(self, path: str, baud: int) -> None:
        from sdins.protocol.serial.capture import CaptureWriter

        self.writer = CaptureWriter(path, baud)

    def on_item(self, item: object) -> None:
        if isinstance(item, Chunk):
            self.writer.write(item.data, item.time_s)

    def on_error(self, exc: Exception) -> None:
        pass

    def close(self) -> None:
        self.writer.close()


class SerialLink:
    """A serial line (:class:`~sdins.protocol.serial.port.SerialReader`) as a :class:`Link`."""

    def __init__(self, reader: SerialReader) -> None:
        self.reader = reader

    def start(self, listeners: Sequence[ItemListener]) -> Reader:
        return _LineReader(self.reader, listeners)

    def recorder(self, path: str) -> Recorder:
        return _LineRecorder(path, self.reader.baud)

    def stats(self) -> JsonObject:
        return _own_stats(self.reader)

    def kernel_drops(self) -> int | None:
        return None

    def close(self) -> None:
        self.reader.close()


#: What the run loops take for a link: a python-can bus, a serial line's reader, or a :class:`Link`.
AnyLink: TypeAlias = "can.BusABC | SerialReader | Link"


def link_of(link: AnyLink) -> Link:
    """The :class:`Link` of a python-can bus or a serial reader (a link as it is).

    Raises
    ------
    TypeError
        For anything else.
    """
    if isinstance(link, SerialReader):
        return SerialLink(link)
    if isinstance(link, can.BusABC):
        return CanLink(link)
    if all(callable(getattr(link, name, None)) for name in ("start", "recorder", "stats", "kernel_drops", "close")):
        return link
    raise TypeError(f"a {type(link).__name__} is no link: a python-can bus, a SerialReader or a Link")


def close_link(link: AnyLink) -> None:
    """Close whichever link it is (:meth:`Link.close`)."""
    link_of(link).close()
