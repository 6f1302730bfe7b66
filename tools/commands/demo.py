"""``sdins demo`` (``make demo``): the emulator and the service as two processes on one link
(:func:`sdins.tools.demo.run_demo`)."""

from __future__ import annotations

import argparse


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
        web=args.web,
        metrics=args.metrics,
        allow_remote=args.allow_remote,
    )


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("demo", help="emulator and service as two processes: summary, .rrd and PNG")
    p.add_argument("--bus", default="pty", help="pty (default) or socketcan:vcan0, or any --bus spec both can open")
    p.add_argument("--scenario", default="baseline", help="emulator scenario (default: %(default)s)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--duration", type=float, default=120.0, help="seconds of scenario time (default: 120)")
    p.add_argument("--speed", type=float, default=6.0, help="real-time factor (default: 6)")
    p.add_argument(
        "--rate",
        type=float,
        default=None,
        help="IMU sample rate, Hz (default: the scenario's); a lower rate runs a long demo faster",
    )
    p.add_argument(
        "--preset", default="baseline", help="the service's filter preset, e.g. adaptive (default: %(default)s)"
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
