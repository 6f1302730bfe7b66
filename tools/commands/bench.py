"""``sdins bench`` (``make bench``): benchmarks side by side with what a user would pick instead
(:func:`sdins.tools.bench.run_bench`)."""

from __future__ import annotations

import argparse

from ..cliutil import nonneg_int, positive_float, positive_int


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("bench", help="benchmarks: print a table, write JSON")
    p.add_argument("--runs", type=positive_int, default=10_000, help="Monte Carlo runs (default: %(default)s)")
    p.add_argument("--epochs", type=positive_int, default=120, help="epochs per run (default: %(default)s)")
    p.add_argument("--steps", type=positive_int, default=2000, help="scalar steps timed (default: %(default)s)")
    p.add_argument("--codec-frames", type=positive_int, default=20_000, help="frames timed per codec figure")
    p.add_argument("--seed", type=nonneg_int, default=7)
    p.add_argument(
        "--skip-service", action="store_true", help="only the parts measured in this process (filter, codecs, CLI)"
    )
    p.add_argument("--service-seconds", type=positive_float, default=60.0, help="seconds of each service run (60)")
    p.add_argument(
        "--latency-seconds",
        type=positive_float,
        default=300.0,
        help="seconds (epochs) of each two-process latency run (300: its p99 is the 3rd worst)",
    )
    p.add_argument("--jitter-seconds", type=positive_float, default=30.0, help="seconds of each paced run (30)")
    p.add_argument("--json", default="bench.json", help="JSON output (default: %(default)s; '' for none)")
    p.add_argument(
        "--table",
        "--readme",
        dest="readme",
        default=None,
        metavar="FILE.md",
        help="also regenerate the performance table in this Markdown file (make bench: docs/performance.md)",
    )
    p.add_argument(
        "--slcan-seconds",
        type=positive_float,
        default=600.0,
        help="seconds of 100 Hz data sent over the pty SLCAN link (600: 210,000 frames)",
    )
    p.add_argument(
        "--only",
        default=None,
        metavar="PART,...",
        help="run only these parts (tools/bench.py's PARTS: an unknown name lists them) and merge into --json",
    )
    p.add_argument(
        "--loss-seeds", type=positive_int, default=40, help="Monte Carlo runs a cell of the loss table (default: 40)"
    )
    p.add_argument("--loss-workers", type=nonneg_int, default=0, help="processes for the loss table (0: one per CPU)")
    p.add_argument(
        "--loss-doc",
        default=None,
        metavar="FILE.md",
        help="also regenerate the loss table in this Markdown file (docs/feeds.md)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..bench import BenchOptions, run_bench

    names = BenchOptions.__dataclass_fields__
    return run_bench(BenchOptions(**{k: v for k, v in vars(args).items() if k in names}))
