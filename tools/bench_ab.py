"""Before and after, side by side: the same ``sdins bench --only`` parts run on a git revision and on the
working tree, alternately (before, after, after, before, ...), on this machine in one sitting, and the
figures that a refactor must not make slower printed with their ratio.

Usage (from the repository, with its ``.venv``)::

    .venv/bin/python -m sdins.tools.bench_ab 7f91a6a --rounds 2 --json build/bench_ab.json

The revision is checked out in a temporary ``git worktree`` and imported ahead of the installed package
(``PYTHONPATH``), so both sides run with the same interpreter and dependencies; every process a part
starts (the emulator, the service) inherits the side it belongs to.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

#: (label, JSON path, unit, lower is better): the figures compared
FIGURES: tuple[tuple[str, tuple[str, ...], str, bool], ...] = (
    ("filter step (one epoch, ours)", ("step", "ours_us"), "us", True),
    ("service capacity, flat out", ("service_throughput", "capacity_frames_per_s"), "/s", False),
    ("service, 1 kHz IMU, latency p50", ("service_throughput", "latency_p50_ms"), "ms", True),
    ("service, 1 kHz IMU, latency p99", ("service_throughput", "latency_p99_ms"), "ms", True),
    ("adaptive service latency p50", ("adaptive_latency_100hz_two_processes", "p50_ms"), "ms", True),
    ("adaptive service latency p99", ("adaptive_latency_100hz_two_processes", "p99_ms"), "ms", True),
    ("plain service latency p50", ("adaptive_latency_100hz_two_processes", "plain", "p50_ms"), "ms", True),
    ("adaptive Monte Carlo, filter", ("adaptive_monte_carlo", "filter_s"), "s", True),
    ("Monte Carlo, filter", ("monte_carlo", "filter_s"), "s", True),
    ("SLCAN throughput, two processes", ("slcan_two_processes_sdins", "frames_per_s"), "/s", False),
    ("serial throughput, stim300", ("serial_two_processes_stim300", "datagrams_per_s"), "/s", False),
)


def _get(d: dict[str, Any], path: Sequence[str]) -> float | None:
    for key in path:
        if not isinstance(d, dict) or key not in d:
            return None
        d = d[key]
    return float(d) if isinstance(d, int | float) else None


def _run_side(tree: Path | None, bench_args: list[str], out: Path) -> dict[str, Any]:
    """One ``sdins bench`` run on ``tree`` (None: the working tree, as installed)."""
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(tree), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    cmd = [sys.executable, "-m", "sdins.tools.cli", "bench", *bench_args, "--json", str(out)]
    subprocess.run(cmd, env=env, check=True)
    return dict(json.loads(out.read_text()))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench_ab", description=__doc__.split("\n\n")[0])
    p.add_argument("rev", help="the revision measured as 'before' (a commit, tag or branch)")
    parts = "monte_carlo,step,service,slcan,serial,adaptive"
    p.add_argument("--parts", default=parts, help="sdins bench --only parts both sides have (%(default)s)")
    p.add_argument("--rounds", type=int, default=2, help="runs of each side, alternated (%(default)s)")
    p.add_argument("--runs", default="1000", help="sdins bench --runs (%(default)s)")
    p.add_argument("--latency-seconds", default="60", help="sdins bench --latency-seconds (%(default)s)")
    p.add_argument("--service-seconds", default="30", help="sdins bench --service-seconds (%(default)s)")
    p.add_argument("--slcan-seconds", default="60", help="sdins bench --slcan-seconds (%(default)s)")
    p.add_argument("--json", default=None, help="write every run's figures here")
    a = p.parse_args(argv)
    if a.rounds < 1:
        p.error(f"--rounds must be >= 1, got {a.rounds}")
    repo = Path(
        subprocess.run(
            ["git", "rev-parse", "--show-toplevel"], capture_output=True, text=True, check=True
        ).stdout.strip()
    )
    bench_args = ["--only", a.parts, "--runs", a.runs, "--latency-seconds", a.latency_seconds]
    bench_args += ["--service-seconds", a.service_seconds, "--slcan-seconds", a.slcan_seconds]
    runs: dict[str, list[dict[str, Any]]] = {"before": [], "after": []}
    with tempfile.TemporaryDirectory(prefix="sdins-ab-") as tmp:
        wt = Path(tmp) / "wt"
        subprocess.run(["git", "-C", str(repo), "worktree", "add", "--detach", "-q", str(wt), a.rev], check=True)
        try:
            pkg_root = Path(tmp) / "path"
            pkg_root.mkdir()
            (pkg_root / "sdins").symlink_to(wt)  # the package is the repository's root
            for r in range(a.rounds):
                order = ("before", "after") if r % 2 == 0 else ("after", "before")
                for side in order:
                    print(f"== round {r + 1}/{a.rounds}: {side} ({a.rev if side == 'before' else 'working tree'})")
                    tree = pkg_root if side == "before" else None
                    try:
                        runs[side].append(_run_side(tree, bench_args, Path(tmp) / f"{side}{r}.json"))
                    except subprocess.CalledProcessError as exc:
                        print(f"bench_ab: sdins bench failed on the {side} side (status {exc.returncode})")
                        return 1
        finally:
            subprocess.run(["git", "-C", str(repo), "worktree", "remove", "--force", str(wt)], check=False)
    rows = []
    print(f"\nbefore = {a.rev}, after = the working tree; medians over {a.rounds} run(s) each\n")
    print(f"| {'figure':34} | {'before':>12} | {'after':>12} | after/before | {'better':6} |")
    print(f"|{'-' * 36}|{'-' * 14}|{'-' * 14}|--------------|--------|")
    for label, path, unit, lower in FIGURES:
        b = [v for v in (_get(x, path) for x in runs["before"]) if v is not None]
        f = [v for v in (_get(x, path) for x in runs["after"]) if v is not None]
        if not b or not f:
            continue
        mb, mf = statistics.median(b), statistics.median(f)
        ratio = mf / mb if mb else float("nan")
        better = "lower" if lower else "higher"
        print(f"| {label:34} | {mb:9.3g} {unit:>2} | {mf:9.3g} {unit:>2} | {ratio:12.3f} | {better:6} |")
        rows.append({"figure": label, "unit": unit, "before": b, "after": f, "ratio_of_medians": ratio})
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps({"rev": a.rev, "rounds": a.rounds, "figures": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
