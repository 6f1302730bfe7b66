"""``sdins emulate``: the IMU emulator process (the command line of :class:`sdins.emulator.emulate.Emulator`).

``sdins emulate --bus SPEC --scenario NAME|FILE --seed N --duration S --rate HZ [--speed K | --fast]
[--record FILE] [--samples FILE --feed PROFILE] [fault options]``. Ctrl-C and SIGTERM stop after the
current sample's frames within a second; exit status 0, 2 for bad input, 3 when the pty's peer closed
the link and did not come back within ``--peer-timeout`` (one line says so), 130 when stopped.
"""

from __future__ import annotations

import argparse
import functools
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from sdins.emulator.scenario import SCENARIO_NAMES, Scenario

from ..cliutil import StderrProgress, add_bus_arguments, check_output_path, nonneg_int, positive_float
from .emulate_faults import add_fault_arguments, add_intruder_arguments, scenario_from_args
from .feed_args import add_feed_arguments, with_feed_rate

if TYPE_CHECKING:
    from sdins.emulator.emulate import Emulator
    from sdins.protocol.transport import BusSpec


@dataclass(frozen=True)
class Plan:
    """An emulator run as its arguments ask, every input checked (:func:`check`): nothing opened yet."""

    scenario: Scenario
    profile: Any  # the feed profile (None: the native feed)
    mount: Any
    duration_s: float
    samples: Any  # a recording played in place of the scenario's pad (None: the scenario's)
    intruder: Any
    spec: BusSpec


def check(args: argparse.Namespace) -> Plan:
    """Every input of ``sdins emulate`` checked, before a bus or a file is opened (``ValueError``
    naming the option otherwise): what ``sdins demo`` asks first, so a bad input makes no folder."""
    from sdins.emulator.stats import check_wire_quanta
    from sdins.protocol.codec import Codec
    from sdins.protocol.feeds import NATIVE, parse_mount
    from sdins.protocol.feeds.load import load_feed_profile
    from sdins.protocol.record import SUFFIXES

    sc = scenario_from_args(args)  # every input checked before the bus opens
    profile, mount = None, None
    spec: BusSpec = args.bus
    if args.feed not in (None, NATIVE):
        profile = with_feed_rate(load_feed_profile(args.feed), args.rate)
        mount = None if args.mount is None else parse_mount(args.mount, where="--mount")
        rate = 1.0 / profile.period_s
        serial = profile.link == "serial"
        if serial != spec.is_serial:
            raise ValueError(
                f"--feed {profile.name} is a {profile.link} IMU: give --bus "
                + ("serial-pty[:LINK] or serial:PORT[@BAUD]" if serial else "a CAN bus (pty, slcan:, virtual:, ...)")
            )
        sc = sc.at_rate(rate)
    elif args.mount is not None:
        raise ValueError("--mount needs --feed (the native feed's axes are the body's)")
    elif spec.is_serial:
        raise ValueError(
            f"--bus {spec.text}: a serial line carries a serial IMU: give --feed stim300 (or a serial profile)"
        )
    else:
        check_wire_quanta(sc, Codec.load())
    samples = None
    if args.samples is not None:
        from sdins.emulator.recorded import load_samples

        if profile is None:
            raise ValueError("--samples plays a recording through a feed profile: give --feed (CAN or serial)")
        samples = load_samples(args.samples)
    duration = args.duration if args.duration is not None else (samples.duration_s if samples else sc.duration_s)
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"--duration must be > 0 s, got {duration!r}")
    if samples is not None and duration > samples.duration_s + 1e-9:
        raise ValueError(f"--duration {duration:g} s: the recording {args.samples} holds {samples.duration_s:.3f} s")
    if args.record is not None:
        check_output_path(args.record, "--record", suffixes=(".sdser",) if spec.is_serial else SUFFIXES)
    intruder = _intruder(args, sc.period_s)
    if args.truth is not None:
        from sdins.protocol.udp_frames import parse_udp

        if not spec.is_serial:
            raise ValueError("--truth is a serial IMU's side channel: on a CAN bus the truth rides on the bus itself")
        parse_udp(args.truth)  # (refused before anything starts)
    return Plan(sc, profile, mount, duration, samples, intruder, spec)


