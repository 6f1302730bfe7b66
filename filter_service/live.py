"""The erection service's run loops: live on a bus (through a python-can ``Notifier``) and replays.

No argparse here: :mod:`sdins.tools.commands.filter` parses the command line and calls these, and so do the
harness, the soak and the benchmarks.

A live run ends in one of the ways of :class:`End`: the emulator's ``EMU_EndOfStream`` after
everything it sent was processed (a clean end), ``stop`` (Ctrl-C), ``max_epochs``, ``idle_exit_s``
without frames, or a lost link. A lost link (the port closed or vanished: :class:`protocol.slcan.
LinkLostError`, or a reader failing for :data:`READER_FAILING_S` with nothing received) is FAULT
``link_lost``: one line on stderr and an event in the JSON lines; then the run ends, or with a
``reopen`` callable the link is reopened with back-off (the filter's state kept) until it is back.

While a live run lasts, Python's cyclic garbage collector runs only after an epoch's outputs went out
(:class:`filter_service.realtime.PacedCollector`), not on the next frame's latency path.
"""

from __future__ import annotations

import enum
import functools
import logging
import queue
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from sdins.protocol.errors import LinkError
from sdins.protocol.record import replay
from sdins.protocol.serial.port import Chunk
from sdins.protocol.slcan import LinkLostError

from .outputs import Outputs
from .realtime import PacedCollector
from .service import ErectionService

log = logging.getLogger(__name__)

READER_FAILING_S = 1.0  # a reader that fails this long with nothing received: the link is lost
BACKOFF_S = (0.25, 5.0)  # reopening a lost link: first wait, longest wait (doubling in between)
TICK_S = 0.1  # the stale-input check runs at least this often, however busy the bus
COLLECT_EVERY_S = 0.5  # garbage collections after epochs: at most this often
COLLECT_IDLE_S = 5.0  # and from the ticks when no epoch closed for this long (no input, a slow epoch)


class End(enum.Enum):
    """Why a live run ended (the command's exit status in brackets)."""

    END_OF_STREAM = "end_of_stream"  # the emulator said its run is over, all of it processed (0)
    MAX_EPOCHS = "max_epochs"  # (0)
    IDLE = "idle"  # no frame for idle_exit_s (0)
    STOPPED = "stopped"  # Ctrl-C or SIGTERM (130)
    LINK_LOST = "link_lost"  # the link closed or vanished, no reconnect (3)
    WRONG_LINE = "wrong_line"  # a serial line not the feed's: no datagram in the first second, or another rate (4)


class ServiceListener(can.Listener):
    """Hands each frame to ``handle`` on the Notifier's thread, under :attr:`lock` (the caller's thread
    takes it for the service's ticks); never raises, counts the reader's errors and notices a lost link.

    A frame is handled on the thread that read it: waking another thread for it costs 0.3 ms, at worst
    1.5 ms, on a 2-core VM, more than an epoch's work. Without ``handle`` (or once it raised, kept in
    :attr:`failure` for the caller to raise) frames are queued instead (:attr:`queue`).
    """

    def __init__(self, handle: Callable[[can.Message], None] | None = None) -> None:
        self.queue: queue.SimpleQueue[can.Message] = queue.SimpleQueue()
        self.lock = threading.Lock()
        self.handle = handle
        self.failure: BaseException | None = None
        self.frames = 0
        self.last_frame = 0.0  # time.monotonic() of the last frame
        self.errors = 0
        self.last_error: str | None = None
        self.link_lost: str | None = None
        self._failing_since: float | None = None

    def on_message_received(self, msg: can.Message) -> None:
        self._failing_since = None
        self.frames += 1
        self.last_frame = time.monotonic()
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
        if isinstance(exc, LinkLostError):  # not a reader error: the link's end (reported as such)
            self.link_lost = str(exc)
            time.sleep(0.05)
            return
        self.errors += 1
        self.last_error = f"{type(exc).__name__}: {exc}"
        if self._failing_since is None:
            self._failing_since = now
        elif now - self._failing_since >= READER_FAILING_S and self.link_lost is None:
            self.link_lost = f"the reader failed for {now - self._failing_since:.1f} s: {self.last_error}"
        time.sleep(0.05 if self.link_lost else 0.01)

    def stop(self) -> None:
        pass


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
                    on_error = getattr(listener, "on_error", None)
                    if isinstance(listener, ServiceListener) and on_error is not None:
                        on_error(exc)
                continue
            if data:
                for listener in self.listeners:
                    listener.on_message_received(Chunk(t, data))  # type: ignore[arg-type]

    def stop(self, timeout: float = 1.0) -> None:
        self._stop.set()
        self._thread.join(timeout)


