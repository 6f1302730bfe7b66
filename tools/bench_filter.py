"""The measurements behind ``sdins bench`` that run in this process: the filter (a step beside
filterpy's, the batch Monte Carlo, the adaptive bank), the codecs beside cantools, the campaign
engines, the installed command's start-up. Each returns its numbers; :mod:`.bench` prints and keeps
them. The service, emulator and link measurements are :mod:`.bench_service`'s."""

from __future__ import annotations

import datetime
import os
import platform
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from sdins.emulator.paper_truth import simulate_paper_truth
from sdins.filter_service.config import ErectionConfig
from sdins.filter_service.erection import ErectionFilter, ErectionFilterBatch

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


def bench_step(n_steps: int, seed: int, rounds: int = 7) -> dict[str, Any]:
    """One scalar ``ErectionFilter.step`` beside filterpy's ``KalmanFilter`` predict+update on the same model.

    Timed in ``rounds`` rounds, each the best of 5 loops of ours then of filterpy's, side by side; the
    ratio is reported as its median over the rounds with its range (a busy machine shows as spread).
    Then run in lockstep to compare x, P, the innovation and S at every step, each against its
    scale: ``RuntimeError`` when any differs by more than 1e-9.
    """
    from filterpy.kalman import KalmanFilter

    cfg = ErectionConfig()
    truth = simulate_paper_truth(truth_params("baseline"), 1, n_steps, seed=seed)
    y = truth.readings[0]
    ours = ErectionFilter(cfg)
    model = ours.model
    transitions = [model.transition(i) for i in range(1, n_steps + 1)]
    kf = KalmanFilter(dim_x=12, dim_z=2)

    def run_ours() -> None:
        ours.reset()
        for i in range(1, n_steps + 1):
            ours.step(y[i])

    def run_filterpy() -> None:
        kf.x = np.zeros(12)
        kf.P = model.P0.copy()
        kf.H, kf.R = model.H, model.R
        for i in range(1, n_steps + 1):
            kf.F, kf.Q = transitions[i - 1]
            kf.predict()
            kf.update(y[i])

    run_ours()  # compiled once (numba caches it on disk), not timed
    pairs = [(_best_of(run_ours, 5) / n_steps, _best_of(run_filterpy, 5) / n_steps) for _ in range(rounds)]
    ratios = sorted(fp / o for o, fp in pairs)
    t_ours, t_fp = (float(np.median([p[k] for p in pairs])) for k in (0, 1))
    ours.reset()
    kf.x, kf.P = np.zeros(12), model.P0.copy()
    scale = np.sqrt(np.diag(model.P0)) + 1e-3  # m1, m2 start known: 1 mm/s is their scale
    dx = dP = dy = dS = 0.0
    for i in range(1, n_steps + 1):
        kf.F, kf.Q = transitions[i - 1]
        kf.predict()
        kf.update(y[i])
        est = ours.step(y[i])
        assert est.innovation is not None and est.S is not None
        dx = max(dx, float(np.max(np.abs(est.x - kf.x) / scale)))
        dP = max(dP, float(np.max(np.abs(est.P - kf.P) / np.outer(scale, scale))))
        dy = max(dy, float(np.max(np.abs(est.innovation - kf.y))) / float(np.sqrt(kf.S[0, 0])))
        dS = max(dS, float(np.max(np.abs(est.S - kf.S))) / float(kf.S.max()))
    worst = max(dx, dP, dy, dS)
    if worst > 1e-9:
        raise RuntimeError(f"our step differs from filterpy's by {worst:.2e} of scale (bar 1e-9)")
    return {
        "steps": n_steps,
        "ours_us": t_ours * 1e6,
        "filterpy_us": t_fp * 1e6,
        "speedup": float(np.median(ratios)),
        "speedup_min": ratios[0],
        "speedup_max": ratios[-1],
        "rounds": rounds,
        "max_x_diff": dx,
        "max_P_diff": dP,
        "max_innovation_diff": dy,
        "max_S_diff": dS,
    }


