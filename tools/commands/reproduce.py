"""``sdins reproduce``: the paper's figures and Monte Carlo statistics (:func:`sdins.tools.reproduce.reproduce`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..cliutil import check_output_path, nonneg_int, positive_float, positive_int

CASE_NAMES = ("baseline", "large-tilt", "fn-0.2", "tau-20", "wiener")  # sdins.tools.cases.CASES (a test checks)


def run(args: argparse.Namespace) -> int:
    from ..reproduce import reproduce

    check_output_path(args.out, "--out", directory=True)
    result = reproduce(
        Path(args.out),
        n_runs=args.runs,
        duration_s=args.duration,
        seed=args.seed,
        cases=args.case or None,
        figures=not args.no_figures,
        progress=not args.quiet,
        mismatch=not args.no_mismatch,
    )
    out = Path(args.out)
    print(f"wrote {out / 'results.md'}, {out / 'results.json'} and {len(result['meta']['figures'])} figures")
    print((out / "results.md").read_text(encoding="utf-8").split("## Monte Carlo")[0].rstrip())
    return 0


DESCRIPTION = (
    "The paper's figures 4-16, Monte Carlo figures, results.md and results.json. For every paper case: "
    "one seeded single run with the paper's initial angles (the figures) and a seeded Monte Carlo over "
    "the independent truth simulator, scored by the time to 10 arcsec (first inside, and inside from then "
    "on), the RMS error beside the filter's sigma at 30/45/60/120 s, and the NEES of (beta, gamma) against "
    "its 95 % chi-square band. Then the baseline and the adaptive filter side by side on pads that sway "
    "otherwise than the paper's (mismatch.png and a table)."
)


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "reproduce",
        help="reproduce the paper's figures 4-16 with Monte Carlo statistics",
        description=DESCRIPTION,
    )
    p.add_argument("--out", default="results/paper", help="output folder (default: %(default)s)")
    p.add_argument("--runs", type=positive_int, default=1000, help="Monte Carlo runs per case (default: %(default)s)")
    p.add_argument("--duration", type=positive_float, default=120.0, help="seconds per run (default: %(default)s)")
    p.add_argument("--seed", type=nonneg_int, default=2026, help="master seed (default: %(default)s)")
    p.add_argument("--case", action="append", choices=CASE_NAMES, help="only this case (repeatable)")
    p.add_argument("--no-figures", action="store_true", help="write results only")
    p.add_argument(
        "--no-mismatch",
        action="store_true",
        help="leave out the table of the baseline and the adaptive filter on mismatched pads",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