def run(args: argparse.Namespace) -> int:
    from sdins.emulator.emulate import DRAIN_S, Emulator
    from sdins.protocol.transport import open_bus

    plan = check(args)
    sc, profile, mount, duration, samples, intruder, spec = (
        plan.scenario, plan.profile, plan.mount, plan.duration_s, plan.samples, plan.intruder, plan.spec
    )  # fmt: skip
    if spec.is_serial:
        if args.go_on_stdin:
            raise ValueError(
                "--go-on-stdin is a shared CAN bus's handshake: a serial line waits for its reader already"
            )
        if intruder is not None:
            raise ValueError("--inject-control and --replay-control send CAN frames: give a CAN bus, not a serial line")
        return _run_serial(args, sc, profile, mount, duration, spec, samples)
    if args.taps and not spec.is_pty:
        raise ValueError("--taps needs --bus pty (a real bus has room for every node already)")
    bus: Any
    if spec.is_pty and args.taps:
        from sdins.protocol.pty_hub import PtyHub

        bus = PtyHub(taps=args.taps, announce=False, **spec.kwargs)
    else:
        bus = open_bus(spec, announce=False) if spec.is_pty else open_bus(spec)
    emu: Emulator | None = None
    previous: dict[signal.Signals, Any] = {}
    gone: list[str] = []  # why the run ended early, when its pty peer left
    try:
        emu = Emulator(
            sc,
            bus,
            seed=args.seed,
            speed=None if args.fast else args.speed,
            record=args.record,
            status=None if args.quiet else StderrProgress(),
            feed=profile,
            mount=mount,
            samples=samples,
            intruder=intruder,
        )
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: emu.stop() if emu else None)
        if spec.is_pty:
            print(f"pty: {bus.channel_info}", flush=True)
            for path in getattr(bus, "tap_paths", []):
                print(f"tap: {path}", flush=True)  # for sdins control, sdins record: the same bus
            print(
                f"[emulate] waiting for a peer to open {bus.channel_info} (slcan:{bus.channel_info})",
                file=sys.stderr,
                flush=True,
            )
            while not bus.wait_open(timeout=0.1):
                if emu.stopping:
                    return 130
            emu.on_sample = functools.partial(_watch_peer, emu, bus, args.peer_timeout, gone)
        if args.go_on_stdin and not _ready_then_go(spec.text):
            return 130
        stats = emu.run(duration)
        if spec.is_pty and getattr(bus, "bitrate", None):
            print(f"[emulate] the peer set {bus.bitrate} bit/s (a pty carries no CAN bit rate)", file=sys.stderr)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if spec.is_pty:
            early = emu is None or emu.stats.stopped_early
            bus.shutdown(drain_timeout=DRAIN_S[1] if early else DRAIN_S[0])
        else:
            bus.shutdown()
    print(f"emulated {stats.samples} samples, sent {stats.frames_sent} frames; {format_summary(stats.summary())}")
    if gone:
        print(f"[emulate] {gone[0]}", file=sys.stderr)
        return EXIT_PEER_GONE
    return 130 if stats.stopped_early else 0


def _ready_then_go(bus: str) -> bool:
    """``--go-on-stdin``: ``ready: BUS`` on stdout, then the first frame only once a line comes on stdin
    (True), or never when stdin ends first (False: the launcher is gone)."""
    print(f"ready: {bus}", flush=True)
    return bool(sys.stdin.readline())