def bench_codec(n: int) -> dict[str, dict[str, float]]:
    """Per-frame decode and encode, ours beside cantools on the same DBC, and our CRC beside crccheck."""
    import timeit

    import cantools
    from crccheck.crc import Crc8SaeJ1850

    from sdins.protocol.codec import Codec
    from sdins.protocol.dbc import dbc_path
    from sdins.protocol.e2e import e2e_crc

    codec = Codec.load()
    db = cantools.database.load_file(str(dbc_path()))
    if not isinstance(db, cantools.database.can.Database):
        raise ValueError("the contract is not a CAN database")

    def per_frame_us(fn: Callable[[], object]) -> float:
        return timeit.timeit(fn, number=n) / n * 1e6

    out: dict[str, dict[str, float]] = {}
    for name in ("IMU_DeltaVelocity", "IMU_Status", "ERECT_Estimate"):
        c = codec[name]
        values = {s.name: (1 if s.is_integer else 3 * s.scale) for s in c._payload_signals}
        data = c.encode(values, counter=1)
        full = c.decode(data)
        if db.decode_message(c.frame_id, data, decode_choices=False) != full:
            raise RuntimeError(f"{name}: our decode differs from cantools'")
        out[name] = {
            "ours_decode_us": per_frame_us(partial(c.decode, data)),
            "cantools_decode_us": per_frame_us(partial(db.decode_message, c.frame_id, data, decode_choices=False)),
            "ours_encode_us": per_frame_us(partial(c.encode, values, counter=1)),
            "cantools_encode_us": per_frame_us(partial(db.encode_message, c.frame_id, full)),
        }
    data = codec["IMU_DeltaVelocity"].encode({"SampleTag": 1, "DV_X": 0.02, "DV_Y": 0.0, "DV_Z": -9.8}, counter=1)
    crc_input = bytes([0x00, 0x01]) + data[1:]
    if Crc8SaeJ1850.calc(crc_input) != e2e_crc(0x100, data):
        raise RuntimeError("our CRC differs from crccheck's")
    out["crc"] = {
        "ours_us": per_frame_us(partial(e2e_crc, 0x100, data)),
        "crccheck_us": per_frame_us(partial(Crc8SaeJ1850.calc, crc_input)),
    }
    return out


def machine() -> dict[str, Any]:
    import os

    import numba

    return {
        "date": datetime.date.today().isoformat(),
        "cpus": os.cpu_count(),
        "numba": numba.__version__,
        "platform": platform.platform(),
    }


#: The throughput campaign: the baseline filter on two pads (2 cells, 2 truths), 40 chunks a cell.
THROUGHPUT_SPEC = {"campaign": {"runs": 40_000, "duration_s": 120, "seed": 1}, "truth": {"sway_freq_hz": [0.25, 0.2]}}
#: The 10^6-run campaign: five assumed sway frequencies on two pads, 10^5 runs a cell.
MILLION_SPEC = {
    "campaign": {"runs": 100_000, "duration_s": 120, "seed": 2026},
    "filter": {"sway_freq_hz": [0.2, 0.225, 0.25, 0.275, 0.3]},
    "truth": {"sway_freq_hz": [0.2, 0.25]},
}


