"""Honest under loss, measured: every shipped profile's level against its sigma when the bus loses frames,
and what the bridge and its charge cost (``sdins bench --only loss,bridge``).

:func:`loss_table` runs, for each profile (the native feed, every CAN and serial profile, the integrated
STIM300), on ``pad-default`` and ``baseline``, with 1 % and 3 % of the frames (datagrams) lost at random
and with a 0.3 s burst at 30 s, ``seeds`` Monte Carlo runs (emulator -> frames -> service, in one
process: :func:`~sdins.tools.harness.run_scenario`), and the lossless runs of the same seeds (what the
loss adds to: its RMS, its sigma): RMS(error / sigma) of beta and gamma at 60 and 120 s, the share of them beyond
3 sigma, and the sigma at 120 s against the lossless run's. The emulated IMU is the profile's grade at
its rounding, 2 ms of arrival jitter, as in ``tests/test_feeds_mc.py``; serial profiles at 250 Hz
(100 Hz for Xbus). :func:`bridge_cost` times a feed's samples through the sampler clean and lossy, and
an epoch's close with and without what the bridges owe.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from sdins.protocol.units import ARCSEC_TO_RAD

PROFILES = (
    "native",
    "j1939",
    "xsens-mti",
    "xsens-mti-rates",
    "bosch-mm7",
    "stim300",
    "kvh-1750",
    "xsens-xbus",
    "stim300-integrated",
)
SCENARIOS = ("pad-default", "baseline")
MODES = {"1%": (0.01, False), "3%": (0.03, False), "burst 0.3 s": (0.0, True)}
SERIAL_RATE_HZ = {"xsens-xbus": 100.0}  # the serial profiles at a rate they allow (250 Hz; Xbus 100 Hz)
SERIAL_DEFAULT_HZ = 250.0
BURST = (30.0, 0.3)  # s: every frame lost from 30 s for 0.3 s
SECONDS = 121  # each run (the 120 s epoch closes)
AT = (60, 120)  # s: where the level is scored
BAR = (0.7, 1.35)  # RMS(error / sigma): the issue's, as tests/test_feeds_mc.py's
BEYOND_3 = 0.02  # at most this share beyond 3 sigma
SIGMA_RATIO_1PCT = 1.5  # sigma at 120 s, 1 % lost, over the lossless run's
SEED0 = 3000


def graded(sc: Any, p: Any) -> Any:
    """Scenario ``sc`` at profile ``p``'s rate, its emulated IMU at the profile's ``[grade]`` (drift,
    angle and velocity random walks): the IMU the profile describes, as the filter is told it."""
    g = p.grade
    imu = dataclasses.replace(
        sc.imu,
        gyro_drift_sigma_meru=g.get("sigma_drift_meru", 0.0),
        gyro_arw_deg_rt_h=g.get("gyro_arw_deg_rt_h", 0.0),
        accel_vrw_mps_rt_h=g.get("accel_vrw_mps_rt_h", 0.0),
    )
    return dataclasses.replace(sc.at_rate(1.0 / p.period_s), imu=imu)


def _setup(profile: str, scenario: str, drop: float, burst: bool) -> tuple[Any, dict[str, Any]]:
    """The scenario and the run's keywords for ``profile`` with the loss asked."""
    from sdins.emulator.scenario import Window, load_scenario
    from sdins.filter_service.feed_setup import FeedSetup, feed_filter_config
    from sdins.protocol.feeds.load import load_feed_profile
    from sdins.protocol.serial.profile import SerialProfile, with_rate

    sc = load_scenario(scenario)
    kw: dict[str, Any] = {}
    if profile != "native":
        p = load_feed_profile(profile)
        if isinstance(p, SerialProfile):
            p = with_rate(p, SERIAL_RATE_HZ.get(profile, SERIAL_DEFAULT_HZ))
        sc = graded(sc, p)
        kw = {"config": feed_filter_config(p), "feed": FeedSetup(p), "jitter_s": 0.002}
    windows = (Window(at_s=BURST[0], duration_s=BURST[1]),) if burst else ()
    sc = dataclasses.replace(sc, faults=dataclasses.replace(sc.faults, drop_rate=drop, burst=windows))
    return sc, kw


def one_run(task: tuple[str, str, float, bool, int]) -> dict[str, Any]:
    """One Monte Carlo run: error / sigma of beta and gamma at :data:`AT`, the sigma at 120 s (arcsec)."""
    from sdins.tools.harness import run_scenario

    profile, scenario, drop, burst, seed = task
    sc, kw = _setup(profile, scenario, drop, burst)
    r = run_scenario(sc, seed, SECONDS, **kw)
    e, s = r.errors(), r.sigmas()
    z = [(e[t - 1, 1:] / s[t - 1, 1:]).tolist() for t in AT]
    return {"z": z, "sigma_120_arcsec": (s[AT[-1] - 1, 1:] / ARCSEC_TO_RAD).tolist()}


