"""Benchmarks of the emulator and the service (part of ``sdins bench``)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import can
import numpy as np

from sdins.emulator.emulate import Emulator
from sdins.emulator.frames import FrameSource
from sdins.emulator.scenario import load_scenario
from sdins.filter_service.config import ErectionConfig
from sdins.filter_service.events import EpochClosed, Event
from sdins.filter_service.live import run_live
from sdins.filter_service.outputs import Outputs
from sdins.filter_service.service import ErectionService
from sdins.protocol.codec import Codec
from sdins.protocol.transport import open_bus

from .bench_links import emulator_on_pty


def bench_emulator_fast(hours: float = 1.0) -> dict[str, float]:
    """Generate and encode ``hours`` of 100 Hz pad data as fast as possible (frames in memory)."""
    sc = load_scenario("pad-default")
    codec = Codec.load()
    source = FrameSource(sc, codec, seed=1)
    n = round(hours * 3600 * sc.rate_hz)
    t0 = time.perf_counter()
    frames = 0
    done = 0
    while done < n:
        m = min(1000, n - done)
        frames += len(source.next(m))
        done += m
    return {"samples": n, "frames": frames, "seconds": time.perf_counter() - t0}


def bench_emulator_bus(seconds: float = 60.0) -> dict[str, float]:
    """Fast mode onto a virtual bus with one receiver: frames/s (python-can copies each frame once)."""
    sc = load_scenario("pad-default")
    tx, rx = open_bus("virtual:bench_emu"), open_bus("virtual:bench_emu")
    try:
        t0 = time.perf_counter()
        stats = Emulator(sc, tx, seed=1, speed=None).run(seconds)
        wall = time.perf_counter() - t0
        got = 0
        while rx.recv(0) is not None:
            got += 1
    finally:
        tx.shutdown()
        rx.shutdown()
    return {"frames": stats.frames_sent, "received": got, "seconds": wall, "frames_per_s": stats.frames_sent / wall}


def bench_jitter(rate_hz: float, seconds: float) -> dict[str, float]:
    """Paced: deviation of each IMU_Status receive timestamp from its ideal time, microseconds."""
    sc = load_scenario("baseline").replace(
        rate_hz=rate_hz, truth_rate_hz=min(10.0, rate_hz), accum_rate_hz=min(10.0, rate_hz)
    )
    tx, rx = open_bus(f"virtual:bench_jit_{rate_hz:g}"), open_bus(f"virtual:bench_jit_{rate_hz:g}")
    status_id = Codec.load()["IMU_Status"].frame_id
    stamps: list[float] = []
    try:
        Emulator(sc, tx, seed=1, speed=1.0).run(seconds)
        while (m := rx.recv(0)) is not None:
            if m.arbitration_id == status_id:
                stamps.append(m.timestamp)
    finally:
        tx.shutdown()
        rx.shutdown()
    t = np.asarray(stamps)
    k = np.arange(t.size)
    ideal = t[0] + k / rate_hz  # the schedule, anchored at the first sample
    dev = np.abs((t - ideal) - np.median(t - ideal)) * 1e6
    return {
        "samples": int(t.size),
        "p50_us": float(np.percentile(dev, 50)),
        "p99_us": float(np.percentile(dev, 99)),
        "max_us": float(dev.max()),
    }


def bench_rerun(epochs: int = 600) -> dict[str, float]:
    """Cost of the rerun logging per epoch (headless .rrd), against a 1 s epoch at a 1 kHz IMU."""
    import tempfile
    from pathlib import Path

    from sdins.filter_service.rerun_log import RerunLogger
    from sdins.tools.harness import run_scenario

    results = run_scenario(load_scenario("baseline"), seed=1, duration_s=20.0).epochs
    with tempfile.TemporaryDirectory() as d:
        logger = RerunLogger(Path(d) / "bench.rrd")
        t0 = time.perf_counter()
        for i in range(epochs):
            logger.log(results[i % len(results)])
        logger.close()
        per_epoch = (time.perf_counter() - t0) / epochs
    return {"epochs": epochs, "per_epoch_us": per_epoch * 1e6, "fraction_of_1s_epoch": per_epoch / 1.0}


def bench_latency(seconds: float = 60.0) -> dict[str, float]:
    """A paced 100 Hz IMU into the service: each epoch's last frame to its ERECT_Estimate, ms."""
    sc = load_scenario("baseline")
    codec = Codec.load()
    tx, rx, listen = (open_bus("virtual:bench_lat") for _ in range(3))
    service = ErectionService()
    outputs = Outputs(service, bus=rx)
    stop = threading.Event()
    worker = threading.Thread(target=run_live, args=(service, rx, outputs), kwargs={"stop": stop, "idle_exit_s": 1.0})
    worker.start()
    try:
        Emulator(sc, tx, seed=3, speed=1.0).run(seconds)
        worker.join(30)
    finally:
        stop.set()
        tx.shutdown()
        rx.shutdown()
    est_id, dth_id = codec["ERECT_Estimate"].frame_id, codec["IMU_DeltaAngle"].frame_id
    last, lat = None, []
    while (m := listen.recv(0)) is not None:
        if m.arbitration_id == dth_id:
            last = m.timestamp
        elif m.arbitration_id == est_id and last is not None:
            lat.append((m.timestamp - last) * 1e3)
    listen.shutdown()
    a = np.asarray(lat)
    return {
        "epochs": int(a.size),
        "p50_ms": float(np.percentile(a, 50)),
        "p99_ms": float(np.percentile(a, 99)),
        "max_ms": float(a.max()),
    }