class _CaptureListener(can.Listener):
    """``--record-input`` of a serial line: each read to a ``.sdser`` file."""

    def __init__(self, path: str, baud: int) -> None:
        from sdins.protocol.serial.capture import CaptureWriter

        self.writer = CaptureWriter(path, baud)

    def on_message_received(self, msg: Any) -> None:
        t, data = msg
        self.writer.write(data, t)

    def stop(self) -> None:
        self.writer.close()


def _handle_item(service: ErectionService, item: Any) -> list[Any]:
    """An item of the link (a frame, a serial line's read) through the service."""
    return service.handle(item)


def _is_serial(bus: Any) -> bool:
    from sdins.protocol.serial.port import SerialReader

    return isinstance(bus, SerialReader)


class _Forward(can.Listener):
    """A listener that outlives its Notifier (a recording kept across reconnects)."""

    def __init__(self, inner: can.Listener) -> None:
        self.inner = inner

    def on_message_received(self, msg: can.Message) -> None:
        self.inner.on_message_received(msg)

    def stop(self) -> None:
        pass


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


def run_replay(
    service: ErectionService,
    source: str | Path | Iterable[can.Message] | Iterable[tuple[float, bytes]],
    outputs: Outputs,
    max_epochs: int | None = None,
    wrong_line_s: float | None = None,
) -> int:
    """Feed a recording (a path, or its frames, or a serial line's ``(time, bytes)`` reads) through the
    service, as fast as possible; deterministic.
    The stale-input check runs on the recording's time, and says why as a live run does (its events);
    ``max_epochs`` ends the replay after that many epochs; ``wrong_line_s`` (a serial line's) ends it
    as a live run ends on a line that is not the feed's (FAULT ``no_feed_frames``, an event)."""
    frames: Iterable[can.Message | Chunk | tuple[float, bytes]]
    if isinstance(source, (str, Path)):
        frames = serial_capture(service, source) if is_serial_capture(source) else replay(source)
    else:
        frames = source
    seen = False
    for item in frames:
        t = item.timestamp if isinstance(item, can.Message) else item[0]  # (a serial line's read: a Chunk)
        results = service.handle(item)
        if max_epochs is not None:
            results = results[: max(0, max_epochs - outputs.epochs)]  # (a feed's coarse window closes several)
        outputs.emit(results)
        if max_epochs is not None and outputs.epochs >= max_epochs:
            return outputs.epochs
        _tick(service, outputs, seen, t)
        seen = True
        if wrong_line_s is not None and (why := service.wrong_line(t, wrong_line_s)) is not None:
            if "no_feed_frames" not in service.faults:  # (else the stale check's event said it already)
                service.refuse_line(why)
                outputs.event("no_feed_frames", why)
            return outputs.epochs
    outputs.emit(service.finish())
    return outputs.epochs


@dataclass
class LiveResult:
    """How a live run went."""

    end: End
    reader_errors: int = 0
    last_reader_error: str | None = None
    link_lost: list[str] = field(default_factory=list)  # why, each time
    wrong_line: str | None = None  # End.WRONG_LINE: what came instead of the feed's datagrams
    reconnects: int = 0
    collections: int = 0  # garbage collections run between epochs
    longest_collection_s: float = 0.0


def _link_stats(bus: can.BusABC) -> dict[str, Any] | None:
    stats = getattr(bus, "stats", None)
    as_dict = getattr(stats, "as_dict", None)
    return as_dict() if callable(as_dict) else None


