"""Emulator -> service runs in one process, for tests, Monte Carlo and benchmarks.

``via="virtual"`` sends the emulator's frames over a python-can virtual bus and receives them through
the service's Notifier and Listener (:func:`filter_service.live.run_live`); ``via="direct"`` hands the
same frames to the service without a bus, through the replay's loop and the same sinks as every run
(:func:`filter_service.live.run_replay`: the early estimate, the stale-input check on the frames' time;
for Monte Carlo over the estimation, where the bus only costs time).
"""

from __future__ import annotations

import itertools
import threading
from collections.abc import Iterator
from dataclasses import dataclass

import can
import numpy as np

from sdins.emulator.emulate import Emulator
from sdins.emulator.frames import FrameSource
from sdins.emulator.scenario import Scenario
from sdins.filter_service.config import ErectionConfig, ServiceConfig
from sdins.filter_service.events import EpochClosed, Event
from sdins.filter_service.feed_setup import FeedSetup
from sdins.filter_service.live import run_live, run_replay
from sdins.filter_service.outputs import Outputs
from sdins.filter_service.results import EpochResult, FloatArray
from sdins.filter_service.service import ErectionService
from sdins.protocol.feeds.profile import Profile
from sdins.protocol.serial.port import Chunk
from sdins.protocol.transport import open_bus

IDLE_FALLBACK_S = 5.0  # via="virtual": no frame this long and no EMU_EndOfStream yet: the run is over

_channel_ids = itertools.count()


@dataclass
class RunResult:
    epochs: list[EpochResult]
    service: ErectionService

    def errors(self) -> np.ndarray:
        """Estimate minus truth of the body's (alpha, beta, gamma), shape (epochs, 3), rad (NaN without truth)."""
        out = np.full((len(self.epochs), 3), np.nan)
        for i, r in enumerate(self.epochs):
            if r.truth_rad is not None:
                out[i] = r.est_body_rad - r.truth_rad
        return out

    def sigmas(self) -> np.ndarray:
        return np.array([r.sigma_body_rad for r in self.epochs])


def run_scenario(
    scenario: Scenario,
    seed: int,
    duration_s: float,
    *,
    via: str = "direct",
    config: ErectionConfig | None = None,
    settings: ServiceConfig | None = None,
    out: str | None = None,
    feed: FeedSetup | None = None,
    jitter_s: float = 0.0,
) -> RunResult:
    """Emulate ``duration_s`` of ``scenario`` and run the service over it.

    With ``feed``, the emulator sends the feed profile's frames (``scenario.rate_hz`` must be the
    profile's rate) and the service reads them (a serial profile's datagrams as the line's bytes,
    its truth frames beside them for the scoring: ``via="direct"`` only). ``via="direct"`` stamps each
    frame with its sample's end time plus a seeded delay uniform in ``[0, jitter_s]`` (a receiver's
    arrival jitter).
    """
    service = ErectionService(config, settings, feed=feed)
    profile = None if feed is None else feed.profile
    mount = None if feed is None else feed.mount
    serial = profile is not None and profile.link == "serial"
    if via == "direct":  # the replay's loop and sinks (the stale check on the frames' time, the early estimate)
        items = _direct_items(scenario, service, seed, duration_s, profile, mount, serial, jitter_s)
        direct = _Collect(service, None, out)
        try:
            run_replay(service, items, direct)
        finally:
            direct.close()
        return RunResult(direct.results, service)
    if via != "virtual":
        raise ValueError(f"via must be 'direct' or 'virtual', got {via!r}")
    if serial:
        raise ValueError("a serial feed runs in one process with via='direct' (a virtual bus carries CAN frames)")
    channel = f"harness_{next(_channel_ids)}"
    # the emulator sends as fast as it can, stamping each frame with its sample's time; the sending bus
    # keeps that stamp, so that a feed timed on arrival sees its samples' spacing, not the host's hiccups
    tx, rx = open_bus(f"virtual:{channel}", preserve_timestamps=True), open_bus(f"virtual:{channel}")
    outputs = _Collect(service, rx, out)
    try:
        emu = Emulator(scenario, tx, seed=seed, speed=None, feed=profile, mount=mount)
        emu.run(duration_s)  # every frame is queued at the service's bus
        # it ends at the emulator's EMU_EndOfStream, queued after every frame; the idle exit is only
        # a fallback (0.15 s of a starved Notifier thread once ended runs with frames still queued)
        run_live(service, rx, outputs, stop=threading.Event(), idle_exit_s=IDLE_FALLBACK_S)
    finally:
        outputs.close()
        tx.shutdown()
        rx.shutdown()
    return RunResult(outputs.results, service)


def _direct_items(
    scenario: Scenario,
    service: ErectionService,
    seed: int,
    duration_s: float,
    profile: Profile | None,
    mount: FloatArray | None,
    serial: bool,
    jitter_s: float,
) -> Iterator[can.Message | Chunk]:
    """The emulator's frames as the service would receive them, one at a time (a serial IMU's
    datagrams as the line's reads), each stamped with its sample's end plus the seeded jitter."""
    source = FrameSource(scenario, service.codec, seed, feed=profile, mount=mount)
    n = round(duration_s * scenario.rate_hz)
    chunk = max(1, round(scenario.rate_hz))
    jitter = np.random.default_rng(np.random.SeedSequence([seed, 0x717])) if jitter_s > 0 else None
    T = scenario.period_s
    done = 0
    last = 0.0
    while done < n:
        m = min(chunk, n - done)
        for fr in source.next(m):
            t = (fr.k + 1) * T + (float(jitter.uniform(0.0, jitter_s)) if jitter is not None else 0.0)
            last = max(last, t)  # frames keep their order on a bus
            if serial and fr.imu:  # a serial IMU's datagram: the line's bytes, read at once
                yield Chunk(last, fr.data)
                continue
            yield can.Message(
                arbitration_id=fr.arbitration_id, data=fr.data, is_extended_id=fr.extended, timestamp=last
            )
        done += m


class _Collect(Outputs):
    """The outputs a run would have (the bus, the JSON lines), keeping each epoch's result too."""

    def __init__(self, service: ErectionService, bus: can.BusABC | None, out: str | None) -> None:
        super().__init__(service, bus=bus, out=out)
        self.results: list[EpochResult] = []

    def on_event(self, event: Event) -> None:
        if isinstance(event, EpochClosed):
            self.results.append(event.result)
        super().on_event(event)