def _run_serial(
    args: argparse.Namespace, sc: Scenario, profile: Any, mount: Any, duration: float, spec: Any, samples: Any
) -> int:
    """The serial IMU: its datagrams on a new pty (``serial-pty``) or a real port (``serial:``)."""
    from sdins.emulator.emulate import Emulator
    from sdins.protocol.serial.port import SerialPty, SerialWriter

    from .feed_args import check_serial_line

    line: Any
    if spec.interface == "sdins_serial_pty":
        line = SerialPty(link=spec.kwargs.get("link"))
    else:
        line = SerialWriter(spec.channel, check_serial_line(spec, profile))
    previous: dict[signal.Signals, Any] = {}
    gone: list[str] = []
    emu: Emulator | None = None
    truth = None
    asked = threading.Event()  # Ctrl-C or SIGTERM
    try:
        if args.truth is not None:
            from sdins.protocol.udp_frames import UdpFrameBus

            truth = UdpFrameBus(args.truth)
        emu = Emulator(
            sc,
            line,
            seed=args.seed,
            speed=None if args.fast else args.speed,
            record=args.record,
            status=None if args.quiet else StderrProgress(),
            feed=profile,
            mount=mount,
            samples=samples,
            truth=truth,
        )

        def stop(*_: Any) -> None:
            asked.set()
            if emu is not None:
                emu.stop()

        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, stop)
        if isinstance(line, SerialPty):
            print(f"pty: {line.path}", flush=True)
            print(
                f"[emulate] {profile.name} at {profile.rate_hz:g} Hz ({profile.layout.length}-byte datagrams, paced at "
                f"{profile.baud} bit/s): waiting for a reader to open {line.path} (serial:{line.path})",
                file=sys.stderr,
                flush=True,
            )
            while not line.wait_open(timeout=0.1):
                if emu.stopping:
                    return 130
            emu.on_sample = functools.partial(_watch_peer, emu, line, args.peer_timeout, gone)
        stats = emu.run(duration)
        if isinstance(line, SerialPty) and not (stats.stopped_early or gone):
            _linger(line, args.linger, asked)  # (the run is sent: the reader ends first, as a real IMU's would)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        line.close()
        if truth is not None:
            truth.shutdown()
    dropped = getattr(line, "dropped_bytes", 0)
    blocked = getattr(line, "blocked", 0)
    print(
        f"emulated {stats.samples} samples, sent {stats.frames_sent} datagrams; {format_summary(stats.summary())}"
        + (f"; dropped {dropped} bytes (no reader)" if dropped else "")
        + (f"; {blocked} datagrams not taken (the reader stopped reading)" if blocked else "")
    )
    if gone:
        print(f"[emulate] {gone[0]}", file=sys.stderr)
        return EXIT_PEER_GONE
    return 130 if stats.stopped_early else 0


def _linger(line: Any, linger_s: float, asked: threading.Event) -> None:
    """After a serial run is sent: the line stays open (a unit still powered, quiet) until the reader
    has read it all and closed it, at most ``linger_s`` (or Ctrl-C): a reader that ends on a quiet line
    (``--idle-exit``) or on the side channel's end ends cleanly, and so does this run."""
    deadline = time.monotonic() + linger_s
    while line.peer_open and time.monotonic() < deadline:
        if asked.wait(0.05):
            return


def _watch_peer(emu: Emulator, bus: Any, timeout_s: float, gone: list[str], k: int) -> None:
    """Between samples: a pty peer that closed the link and has not come back for ``timeout_s`` ends
    the run (a new one on the same path within it carries on, as a restarted service does)."""
    away = bus.peer_gone_s
    if away is not None and away > timeout_s and not gone:
        gone.append(
            f"the peer closed {bus.channel_info} {away:.1f} s ago and did not come back: ended at sample {k} of the run"
        )
        emu.stop()


