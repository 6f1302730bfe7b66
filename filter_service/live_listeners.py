"""The live loop's listener (an :class:`~.links.ItemListener`, pushed to one way by a link's reader):
the service's, which handles each item on the reader's thread and notices a lost link."""

from __future__ import annotations

import errno
import queue
import threading
import time
from collections.abc import Callable

import can

from sdins.protocol.can_errors import BusErrors
from sdins.protocol.slcan import LinkLostError

READER_FAILING_S = 1.0  # a reader that fails this long with nothing received: the link is lost
#: a reader's errors that say the link is gone at once: a SocketCAN interface down or removed (the
#: kernel reports it once on each socket bound to it, which then reads nothing)
LINK_GONE_ERRNOS = frozenset({errno.ENETDOWN, errno.ENODEV})


class ServiceListener:
    """Hands each item of a :class:`~.links.Link` (a frame, a serial line's read) to ``handle`` on the
    link's reader thread (a CAN link's: its Notifier's), under :attr:`lock` (the caller's thread takes it
    for the service's ticks); never raises, counts the reader's errors and notices a lost link.

    An item is handled on the thread that read it: waking another thread for it costs 0.3 ms, at worst
    1.5 ms, on a 2-core VM, more than an epoch's work. Without ``handle`` (or once it raised, kept in
    :attr:`failure` for the caller to raise) frames are queued instead (:attr:`queue`).
    """

    def __init__(self, handle: Callable[[object], None] | None = None) -> None:
        self.queue: queue.SimpleQueue[object] = queue.SimpleQueue()
        self.lock = threading.Lock()
        self.handle = handle
        self.failure: BaseException | None = None
        self.frames = 0
        self.last_frame = 0.0  # time.monotonic() of the last frame
        self.errors = 0
        self.last_error: str | None = None
        self.link_lost: str | None = None
        self.bus_errors = BusErrors()  # the controller's error frames (SocketCAN's), by class
        self.bus_off_said = 0  # bus-off error frames said as an event so far
        self._failing_since: float | None = None

    def on_item(self, msg: object) -> None:
        """One item of the link (a frame, a serial line's read), handled here or queued."""
        self._failing_since = None
        self.frames += 1
        self.last_frame = time.monotonic()
        if isinstance(msg, can.Message) and msg.is_error_frame:  # (by class here; the service refuses it: no data)
            self.bus_errors.count(msg)
        if self.handle is None or self.failure is not None:
            self.queue.put(msg)
            return
        try:
            with self.lock:
                self.handle(msg)
        except Exception as exc:  # the service's, not the reader's: the caller's thread raises it
            self.failure = exc

    def on_error(self, exc: Exception) -> None:
        # python-can's Notifier ends its thread on an exception unless a listener handles it
        # (python-can issues #907, #1667): count it, back off a little, and keep reading.
        now = time.monotonic()
        if isinstance(exc, LinkLostError) or _link_gone(exc):  # not a reader error: the link's end
            self.link_lost = str(exc) if isinstance(exc, LinkLostError) else f"the interface went down: {exc}"
            time.sleep(0.05)
            return
        self.errors += 1
        self.last_error = f"{type(exc).__name__}: {exc}"
        if self._failing_since is None:
            self._failing_since = now
        elif now - self._failing_since >= READER_FAILING_S and self.link_lost is None:
            self.link_lost = f"the reader failed for {now - self._failing_since:.1f} s: {self.last_error}"
        time.sleep(0.05 if self.link_lost else 0.01)


def _link_gone(exc: Exception) -> bool:
    """A reader's error that is the link's end (:data:`LINK_GONE_ERRNOS`): python-can's
    ``CanOperationError`` carries the errno as its ``error_code``, an ``OSError`` as its ``errno``."""
    code = exc.error_code if isinstance(exc, can.CanError) else getattr(exc, "errno", None)
    return code in LINK_GONE_ERRNOS
