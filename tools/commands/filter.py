"""``sdins filter``: the real-time erection service on a bus, or a replay of a recording.

``sdins filter --bus SPEC [--preset NAME | --config FILE.toml] [--out FILE.jsonl] [--rerun FILE.rrd|web|serve|spawn]
[--metrics [HOST:]PORT]
[--reconnect]``; ``sdins filter --replay FILE.{log,asc,blf} --out FILE.jsonl`` (as fast as possible,
deterministic). The run loops are :mod:`sdins.filter_service.live`; this module is the command line
only (heavy imports inside :func:`run`, so that ``--help`` answers at once).

Exit status: 0 after a clean end (the emulator's end of stream, ``--epochs``, ``--idle-exit``, the end
of a replay), 2 for bad input (a serial line at a baud rate that cannot carry the feed, or whose bytes
carry none of its datagrams in the first second), 3 when the link was lost (without ``--reconnect``),
4 when a replay, an idle exit or the end of stream came without a level (the feed never matched: FAULT
``no_feed_frames``; the mounting never levelled: FAULT ``coarse_level``; one line says which), 130 on
Ctrl-C.
"""

from __future__ import annotations

import argparse
import itertools
import math
import shutil
import signal
import sys
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sdins.filter_service.config import PRESETS, ErectionConfig, preset

from ..cliutil import (
    StderrProgress,
    add_bus_arguments,
    check_output_path,
    control_id,
    positive_float,
    positive_int,
)
from .control import CONTROL_ID

if TYPE_CHECKING:
    from sdins.filter_service.live import LiveResult
    from sdins.filter_service.service import ErectionService

EXIT_LINK_LOST = 3
WRONG_LINE_S = 1.0  # a serial line whose bytes carry no datagram of the feed for this long ends the run (4)
EXIT_NO_LEVEL = 4  # the run ended without one epoch: its feed never matched, or it never levelled


def _service_from_args(args: argparse.Namespace) -> ErectionService:
    from sdins.filter_service.config import ServiceConfig
    from sdins.filter_service.service import ErectionService

    feed = feed_setup(args)
    base = None if feed is None else feed_filter_config_of(feed)
    if args.config is not None:
        config = ErectionConfig.from_toml(args.config, base=base)
    elif base is not None:  # a preset's own keys (adaptive: the sway found from the readings) over the feed's
        config = base.replace(**_preset_keys(args.preset))
    else:
        config = preset(args.preset)
    if args.dt is not None:
        config = config.replace(dt_s=args.dt)
    settings = ServiceConfig(
        converged_arcsec=args.converged_arcsec,
        control_id=args.control_id,
        autostart=not args.wait_start,
    )
    return ErectionService(
        config, settings, feed=feed, control_verifier=_control_verifier(args), output_signer=_output_signer(args)
    )


def check(args: argparse.Namespace) -> ErectionService:
    """The inputs of ``sdins filter`` that make its service (preset, config, feed, keys, the link's kind)
    checked before a bus, a port or a file is opened; the service made of them (``ValueError`` naming
    the option otherwise). What ``sdins demo`` asks first, so a bad input makes no folder."""
    service = _service_from_args(args)
    spec = args.bus
    profile = service.feed.profile if service.feed is not None else None
    if spec is not None:
        if profile is not None and profile.link == "serial" and not spec.is_serial:
            raise ValueError(f"--feed {profile.name}: a serial IMU is read with --bus serial:<port>[@baud]")
        if spec.is_serial:
            check_serial_line(spec, profile)
    if args.truth is not None:
        from sdins.protocol.udp_frames import parse_udp

        parse_udp(args.truth)
    return service