def format_summary(summary: dict[str, Any]) -> str:
    """An emulator run's summary as one readable line (lateness: send start after its deadline).

    >>> format_summary({"samples": 10, "late_p50_us": 3.0, "late_p99_us": 299000.0, "faults": {"dropped": 0}})
    'samples 10, lateness p50 3 us, lateness p99 299 ms (send start after its deadline), faults none'
    """
    parts = []
    for key, v in summary.items():
        if key.startswith("late_"):
            us = float(v)
            text = f"{us / 1e3:.0f} ms" if us >= 10_000 else f"{us:.0f} us"
            name = {"late_p50_us": "lateness p50", "late_p99_us": "lateness p99", "late_max_us": "lateness max"}[key]
            parts.append(f"{name} {text}" + (" (send start after its deadline)" if key == "late_p99_us" else ""))
        elif key == "faults":
            active = {k: n for k, n in v.items() if n}
            parts.append("faults " + (", ".join(f"{k} {n}" for k, n in active.items()) if active else "none"))
        else:
            parts.append(f"{key.replace('_', ' ')} {v}")
    return ", ".join(parts)


def _intruder(args: argparse.Namespace, period_s: float) -> Any:
    """The intruder of ``--inject-control`` and ``--replay-control`` (None without either)."""
    if not args.inject_control and not args.replay_control:
        return None
    from sdins.emulator.intruder import Intruder, parse_injection, parse_replay

    injections = [parse_injection(t) for t in args.inject_control or []]
    injections += [parse_replay(t) for t in args.replay_control or []]
    return Intruder(injections, period_s)


EXIT_PEER_GONE = 3  # the pty's peer closed the link and did not come back within --peer-timeout


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("emulate", help="the IMU emulator: scenario truth and IMU frames on a bus")
    add_bus_arguments(p)
    p.add_argument(
        "--scenario",
        default="baseline",
        help=f"a shipped scenario ({', '.join(SCENARIO_NAMES)}) or a TOML file (default: %(default)s)",
    )
    p.add_argument("--seed", type=nonneg_int, default=0, help="seed of every random draw (default: %(default)s)")
    p.add_argument("--duration", type=float, default=None, help="seconds of scenario time (default: the scenario's)")
    p.add_argument(
        "--rate",
        type=float,
        default=None,
        help="IMU sample rate, Hz, 1-2000 (default: the scenario's; a feed's: one its profile allows)",
    )
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--speed", type=float, default=1.0, help="real-time factor K (default: %(default)s)")
    pace.add_argument("--fast", action="store_true", help="as fast as the bus takes the frames")
    p.add_argument("--record", default=None, help="also write every frame sent to .log/.asc/.blf")
    p.add_argument(
        "--samples",
        default=None,
        metavar="FILE",
        help="play a recorded IMU (.npz: imu_gyr, imu_acc, t_s or sampling_rate; .csv: t_s,gyro_x..accel_z; "
        "sensor axes, SI) through --feed at its rate, in place of the scenario's pad (docs/feeds.md)",
    )
    p.add_argument("--quiet", action="store_true", help="no live status line")
    p.add_argument(
        "--go-on-stdin",
        action="store_true",
        help="a launcher's handshake on a shared bus: print 'ready: BUS' once the bus is open, then send "
        "the first frame only when a line comes on stdin (sdins demo starts it beside the service)",
    )
    p.add_argument(
        "--taps",
        type=nonneg_int,
        default=0,
        help="pty: this many more links on the same bus (printed as 'tap: PATH'), for sdins control "
        "and sdins record beside the service (default: %(default)s)",
    )
    p.add_argument(
        "--peer-timeout",
        type=positive_float,
        default=10.0,
        help="pty: end when the peer that opened the link has been gone this long, s (a service "
        "restarted on the same path within it carries on; default: %(default)s)",
    )
    p.add_argument(
        "--truth",
        default=None,
        metavar="udp:[HOST:]PORT",
        help="a serial IMU: its truth and end of run beside the line, as CAN frames over UDP on loopback "
        "(sdins filter --truth listens there)",
    )
    p.add_argument(
        "--linger",
        type=positive_float,
        default=10.0,
        help="serial-pty: after the run, keep the line open (quiet) this long for its reader to end "
        "first, s (default: %(default)s)",
    )
    add_feed_arguments(p, receiver=False)
    add_intruder_arguments(p)
    add_fault_arguments(p)
    p.set_defaults(func=run)
