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


def bench_service(seconds: float = 60.0, rate_fps: float = 10_000.0) -> dict[str, Any]:
    """Frames fed to the service at ``rate_fps`` for ``seconds`` over a virtual bus (1 kHz IMU frames, 3.5 per
    sample); throughput, none lost, and the latency from each epoch's last frame to its ERECT_Estimate."""
    sc = load_scenario("baseline").replace(rate_hz=1000.0, truth_rate_hz=10.0, accum_rate_hz=10.0)
    codec = Codec.load()
    n_samples = round(seconds * rate_fps / 3.05)  # 3 IMU frames a sample, truth and sums at 10 Hz
    source = FrameSource(sc, codec, seed=2)
    frames = []
    done = 0
    while done < n_samples:
        m = min(1000, n_samples - done)
        frames += [
            can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False) for f in source.next(m)
        ]
        done += m
    tx, rx = open_bus("virtual:bench_svc"), open_bus("virtual:bench_svc")
    out_bus = open_bus("virtual:bench_svc")
    service = ErectionService()
    outputs = Outputs(service, bus=rx)
    stop = threading.Event()
    worker = threading.Thread(target=run_live, args=(service, rx, outputs), kwargs={"stop": stop, "idle_exit_s": 1.0})
    worker.start()
    est_id = codec["ERECT_Estimate"].frame_id
    dth_id = codec["IMU_DeltaAngle"].frame_id
    try:
        t0 = time.perf_counter()
        per_tick = 50
        period = per_tick / rate_fps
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
    # latency: the epoch's last IMU_DeltaAngle (sent by tx) to the ERECT_Estimate (sent by the service)
    last_dth = None
    latencies = []
    est_seen = 0
    while (msg := out_bus.recv(0)) is not None:
        if msg.arbitration_id == dth_id:
            last_dth = msg.timestamp
        elif msg.arbitration_id == est_id:
            est_seen += 1
            if last_dth is not None:
                latencies.append((msg.timestamp - last_dth) * 1e3)
    out_bus.shutdown()
    lat = np.asarray(latencies) if latencies else np.zeros(1)
    return {
        "frames": len(frames),
        "seconds": wall,
        "offered_frames_per_s": len(frames) / wall,
        "processed": service.rx.total,
        "lost": len(frames) - service.rx.total,
        "epochs": outputs.epochs,
        "estimates_on_bus": est_seen,
        "latency_p50_ms": float(np.percentile(lat, 50)),
        "latency_p99_ms": float(np.percentile(lat, 99)),
        "latency_max_ms": float(lat.max()),
    }
