"""``sdins filter``: the real-time erection service on a bus, or a replay of a recording.

``sdins filter --bus SPEC [--preset NAME | --config FILE.toml] [--out FILE.jsonl] [--rerun FILE.rrd|serve|spawn]``
``sdins filter --replay FILE.{log,asc,blf} --out FILE.jsonl`` (as fast as possible, deterministic)

Frames are received through a python-can ``Notifier``; the ``Listener`` only queues them (and, unlike
a bare Notifier, survives any exception: it counts it and goes on). The main thread runs the service
and publishes each epoch on the bus, as a JSON line and as rerun timelines.
"""

from __future__ import annotations

import argparse
import itertools
import json
import queue
import signal
import sys
import threading
import time
from collections.abc import Iterable
from pathlib import Path
from typing import IO, Any

import can

from protocol.cliutil import check_output_path, positive_float, positive_int
from protocol.record import SUFFIXES, replay
from protocol.transport import BusSpec, add_bus_arguments, open_bus

from .config import ErectionConfig, preset
from .service import EpochResult, ErectionService, ServiceConfig, State


class ServiceListener(can.Listener):
    """Queues frames for the service thread; never raises, counts the reader's errors."""

    def __init__(self) -> None:
        self.queue: queue.SimpleQueue[can.Message] = queue.SimpleQueue()
        self.errors = 0
        self.last_error: str | None = None

    def on_message_received(self, msg: can.Message) -> None:
        self.queue.put(msg)

    def on_error(self, exc: Exception) -> None:
        # python-can's Notifier ends its thread on an exception unless a listener handles it
        # (python-can issues #907, #1667): count it, back off a little, and keep reading.
        self.errors += 1
        self.last_error = f"{type(exc).__name__}: {exc}"
        time.sleep(0.01)

    def stop(self) -> None:
        pass


class Outputs:
    """Where each epoch goes: the bus, a JSON-lines file, rerun, and a status line."""

    def __init__(
        self,
        service: ErectionService,
        *,
        bus: can.BusABC | None = None,
        out: str | Path | None = None,
        rerun: str | None = None,
        status: bool = False,
    ) -> None:
        self.service = service
        self.bus = bus
        self.status = status
        self.send_failed = 0
        self.estimate_sent_at = 0.0
        self.epochs = 0
        self.last: EpochResult | None = None
        self._file: IO[str] | None = None
        if out is not None:
            path = Path(out)
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file = path.open("w", encoding="utf-8")
        self.rerun = None
        if rerun is not None:
            from .rerun_log import RerunLogger

            self.rerun = RerunLogger(rerun)
            if rerun.startswith("serve"):
                print(f"[filter] rerun: connect a viewer to {self.rerun.url}", file=sys.stderr, flush=True)

    def emit(self, results: Iterable[EpochResult]) -> None:
        for r in results:
            if self.bus is not None:
                for i, msg in enumerate(self.service.output_frames(r)):
                    try:
                        self.bus.send(msg, timeout=0.1)
                    except can.CanError:
                        self.send_failed += 1
                    if i == 0:
                        self.estimate_sent_at = time.time()  # ERECT_Estimate is the first frame out
            if self._file is not None:
                self._file.write(json.dumps(r.to_json()) + "\n")
                self._file.flush()
            if self.rerun is not None:
                self.rerun.log(r)
            self.epochs += 1
            self.last = r
            if self.status:
                self.print_status(r)

    def print_status(self, r: EpochResult) -> None:
        arc = r.to_json()
        est, sig = arc["est_arcsec"], arc["sigma_arcsec"]
        rx = self.service.rx
        print(
            f"\r[filter] epoch {r.epoch:5d} t={r.t_s:7.1f} s {r.state.name:9s} beta {est['beta']:10.2f} "
            f"+-{sig['beta']:6.2f}  gamma {est['gamma']:10.2f} +-{sig['gamma']:6.2f} arcsec  "
            f"frames {rx.total} rejected {rx.rejected}   ",
            end="",
            file=sys.stderr,
            flush=True,
        )

    def close(self) -> None:
        if self.status and self.last is not None:
            print(file=sys.stderr)
        if self._file is not None:
            self._file.close()
        if self.rerun is not None:
            self.rerun.close()


def run_replay(service: ErectionService, source: str | Path | Iterable[can.Message], outputs: Outputs) -> int:
    """Feed a recording (a path, or its frames) through the service, as fast as possible; deterministic."""
    frames = replay(source) if isinstance(source, (str, Path)) else source
    for msg in frames:
        outputs.emit(service.handle(msg))
        service.tick(msg.timestamp)
    outputs.emit(service.finish())
    return outputs.epochs


def run_live(
    service: ErectionService,
    bus: can.BusABC,
    outputs: Outputs,
    *,
    stop: threading.Event,
    max_epochs: int | None = None,
    idle_exit_s: float | None = None,
    record_input: str | None = None,
) -> None:
    """Receive through a Notifier until ``stop``, ``max_epochs`` or ``idle_exit_s`` without frames."""
    listener = ServiceListener()
    listeners: list[can.Listener] = [listener]
    if record_input is not None:
        listeners.append(can.Logger(record_input))
    notifier = can.Notifier(bus, listeners, timeout=0.05)
    last_frame = time.monotonic()
    seen = False
    try:
        while not stop.is_set():
            try:
                msg = listener.queue.get(timeout=0.05)
            except queue.Empty:
                if service.tick(time.time()) and outputs.status and outputs.last is not None:
                    outputs.print_status(outputs.last)
                if idle_exit_s is not None and seen and time.monotonic() - last_frame > idle_exit_s:
                    break
                continue
            seen = True
            last_frame = time.monotonic()
            outputs.emit(service.handle(msg))
            if max_epochs is not None and outputs.epochs >= max_epochs:
                return
        while True:  # the stream ended or we were stopped: what was received, then the tail
            try:
                outputs.emit(service.handle(listener.queue.get_nowait()))
            except queue.Empty:
                break
        outputs.emit(service.finish())
    finally:
        notifier.stop()
        service.reader_errors = listener.errors


