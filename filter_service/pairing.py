"""Pairing the IMU's frames into samples, in order, with lost data made explicit.

``IMU_Status`` gives each sample its full ``SampleIndex``; ``IMU_DeltaVelocity`` and
``IMU_DeltaAngle`` carry ``SampleTag = SampleIndex mod 16``, so an increment belongs to the sample with
its tag nearest the latest index (frames may be lost, repeated or swapped; within 8 samples the
pairing is unambiguous). A sample is released in index order once it is complete, or once the
stream is ``window`` samples past it. Missing increments are filled in (imputed) from the mean of
recent samples — a short mean for short gaps, a mean over about one sway period for long ones — and
the sample says so, so that the filter can widen its covariance for the data that never came.

>>> p = SamplePairer(q_dv=0.02, q_dth=1e-7)
>>> p.status(0, 0.01, False) + p.velocity(0, (0.0, 0.0, 0.1))
[]
>>> out = p.angle(0, (0.0, 0.0, 0.0))
>>> [(s.index, s.imputed_dv, s.imputed_dtheta) for s in out]
[(0, False, False)]
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sdins.protocol.contract import ACCUM_MODULO, SAMPLE_TAG_MODULO

from .samples import Sample

FloatArray = NDArray[np.floating[Any]]
TAG_MODULO = SAMPLE_TAG_MODULO  # the increments' SampleTag: SampleIndex mod this (sdins.dbc)
SHORT_MEAN = 8  # samples in the mean used for short gaps


class _Instrument:
    """What the pairer keeps of one instrument (the accelerometers' ``dv`` or the gyros' ``dtheta``):
    its quantum, the means of recent samples for imputation, and the IMU's running sums with the
    offset, history and late corrections that recover lost counts from them."""

    __slots__ = ("accum", "history", "late", "long", "offset", "quantum", "short", "sum")

    def __init__(self, quantum: float | None) -> None:
        self.quantum = quantum  # m/s or rad per count on the wire; None: no running-sum recovery
        self.short: deque[FloatArray] = deque(maxlen=SHORT_MEAN)  # recent received increments
        self.long: deque[FloatArray] = deque(maxlen=SHORT_MEAN)  # about one sway period of them
        self.accum: dict[int, FloatArray] = {}  # the IMU's sums (counts) by sample, not yet released
        self.sum = np.zeros(3)  # counts released since the stream start
        self.offset: FloatArray | None = None  # the IMU's sums at our sample 0 (None: not known yet)
        self.history: dict[int, FloatArray] = {}  # our sums by released sample (for late sums)
        self.late = np.zeros(3)  # a correction found after its sample was released, for the next one

    def reset(self) -> None:
        self.accum.clear()
        self.history.clear()
        self.sum = np.zeros(3)
        self.offset = None
        self.late = np.zeros(3)

    def resize_long(self, n: int) -> None:
        self.long = deque(self.long, maxlen=n)

    def received(self, value: FloatArray) -> None:
        self.short.append(value)
        self.long.append(value)

    def mean(self, long: bool) -> FloatArray:
        values = self.long if long else self.short
        if not values:
            return np.zeros(3)
        return np.mean(np.asarray(values), axis=0)


@dataclass
class _Pending:
    dv: FloatArray | None = None
    dtheta: FloatArray | None = None
    has_status: bool = False


@dataclass
class PairingStats:
    complete: int = 0
    imputed_dv: int = 0
    imputed_dtheta: int = 0
    lost_samples: int = 0  # samples of which nothing arrived
    orphans: int = 0  # increments that matched no sample
    restarts: int = 0
    syncs: int = 0  # accumulated-count frames matched
    corrected_counts: float = 0.0  # |counts| recovered from them (what imputation got wrong)
    gaps: list[int] = field(default_factory=list)


class SamplePairer:
    """Frames in, samples out (in index order).

    Parameters
    ----------
    q_dv, q_dth : float or None, m/s and rad
        The wire's quanta (one count of ``IMU_DeltaVelocity`` and ``IMU_DeltaAngle``): the running
        sums are counts of them. None for an instrument: no recovery from its sums.
    window : int
        Samples the stream may run ahead before a sample is released incomplete (<= 8).
    long_mean_s : float, s
        Span of the mean used for long gaps (about one sway period), sized once the period is known.
    """

    def __init__(self, *, q_dv: float | None, q_dth: float | None, window: int = 4, long_mean_s: float = 4.0) -> None:
        if not 1 <= window <= TAG_MODULO // 2:
            raise ValueError(f"window must be 1..8 samples, got {window}")
        for name, q in (("q_dv", q_dv), ("q_dth", q_dth)):
            if q is not None and not q > 0:
                raise ValueError(f"{name} must be > 0 (one count on the wire), got {q!r}")
        self.window = window
        self.period_s: float | None = None
        self.latest: int | None = None  # newest SampleIndex seen
        self.next: int | None = None  # next index to release
        self._pending: dict[int, _Pending] = {}
        self._orphans: list[tuple[int, str, FloatArray]] = []  # increments before any status
        self.long_mean_s = long_mean_s
        self._inst = {"dv": _Instrument(q_dv), "dtheta": _Instrument(q_dth)}
        self.stats = PairingStats()

    def reset(self) -> None:
        """Forget the stream (an IMU restart, or a RESET command)."""
        self.latest = None
        self.next = None
        self._pending.clear()
        self._orphans.clear()
        for inst in self._inst.values():
            inst.reset()

    def accumulated(self, tag: int, kind: str, raw_counts: Sequence[int]) -> list[Sample]:
        """An ``IMU_VelocityAccum`` (``kind="dv"``) or ``IMU_AngleAccum`` (``"dtheta"``) frame: the IMU's
        running count sums (mod ``ACCUM_MODULO`` counts) through the sample with ``tag``."""
        k = self._index_for_tag(tag)
        if k is None:
            return []  # before any status: the first sums after the start set the offset anyway
        inst = self._inst[kind]
        value = np.asarray(raw_counts, dtype=float)
        if self.next is not None and k < self.next:  # that sample is out already: correct the next one
            past = inst.history.get(k)
            if past is not None and inst.offset is not None:
                inst.late += self._wrap(value - past - inst.offset)
            return []
        inst.accum[k] = value
        if self.latest is None or k > self.latest:
            self.latest = k
        return self._release()

    @staticmethod
    def _wrap(x: FloatArray) -> FloatArray:
        """A difference of running sums (mod ACCUM_MODULO counts) as the nearest signed value."""
        half = ACCUM_MODULO / 2
        return (x + half) % ACCUM_MODULO - half

    # -- frames -------------------------------------------------------------------------------------
    def _index_for_tag(self, tag: int) -> int | None:
        if self.latest is None:
            return None
        k = self.latest + ((tag - self.latest + TAG_MODULO // 2) % TAG_MODULO) - TAG_MODULO // 2
        return k

    def status(self, index: int, period_s: float, restarted: bool) -> list[Sample]:
        """An ``IMU_Status`` frame: the sample's full index."""
        out: list[Sample] = []
        if period_s > 0 and period_s != self.period_s:
            self.period_s = period_s
            n = max(SHORT_MEAN, round(self.long_mean_s / period_s))
            for inst in self._inst.values():
                inst.resize_long(n)
        if self.latest is not None and (index < self.latest - TAG_MODULO or (restarted and index < self.latest)):
            out += self.flush()  # the IMU restarted: release what is pending, start again
            self.reset()
            self.stats.restarts += 1
        if self.next is None:
            self.next = index
            if index == 0:  # the IMU's own start: its sums begin with our sample 0
                for inst in self._inst.values():
                    inst.offset = np.zeros(3)
            # increments that came before the first status may belong to earlier samples: the stream
            # starts with the first sample any frame of which arrived
            for tag, _, _ in self._orphans:
                k = index + ((tag - index + TAG_MODULO // 2) % TAG_MODULO) - TAG_MODULO // 2
                if index - TAG_MODULO // 2 < k < self.next:
                    self.next = k
        if self.latest is None or index > self.latest:
            self.latest = index
        if index >= self.next:
            self._pending.setdefault(index, _Pending()).has_status = True
        if self._orphans:
            orphans, self._orphans = self._orphans, []
            for tag, kind, value in orphans:
                out += self._increment(tag, kind, value)
        return out + self._release()

    def velocity(self, tag: int, dv: Sequence[float] | FloatArray) -> list[Sample]:
        return self._increment(tag, "dv", np.asarray(dv, dtype=float))

    def angle(self, tag: int, dtheta: Sequence[float] | FloatArray) -> list[Sample]:
        return self._increment(tag, "dtheta", np.asarray(dtheta, dtype=float))

    def _increment(self, tag: int, kind: str, value: FloatArray) -> list[Sample]:
        k = self._index_for_tag(tag)
        if k is None:
            if len(self._orphans) < 2 * TAG_MODULO:
                self._orphans.append((tag, kind, value))
            else:
                self.stats.orphans += 1
            return []
        if self.next is None or k < self.next:
            self.stats.orphans += 1  # already released (a late duplicate or a very late frame)
            return []
        p = self._pending.setdefault(k, _Pending())
        if kind == "dv":
            if p.dv is None:
                p.dv = value
        elif p.dtheta is None:
            p.dtheta = value
        if k > (self.latest or k):
            self.latest = k
        return self._release()

    # -- release ------------------------------------------------------------------------------------
    def _release(self) -> list[Sample]:
        out: list[Sample] = []
        latest = self.latest
        if self.next is None or latest is None:
            return out
        while self.next is not None and self.next <= latest:
            p = self._pending.get(self.next)
            complete = p is not None and p.dv is not None and p.dtheta is not None
            if not complete and latest - self.next < self.window:
                break  # wait a little for the rest of this sample
            if complete and p is not None:
                out.append(self._emit(self.next, p))
                del self._pending[self.next]
                self.next += 1
                continue
            # release incomplete: how long is the run of samples with nothing, from here?
            gap = 0
            j = self.next
            while j <= latest and j not in self._pending:
                gap += 1
                j += 1
            if gap:
                for i in range(gap):
                    out.append(self._emit(self.next + i, _Pending(), gap=gap))
                self.stats.lost_samples += gap
                self.stats.gaps.append(gap)
                self.next += gap
            else:
                out.append(self._emit(self.next, self._pending.pop(self.next), gap=1))
                self.next += 1
        return out

    def flush(self) -> list[Sample]:
        """Release everything pending (the end of a stream)."""
        out: list[Sample] = []
        if self.next is None or self.latest is None:
            return out
        while self.next <= self.latest:
            p = self._pending.pop(self.next, _Pending())
            out.append(self._emit(self.next, p, gap=1))
            self.next += 1
        return out

    def _sync(self, index: int, kind: str, inc: FloatArray) -> tuple[FloatArray, tuple[bool, bool]]:
        """Add a released increment to the running sum; where the IMU's sums are known, correct it."""
        inst = self._inst[kind]
        q = inst.quantum
        if q is None:
            return inc, (False, False)
        counts = inc / q + inst.late
        inst.late = np.zeros(3)
        s = inst.sum + counts
        acc = inst.accum.pop(index, None)
        synced = False
        baseline = False
        if acc is not None:
            if inst.offset is None:
                inst.offset = self._wrap(acc - s)  # the IMU counted before our sample 0
                baseline = True
            else:
                diff = self._wrap(acc - s - inst.offset)
                if np.any(diff != 0):
                    counts = counts + diff
                    s = s + diff
                    self.stats.corrected_counts += float(np.abs(diff).sum())
                synced = True
                self.stats.syncs += 1
        inst.sum = s
        inst.history[index] = s.copy()
        inst.history.pop(index - 2 * TAG_MODULO, None)
        for old in [k for k in inst.accum if k < index]:
            del inst.accum[old]
        return counts * q, (synced, baseline)

    def _emit(self, index: int, p: _Pending, gap: int = 0) -> Sample:
        long = gap > SHORT_MEAN * 2
        imputed_dv = p.dv is None
        imputed_dth = p.dtheta is None
        acc, gyro = self._inst["dv"], self._inst["dtheta"]
        dv = p.dv if p.dv is not None else acc.mean(long)
        dth = p.dtheta if p.dtheta is not None else gyro.mean(long)
        received_dv, received_dth = dv, dth
        dv, (synced_dv, baseline_dv) = self._sync(index, "dv", dv)
        dth, _ = self._sync(index, "dtheta", dth)
        if not imputed_dv:
            acc.received(received_dv)
        if not imputed_dth:
            gyro.received(received_dth)
        if imputed_dv or imputed_dth:
            self.stats.imputed_dv += int(imputed_dv)
            self.stats.imputed_dtheta += int(imputed_dth)
        else:
            self.stats.complete += 1
        gap_out = gap if (imputed_dv or imputed_dth) else 0
        return Sample(index, dth, dv, imputed_dth, imputed_dv, gap_out, synced_dv, baseline_dv)