def bench_latency_two_processes(
    seconds: float = 60.0, config: ErectionConfig | None = None, cpus: tuple[int, int] | None = None
) -> dict[str, Any]:
    """As deployed: the emulator paced at 100 Hz in its own process on the pty link, the service here (its
    filter ``config``: the baseline by default); from the receive time of each epoch's last frame to the
    moment its ERECT_Estimate has been sent, ms. With ``cpus`` (the emulator's, the service's) each
    process runs on its own CPU, as an IMU does not share the service's."""
    import os

    if cpus is None:
        return _latency_two_processes(seconds, config, None)
    emu_cpu, svc_cpu = cpus
    saved = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {svc_cpu})  # this thread, and the Notifier's thread it starts
    try:
        out = _latency_two_processes(seconds, config, lambda: os.sched_setaffinity(0, {emu_cpu}))
    finally:
        os.sched_setaffinity(0, saved)
    return {**out, "cpus": list(cpus)}


def _latency_two_processes(
    seconds: float, config: ErectionConfig | None, preexec: Callable[[], None] | None
) -> dict[str, Any]:
    service = ErectionService(config)  # made before the link opens, as `sdins filter` does: the emulator
    # streams from then on
    lat: list[float] = []
    args = ["--bus", "pty", "--scenario", "baseline", "--duration", str(seconds)]
    with emulator_on_pty(args, preexec) as (emu, path):
        bus = open_bus(f"slcan:{path}")

        outputs = Outputs(service, bus=bus)

        class Timed:  # a sink after the outputs: the epoch's ERECT_Estimate went out before it closed
            closing: can.Message | None = None

            def on_event(self, event: Event) -> None:
                if isinstance(event, EpochClosed) and self.closing is not None:
                    lat.append((outputs.estimate_sent_at - self.closing.timestamp) * 1e3)

        timed = Timed()
        service.attach(timed)
        original = service.handle

        def handle(msg: Any) -> Any:
            timed.closing = msg
            return original(msg)

        service.handle = handle  # type: ignore[method-assign,assignment]
        try:
            run_live(service, bus, outputs, stop=threading.Event(), idle_exit_s=2.0)
        finally:
            try:
                bus.shutdown()
            except can.CanError:
                pass  # the emulator closed the pty already
        emu.wait(30)
    a = np.asarray(lat)
    return {
        "epochs": int(a.size),
        "p50_ms": float(np.percentile(a, 50)),
        "p99_ms": float(np.percentile(a, 99)),
        "max_ms": float(a.max()),
        "over_2ms": int((a > 2.0).sum()),
    }