def _service_from_args(args: argparse.Namespace) -> ErectionService:
    if args.config is not None:
        config = ErectionConfig.from_toml(args.config)
    else:
        config = preset(args.preset)
    if args.dt is not None:
        config = config.replace(dt_s=args.dt)
    settings = ServiceConfig(
        converged_arcsec=args.converged_arcsec,
        control_id=args.control_id,
        autostart=not args.wait_start,
    )
    return ErectionService(config, settings)


def run(args: argparse.Namespace) -> int:
    if (args.bus is None) == (args.replay is None):
        raise ValueError("give either --bus SPEC (live) or --replay FILE")
    r = args.rerun
    if r is not None and r != "spawn" and not r.endswith(".rrd") and not (r == "serve" or r.startswith("serve:")):
        raise ValueError(f"--rerun {r}: expected a .rrd file, 'serve', 'serve:PORT' or 'spawn'")
    service = _service_from_args(args)  # config errors before anything starts
    if args.out is not None:
        check_output_path(args.out, "--out")
    if r is not None and r.endswith(".rrd"):
        check_output_path(r, "--rerun", suffixes=(".rrd",))
    if args.record_input is not None:
        check_output_path(args.record_input, "--record-input", suffixes=SUFFIXES)
    if args.replay is not None:
        frames = replay(args.replay)
        first = next(frames, None)  # a recording that is not one is refused before any output is made
        replay_out = Outputs(service, out=args.out, rerun=args.rerun, status=not args.quiet)
        try:
            n = run_replay(service, itertools.chain([] if first is None else [first], frames), replay_out)
        finally:
            replay_out.close()
        print(f"replayed {args.replay}: {n} epochs; frames {service.rx.summary()}")
        return 0
    spec: BusSpec = args.bus
    bus = open_bus(spec)
    stop = threading.Event()
    previous: dict[signal.Signals, Any] = {}
    outputs: Outputs | None = None
    try:
        outputs = Outputs(service, bus=bus, out=args.out, rerun=args.rerun, status=not args.quiet)
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())
        run_live(service, bus, outputs, stop=stop, max_epochs=args.epochs, idle_exit_s=args.idle_exit,
                 record_input=args.record_input)  # fmt: skip
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if outputs is not None:
            outputs.close()
        try:
            bus.shutdown()
        except (can.CanError, OSError) as exc:  # the link is gone already (the IMU side closed it)
            print(f"[filter] bus shutdown: {exc}", file=sys.stderr)
    last = outputs.last if outputs is not None else None
    state = last.state.name if last is not None else State.WAITING.name
    print(f"filtered {outputs.epochs if outputs else 0} epochs, final state {state}; frames {service.rx.summary()}; "
          f"reader errors {service.reader_errors}")  # fmt: skip
    return 130 if stop.is_set() else 0


def _control_id(text: str) -> int:
    try:
        v = int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an 11-bit CAN ID like 0x080, got {text!r}") from None
    if not 0 <= v < 0x800:
        raise argparse.ArgumentTypeError(f"expected an 11-bit CAN ID (0..0x7FF), got {text!r}")
    return v




def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from .config import PRESETS

    p = subparsers.add_parser("filter", help="the erection service: live on a bus, or a replay")
    src = p.add_argument_group("source (one of)")
    add_bus_arguments(src, required=False)
    src.add_argument("--replay", default=None, help="a recording (.log, .asc, .blf), as fast as possible")
    cfg = p.add_mutually_exclusive_group()
    cfg.add_argument("--preset", default="baseline", choices=list(PRESETS), help="filter preset (default: %(default)s)")
    cfg.add_argument("--config", default=None, help="filter configuration TOML")
    p.add_argument("--dt", type=positive_float, default=None, help="epoch, s (default: the config's, 1 s)")
    p.add_argument("--out", default=None, help="JSON lines, one object per epoch")
    p.add_argument("--rerun", default=None, help="FILE.rrd (headless), serve[:PORT] (127.0.0.1 only), or spawn")
    p.add_argument("--record-input", default=None, help="also record every received frame (.log/.asc/.blf)")
    p.add_argument("--epochs", type=positive_int, default=None, help="stop after this many epochs")
    p.add_argument("--idle-exit", type=positive_float, default=None, help="stop after this many seconds without frames")
    p.add_argument("--converged-arcsec", type=positive_float, default=10.0, help="CONVERGED threshold (default: 10)")
    p.add_argument("--control-id", type=_control_id, default=0x080, help="ID obeyed for ERECT_Control (0x080)")
    p.add_argument("--wait-start", action="store_true", help="wait for a START command")
    p.add_argument("--quiet", action="store_true", help="no live status line")
    p.set_defaults(func=run)
