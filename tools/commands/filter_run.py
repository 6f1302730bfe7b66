"""What ``sdins filter`` runs once its arguments are parsed: a replay as fast as possible, or a live
run on a bus or a serial line, with its outputs, its signals and its one summary line; the exit
status from how it ended. :mod:`.filter` is the parser and the checks; the loops themselves are
:mod:`sdins.filter_service.live`. Heavy imports inside the functions."""

from __future__ import annotations

import argparse
import itertools
import shutil
import signal
import sys
import threading
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..cliutil import StderrProgress, check_output_path
from .feed_args import check_serial_line
from .filter_setup import (
    EXIT_LINK_LOST,
    EXIT_NO_LEVEL,
    LISTENING,
    WRONG_LINE_S,
    _service_from_args,
    control_notice,
    waiting_hint,
)
from .watch_args import announce_watch, watch_options

if TYPE_CHECKING:
    from sdins.filter_service.live import LiveResult
    from sdins.filter_service.outputs import Outputs
    from sdins.filter_service.service import ErectionService
    from sdins.protocol.transport import BusSpec


def run(args: argparse.Namespace) -> int:
    """``sdins filter``: every input checked before anything opens, then the replay or the live run."""
    from sdins.filter_service.live_serial import is_serial_capture
    from sdins.protocol.record import SUFFIXES

    if (args.bus is None) == (args.replay is None):
        raise ValueError("give either --bus SPEC (live) or --replay FILE")
    watch = watch_options(args)  # (addresses and ports checked before anything starts)
    if "spawn" in (args.rerun or ()) and shutil.which("rerun") is None:
        raise ValueError(
            "--rerun spawn: no rerun viewer on PATH (the project's is .venv/bin/rerun: activate the "
            "venv, or write --rerun FILE.rrd and open it with rerun later)"
        )
    service = _service_from_args(args)  # config errors before anything starts
    if args.out is not None:
        check_output_path(args.out, "--out")
    for r in args.rerun or ():
        if r.endswith(".rrd"):
            check_output_path(r, "--rerun", suffixes=(".rrd",))
    serial = service.feed is not None and service.feed.profile.link == "serial"
    if args.record_input is not None:
        check_output_path(args.record_input, "--record-input", suffixes=(".sdser",) if serial else SUFFIXES)
    if args.as_socketcan and args.replay is None:
        raise ValueError("--as-socketcan is for --replay (live on SocketCAN, the kernel filters the frames itself)")
    if args.replay is not None:
        return _replay(args, service, watch, serial or is_serial_capture(args.replay))
    return _live(args, service, watch, serial)


def _replay(args: argparse.Namespace, service: ErectionService, watch: dict[str, Any], serial: bool) -> int:
    """``--replay FILE``: a serial capture (its reads, at their times) or a CAN recording, as fast as
    possible; status 0, or 4 without a level."""
    from sdins.filter_service.live import run_replay
    from sdins.filter_service.live_bus import as_socketcan_gave
    from sdins.filter_service.live_serial import serial_capture
    from sdins.filter_service.outputs import Outputs
    from sdins.protocol.record import replay

    source: Any
    wrong_line_s = None
    if serial:
        if args.as_socketcan:
            raise ValueError("--as-socketcan: a serial capture is no CAN bus's recording")
        source = serial_capture(service, args.replay)  # (a serial line carries no control frame: no notice)
        wrong_line_s = WRONG_LINE_S
    else:
        frames = replay(args.replay)
        if args.as_socketcan:  # (what the service's socket on that bus was given: its receive filters')
            frames = as_socketcan_gave(frames, service)
        first = next(frames, None)  # a recording that is not one is refused before any output is made
        print(control_notice(service), file=sys.stderr, flush=True)
        source = itertools.chain([] if first is None else [first], frames)
    out = Outputs(service, out=args.out, status=None if args.quiet else StderrProgress(), **watch)
    announce_watch(out)
    try:
        n = run_replay(service, source, out, max_epochs=args.epochs, wrong_line_s=wrong_line_s)
    finally:
        out.close()
    print(f"replayed {args.replay}: {n} epochs; frames {_frames_text(service)}")
    return _no_level(service, n) or 0