def _output_signer(args: argparse.Namespace) -> Any:
    """The output key's signer (``--output-key``, or ``output_key`` in the config's ``[service]``), or
    None: the outputs unauthenticated (as they always were)."""
    from sdins.protocol.secoc import (
        OUTPUT_RESERVE,
        FreshnessCounter,
        OutputSigner,
        check_writable,
        freshness_path,
        load_key,
    )

    key_path, fv_path = args.output_key, args.output_freshness
    if key_path is None and args.config is not None:
        table = service_table(args.config)
        key_path = table.get("output_key")
        fv_path = fv_path if fv_path is not None else table.get("output_freshness")
    if key_path is None:
        return None
    key = load_key(key_path)
    path = Path(fv_path) if fv_path is not None else freshness_path(key, "output-tx")
    check_writable(path)
    return OutputSigner(key, FreshnessCounter(path, reserve=OUTPUT_RESERVE))


def _control_verifier(args: argparse.Namespace) -> Any:
    """The control key's verifier (``--control-key``, or ``control_key`` in the config's ``[service]``),
    or None: control unauthenticated."""
    from sdins.protocol.secoc import FreshnessVerifier, check_writable, freshness_path, load_key

    key_path, fv_path = args.control_key, args.control_freshness
    if key_path is None and args.config is not None:
        table = service_table(args.config)
        key_path = table.get("control_key")
        fv_path = fv_path if fv_path is not None else table.get("control_freshness")
    if key_path is None:
        return None
    key = load_key(key_path)
    path = Path(fv_path) if fv_path is not None else freshness_path(key, "control-rx")
    check_writable(path)
    return FreshnessVerifier(key, path)


def waiting_hint(service: ErectionService, control_id: int) -> str:
    """What ``--wait-start`` waits for, and how to send it on this machine (the key's frame with a key)."""
    tap = "--bus <the emulator's tap> with sdins emulate --bus pty --taps 1"
    if service.control.authenticated:
        return (
            "[filter] waiting for START: an ERECT_ControlSecured frame (0x081) signed by the control key "
            f"(on this machine: sdins control start --key <the key file> {tap})"
        )
    return (
        f"[filter] waiting for START: an ERECT_Control frame on ID 0x{control_id:03X} "
        f"(on this machine: sdins control start {tap})"
    )


LISTENING = "[filter] listening on"  # the line a process that starts the service waits for (its readiness)


def control_notice(service: ErectionService) -> str:
    """What the service obeys and signs, said at the start (stderr)."""
    v, signer = service.control.verifier, service.output_signer
    lines = [
        "[filter] control is unauthenticated: any node on the bus can START, RESET or STOP this "
        "service (give --control-key FILE: docs/security.md)"
        if v is None
        else f"[filter] control authenticated: only ERECT_ControlSecured (0x081) frames signed by key "
        f"{v.key_check} are obeyed; freshness in {v.path}"
    ]
    if signer is not None:
        lines.append(
            f"[filter] outputs signed by key {signer.key_check}: an ERECT_Authenticator (0x206) after each "
            f"ERECT_Estimate and ERECT_Status; freshness in {signer.counter.path}"
        )
    return "\n".join(lines)


def service_table(path: str | Path) -> dict[str, str]:
    """The ``[service]`` table of a filter config TOML (``control_key``, ``control_freshness``,
    ``output_key``, ``output_freshness``: paths, relative to the file's folder), empty when it has none.

    Raises
    ------
    ValueError
        An unknown key in it, or a value that is not a string.
    """
    from sdins.protocol.fields import read_toml

    data = read_toml(Path(path), "the config").get("service", {})
    known = {"control_key", "control_freshness", "output_key", "output_freshness"}
    if not isinstance(data, dict) or set(data) - known:
        extra = sorted(set(data) - known) if isinstance(data, dict) else data
        raise ValueError(f"{path}: [service] takes {', '.join(sorted(known))}; got {extra!r}")
    out = {}
    for k, v in data.items():
        if not isinstance(v, str):
            raise ValueError(f"{path}: [service] {k} must be a path (a string), got {v!r}")
        out[k] = str(Path(path).parent / Path(v).expanduser())
    return out


def _preset_keys(name: str) -> dict[str, Any]:
    """What preset ``name`` changes from the paper baseline (the keys a feed's config takes from it)."""
    import dataclasses

    base, chosen = dataclasses.asdict(ErectionConfig()), dataclasses.asdict(preset(name))
    return {k: v for k, v in chosen.items() if v != base[k]}