def run_live(
    service: ErectionService,
    bus: can.BusABC,
    outputs: Outputs,
    *,
    stop: threading.Event,
    max_epochs: int | None = None,
    idle_exit_s: float | None = None,
    record_input: str | None = None,
    reopen: Callable[[], can.BusABC] | None = None,
    on_bus: Callable[[can.BusABC], None] | None = None,
    wrong_line_s: float | None = None,
    side: list[can.BusABC] | None = None,
) -> LiveResult:
    """Receive through a Notifier until the stream ends, ``stop``, ``max_epochs``, ``idle_exit_s``
    without frames, or the link is lost (and, with ``reopen``, not back before ``stop``).

    Parameters
    ----------
    reopen : callable, optional
        Opens the bus again after a lost link (raising ``ValueError`` while it is not back); the
        service's state is kept across. Without it a lost link ends the run.
    on_bus : callable, optional
        Called with each bus opened by ``reopen`` (the caller's outputs send on it).
    wrong_line_s : float, optional, s
        A serial line: end (:attr:`End.WRONG_LINE`, the reason in :attr:`LiveResult.wrong_line`) when
        bytes came for this long and not one of the feed's datagrams.
    side : list of can.BusABC, optional
        Side channels read beside the link, into the same service (a serial IMU's truth and its end of
        run: :mod:`sdins.protocol.udp_frames`); the caller's to shut down.

    Returns
    -------
    LiveResult
        Why it ended. The bus passed in, or the last one reopened (``on_bus``'s last call), is the
        caller's to shut down; a lost one is shut down here before it is reopened.
    """
    listener = ServiceListener()
    logger: can.Listener | None = None
    if record_input is not None:
        serial_baud = getattr(bus, "baud", None) if _is_serial(bus) else None
        logger = _CaptureListener(record_input, serial_baud) if serial_baud else can.Logger(record_input)
    result = LiveResult(End.STOPPED)
    outputs.link = functools.partial(_link_stats, bus)
    collector = PacedCollector(COLLECT_EVERY_S)
    try:
        with collector:
            while True:
                end = _pump(
                    service,
                    bus,
                    outputs,
                    listener,
                    logger,
                    stop,
                    max_epochs,
                    idle_exit_s,
                    collector,
                    wrong_line_s,
                    side,
                )
                if end is not End.LINK_LOST:
                    result.end = end
                    if end is End.WRONG_LINE:
                        why = service.wrong_line(time.time(), 0.0) or "the line is not the feed's"
                        result.wrong_line = why
                        if "no_feed_frames" not in service.faults:  # (else the stale check's event said it already)
                            service.refuse_line(why)
                            outputs.event("no_feed_frames", why)
                    break
                why = listener.link_lost or "the link is gone"
                result.link_lost.append(why)
                service.lose_link(why)
                outputs.event("link_lost", why)
                if reopen is None:
                    outputs.emit(service.finish())
                    result.end = End.LINK_LOST
                    break
                try:  # the dead link's port goes before it is opened again
                    bus.shutdown()
                except (can.CanError, OSError):
                    pass
                new_bus = _reopen(reopen, stop, outputs)
                if new_bus is None:  # stopped while waiting for the link
                    outputs.emit(service.finish())
                    result.end = End.STOPPED
                    break
                bus = new_bus
                outputs.link = functools.partial(_link_stats, bus)
                if on_bus is not None:
                    on_bus(bus)
                listener.link_lost = None
                result.reconnects += 1
                service.restore_link()
                outputs.event("link_restored", f"reopened after {result.reconnects} loss(es)")
    finally:
        result.reader_errors = listener.errors
        result.last_reader_error = listener.last_error
        result.collections, result.longest_collection_s = collector.collections, collector.longest_s
        if logger is not None:
            logger.stop()
    return result