def _link_opener(spec: BusSpec, service: ErectionService) -> Callable[[], Any]:
    """How to open (and reopen) the link ``--bus`` names: a serial line checked against the feed's
    datagram rate, or a CAN bus; ``ValueError`` for a link that is not the feed's kind."""
    from sdins.filter_service.live_bus import open_service_bus

    profile = service.feed.profile if service.feed is not None else None
    if spec.is_serial and spec.interface != "sdins_serial":
        raise ValueError(f"--bus {spec.text}: the service reads a serial line as serial:<port>[@baud]")
    if profile is not None and profile.link == "serial" and not spec.is_serial:
        raise ValueError(f"--feed {profile.name}: a serial IMU is read with --bus serial:<port>[@baud]")
    if spec.interface == "sdins_slcan" and spec.channel and spec.channel.startswith("/dev/pts/") and spec.kwargs:
        print(
            f"[filter] {spec.text}: a pseudo-terminal carries no CAN bit rate; the device is told "
            f"S<n> for {spec.kwargs['bitrate']} bit/s and may refuse it",
            file=sys.stderr,
        )
    if not spec.is_serial:  # (on SocketCAN: the kernel filters to the service's IDs, a burst's buffer)
        return lambda: open_service_bus(spec, service)
    from sdins.protocol.serial.port import SerialReader

    baud = check_serial_line(spec, profile)
    port = spec.channel or ""
    return lambda: SerialReader(port, baud)


def _live(args: argparse.Namespace, service: ErectionService, watch: dict[str, Any], serial: bool) -> int:
    """``--bus SPEC``: the live run until its end; the status from how it ended."""
    import can

    from sdins.filter_service.links import AnyLink, close_link
    from sdins.filter_service.live import run_live

    spec: BusSpec = args.bus
    open_link = _link_opener(spec, service)
    truth = None
    if args.truth is not None:  # (the side channel first: its port in use is refused before the line opens)
        from sdins.protocol.udp_frames import UdpFrameBus

        if not spec.is_serial:
            raise ValueError("--truth is a serial IMU's side channel: on a CAN bus the truth comes on the bus")
        truth = UdpFrameBus(args.truth, listen=True)
    try:  # the outputs before the link: a rerun logger's start (0.4 s) between the link's opening and its
        # first read would queue an IMU's bytes there, and they would come as a burst the clock must not learn
        missing = _first_missing(args.out)
        made = _outputs(args, service, watch)
    except BaseException:
        if truth is not None:
            truth.shutdown()
        raise
    try:
        bus = open_link()
    except (ValueError, OSError):
        _unmade(made, args.out, missing)
        if truth is not None:
            truth.shutdown()
        raise
    if not spec.is_serial:
        made.bus = bus
    outputs: Outputs | None = made
    _say_listening(args, service, bus, truth is not None)
    holder = {"bus": bus}
    stop = threading.Event()
    previous: dict[signal.Signals, Any] = {}
    result = None
    try:
        announce_watch(outputs)

        def on_bus(new: AnyLink) -> None:
            holder["bus"] = new
            if outputs is not None and isinstance(new, can.BusABC):  # (a serial line carries no output)
                outputs.bus = new

        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())
        result = run_live(
            service,
            bus,
            outputs,
            stop=stop,
            max_epochs=args.epochs,
            idle_exit_s=args.idle_exit,
            record_input=args.record_input,
            reopen=open_link if args.reconnect else None,
            on_bus=on_bus,
            wrong_line_s=WRONG_LINE_S if spec.is_serial else None,
            side=[truth] if truth is not None else None,
        )
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if outputs is not None:
            outputs.close()
        if truth is not None:
            truth.shutdown()
        try:
            close_link(holder["bus"])
        except (can.CanError, OSError) as exc:  # the link is gone already (the IMU side closed it)
            print(f"[filter] bus shutdown: {exc}", file=sys.stderr)
    print(_live_summary(service, outputs, holder["bus"], spec, result))
    return _live_status(service, result, outputs.epochs if outputs is not None else 0)


def _outputs(args: argparse.Namespace, service: ErectionService, watch: dict[str, Any]) -> Outputs:
    """A live run's outputs, without the bus (set once the link is open)."""
    from sdins.filter_service.outputs import Outputs

    return Outputs(
        service,
        out=args.out,
        status=None if args.quiet else StderrProgress(),
        total_s=args.epochs * service.config.dt_s if args.epochs else None,
        live=True,
        **watch,
    )


def _first_missing(out: str | None) -> Path | None:
    """The outermost folder of ``out``'s that does not exist yet (the outputs will make it), or None."""
    if out is None:
        return None
    missing = None
    for folder in Path(out).absolute().parents:
        if folder.exists():
            break
        missing = folder
    return missing


def _unmade(outputs: Outputs, out: str | None, missing: Path | None) -> None:
    """Outputs made for a link that did not open: closed, and what they made taken back (the JSON-lines
    file while nothing is in it, the folders made for it while empty): a run that never started
    leaves nothing."""
    outputs.close()
    if out is None or not Path(out).is_file() or Path(out).stat().st_size:
        return
    path = Path(out).absolute()
    path.unlink()
    if missing is not None:
        for folder in path.parents:
            try:
                folder.rmdir()
            except OSError:  # (not empty: something else is in it)
                return
            if folder == missing:
                return


