"""``--rerun``, ``--metrics``, ``--allow-remote``: where a person or a machine watches a run of the
service; the arguments, checked before anything starts, and the URLs announced once it does."""

from __future__ import annotations

import argparse
import sys
from typing import Any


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
    """The URLs to open (one line each, on stderr, at once: a script waits for them). Each line goes
    out in one write with its newline, so a log record from another thread cannot join a URL."""
    lines = []
    if outputs.rerun is not None and outputs.rerun.viewer_url:
        lines.append(f"[filter] rerun web viewer: {outputs.rerun.viewer_url}")
    elif outputs.rerun is not None and outputs.rerun.url.startswith("rerun+"):
        lines.append(f"[filter] rerun: connect a viewer with: rerun --connect {outputs.rerun.url}")
    if outputs.monitor is not None:
        u = outputs.monitor.url
        lines.append(f"[filter] metrics: {u}/metrics  status: {u}/status")
    for line in lines:
        sys.stderr.write(f"{line}\n")
        sys.stderr.flush()