FRAMES_PER_SAMPLE = 3.05  # 1 kHz IMU frames: 3 a sample, the truth and the sums at 10 Hz
IMU_RATE_HZ = 1000.0  # the IMU :func:`bench_service` offers: its frames at its own rate by default


def _service_frames(n_frames: int, seed: int = 2) -> list[can.Message]:
    """About ``n_frames`` of a 1 kHz IMU's contract frames (the baseline pad), in sending order."""
    sc = load_scenario("baseline").replace(rate_hz=1000.0, truth_rate_hz=10.0, accum_rate_hz=10.0)
    source = FrameSource(sc, Codec.load(), seed=seed)
    n_samples = max(1, round(n_frames / FRAMES_PER_SAMPLE))
    frames: list[can.Message] = []
    done = 0
    while done < n_samples:
        m = min(1000, n_samples - done)
        frames += [
            can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False) for f in source.next(m)
        ]
        done += m
    return frames


def service_capacity(frames: list[can.Message]) -> float:
    """Frames a second the service handles flat out in this process (no bus, no outputs), after a
    warm-up on the first 5,000 (numba's dispatch, the caches)."""
    warm = ErectionService()
    for msg in frames[:5000]:
        warm.handle(msg)
    service = ErectionService()
    t0 = time.perf_counter()
    for msg in frames:
        service.handle(msg)
    return len(frames) / (time.perf_counter() - t0)


def bench_service(seconds: float = 60.0, rate_fps: float | None = None) -> dict[str, Any]:
    """1 kHz IMU frames over a virtual bus to the live service for ``seconds``, offered at ``rate_fps``
    (by default the IMU's own rate, 3,050 frames/s: what a live service must keep up with; a sender in
    this process, sharing the interpreter, cannot offer many times that): throughput, none lost, each
    epoch's latency from its own closing frame (sent) to its ERECT_Estimate (sent), ms; and the
    service's capacity flat out, on 30,000 of the same frames in this process (:func:`service_capacity`).

    Raises
    ------
    ValueError
        A ``rate_fps`` or ``seconds`` that is not > 0.
    """
    offered = rate_fps if rate_fps is not None else FRAMES_PER_SAMPLE * IMU_RATE_HZ
    if not (offered > 0 and seconds > 0):
        raise ValueError(f"seconds and rate_fps must be > 0, got {seconds!r} and {rate_fps!r}")
    capacity = service_capacity(_service_frames(30_000, seed=5))
    frames = _service_frames(round(seconds * offered))
    tx, rx = open_bus("virtual:bench_svc"), open_bus("virtual:bench_svc")
    service = ErectionService()
    outputs = Outputs(service, bus=rx)
    latencies: list[float] = []
    original = service.handle

    def handle(item: object) -> Any:
        out = original(item)
        if out and isinstance(item, can.Message):  # (this frame closed the epoch: from its send, by tx)
            latencies.append((outputs.estimate_sent_at - item.timestamp) * 1e3)
        return out

    service.handle = handle  # type: ignore[method-assign]
    stop = threading.Event()
    worker = threading.Thread(target=run_live, args=(service, rx, outputs), kwargs={"stop": stop, "idle_exit_s": 1.0})
    worker.start()
    try:
        t0 = time.perf_counter()
        per_tick = 50
        period = per_tick / offered
        for i in range(0, len(frames), per_tick):
            due = t0 + (i // per_tick) * period
            while time.perf_counter() < due:
                time.sleep(0.0002)
            for frame in frames[i : i + per_tick]:
                tx.send(frame)
        wall = time.perf_counter() - t0
        worker.join(120)
    finally:
        stop.set()
        tx.shutdown()
        rx.shutdown()
    lat = np.asarray(latencies) if latencies else np.zeros(1)
    return {
        "frames": len(frames),
        "seconds": wall,
        "capacity_frames_per_s": capacity,
        "offered_frames_per_s": len(frames) / wall,
        "processed": service.rx.total,
        "lost": len(frames) - service.rx.total,
        "epochs": outputs.epochs,
        "latency_p50_ms": float(np.percentile(lat, 50)),
        "latency_p99_ms": float(np.percentile(lat, 99)),
        "latency_max_ms": float(lat.max()),
    }
