"""From IMU samples to the frames of the contract, and the faults injected on the wire.

Per sample the IMU sends ``IMU_Status``, ``IMU_DeltaVelocity``, ``IMU_DeltaAngle`` (in that order),
preceded every ``accum_every`` samples by ``IMU_VelocityAccum`` and ``IMU_AngleAccum`` (the running
count sums through that sample, modulo 65536, so that a receiver recovers lost increments exactly);
every ``truth_every`` samples the truth side channel (``EMU_Truth``, ``EMU_TruthAzimuth``,
``EMU_TruthDrift``, the body at the sample's end, ``TruthSample`` = the IMU's SampleIndex mod 65536)
comes just before the sample's IMU frames. Faults act on the IMU frames only: the truth is never faulted, so every run
can be scored.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from sdins.protocol.codec import Codec
from sdins.protocol.contract import (
    ACCUM_MODULO,
    COUNTER_MODULO,
    SAMPLE_INDEX_MODULO,
    SAMPLE_TAG_MODULO,
    TRUTH_SAMPLE_MODULO,
)
from sdins.protocol.units import RAD_S_TO_MERU, RAD_TO_ARCSEC

from .feed_frames import FeedFrameBuilder, SerialDatagramBuilder
from .imu import ImuEmulator, ImuSamples
from .recorded import RecordedImu, RecordedSamples
from .scenario import STUCK_AXES, Faults, Scenario
from .wire import FaultLog, Frame, LineFaults, WireFaults

IntArray = NDArray[np.int64]
RESTART_FLAG_SAMPLES = 10  # samples that carry Restarted after an IMU restart


class FrameBuilder:
    """Encodes samples into frames: sample index and alive counters, restarts, stuck axes.

    Parameters
    ----------
    scenario : Scenario
    codec : Codec
    faults : Faults
        The IMU-level faults used here are ``restart_s`` and ``stuck``.
    """

    def __init__(self, scenario: Scenario, codec: Codec, faults: Faults) -> None:
        self.sc = scenario
        self.codec = codec
        self.dv = codec["IMU_DeltaVelocity"]
        self.dth = codec["IMU_DeltaAngle"]
        self.status = codec["IMU_Status"]
        self.truth = codec["EMU_Truth"]
        self.truth_az = codec["EMU_TruthAzimuth"]
        self.truth_drift = codec["EMU_TruthDrift"]
        self.acc_v = codec["IMU_VelocityAccum"]
        self.acc_a = codec["IMU_AngleAccum"]
        self._cum_accel = np.zeros(3, dtype=np.int64)  # count sums since the IMU (re)started
        self._cum_gyro = np.zeros(3, dtype=np.int64)
        T = scenario.period_s
        self.restart_k = sorted({round(t / T) for t in faults.restart_s})
        self.stuck = [
            (STUCK_AXES.index(s.axis), round(s.at_s / T), round((s.at_s + s.duration_s) / T)) for s in faults.stuck
        ]
        self._stuck_value: dict[int, NDArray[np.int64]] = {}
        self.period_us = round(T * 1e6)
        self.log = FaultLog()

    def _base(self, k: NDArray[np.int64]) -> NDArray[np.int64]:
        """The sample of the last restart at or before each k (0 when none)."""
        base = np.zeros_like(k)
        for r in self.restart_k:
            base = np.where(k >= r, r, base)
        return base

    def build(self, s: ImuSamples) -> list[Frame]:
        """The frames of a chunk of samples, in sending order."""
        k = s.k
        m = k.size
        gyro, accel = self._held(k, s.gyro_counts.copy(), s.accel_counts.copy())
        base = self._base(k)
        self.log.restarts += sum(1 for r in self.restart_k if k[0] <= r <= k[-1] and r > 0)
        index = k - base
        counters = index % COUNTER_MODULO
        tag = index % SAMPLE_TAG_MODULO
        restarted = (base > 0) & (index < RESTART_FLAG_SAMPLES)
        qa, qg = self.sc.imu.accel_quantum_mps, self.sc.imu.gyro_quantum_rad
        status = self.status.encode_many(
            {
                "Fault": np.zeros(m, dtype=np.int64),
                "GyroSaturated": s.gyro_saturated.astype(np.int64),
                "AccelSaturated": s.accel_saturated.astype(np.int64),
                "Restarted": restarted.astype(np.int64),
                "SampleIndex": index % SAMPLE_INDEX_MODULO,
                "SamplePeriod": np.full(m, self.period_us * 1e-6),
            },
            counters,
        )
        dv = self.dv.encode_many(
            {"SampleTag": tag, "DV_X": accel[:, 0] * qa, "DV_Y": accel[:, 1] * qa, "DV_Z": accel[:, 2] * qa},
            counters,
        )
        dth = self.dth.encode_many(
            {"SampleTag": tag, "DTH_X": gyro[:, 0] * qg, "DTH_Y": gyro[:, 1] * qg, "DTH_Z": gyro[:, 2] * qg},
            counters,
        )
        cum_a, cum_g = self._running_sums(k, accel, gyro)
        accum = self._accum_by_row(index, tag, cum_a, cum_g)
        truth = self._truth_by_row(s, index)
        frames: list[Frame] = []
        sid, vid, aid = self.status.frame_id, self.dv.frame_id, self.dth.frame_id
        tid, taid, tdid = self.truth.frame_id, self.truth_az.frame_id, self.truth_drift.frame_id
        for j in range(m):
            kj = int(k[j])
            if j in truth:  # the truth first: it is there when the sample's last frame closes an epoch
                a, b, c = truth[j]
                frames += [Frame(kj, tid, a, False), Frame(kj, taid, b, False), Frame(kj, tdid, c, False)]
            if j in accum:  # the sums through this sample, before its own frames
                av, aa = accum[j]
                frames += [Frame(kj, self.acc_v.frame_id, av), Frame(kj, self.acc_a.frame_id, aa)]
            frames.append(Frame(kj, sid, status[j].tobytes()))
            frames.append(Frame(kj, vid, dv[j].tobytes()))
            frames.append(Frame(kj, aid, dth[j].tobytes()))
        return frames

    def _held(self, k: IntArray, gyro: IntArray, accel: IntArray) -> tuple[IntArray, IntArray]:
        """The counts with each stuck axis held at its last value before the fault (in place)."""
        for i, (axis, start, stop) in enumerate(self.stuck):
            inside = (k >= start) & (k < stop)
            if not inside.any():
                continue
            counts = accel if axis < 3 else gyro
            col = axis % 3
            if i not in self._stuck_value:
                first = int(np.flatnonzero(inside)[0])
                self._stuck_value[i] = counts[first - 1, col] if first > 0 else counts[first, col]
            counts[inside, col] = self._stuck_value[i]
            self.log.stuck_samples += int(inside.sum())
        return gyro, accel

    def _running_sums(self, k: IntArray, accel: IntArray, gyro: IntArray) -> tuple[IntArray, IntArray]:
        """The running count sums through each sample (reset at an IMU restart), carried across chunks."""
        m = k.size
        restart_rows = [int(np.searchsorted(k, r)) for r in self.restart_k if k[0] <= r <= k[-1]]
        cum_a = np.empty_like(accel)
        cum_g = np.empty_like(gyro)
        start = 0
        for stop in [*restart_rows, m]:
            if stop > start:
                cum_a[start:stop] = self._cum_accel + np.cumsum(accel[start:stop], axis=0)
                cum_g[start:stop] = self._cum_gyro + np.cumsum(gyro[start:stop], axis=0)
                self._cum_accel, self._cum_gyro = cum_a[stop - 1].copy(), cum_g[stop - 1].copy()
            if stop < m:  # a restart at row `stop`: the sums start again
                self._cum_accel = np.zeros(3, dtype=np.int64)
                self._cum_gyro = np.zeros(3, dtype=np.int64)
            start = stop
        return cum_a, cum_g

    def _accum_by_row(
        self, index: IntArray, tag: IntArray, cum_a: IntArray, cum_g: IntArray
    ) -> dict[int, tuple[bytes, bytes]]:
        """The accumulated-count frames (sent every ``accum_every`` samples), by the row they follow."""
        qa, qg = self.sc.imu.accel_quantum_mps, self.sc.imu.gyro_quantum_rad
        acc_rows = np.flatnonzero((index + 1) % self.sc.accum_every == 0)
        accum: dict[int, tuple[bytes, bytes]] = {}
        if acc_rows.size:
            ca, cg = cum_a[acc_rows] % ACCUM_MODULO, cum_g[acc_rows] % ACCUM_MODULO
            acc_counters = (index[acc_rows] // self.sc.accum_every) % COUNTER_MODULO
            fv = self.acc_v.encode_many(
                {
                    "SampleTag": tag[acc_rows],
                    "ACC_DV_X": ca[:, 0] * qa,
                    "ACC_DV_Y": ca[:, 1] * qa,
                    "ACC_DV_Z": ca[:, 2] * qa,
                },
                acc_counters,
            )
            fa = self.acc_a.encode_many(
                {
                    "SampleTag": tag[acc_rows],
                    "ACC_DTH_X": cg[:, 0] * qg,
                    "ACC_DTH_Y": cg[:, 1] * qg,
                    "ACC_DTH_Z": cg[:, 2] * qg,
                },
                acc_counters,
            )
            for j, row in enumerate(acc_rows):
                accum[int(row)] = (fv[j].tobytes(), fa[j].tobytes())
        return accum

    def _truth_by_row(self, s: ImuSamples, index: IntArray) -> dict[int, tuple[bytes, bytes, bytes]]:
        """The truth frames (every ``truth_every`` samples), by the row they come before."""
        truth_rows = np.flatnonzero((index + 1) % self.sc.truth_every == 0)
        truth: dict[int, tuple[bytes, bytes, bytes]] = {}
        if truth_rows.size:
            ang = s.truth_angles_rad[truth_rows] * RAD_TO_ARCSEC
            drift = s.truth_drift_rad_s[truth_rows] * RAD_S_TO_MERU
            ts = index[truth_rows] % TRUTH_SAMPLE_MODULO  # the IMU's own sample index, as on the wire
            t1 = self.truth.encode_many({"TRUE_BETA": ang[:, 1], "TRUE_GAMMA": ang[:, 2], "TruthSample": ts})
            t2 = self.truth_az.encode_many({"TRUE_ALPHA": ang[:, 0], "TruthSample": ts})
            t3 = self.truth_drift.encode_many(
                {"TRUE_DX": drift[:, 0], "TRUE_DY": drift[:, 1], "TRUE_DZ": drift[:, 2], "TruthSample": ts}
            )
            for j, row in enumerate(truth_rows):
                truth[int(row)] = (t1[j].tobytes(), t2[j].tobytes(), t3[j].tobytes())
        return truth


class FrameSource:
    """The IMU, its frames and the wire faults together: ``next(m)`` gives the next ``m`` samples' frames
    in sending order, faults applied (one place for the emulator process, tests and benchmarks).

    Parameters
    ----------
    scenario : Scenario
    codec : Codec
    seed : int or SeedSequence
    """

    def __init__(
        self,
        scenario: Scenario,
        codec: Codec,
        seed: int | np.random.SeedSequence | None = 0,
        feed: Any = None,
        mount: NDArray[np.floating[Any]] | None = None,
        samples: RecordedSamples | None = None,
    ) -> None:
        self.imu: ImuEmulator | RecordedImu = ImuEmulator(scenario, seed)
        self.builder: FrameBuilder | FeedFrameBuilder | SerialDatagramBuilder
        serial = feed is not None and feed.link == "serial"
        if feed is None:
            if samples is not None:
                raise ValueError("--samples plays a recording through a feed profile: give --feed (CAN or serial)")
            self.builder = FrameBuilder(scenario, codec, scenario.faults)
        elif serial:
            self.builder = SerialDatagramBuilder(scenario, codec, feed, mount)
        else:
            self.builder = FeedFrameBuilder(scenario, codec, feed, mount)
        fb = self.builder
        if samples is not None and not isinstance(fb, FrameBuilder):  # (the faults keep the emulated IMU's rng)
            self.imu = RecordedImu(samples, scenario.period_s, fb.mount, self.imu.fault_rng)
        first = len(feed.layout.header) if serial else 0  # (a datagram's flipped byte is after its header)
        self.wire = WireFaults(
            scenario.faults, scenario.period_s, self.imu.fault_rng, self.builder.log, flip_from=first
        )
        f = scenario.faults
        if (f.serial_any or f.status_invalid) and not serial:
            raise ValueError(
                "byte, cut-short, power-up noise and status faults are a serial line's: give a serial --feed"
            )
        self.line = (
            LineFaults(f, self.imu.fault_rng.spawn(1)[0], self.builder.log, feed.layout) if f.serial_any else None
        )

    @property
    def log(self) -> FaultLog:
        return self.builder.log

    def next(self, m: int) -> list[Frame]:
        frames = self.wire.apply(self.builder.build(self.imu.generate(m)))
        return self.line.apply(frames) if self.line is not None else frames