def _say_listening(args: argparse.Namespace, service: ErectionService, bus: Any, truth: bool) -> None:
    """The lines once the link is open: who may command the service, what the kernel does for it (on
    SocketCAN), the LISTENING line a launcher waits for, and what ``--wait-start`` waits for."""
    from sdins.filter_service.live_bus import kernel_text

    spec: BusSpec = args.bus
    if not spec.is_serial:  # (a serial IMU's line carries no control frame)
        print(control_notice(service), file=sys.stderr, flush=True)
        kernel = kernel_text(bus)
        if kernel is not None:
            print(f"[filter] {spec.text}: {kernel}", file=sys.stderr, flush=True)
    print(f"{LISTENING} {spec.text}" + (f" (truth on {args.truth})" if truth else ""), file=sys.stderr, flush=True)
    if args.wait_start:
        print(waiting_hint(service, args.control_id), file=sys.stderr, flush=True)


def _live_status(service: ErectionService, result: LiveResult | None, epochs: int) -> int:
    """The exit status of a live run from how it ended: 130 stopped, 4 a wrong line or no level, 3 the
    link lost, else 0."""
    from sdins.filter_service.live import End

    if result is None or result.end is End.STOPPED:
        return 130
    if result.end is End.WRONG_LINE:  # (its FAULT no_feed_frames line said why)
        return EXIT_NO_LEVEL
    if result.end is End.LINK_LOST:
        return EXIT_LINK_LOST
    return _no_level(service, epochs) or 0


def _live_summary(service: ErectionService, outputs: Any, bus: Any, spec: BusSpec, result: LiveResult | None) -> str:
    """The live run's one line at its end: epochs, the final state, the frames, the link, how it ended."""
    from sdins.protocol.contract import State
    from sdins.protocol.receive import format_counts

    last = outputs.last if outputs is not None else None
    state = last.state.name if last is not None else State.WAITING.name
    link = getattr(bus, "stats", None)
    if spec.is_serial and link is not None:
        link_text = f"; line {link.bytes} bytes in {link.reads} reads"
    else:
        link_text = f"; link noise {link.noise_lines} lines ({format_counts(dict(link.noise))})" if link else ""
    if result is not None and result.kernel_drops is not None:
        link_text += f"; kernel drops {result.kernel_drops}"
    if result is not None and result.bus_errors.frames:
        link_text += f"; error frames {result.bus_errors.text()}"
    return (
        f"filtered {outputs.epochs if outputs else 0} epochs, final state {state}; "
        f"frames {_frames_text(service)}{link_text}; {_end_text(service, result)}"
    )


def _no_level(service: ErectionService, epochs: int) -> int | None:
    """EXIT_NO_LEVEL, with one line saying why, when the run made no epoch for a feed's fault."""
    faults = set(service.faults)
    if epochs or not faults & {"no_feed_frames", "coarse_level"}:
        return None
    why = service.feed_problem or ", ".join(sorted(faults))
    print(
        f"sdins filter: no level: FAULT {', '.join(sorted(faults & {'no_feed_frames', 'coarse_level'}))}: {why}",
        file=sys.stderr,
    )
    return EXIT_NO_LEVEL


def _frames_text(service: ErectionService) -> str:
    """The contract's frame classes, and a feed's own counts (its profile's frames, the other nodes')."""
    from sdins.protocol.receive import format_counts

    text = format_counts(service.rx.summary())
    if service.front is not None:
        frames = service.front.summary()["frames"]  # (a front end's frames by kind)
        text += (
            f"; feed {service.front.profile.name}: {format_counts(frames if isinstance(frames, Mapping) else {})}, "
            f"other nodes' frames {service.front.other_frames}"
        )
        if service.feed_problem is not None:
            text += f"; {service.feed_problem}"
    return text


def _end_text(service: ErectionService, result: LiveResult | None) -> str:
    from sdins.filter_service.live import End

    if result is None:
        return "interrupted"
    text = f"ended: {result.end.value}"
    eos = service.end_of_stream
    if result.end is End.END_OF_STREAM and eos is not None:
        text += f" ({eos['reason'].lower()}: {eos['samples']} samples sent, {service.n_samples} processed)"
    if result.link_lost:
        text += f"; link lost {len(result.link_lost)}x ({result.link_lost[-1]}), reopened {result.reconnects}x"
    for kind, n in service.native.status_problems.most_common(3):
        text += f"; refused {n} IMU_Status ({kind}; the last: {service.native.last_status_problem[kind]})"
    if result.reader_errors:
        text += f"; reader errors {result.reader_errors} (last: {result.last_reader_error})"
    return text
