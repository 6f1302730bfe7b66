"""The erection service's run loops: live on a link (:mod:`.links`: a CAN bus, a serial line) and replays.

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
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from sdins.protocol.can_errors import BusErrors
from sdins.protocol.errors import LinkError
from sdins.protocol.record import replay
from sdins.protocol.serial.port import Chunk

from .links import AnyLink, Link, Recorder, link_of
from .live_listeners import ServiceListener
from .live_serial import is_serial_capture, serial_capture
from .outputs import Outputs
from .realtime import PacedCollector
from .service import ErectionService

log = logging.getLogger(__name__)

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


def _handle_item(service: ErectionService, item: Any) -> list[Any]:
    """An item of the link (a frame, a serial line's read) through the service."""
    return service.handle(item)


def _limit(service: ErectionService, max_epochs: int | None) -> None:
    """The run's last epoch, into the service (it takes nothing after it)."""
    if max_epochs is not None:
        if max_epochs < 0:
            raise ValueError(f"max_epochs must be >= 0, got {max_epochs!r}")
        service.max_epochs = max_epochs


def run_replay(
    service: ErectionService,
    source: str | Path | Iterable[can.Message | tuple[float, bytes]],
    outputs: Outputs | None = None,
    max_epochs: int | None = None,
    wrong_line_s: float | None = None,
) -> int:
    """Feed a recording (a path, or its frames, or a serial line's ``(time, bytes)`` reads) through the
    service, as fast as possible; deterministic; returns the epochs closed.
    The epochs and events go to the service's sinks (``outputs`` among them: its status line is
    refreshed on the stale-input check's ticks). The stale-input check runs on the recording's time,
    and says why as a live run does (its events); ``max_epochs`` ends the replay after that many epochs
    (the service's :attr:`~.service.ErectionService.max_epochs`); ``wrong_line_s`` (a serial line's)
    ends it as a live run ends on a line that is not the feed's (FAULT ``no_feed_frames``, an event)."""
    _limit(service, max_epochs)
    frames: Iterable[can.Message | Chunk | tuple[float, bytes]]
    if isinstance(source, (str, Path)):
        frames = serial_capture(service, source) if is_serial_capture(source) else replay(source)
    else:
        frames = source
    seen = False
    for item in frames:
        t = item.timestamp if isinstance(item, can.Message) else item[0]  # (a serial line's read: a Chunk)
        service.handle(item)
        if service.done:
            return service.epochs_closed
        _tick(service, outputs, seen, t)
        seen = True
        if wrong_line_s is not None and (why := service.wrong_line(t, wrong_line_s)) is not None:
            if "no_feed_frames" not in service.faults:  # (else the stale check's event said it already)
                service.refuse_line(why)
                service.report("no_feed_frames", why)
            return service.epochs_closed
    service.finish()
    return service.epochs_closed


@dataclass
class LiveResult:
    """How a live run went."""

    end: End
    reader_errors: int = 0
    last_reader_error: str | None = None
    link_lost: list[str] = field(default_factory=list)  # why, each time
    wrong_line: str | None = None  # End.WRONG_LINE: what came instead of the feed's datagrams
    reconnects: int = 0
    bus_errors: BusErrors = field(default_factory=BusErrors)  # the controller's error frames (SocketCAN)
    kernel_drops: int | None = None  # frames the kernel dropped at the socket (SocketCAN; summed over reopens)
    collections: int = 0  # garbage collections run between epochs
    longest_collection_s: float = 0.0


def _link_stats(link: Link, listener: ServiceListener | None = None) -> dict[str, Any] | None:
    """The link's counts for a JSON line: an SLCAN or serial link's own; a SocketCAN socket's kernel
    drops and buffer; the error frames, once one came."""
    out = link.stats()
    if listener is not None and listener.bus_errors.frames:
        out.update(listener.bus_errors.as_dict())
    return out or None


def run_live(
    service: ErectionService,
    bus: AnyLink,
    outputs: Outputs | None,
    *,
    stop: threading.Event,
    max_epochs: int | None = None,
    idle_exit_s: float | None = None,
    record_input: str | None = None,
    reopen: Callable[[], AnyLink] | None = None,
    on_bus: Callable[[AnyLink], None] | None = None,
    wrong_line_s: float | None = None,
    side: Sequence[AnyLink] | None = None,
) -> LiveResult:
    """Receive from the link (its reader's thread: :mod:`.links`) until the stream ends, ``stop``,
    ``max_epochs``, ``idle_exit_s`` without frames, or the link is lost (and, with ``reopen``, not
    back before ``stop``).

    Parameters
    ----------
    bus : can.BusABC, SerialReader or Link
        The link (:func:`~.links.link_of`): a python-can bus, a serial line's reader, a link's own.
    reopen : callable, optional
        Opens the bus again after a lost link (raising ``ValueError`` while it is not back); the
        service's state is kept across. Without it a lost link ends the run.
    on_bus : callable, optional
        Called with each bus opened by ``reopen`` (the caller's outputs send on it).
    wrong_line_s : float, optional, s
        A serial line: end (:attr:`End.WRONG_LINE`, the reason in :attr:`LiveResult.wrong_line`) when
        bytes came for this long and not one of the feed's datagrams.
    side : list of can.BusABC (or links), optional
        Side channels read beside the link, into the same service (a serial IMU's truth and its end of
        run: :mod:`sdins.protocol.udp_frames`); the caller's to shut down.

    Returns
    -------
    LiveResult
        Why it ended. The bus passed in, or the last one reopened (``on_bus``'s last call), is the
        caller's to shut down; a lost one is shut down here before it is reopened.
    """
    _limit(service, max_epochs)
    listener = ServiceListener()
    link = link_of(bus)
    logger = link.recorder(record_input) if record_input is not None else None
    result = LiveResult(End.STOPPED)
    if outputs is not None:
        outputs.link = functools.partial(_link_stats, link, listener)
    collector = PacedCollector(COLLECT_EVERY_S)
    try:
        with collector:
            while True:
                end = _pump(
                    service,
                    link,
                    outputs,
                    listener,
                    logger,
                    stop,
                    idle_exit_s,
                    collector,
                    wrong_line_s,
                    side,
                )
                if end is not End.LINK_LOST:
                    result.end = end
                    if end is End.WRONG_LINE:
                        result.wrong_line = _refuse_line(service)
                    break
                new_bus = _after_loss(service, link, outputs, listener, result, stop, reopen)
                if new_bus is None:
                    break
                link = link_of(new_bus)
                if on_bus is not None:
                    on_bus(new_bus)
    finally:
        _tally(result, listener, collector, link)
        if logger is not None:
            logger.close()
    return result


def _tally(result: LiveResult, listener: ServiceListener, collector: PacedCollector, link: Link) -> None:
    """What the run's reader, collector and (last) socket counted, into its result."""
    _add_drops(result, link)
    result.bus_errors = listener.bus_errors
    result.reader_errors, result.last_reader_error = listener.errors, listener.last_error
    result.collections, result.longest_collection_s = collector.collections, collector.longest_s


def _add_drops(result: LiveResult, link: Link) -> None:
    """A SocketCAN socket's kernel drops into the run's (before it is shut down or reopened)."""
    drops = link.kernel_drops()
    if drops is not None:
        result.kernel_drops = (result.kernel_drops or 0) + drops


def _refuse_line(service: ErectionService) -> str:
    """A serial line that is not the feed's: FAULT ``no_feed_frames`` (said once) and why."""
    why = service.wrong_line(time.time(), 0.0) or "the line is not the feed's"
    if "no_feed_frames" not in service.faults:  # (else the stale check's event said it already)
        service.refuse_line(why)
        service.report("no_feed_frames", why)
    return why


def _after_loss(
    service: ErectionService,
    link: Link,
    outputs: Outputs | None,
    listener: ServiceListener,
    result: LiveResult,
    stop: threading.Event,
    reopen: Callable[[], AnyLink] | None,
) -> AnyLink | None:
    """A lost link said and counted; the link reopened (``reopen``, the service's state kept), or None
    and ``result.end`` set when the run ends here (no ``reopen``, or stopped while waiting)."""
    why = listener.link_lost or "the link is gone"
    result.link_lost.append(why)
    service.lose_link(why)
    service.report("link_lost", why)
    if reopen is None:
        service.finish()
        result.end = End.LINK_LOST
        return None
    _add_drops(result, link)
    try:  # the dead link's port goes before it is opened again
        link.close()
    except (can.CanError, OSError):
        pass
    new_bus = _reopen(reopen, stop)
    if new_bus is None:  # stopped while waiting for the link
        service.finish()
        result.end = End.STOPPED
        return None
    if outputs is not None:
        outputs.link = functools.partial(_link_stats, link_of(new_bus), listener)
    listener.link_lost = None
    result.reconnects += 1
    service.restore_link()
    service.report("link_restored", f"reopened after {result.reconnects} loss(es)")
    return new_bus


def _reopen(reopen: Callable[[], AnyLink], stop: threading.Event) -> AnyLink | None:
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


def _tick(service: ErectionService, outputs: Outputs | None, seen: bool, now: float | None = None) -> None:
    """The stale-input check (at ``now``, the frames' time: the wall clock by default), and the event
    that says why when it changed the state."""
    if service.tick(time.time() if now is None else now):
        if service.epochs_closed == 0 and service.feed_problem is not None:
            service.report("no_feed_frames", service.feed_problem)
        elif service.epochs_closed == 0 and service.no_input_reported and not seen:
            stale = service.settings.stale_s
            service.report("stale_input", f"no IMU sample for {stale:g} s since the start")
        elif outputs is not None:
            outputs.refresh()


def _pump(
    service: ErectionService,
    link: Link,
    outputs: Outputs | None,
    listener: ServiceListener,
    logger: Recorder | None,
    stop: threading.Event,
    idle_exit_s: float | None,
    collector: PacedCollector,
    wrong_line_s: float | None = None,
    side: Sequence[AnyLink] | None = None,
) -> End:
    """One link's run: its items to the service on the link's reader thread, the ticks and the ends
    watched here, until an end (then what was queued, and the tail released)."""
    done = threading.Event()  # the service's max_epochs reached: later frames are left alone

    def handle(msg: object) -> None:
        if done.is_set():
            return
        if listener.bus_errors.bus_off > listener.bus_off_said:  # (an error frame, counted: said as it comes)
            listener.bus_off_said = listener.bus_errors.bus_off
            service.report("bus_off", f"an error frame says the CAN controller is bus-off ({listener.bus_off_said})")
        results = _handle_item(service, msg)  # (its epochs went to the service's sinks as they closed)
        if service.done:
            done.set()
        if results:  # the epoch's outputs are out: the next epoch's frames are far off
            collector.collect()

    listener.handle = handle
    reader = link.start([listener] if logger is None else [listener, logger])
    beside = [link_of(b).start([listener]) for b in side or ()]  # (into the same service, one way)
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
        reader.stop(timeout=1.0)
        for n in beside:
            n.stop(timeout=1.0)
        listener.handle = None
    with listener.lock:  # (a Notifier thread that outlived its stop's timeout may still be handling)
        if listener.failure is not None:
            raise listener.failure
        while True:  # what was queued before the end, then (unless the link is to be reopened) the tail
            try:
                _handle_item(service, listener.queue.get_nowait())
            except queue.Empty:
                break
        if end is not End.LINK_LOST:
            service.finish()
    return end