def feed_filter_config_of(feed: Any) -> ErectionConfig:
    from sdins.filter_service.feed_setup import feed_filter_config

    return feed_filter_config(feed.profile)


def feed_setup(args: argparse.Namespace) -> Any:
    """The ``--feed``/``--mount``/``--heading-deg``/``--j1939-source`` arguments as a FeedSetup (None: native)."""
    from sdins.protocol.feeds import NATIVE, parse_mount
    from sdins.protocol.feeds.load import load_feed_profile

    if args.feed in (None, NATIVE):
        for flag, v in (
            ("--mount", args.mount),
            ("--heading-deg", args.heading_deg),
            ("--j1939-source", args.j1939_source),
            ("--rate", getattr(args, "rate", None)),
        ):
            if v is not None:
                raise ValueError(f"{flag} needs --feed (the native feed's axes are the body's)")
        return None
    from sdins.filter_service.feed_setup import FeedSetup

    h = args.heading_deg
    if h is not None and not (math.isfinite(h) and -360.0 <= h <= 360.0):
        raise ValueError(f"--heading-deg must be a finite angle in [-360, 360] deg, got {h!r}")
    profile = with_feed_rate(load_feed_profile(args.feed), getattr(args, "rate", None))
    mount = None if args.mount is None else parse_mount(args.mount, where="--mount")
    if args.j1939_source is not None and getattr(profile, "ids", None) != "j1939":
        raise ValueError(f"--j1939-source: feed {profile.name!r} is not J1939")
    return FeedSetup(profile, mount=mount, heading_deg=args.heading_deg, j1939_source=args.j1939_source)


def with_feed_rate(profile: Any, rate: float | None) -> Any:
    """``--rate``: a serial profile at another of its rates; a CAN profile's must be its own."""
    from sdins.protocol.serial.profile import SerialProfile, with_rate

    if rate is None:
        return profile
    if isinstance(profile, SerialProfile):
        return with_rate(profile, rate)
    if not math.isclose(rate, 1.0 / profile.period_s, rel_tol=1e-9):
        raise ValueError(
            f"--rate {rate:g} Hz: feed {profile.name!r} runs at {1.0 / profile.period_s:g} Hz (its period_s)"
        )
    return profile


def check_serial_line(spec: Any, profile: Any) -> int:
    """The baud rate a serial spec reads ``profile`` at (its ``@baud``, or the profile's); ValueError
    when that line cannot carry the datagram rate, or the feed is not a serial profile."""
    from sdins.protocol.serial.profile import BITS_PER_BYTE_ON_THE_LINE, SerialProfile

    if not isinstance(profile, SerialProfile):
        raise ValueError(
            f"--bus {spec.text}: a serial line carries a serial IMU's datagrams: give --feed stim300 "
            "(or a serial profile)"
        )
    baud = int(spec.kwargs.get("baud", profile.baud))
    need = profile.layout.length * profile.rate_hz
    have = baud / BITS_PER_BYTE_ON_THE_LINE
    if need > have:
        raise ValueError(
            f"--bus {spec.text}: {baud} bit/s carries {have:.0f} bytes/s, but {profile.name}'s "
            f"{profile.layout.length}-byte datagrams at {profile.rate_hz:g} Hz need {need:.0f} (raise the baud rate "
            f"or lower --rate; the profile's is {profile.baud})"
        )
    return baud


