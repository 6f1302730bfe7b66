"""``sdins bench``: benchmarks that print a table and write JSON."""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from emulator.paper_truth import simulate_paper_truth
from filter_service.config import ErectionConfig
from filter_service.erection import ErectionFilter, ErectionFilterBatch

from .cases import truth_params


def _best_of(fn: Callable[[], Any], repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_monte_carlo(n_runs: int, n_epochs: int, seed: int) -> dict[str, float]:
    """Truth simulation and batch filtering of the baseline, seconds."""
    t0 = time.perf_counter()
    truth = simulate_paper_truth(truth_params("baseline"), n_runs, n_epochs, seed=seed)
    t1 = time.perf_counter()
    batch = ErectionFilterBatch(ErectionConfig(), n_runs)
    for i in range(1, n_epochs + 1):
        batch.step(truth.readings[:, i])
    t2 = time.perf_counter()
    return {"runs": n_runs, "epochs": n_epochs, "truth_s": t1 - t0, "filter_s": t2 - t1, "total_s": t2 - t0}


def bench_step(n_steps: int, seed: int) -> dict[str, float]:
    """One scalar ``ErectionFilter.step`` beside filterpy's ``KalmanFilter`` predict+update."""
    from filterpy.kalman import KalmanFilter

    cfg = ErectionConfig()
    truth = simulate_paper_truth(truth_params("baseline"), 1, n_steps, seed=seed)
    y = truth.readings[0]
    ours = ErectionFilter(cfg)

    def run_ours() -> None:
        ours.reset()
        for i in range(1, n_steps + 1):
            ours.step(y[i])

    kf = KalmanFilter(dim_x=12, dim_z=2)
    model = ours.model
    transitions = [model.transition(i) for i in range(1, n_steps + 1)]

    def run_filterpy() -> None:
        kf.x = np.zeros(12)
        kf.P = model.P0.copy()
        kf.H, kf.R = model.H, model.R
        for i in range(1, n_steps + 1):
            kf.F, kf.Q = transitions[i - 1]
            kf.predict()
            kf.update(y[i])

    t_ours = _best_of(run_ours, 5) / n_steps
    t_fp = _best_of(run_filterpy, 5) / n_steps
    run_ours()
    run_filterpy()
    diff = float(np.max(np.abs(ours.x - kf.x) / np.sqrt(np.diag(model.P0) + 1e-30)))
    return {
        "ours_us": t_ours * 1e6,
        "filterpy_us": t_fp * 1e6,
        "speedup": t_fp / t_ours,
        "max_state_diff_in_sigma0": diff,
        "note_filterpy_excludes_phi_q_build": 1.0,
    }


def run(args: argparse.Namespace) -> int:
    results: dict[str, Any] = {"python": platform.python_version(), "numpy": np.__version__}
    print("sdins bench")
    mc = bench_monte_carlo(args.runs, args.epochs, args.seed)
    results["monte_carlo"] = mc
    print(f"  Monte Carlo {mc['runs']} runs x {mc['epochs']} epochs (baseline):")
    print(
        f"    truth {mc['truth_s']:.2f} s, filter {mc['filter_s']:.2f} s, total {mc['total_s']:.2f} s"
        f"  ({mc['runs'] / mc['total_s']:.0f} runs/s)"
    )
    st = bench_step(args.steps, args.seed)
    results["step"] = st
    print(
        f"  scalar step: ours {st['ours_us']:.1f} us (incl. Phi/Q build), "
        f"filterpy predict+update {st['filterpy_us']:.1f} us (Phi/Q prebuilt): x{st['speedup']:.2f}; "
        f"states agree to {st['max_state_diff_in_sigma0']:.1e} sigma0"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
        print(f"  wrote {args.json}")
    return 0


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("bench", help="benchmarks: print a table, write JSON")
    p.add_argument("--runs", type=int, default=10_000, help="Monte Carlo runs (default: %(default)s)")
    p.add_argument("--epochs", type=int, default=120, help="epochs per run (default: %(default)s)")
    p.add_argument("--steps", type=int, default=2000, help="scalar steps timed (default: %(default)s)")
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--json", default="bench.json", help="JSON output (default: %(default)s; '' for none)")
    p.set_defaults(func=run)