def bench_campaign(million: bool = True) -> dict[str, Any]:
    """``sdins campaign``'s throughput: run-epochs per second of the embedded Dask cluster on 1 and 2
    workers, and this process alone (no Dask), on :data:`THROUGHPUT_SPEC`; the same numbers from each
    (checked); then the 10^6-run :data:`MILLION_SPEC` on every core, wall time from the spec to the
    written results. ``RuntimeError`` when two engines' results differ."""
    import tempfile

    from .campaign import Spec, run_campaign

    spec = Spec.from_mapping(THROUGHPUT_SPEC)
    out: dict[str, Any] = {
        "cells": len(spec.cells()),
        "runs_per_cell": spec.runs,
        "epochs": round(spec.duration_s),
        "engines": {},
    }
    csv: dict[str, bytes] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, workers in (("this process", 0), ("1 worker", 1), ("2 workers", 2)):
            t0 = time.perf_counter()
            _, info = run_campaign(spec, Path(tmp) / name, workers=workers, progress=False)
            wall = time.perf_counter() - t0
            out["engines"][name] = {
                "workers": workers,
                "run_epochs": info.run_epochs,
                "compute_s": info.seconds,
                "wall_s": wall,
                "run_epochs_per_s": info.run_epochs_per_s,
            }
            csv[name] = (Path(tmp) / name / "results.csv").read_bytes()
            print(
                f"  campaign throughput, {name}: {info.run_epochs_per_s:,.0f} run-epochs/s "
                f"({info.run_epochs:,} in {info.seconds:.1f} s; {wall:.1f} s wall, start-up included)"
            )
        if len(set(csv.values())) != 1:
            raise RuntimeError("the engines' results.csv differ: the campaign is not engine-independent")
        e = out["engines"]
        out["scaling_2_over_1"] = e["2 workers"]["run_epochs_per_s"] / e["1 worker"]["run_epochs_per_s"]
        out["dask_over_inline_1_worker"] = e["1 worker"]["run_epochs_per_s"] / e["this process"]["run_epochs_per_s"]
        print(
            f"  scaling 1 -> 2 workers: x{out['scaling_2_over_1']:.2f}; 1 worker vs this process alone: "
            f"x{out['dask_over_inline_1_worker']:.2f}; results identical on all three"
        )
        if million:
            big = Spec.from_mapping(MILLION_SPEC)
            t0 = time.perf_counter()
            stats, info = run_campaign(big, Path(tmp) / "million", progress=False)
            wall = time.perf_counter() - t0
            runs = big.runs * len(stats)
            out["million"] = {
                "cells": len(stats),
                "runs": runs,
                "epochs": round(big.duration_s),
                "workers": os.cpu_count() or 1,
                "wall_s": wall,
                "compute_s": info.seconds,
                "run_epochs_per_s": info.run_epochs_per_s,
            }
            print(
                f"  a {runs:,}-run campaign ({len(stats)} cells x {big.runs:,} runs x {round(big.duration_s)} s) "
                f"on {info.workers} workers: {wall:.0f} s ({info.run_epochs_per_s:,.0f} run-epochs/s)"
            )
    return out


def bench_adaptive_monte_carlo(n_runs: int, n_epochs: int, seed: int) -> dict[str, Any]:
    """The adaptive filter's batch Monte Carlo (truth + filter) on the tau-20 pad, seconds; its compile
    (or numba cache load) is done first on a small batch and reported apart."""
    from sdins.filter_service.adaptive import AdaptiveErectionFilterBatch
    from sdins.filter_service.config import preset

    cfg = preset("adaptive")
    t0 = time.perf_counter()
    warm = AdaptiveErectionFilterBatch(cfg, 2)
    warm.step(np.zeros((2, 2)))
    warm.P_theta()
    t1 = time.perf_counter()
    truth = simulate_paper_truth(truth_params("tau-20"), n_runs, n_epochs, seed=seed)
    t2 = time.perf_counter()
    batch = AdaptiveErectionFilterBatch(cfg, n_runs)
    for i in range(1, n_epochs + 1):
        batch.step(truth.readings[:, i])
        if i in (30, 60, 120):
            batch.P_theta()  # what a Monte Carlo scores
    t3 = time.perf_counter()
    return {
        "runs": n_runs,
        "epochs": n_epochs,
        "models": batch.n_models,
        "warmup_s": t1 - t0,
        "truth_s": t2 - t1,
        "filter_s": t3 - t2,
        "total_s": t3 - t1,
        "models_alive_at_end": float(batch.bank.alive.sum(axis=1).mean()),
    }


def bench_cli_help(repeats: int = 15) -> dict[str, Any]:
    """Wall time of ``sdins filter --help`` as a user types it (the installed script), seconds."""
    import shutil
    import subprocess
    import sys

    exe = shutil.which("sdins", path=str(Path(sys.executable).parent)) or "sdins"
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run([exe, "filter", "--help"], check=True, capture_output=True)
        times.append(time.perf_counter() - t0)
    a = np.asarray(times)
    return {"repeats": repeats, "median_s": float(np.median(a)), "max_s": float(a.max())}
