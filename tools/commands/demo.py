"""``sdins demo`` (``make demo``): the emulator and the service as two processes on one link
(:func:`sdins.tools.demo.run_demo`)."""

from __future__ import annotations

import argparse

from ..cliutil import nonneg_int, positive_float


def run(args: argparse.Namespace) -> int:
    from ..demo import run_demo

    return run_demo(
        out=args.out,
        bus=args.bus,
        scenario=args.scenario,
        seed=args.seed,
        duration=args.duration,
        speed=args.speed,
        preset=args.preset,
        rate_hz=args.rate,
        feed=args.feed,
        web=args.web,
        metrics=args.metrics,
        allow_remote=args.allow_remote,
    )


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from sdins.emulator.scenario import SCENARIO_NAMES
    from sdins.filter_service.config import PRESETS
    from sdins.protocol.feeds.names import SERIAL_SHIPPED, SHIPPED

    p = subparsers.add_parser("demo", help="emulator and service as two processes: summary, .rrd and PNG")
    p.add_argument(
        "--bus", default="pty", help="pty (default), socketcan:vcan0, or any CAN --bus spec both ends can open"
    )
    p.add_argument(
        "--scenario",
        default="baseline",
        help=f"emulator scenario: {', '.join(SCENARIO_NAMES)}, or a TOML file (default: %(default)s)",
    )
    p.add_argument(
        "--feed",
        default=None,
        metavar="PROFILE",
        help=(
            f"an IMU profile both ends speak: CAN {', '.join(SHIPPED)}; serial {', '.join(SERIAL_SHIPPED)} "
            "(over a serial pty, the truth beside it on a loopback UDP port); default: the native frames"
        ),
    )
    p.add_argument(
        "--seed", type=nonneg_int, default=1, help="seed of the emulator's every random draw (default: %(default)s)"
    )
    p.add_argument(
        "--duration", type=positive_float, default=120.0, help="seconds of scenario time (default: %(default)g)"
    )
    p.add_argument("--speed", type=positive_float, default=6.0, help="real-time factor (default: %(default)g)")
    p.add_argument(
        "--rate",
        type=positive_float,
        default=None,
        help=(
            "IMU sample rate, Hz (default: the scenario's; a CAN feed's own; a serial feed's highest up to 250 Hz "
            "its baud rate carries); a lower rate runs a long demo faster"
        ),
    )
    p.add_argument(
        "--preset",
        default="baseline",
        choices=list(PRESETS),
        help="the service's filter preset (default: %(default)s)",
    )
    p.add_argument("--out", default="results/demo", help="output folder (default: %(default)s)")
    p.add_argument(
        "--web",
        nargs="?",
        const="9090",
        default=None,
        metavar="[HOST:]PORT",
        help="also stream to rerun's web viewer for a browser (127.0.0.1:9090 unless given); the URL is printed",
    )
    p.add_argument(
        "--metrics", default=None, metavar="[HOST:]PORT", help="the service's /metrics and /status (sdins filter)"
    )
    p.add_argument("--allow-remote", action="store_true", help="let --web and --metrics name a non-loopback host")
    p.set_defaults(func=run)
