"""``sdins campaign``: a Monte Carlo campaign over a grid of parameters (:mod:`sdins.tools.campaign`)."""

from __future__ import annotations

import argparse

from ..cliutil import check_output_path, nonneg_int, positive_float


def run(args: argparse.Namespace) -> int:
    import sys

    from ..campaign import Spec, run_campaign
    from ..campaign.engine import ChunkFailedError

    spec = Spec.from_toml(args.spec)  # a bad spec is one line (exit 2) before anything starts
    out = check_output_path(args.out, "--out", directory=True)
    monitor = None
    if args.metrics is not None:
        from sdins.filter_service.monitor import CampaignMonitor, parse_listen

        monitor = CampaignMonitor(parse_listen(args.metrics, "--metrics", allow_remote=args.allow_remote))
        u = monitor.url
        print(f"[campaign] metrics: {u}/metrics  status: {u}/status", file=sys.stderr, flush=True)
    try:
        stats, info = run_campaign(
            spec,
            out,
            scheduler=args.scheduler,
            workers=args.workers,
            connect_timeout_s=args.connect_timeout,
            progress=not args.quiet,
            monitor=monitor,
        )
    except ChunkFailedError as exc:
        print(f"sdins campaign: {exc}", file=sys.stderr)
        return 1
    finally:
        if monitor is not None:
            monitor.close()
    rate = f", {info.run_epochs_per_s:,.0f} run-epochs/s" if info.run_epochs else ""
    print(
        f"{len(stats)} cell(s) on {info.engine}: {info.tasks - info.resumed} chunk(s) computed, "
        f"{info.resumed} resumed{rate}"
    )
    print(f"wrote into {out}: {', '.join(info.written)}")
    return 0


DESCRIPTION = (
    "Run a Monte Carlo campaign: every combination (cell) of the grid axes in SPEC.toml (any value given as a "
    "list in [filter] or [truth]) times [campaign] runs, on Dask. Writes DIR/results.csv (and .parquet where "
    "pyarrow is present), one row per cell and epoch; DIR/summary.md; RMS and heat-map plots. Finished chunks "
    "are kept in DIR: a campaign stopped with Ctrl-C resumes with the same command. Results are the same to the "
    "last bit on any engine and number of workers."
)


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "campaign", help="a Monte Carlo campaign over a grid of parameters, on Dask", description=DESCRIPTION
    )
    p.add_argument("spec", metavar="SPEC.toml", help="the campaign spec ([campaign], [filter], [truth])")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (kept chunks make it resumable)")
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="an existing Dask cluster's scheduler (tcp://HOST:PORT); default: an embedded one",
    )
    where.add_argument(
        "--workers",
        type=nonneg_int,
        metavar="N",
        help="worker processes of the embedded cluster (default: one per core); 0: this process, no Dask",
    )
    p.add_argument(
        "--connect-timeout",
        type=positive_float,
        default=10.0,
        metavar="S",
        help="seconds to wait for --scheduler to answer (default: %(default)s)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--metrics",
        default=None,
        metavar="[HOST:]PORT",
        help="serve the progress (chunks done, run-epochs/s, ETA) as /metrics (Prometheus) and /status on 127.0.0.1",
    )
    p.add_argument("--allow-remote", action="store_true", help="let --metrics HOST:PORT name a non-loopback host")
    p.set_defaults(func=run)