def summarize(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """A cell's runs (:func:`one_run`): RMS(error / sigma) by time and axis, the share beyond 3 sigma,
    the mean sigma at 120 s (arcsec)."""
    z = np.array([r["z"] for r in runs])  # (runs, at, axis)
    rms = np.sqrt(np.mean(z**2, axis=0))  # (at, axis)
    return {
        "runs": len(runs),
        "rms": {f"{t}s": dict(zip(("beta", "gamma"), rms[i].round(3).tolist(), strict=True)) for i, t in enumerate(AT)},
        "beyond_3": round(float(np.mean(np.abs(z) > 3.0)), 4),
        "sigma_120_arcsec": round(float(np.mean([r["sigma_120_arcsec"] for r in runs])), 2),
    }


def loss_table(seeds: int, workers: int | None = None, progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Every cell's summary (module docstring): ``out[profile][scenario][mode]``, the lossless
    reference under ``"lossless"``, and the bars met (``rms_ok``, ``beyond_ok``, ``sigma_ok``)."""
    if seeds < 1:
        raise ValueError(f"seeds must be >= 1, got {seeds}")
    tasks: list[tuple[str, str, str, tuple[str, str, float, bool, int]]] = []
    for profile in PROFILES:
        for scenario in SCENARIOS:
            for mode, (drop, burst) in {"lossless": (0.0, False), **MODES}.items():
                for s in range(seeds):
                    tasks.append((profile, scenario, mode, (profile, scenario, drop, burst, SEED0 + s)))
    workers = workers or max(1, len(os.sched_getaffinity(0)))
    runs: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for i, ((profile, scenario, mode, _), r) in enumerate(
            zip(tasks, pool.map(one_run, [t[3] for t in tasks], chunksize=4), strict=True)
        ):
            runs.setdefault((profile, scenario, mode), []).append(r)
            done = i + 1
            if progress is not None and (done % 50 == 0 or done == len(tasks)):
                el = time.perf_counter() - t0
                progress(
                    f"  loss: {done}/{len(tasks)} runs, {el:.0f} s, about {el / done * (len(tasks) - done):.0f} s left"
                )
    out: dict[str, Any] = {"seeds": seeds, "bar": list(BAR), "beyond_3_max": BEYOND_3, "cells": {}}
    for (profile, scenario, mode), rs in runs.items():
        out["cells"].setdefault(profile, {}).setdefault(scenario, {})[mode] = summarize(rs)
    for by_scenario in out["cells"].values():
        for cells in by_scenario.values():
            ref = cells["lossless"]["sigma_120_arcsec"]
            for mode, c in cells.items():
                if mode == "lossless":
                    continue
                c["sigma_ratio"] = round(c["sigma_120_arcsec"] / ref, 3)
                values = [v for at in c["rms"].values() for v in at.values()]
                c["rms_ok"] = all(BAR[0] <= v <= BAR[1] for v in values)
                c["beyond_ok"] = c["beyond_3"] <= BEYOND_3
                if mode == "1%":
                    c["sigma_ok"] = c["sigma_ratio"] <= SIGMA_RATIO_1PCT
    return out


def chance_note(seeds: int, bar: list[float], beyond_3_max: float) -> str:
    """How often a consistent filter's cell misses the bars by chance at this many seeds: each RMS is
    over ``seeds`` values of error / sigma (chi with ``seeds`` degrees of freedom), a cell has four (two
    axes, two times), and its ``4 * seeds`` values are each beyond 3 sigma with probability 0.27 %; the
    cell's chance, both bars at once, from 20000 seeded draws of such cells (standard error < 0.4 points)."""
    from scipy import stats

    lo, hi = bar
    p_rms = stats.chi2.cdf(seeds * lo**2, seeds) + stats.chi2.sf(seeds * hi**2, seeds)  # one RMS off the bar
    n = 4 * seeds
    p_3 = 2 * stats.norm.sf(3.0)  # one value beyond 3 sigma
    p_beyond = stats.binom.sf(int(np.floor(beyond_3_max * n)), n, p_3)  # more of them than the bar lets
    z = np.random.default_rng(0).standard_normal((20000, 4, seeds))  # (the two are not independent: a draw)
    off = ((np.sqrt((z**2).mean(axis=2)) < lo) | (np.sqrt((z**2).mean(axis=2)) > hi)).any(axis=1)
    p_cell = float((off | ((np.abs(z) > 3.0).reshape(len(z), -1).mean(axis=1) > beyond_3_max)).mean())
    return (
        f"At {seeds} seeds a consistent filter's cell misses a bar by chance {100 * p_cell:.0f} % of the time "
        f"(an RMS off its bar {100 * p_rms:.1f} %, too many beyond 3 sigma {100 * p_beyond:.1f} %)."
    )


def render_table(t: dict[str, Any]) -> str:
    """The loss table as Markdown (docs/feeds.md's generated block)."""
    lines = [
        f"{t['seeds']} seeds a cell; RMS(error / sigma) of beta and gamma at 60 s / 120 s (bar "
        f"{t['bar'][0]}-{t['bar'][1]}), the share of them beyond 3 sigma (bar {100 * t['beyond_3_max']:.0f} %), "
        "and the sigma at 120 s over the lossless run's. "
        f"{chance_note(t['seeds'], t['bar'], t['beyond_3_max'])}",
        "",
        "| profile | pad | loss | RMS beta 60/120 | RMS gamma 60/120 | > 3 sigma | sigma 120 s, arcsec | x lossless "
        "| bars |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for profile, by_scenario in t["cells"].items():
        for scenario, cells in by_scenario.items():
            for mode, c in cells.items():
                r = c["rms"]
                ratio = "" if mode == "lossless" else f"{c['sigma_ratio']:.2f}"
                checks = () if mode == "lossless" else (("RMS", "rms_ok"), ("> 3 sigma", "beyond_ok"))
                missed = [n for n, k in checks if not c[k]]
                bars = "" if mode == "lossless" else ("met" if not missed else "missed: " + ", ".join(missed))
                lines.append(
                    f"| {profile} | {scenario} | {mode} | {r['60s']['beta']:.2f} / {r['120s']['beta']:.2f} | "
                    f"{r['60s']['gamma']:.2f} / {r['120s']['gamma']:.2f} | {100 * c['beyond_3']:.1f} % | "
                    f"{c['sigma_120_arcsec']:.1f} | {ratio} | {bars} |"
                )
    return "\n".join(lines)


def bridge_cost(seconds: float = 60.0, drop: float = 0.01) -> dict[str, Any]:
    """What a feed's sample costs through the sampler (decoded readings in, samples out), clean and
    with ``drop`` of its frames lost, and what an epoch's close costs with what the bridges owe (the
    charge, the shadow filter) against one without: j1939 at 100 Hz, pad-default, in this process."""
    import can

    from sdins.emulator.frames import FrameSource
    from sdins.emulator.scenario import load_scenario
    from sdins.filter_service.feed import FeedSampler
    from sdins.filter_service.feed_setup import FeedSetup, feed_filter_config
    from sdins.filter_service.service import ErectionService
    from sdins.protocol.feeds import FeedDecoder, load_profile

    p = load_profile("j1939")
    out: dict[str, Any] = {"profile": "j1939", "seconds": seconds, "drop": drop}
    for label, rate in (("clean", 0.0), ("lossy", drop)):
        sc = load_scenario("pad-default")
        sc = dataclasses.replace(sc, faults=dataclasses.replace(sc.faults, drop_rate=rate))
        service = ErectionService(feed_filter_config(p), feed=FeedSetup(p))
        src = FrameSource(sc, service.codec, 11, feed=p)
        frames = [fr for fr in src.next(round(seconds / p.period_s)) if fr.imu]
        msgs = [
            can.Message(
                arbitration_id=fr.arbitration_id,
                data=fr.data,
                is_extended_id=fr.extended,
                timestamp=(fr.k + 1) * p.period_s,
            )
            for fr in frames
        ]
        dec = FeedDecoder(p)
        readings = [r for m in msgs for r in dec.feed(m)] + dec.flush()
        best = math.inf
        for _ in range(3):
            sampler = FeedSampler(p)
            t0 = time.perf_counter()
            n = 0
            for r in readings:
                n += len(sampler.add(r))
            n += len(sampler.flush())
            best = min(best, time.perf_counter() - t0)
        t0 = time.perf_counter()
        epochs = 0
        for m in msgs:
            epochs += len(service.handle(m))
        epochs += len(service.finish())
        whole = time.perf_counter() - t0
        out[label] = {
            "samples": n,
            "bridged": sampler.bridge.bridged,
            "sampler_us_per_sample": 1e6 * best / max(1, n),
            "service_us_per_frame": 1e6 * whole / max(1, len(msgs)),
            "epochs": epochs,
        }
    out["epoch_close"] = _epoch_close_cost()
    return out


def _epoch_close_cost(epochs: int = 400) -> dict[str, float]:
    """An epoch's close (the filter's step and the result) with nothing owed, and with a bridge's
    charge and the shadow filter's step, us (the median over ``epochs``)."""
    from sdins.filter_service.config import ErectionConfig
    from sdins.filter_service.filters import erection_filter
    from sdins.filter_service.ledger import bridge_noise

    f, shadow = erection_filter(ErectionConfig()), erection_filter(ErectionConfig())
    var = np.array([1e-9, 1e-8, 1e-8, 1e-9, 3e-5, 3e-5])
    mat = np.eye(3)
    plain, owed = [], []
    for i in range(epochs):
        y = (1e-3 * math.sin(i), 1e-3 * math.cos(i))
        t0 = time.perf_counter()
        f.step(y)
        plain.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        q = bridge_noise(var, mat)
        f.step(y, q)
        shadow.step(y)
        owed.append(time.perf_counter() - t0)
    return {"plain_us": 1e6 * float(np.median(plain)), "owed_us": 1e6 * float(np.median(owed))}