def add_feed_arguments(p: argparse.ArgumentParser, *, receiver: bool) -> None:
    from sdins.protocol.feeds.names import SERIAL_SHIPPED, SHIPPED

    g = p.add_argument_group("feed (a real IMU's frames)")
    g.add_argument(
        "--feed",
        default=None,
        metavar="NAME|FILE.toml",
        help=(
            f"feed profile: native (default); CAN {', '.join(SHIPPED)}; serial {', '.join(SERIAL_SHIPPED)}; "
            "or a profile file (docs/feeds.md)"
        ),
    )
    g.add_argument(
        "--mount",
        default=None,
        metavar="R11,...,R33",
        help="rotation from the feed's sensor axes to the body's (body = R sensor, row-major; default: the profile's)",
    )
    if receiver:
        g.add_argument(
            "--heading-deg",
            type=float,
            default=None,
            help="the body's heading (its z axis, clockwise from north), if known",
        )
        g.add_argument(
            "--j1939-source",
            type=lambda t: int(t, 0),
            default=None,
            metavar="SA",
            help="J1939: take only this source address (default: lock the first seen)",
        )
        g.add_argument(
            "--rate",
            type=float,
            default=None,
            metavar="HZ",
            help="a serial IMU's output rate, one its profile allows (default: the profile's)",
        )


