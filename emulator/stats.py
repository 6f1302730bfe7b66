"""What the emulator says of a run: how late each send started (a histogram with exact percentiles
of the bins), the counts of what it sent and the faults it acted, and the check that a scenario's
quanta are the wire's."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sdins.protocol.codec import Codec
from sdins.protocol.json_types import JsonObject

from .scenario import Scenario
from .wire import FaultLog


class LatenessHistogram:
    """Send lateness in 1 us bins up to 100 ms, 1 ms bins up to 10 s (and the exact maximum):
    constant memory and constant cost per sample however long the run (a list of every sample grows
    by ~57 MB in 30 min at 1 kHz).

    >>> h = LatenessHistogram()
    >>> for us in (3.2, 5.0, 7.9, 250_000.0, 250_400.0, 900_000.0):
    ...     h.add(us)
    >>> len(h), h.percentile(50), h.percentile(60), h.max_us
    (6, 8.0, 251000.0, 900000.0)
    """

    FINE = 100_000  # bin k < FINE holds [k, k + 1) us
    COARSE = 9_900  # then bin FINE + j holds [100 + j, 101 + j) ms; the last one everything from 10 s on

    def __init__(self) -> None:
        self.counts = np.zeros(self.FINE + self.COARSE + 1, dtype=np.int64)
        self.n = 0
        self.max_us = 0.0

    def add(self, us: float) -> None:
        us = max(us, 0.0)
        if us < self.FINE:
            k = int(us)
        else:
            k = self.FINE + min(int((us - self.FINE) / 1e3), self.COARSE)
        self.counts[k] += 1
        self.n += 1
        if us > self.max_us:
            self.max_us = us

    def __len__(self) -> int:
        return self.n

    def percentile(self, p: float) -> float:
        """The ``p`` % point, us: the upper edge of its bin (1 us, or 1 ms above 100 ms), at most the maximum."""
        if self.n == 0:
            return 0.0
        k = int(np.searchsorted(np.cumsum(self.counts), math.ceil(p / 100.0 * self.n)))
        edge = float(k + 1) if k < self.FINE else self.FINE + (k - self.FINE + 1) * 1e3
        return min(edge, self.max_us) if k < self.FINE + self.COARSE else self.max_us


@dataclass
class EmulatorStats:
    """What a run did."""

    samples: int = 0
    frames_sent: int = 0
    truth_frames: int = 0
    frames_heard: int = 0  # frames others sent on the bus (the service's outputs), read and dropped
    send_failed: int = 0
    injected: int = 0  # the intruder's control frames (--inject-control, --replay-control)
    elapsed_s: float = 0.0
    lateness: LatenessHistogram = field(default_factory=LatenessHistogram)  # paced: send start minus due
    faults: FaultLog = field(default_factory=FaultLog)
    stopped_early: bool = False

    def summary(self) -> JsonObject:
        late = self.lateness
        return {
            "samples": self.samples,
            "frames_sent": self.frames_sent,
            "truth_frames": self.truth_frames,
            "frames_heard": self.frames_heard,
            "send_failed": self.send_failed,
            "injected": self.injected,
            "elapsed_s": round(self.elapsed_s, 3),
            "late_p50_us": late.percentile(50),
            "late_p99_us": late.percentile(99),
            "late_max_us": round(late.max_us, 1),
            "faults": {**self.faults.as_dict()},
            "stopped_early": self.stopped_early,
        }


def check_wire_quanta(scenario: Scenario, codec: Codec) -> None:
    """The scenario's quanta must be the DBC's (the wire carries counts of them)."""
    qa = codec["IMU_DeltaVelocity"].spec.signal("DV_X").scale
    qg = codec["IMU_DeltaAngle"].spec.signal("DTH_X").scale
    if not math.isclose(scenario.imu.accel_quantum_mps, qa, rel_tol=1e-12):
        raise ValueError(
            f"scenario [imu] accel_quantum_mps = {scenario.imu.accel_quantum_mps:g} m/s, but the wire "
            f"(sdins.dbc) carries counts of {qa:g} m/s"
        )
    if not math.isclose(scenario.imu.gyro_quantum_rad, qg, rel_tol=1e-12):
        raise ValueError(
            f"scenario [imu] gyro_quantum_rad = {scenario.imu.gyro_quantum_rad:g} rad, but the wire "
            f"(sdins.dbc) carries counts of {qg:g} rad"
        )