def _reopen(reopen: Callable[[], can.BusABC], stop: threading.Event, outputs: Outputs) -> can.BusABC | None:
    wait, longest = BACKOFF_S
    last = ""
    while not stop.is_set():
        try:
            return reopen()
        except LinkError as exc:  # (only a link's: any other error ends the run, as at its start)
            if str(exc) != last:
                last = str(exc)
                log.warning("reconnecting (every <= %g s): %s", longest, exc)
        stop.wait(wait)
        wait = min(2 * wait, longest)
    return None


def _tick(service: ErectionService, outputs: Outputs, seen: bool, now: float | None = None) -> None:
    """The stale-input check (at ``now``, the frames' time: the wall clock by default), and the event
    that says why when it changed the state."""
    if service.tick(time.time() if now is None else now):
        if outputs.last is None and service.feed_problem is not None:
            outputs.event("no_feed_frames", service.feed_problem)
        elif outputs.last is None and service.no_input_reported and not seen:
            stale = service.settings.stale_s
            outputs.event("stale_input", f"no IMU sample for {stale:g} s since the start")
        elif outputs.status and outputs.last is not None:
            outputs.show_status(outputs.last)


def _pump(
    service: ErectionService,
    bus: can.BusABC,
    outputs: Outputs,
    listener: ServiceListener,
    logger: can.Listener | None,
    stop: threading.Event,
    max_epochs: int | None,
    idle_exit_s: float | None,
    collector: PacedCollector,
    wrong_line_s: float | None = None,
    side: list[can.BusABC] | None = None,
) -> End:
    """One bus's run: frames to the service on the Notifier's thread, the ticks and the ends watched
    here, until an end (then what was queued, and the tail released)."""
    done = threading.Event()  # max_epochs reached: later frames are left alone

    def handle(msg: can.Message) -> None:
        if done.is_set():
            return
        results = _handle_item(service, msg)
        if max_epochs is not None:  # (a feed's coarse window, or a serial read, closes several)
            results = results[: max(0, max_epochs - outputs.epochs)]
        outputs.emit(results)
        if max_epochs is not None and outputs.epochs >= max_epochs:
            done.set()
        if results:  # the epoch's outputs are out: the next epoch's frames are far off
            collector.collect()

    listener.handle = handle
    listeners: list[can.Listener] = [listener] + ([_Forward(logger)] if logger is not None else [])
    notifier: Any = ByteNotifier(bus, listeners) if _is_serial(bus) else can.Notifier(bus, listeners, timeout=0.05)
    beside = [can.Notifier(b, [listener], timeout=0.05) for b in side or ()]  # (into the same service, one way)
    frames_before = listener.frames
    started = time.monotonic()
    end = End.STOPPED
    try:
        while not stop.wait(TICK_S / 2):
            if listener.failure is not None:
                raise listener.failure
            if done.is_set():
                return End.MAX_EPOCHS
            seen = listener.frames > frames_before
            if service.end_of_stream is not None:  # (before a loss: the emulator closes after it)
                end = End.END_OF_STREAM
                break
            if listener.link_lost is not None:
                end = End.LINK_LOST
                break
            with listener.lock:
                _tick(service, outputs, seen)
                collector.collect(after_s=COLLECT_IDLE_S)
                if wrong_line_s is not None and service.wrong_line(time.time(), wrong_line_s) is not None:
                    end = End.WRONG_LINE
                    break
            if idle_exit_s is not None:  # without a frame since the last one, or since the start when none came
                last = listener.last_frame if listener.frames > frames_before else started
                if time.monotonic() - last > idle_exit_s:
                    end = End.IDLE
                    break
    finally:
        notifier.stop(timeout=1.0)
        for n in beside:
            n.stop(timeout=1.0)
        listener.handle = None
    with listener.lock:  # (a Notifier thread that outlived its stop's timeout may still be handling)
        if listener.failure is not None:
            raise listener.failure
        while True:  # what was queued before the end, then (unless the link is to be reopened) the tail
            try:
                outputs.emit(_handle_item(service, listener.queue.get_nowait()))
            except queue.Empty:
                break
        if end is not End.LINK_LOST:
            outputs.emit(service.finish())
    return end