def run(args: argparse.Namespace) -> int:
    import can

    from sdins.filter_service.live import End, is_serial_capture, run_live, run_replay, serial_capture
    from sdins.filter_service.outputs import Outputs
    from sdins.protocol.contract import State
    from sdins.protocol.receive import format_counts
    from sdins.protocol.record import SUFFIXES, replay
    from sdins.protocol.transport import BusSpec, open_bus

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
    if args.replay is not None and (serial or is_serial_capture(args.replay)):
        capture = serial_capture(service, args.replay)  # (a serial line carries no control frame: no notice)
        replay_out = Outputs(service, out=args.out, status=None if args.quiet else StderrProgress(), **watch)
        announce_watch(replay_out)
        try:
            n = run_replay(service, capture, replay_out, max_epochs=args.epochs, wrong_line_s=WRONG_LINE_S)
        finally:
            replay_out.close()
        print(f"replayed {args.replay}: {n} epochs; frames {_frames_text(service)}")
        return _no_level(service, n) or 0
    if args.replay is not None:
        frames = replay(args.replay)
        first = next(frames, None)  # a recording that is not one is refused before any output is made
        print(control_notice(service), file=sys.stderr, flush=True)
        replay_out = Outputs(service, out=args.out, status=None if args.quiet else StderrProgress(), **watch)
        announce_watch(replay_out)
        try:
            n = run_replay(
                service, itertools.chain([] if first is None else [first], frames), replay_out, max_epochs=args.epochs
            )
        finally:
            replay_out.close()
        print(f"replayed {args.replay}: {n} epochs; frames {_frames_text(service)}")
        return _no_level(service, n) or 0
    spec: BusSpec = args.bus
    if spec.is_serial and spec.interface != "sdins_serial":
        raise ValueError(f"--bus {spec.text}: the service reads a serial line as serial:<port>[@baud]")
    if serial and not spec.is_serial:
        raise ValueError(f"--feed {service.feed.profile.name}: a serial IMU is read with --bus serial:<port>[@baud]")  # type: ignore[union-attr]
    if spec.is_serial:
        from sdins.protocol.serial.port import SerialReader

        baud = check_serial_line(spec, service.feed.profile if service.feed is not None else None)
        port = spec.channel or ""
        open_link: Any = lambda: SerialReader(port, baud)  # noqa: E731
    else:
        open_link = lambda: open_bus(spec)  # noqa: E731
    if spec.interface == "sdins_slcan" and spec.channel and spec.channel.startswith("/dev/pts/") and spec.kwargs:
        print(
            f"[filter] {spec.text}: a pseudo-terminal carries no CAN bit rate; the device is told "
            f"S<n> for {spec.kwargs['bitrate']} bit/s and may refuse it",
            file=sys.stderr,
        )
    truth = None
    if args.truth is not None:  # (the side channel first: its port in use is refused before the line opens)
        from sdins.protocol.udp_frames import UdpFrameBus

        if not spec.is_serial:
            raise ValueError("--truth is a serial IMU's side channel: on a CAN bus the truth comes on the bus")
        truth = UdpFrameBus(args.truth, listen=True)
    try:
        bus = open_link()
    except (ValueError, OSError):
        if truth is not None:
            truth.shutdown()
        raise
    if not spec.is_serial:  # (a serial IMU's line carries no control frame)
        print(control_notice(service), file=sys.stderr, flush=True)
    print(f"{LISTENING} {spec.text}" + (f" (truth on {args.truth})" if truth else ""), file=sys.stderr, flush=True)
    if args.wait_start:
        print(waiting_hint(service, args.control_id), file=sys.stderr, flush=True)
    holder = {"bus": bus}
    stop = threading.Event()
    previous: dict[signal.Signals, Any] = {}
    outputs: Outputs | None = None
    result = None
    try:
        total_s = args.epochs * service.config.dt_s if args.epochs else None
        outputs = Outputs(
            service,
            bus=None if spec.is_serial else bus,
            out=args.out,
            status=None if args.quiet else StderrProgress(),
            total_s=total_s,
            live=True,
            **watch,
        )
        announce_watch(outputs)

        def on_bus(new: can.BusABC) -> None:
            holder["bus"] = new
            if outputs is not None and not spec.is_serial:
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
            holder["bus"].shutdown()
        except (can.CanError, OSError) as exc:  # the link is gone already (the IMU side closed it)
            print(f"[filter] bus shutdown: {exc}", file=sys.stderr)
    last = outputs.last if outputs is not None else None
    state = last.state.name if last is not None else State.WAITING.name
    link = getattr(holder["bus"], "stats", None)
    if spec.is_serial and link is not None:
        link_text = f"; line {link.bytes} bytes in {link.reads} reads"
    else:
        link_text = f"; link noise {link.noise_lines} lines ({format_counts(dict(link.noise))})" if link else ""
    print(
        f"filtered {outputs.epochs if outputs else 0} epochs, final state {state}; "
        f"frames {_frames_text(service)}{link_text}; {_end_text(service, result)}"
    )
    if result is None or result.end is End.STOPPED:
        return 130
    if result.end is End.WRONG_LINE:  # (its FAULT no_feed_frames line said why)
        return EXIT_NO_LEVEL
    if result.end is End.LINK_LOST:
        return EXIT_LINK_LOST
    return _no_level(service, outputs.epochs if outputs else 0) or 0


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
        text += (
            f"; feed {service.front.profile.name}: {format_counts(service.front.summary()['frames'])}, "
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


def add_watch_arguments(p: argparse.ArgumentParser) -> None:
    """``--rerun``, ``--metrics``, ``--allow-remote``: where a person or a machine watches the run."""
    g = p.add_argument_group("watch it (rerun, Prometheus, status)")
    g.add_argument(
        "--rerun",
        action="append",
        default=None,
        metavar="TARGET",
        help="FILE.rrd (headless), web[:[HOST:]PORT] (rerun's web viewer for a browser, default port 9090), "
        "serve[:PORT] (a native viewer's gRPC), or spawn; a file and one server may both be given",
    )
    g.add_argument(
        "--rerun-memory-limit",
        default=None,
        metavar="SIZE",
        help="what the rerun server keeps for viewers that connect late (default: 256MB; the oldest goes first)",
    )
    g.add_argument(
        "--metrics",
        default=None,
        metavar="[HOST:]PORT",
        help="serve /metrics (Prometheus) and /status (the last epoch's JSON line) on 127.0.0.1:PORT",
    )
    g.add_argument(
        "--allow-remote",
        action="store_true",
        help="let --rerun web:HOST:PORT and --metrics HOST:PORT name an address other machines reach",
    )


def watch_options(args: argparse.Namespace) -> dict[str, Any]:
    """The :class:`~sdins.filter_service.outputs.Outputs` keywords of ``--rerun``/``--metrics``, checked
    (a host that is not loopback without ``--allow-remote``, a port in use: ``ValueError``, status 2)."""
    from sdins.filter_service.monitor import check_port_free, parse_listen
    from sdins.filter_service.rerun_log import plan_targets

    metrics = None
    if args.metrics is not None:
        metrics = parse_listen(args.metrics, "--metrics", allow_remote=args.allow_remote)
        check_port_free(metrics, "--metrics")
    if args.rerun:
        plan_targets(args.rerun, allow_remote=args.allow_remote)
    return {
        "rerun": args.rerun,
        "metrics": metrics,
        "allow_remote": args.allow_remote,
        "rerun_memory_limit": args.rerun_memory_limit,
    }


def announce_watch(outputs: Any) -> None:
    """The URLs to open (one line each, on stderr, at once: a script waits for them)."""
    if outputs.rerun is not None and outputs.rerun.viewer_url:
        print(f"[filter] rerun web viewer: {outputs.rerun.viewer_url}", file=sys.stderr, flush=True)
    elif outputs.rerun is not None and outputs.rerun.url.startswith("rerun+"):
        print(
            f"[filter] rerun: connect a viewer with: rerun --connect {outputs.rerun.url}", file=sys.stderr, flush=True
        )
    if outputs.monitor is not None:
        u = outputs.monitor.url
        print(f"[filter] metrics: {u}/metrics  status: {u}/status", file=sys.stderr, flush=True)


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("filter", help="the erection service: live on a bus, or a replay")
    src = p.add_argument_group("source (one of)")
    add_bus_arguments(src, required=False)
    src.add_argument(
        "--replay",
        default=None,
        help="a recording (.log, .asc, .blf; a serial line's .sdser, .bin or .raw), as fast as possible",
    )
    cfg = p.add_mutually_exclusive_group()
    cfg.add_argument("--preset", default="baseline", choices=list(PRESETS), help="filter preset (default: %(default)s)")
    cfg.add_argument("--config", default=None, help="filter configuration TOML")
    p.add_argument("--dt", type=positive_float, default=None, help="epoch, s (default: the config's, 1 s)")
    p.add_argument("--out", default=None, help="JSON lines, one object per epoch")
    add_watch_arguments(p)
    p.add_argument(
        "--record-input", default=None, help="also record every received frame (.log/.asc/.blf; a serial line: .sdser)"
    )
    p.add_argument("--epochs", type=positive_int, default=None, help="stop after this many epochs")
    p.add_argument("--idle-exit", type=positive_float, default=None, help="stop after this many seconds without frames")
    p.add_argument("--converged-arcsec", type=positive_float, default=10.0, help="CONVERGED threshold (default: 10)")
    p.add_argument("--control-id", type=control_id, default=CONTROL_ID, help="ID obeyed for ERECT_Control (0x080)")
    p.add_argument("--wait-start", action="store_true", help="wait for a START command (sdins control start)")
    p.add_argument(
        "--control-key",
        default=None,
        metavar="FILE",
        help="obey only control frames signed with this key (ERECT_ControlSecured; sdins keygen makes one)",
    )
    p.add_argument(
        "--output-key",
        default=None,
        metavar="FILE",
        help="sign ERECT_Estimate and ERECT_Status with this key (an ERECT_Authenticator after each; sdins verify)",
    )
    p.add_argument(
        "--output-freshness",
        default=None,
        metavar="FILE",
        help="the outputs' freshness file (default: ~/.local/state/sdins/<key check>-output-tx.fv)",
    )
    p.add_argument(
        "--control-freshness",
        default=None,
        metavar="FILE",
        help="where the last obeyed freshness value is kept (default: ~/.local/state/sdins/<key check>-control-rx.fv)",
    )
    p.add_argument(
        "--reconnect",
        action="store_true",
        help="on a lost link keep the state and reopen the port with back-off (default: end, status 3)",
    )
    p.add_argument("--quiet", action="store_true", help="no live status line")
    p.add_argument(
        "--truth",
        default=None,
        metavar="udp:[HOST:]PORT",
        help="a serial IMU's side channel: the emulator's truth (to score the level) and its end of run, "
        "CAN frames over UDP on loopback (sdins emulate --truth sends them)",
    )
    add_feed_arguments(p, receiver=True)
    p.set_defaults(func=run)
