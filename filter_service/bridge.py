"""A feed's lost samples bridged from both sides, and what the bridge cannot know, as a variance.

A feed's sample may come with an instrument, or some of its axes, missing: a lost frame of a two-frame
sample (J1939's ARI without its ACCS), one of a Bosch MM7's three frames, a datagram the line damaged,
a hole the counter or the clock found. The :class:`Bridge` takes a feed's samples in order (sensor
axes; what is missing is NaN), holds a sample with a hole until the samples after the hole have come,
fills the hole from both sides and releases the samples in order, each bridged one with the variance of
what the bridge could not know (:attr:`~.samples.Sample.bridge_var`). A sample with nothing missing,
when nothing is held, goes straight through: a clean feed's samples are the ones it would give without
a bridge, bit for bit.

**The fill.** A hole of ``n`` samples is filled by the rate interpolated linearly between the mean
``B`` of the ``k_b`` samples before it and the mean ``A`` of the ``k_a`` samples after it (the windows'
centres), ``k = min(n, WAIT_S / T)`` on each side: the last value held is a worse guess on a pad
that rocks, and the epoch's mean a worse one still.

**The law** (one for a lost sample, ten, and a 0.3 s burst). What the fill leaves unknown is measured
on the feed's own recent samples (:data:`HISTORY_S` of them, per axis): the same bridge laid over every
stretch of ``n`` samples that did come,

    e_j = S(j, j + n) - n (B_j + lambda (A_j - B_j)),    V(n) = robust mean of e_j^2,

with ``S`` the stretch's sum and ``lambda`` the interpolation's weight at the hole's centre; robust: the
mean square winsorised at :data:`CLIP` robust sigmas, so that a stray value does not make it and the
signal's own spread does. ``V(n)`` is at least ``n`` times the profile's floor per sample (a count's
rounding, ``q^2 / 12``, and the grade's white noise, ``w^2 T``). A white increment (a sensor's noise, a
pad whose rate is rough at the sample's scale) gives ``V(1) = 1.5 sigma^2``; a smooth one little more
than its curvature. A hole longer than the history can measure takes ``V`` of the longest stretch it
can, grown as ``n^3`` (a rate that wanders: the fastest a bridge's error grows).

**Where it goes.** An increment or a rate lost is lost for good: its variance is the filter's process
noise on the states it disturbs (the tilt for an angle increment, the integrators for a velocity one;
:meth:`~.ledger.EpochLedger.extras`). A device's running sums (``quantity = "integrated"``) bring the
hole's total with the next reading (the *carrier*): the fill is then made to add up to it, and what is
left is only how the total is spread over the hole (``V / 4`` of the hole with its carrier, an
epoch's reading less exact while it ends inside the hole), never a loss (``persists`` False).

>>> import numpy as np
>>> from sdins.filter_service.samples import Sample
>>> b = Bridge(0.01, (np.zeros(3), np.zeros(3)))
>>> ramp = [Sample(i, np.full(3, 1e-3 * i), np.zeros(3), duration_s=0.01) for i in range(64)]
>>> len(b.push_many(ramp))  # nothing lost: through at once
64
>>> lost = Sample(64, np.full(3, np.nan), np.zeros(3), imputed_dtheta=True, gap=1, duration_s=0.01)
>>> b.push(lost)  # held until the sample after it came
[]
>>> out = b.push(Sample(65, np.full(3, 0.065), np.zeros(3), duration_s=0.01))
>>> [round(float(s.dtheta[0]), 6) for s in out], out[0].bridge_var[:3].tolist()
([0.064, 0.065], [0.0, 0.0, 0.0])
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sdins.protocol.feeds.profile import Profile
from sdins.protocol.feeds.reading import has_nan
from sdins.protocol.json_types import JsonObject
from sdins.protocol.units import DEG_TO_RAD, SQRT_SECONDS_PER_HOUR

from .bridge_law import GAP_BUCKETS, MIN_POSITIONS, History, gap_bucket, interpolated
from .samples import Sample

FloatArray = NDArray[np.floating[Any]]

HISTORY_S = 10.0  # the recent samples the law is measured on
HISTORY_ROWS = (256, 1 << 15)  # ... at least and at most this many
WAIT_S = 0.5  # the windows each side of a hole: at most this long (a hole waits for its after-window)
MAX_HOLD_S = 2.0  # a hole waits at most this long for the history the law needs
GYRO, ACCEL = 0, 1  # the instruments, in the order of bridge_var's halves


def bridge_floor(profile: Profile) -> tuple[FloatArray, FloatArray]:
    """The least a lost sample of each instrument can owe the filter, sensor axes (rad^2, (m/s)^2): a
    count's rounding (``q^2 / 12``, ``q`` a sample's count) and the profile's white noise over a
    sample (``[grade]``'s angle and velocity random walks)."""
    T = profile.period_s
    out = []
    for inst, walk, to_si in (
        (profile.gyro, "gyro_arw_deg_rt_h", DEG_TO_RAD),
        (profile.accel, "accel_vrw_mps_rt_h", 1.0),
    ):
        q = inst.resolution_si * (T if inst.quantity == "rate" else 1.0)
        w = profile.grade.get(walk, 0.0) * to_si / SQRT_SECONDS_PER_HOUR
        out.append(np.full(3, q * q / 12.0 + w * w * T))
    return out[0], out[1]


@dataclass
class _Held:
    """A sample the bridge holds: its increments (sensor axes; NaN where missing) and what it owes."""

    s: Sample
    span: int
    holes: int = 0  # holes (per instrument) it is part of that are not filled yet
    var: FloatArray = field(default_factory=lambda: np.zeros(6))
    persists: bool = True
    recovers: bool = False
    bridged: bool = False


@dataclass
class _Hole:
    """One instrument's run of samples with something missing (and, integrated, its carrier)."""

    row: int  # its first row in the instrument's history
    items: list[_Held] = field(default_factory=list)
    n: int = 0  # rows
    after: int = 0  # rows come whole after it
    total: FloatArray | None = None  # integrated: the hole's total and its carrier's, brought by the carrier
    carrier: _Held | None = None


class Bridge:
    """A feed's samples in (sensor axes, missing increments NaN), the same samples out, holes bridged
    (module docstring).

    Parameters
    ----------
    period_s : float, s
        The feed's nominal sample period.
    floor : (ndarray, ndarray), each shape (3,)
        The gyros' (rad^2) and accelerometers' ((m/s)^2) variance floor per sample, sensor axes.
    integrated : (bool, bool)
        The gyros' and accelerometers' readings are running sums: a hole's total comes with the
        sample after it (:attr:`~.samples.Sample.carrier`).
    """

    def __init__(
        self,
        period_s: float,
        floor: tuple[FloatArray, FloatArray],
        integrated: tuple[bool, bool] = (False, False),
    ) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s must be > 0 s, got {period_s!r}")
        self.T = period_s
        rows = int(min(max(HISTORY_ROWS[0], round(HISTORY_S / period_s)), HISTORY_ROWS[1]))
        self.history = (History(rows), History(rows))
        self.floor = tuple(np.asarray(f, dtype=float).reshape(3) for f in floor)
        self.integrated = integrated
        self.k_max = max(1, round(WAIT_S / period_s))
        self.max_hold_rows = max(1, round(MAX_HOLD_S / period_s))
        self._held: deque[_Held] = deque()
        self._holes: list[_Hole | None] = [None, None]
        self._opened: list[int] = [0, 0]  # the stream's row when the open hole opened (for MAX_HOLD_S)
        self._run = 0  # the current run of samples with something missing (rows)
        self.bridged = 0  # stream samples bridged (something of them filled in)
        self.gaps: Counter[str] = Counter()  # runs of them, by length class (:func:`gap_bucket`)

    def summary(self) -> JsonObject:
        """What the bridge did, for the JSON's ``feed.samples`` (nothing on a clean stream): samples
        bridged, and the runs of them by length."""
        if not self.bridged:
            return {}
        order = {name: i for i, (_, name) in enumerate(GAP_BUCKETS)}
        return {"bridged": self.bridged, "gaps": dict(sorted(self.gaps.items(), key=lambda kv: order[kv[0]]))}

    @property
    def holding(self) -> int:
        """Samples held, waiting for the samples after a hole."""
        return len(self._held)

    def _k(self, n: int) -> int:
        return min(max(1, n), self.k_max)

    # -- in ------------------------------------------------------------------------------------------
    def push(self, s: Sample) -> list[Sample]:
        """One sample (in order); returns the samples released (none while a hole waits). What is
        missing is NaN, and the sample says so (``imputed_dtheta``, ``imputed_dv``)."""
        if not (self._held or s.imputed_dtheta or s.imputed_dv or s.carrier):
            self._whole(s)  # the clean path: written, through at once
            return [s]
        dth, dv = s.dtheta, s.dv
        miss = (has_nan(dth), has_nan(dv))
        h = _Held(s, max(1, s.span))
        self._count_run(miss[0] or miss[1], h.span)
        for inst, inc in ((GYRO, dth), (ACCEL, dv)):
            self._instrument(inst, h, inc, miss[inst])
        self._held.append(h)
        return self._release()

    def push_many(self, samples: list[Sample]) -> list[Sample]:
        """:meth:`push` of each, in order (a clean read's at once)."""
        if self._held or any(s.imputed_dtheta or s.imputed_dv or s.carrier or s.span != 1 for s in samples):
            return [r for s in samples for r in self.push(s)]
        if samples:
            T = self.T
            scale = np.array([T / s.duration_s if s.duration_s > 0 else 1.0 for s in samples])[:, None]
            self.history[GYRO].write_many(np.array([s.dtheta for s in samples]) * scale)
            self.history[ACCEL].write_many(np.array([s.dv for s in samples]) * scale)
            self._count_run(False, 0)
        return samples

    def flush(self) -> list[Sample]:
        """The end of the stream: every hole bridged with what came after it; all released."""
        for inst in (GYRO, ACCEL):
            if self._holes[inst] is not None:
                self._close(inst, final=True)
        self._count_run(False, 0)
        return self._release()

    # -- the histories -------------------------------------------------------------------------------
    def _row(self, inc: FloatArray, s: Sample) -> FloatArray:
        """A sample's increment as one of its rows' (per nominal period)."""
        d = s.duration_s
        if d > 0:
            return inc * (self.T / d)
        return inc / max(1, s.span)

    def _scale(self, h: _Held) -> float:
        """A sample's increment over the sum of its rows."""
        d = h.s.duration_s
        return d / (self.T * h.span) if d > 0 else 1.0

    def _whole(self, s: Sample) -> None:
        self._count_run(False, 0)
        for inst, inc in ((GYRO, s.dtheta), (ACCEL, s.dv)):
            self.history[inst].write(self._row(inc, s), max(1, s.span))

    def _count_run(self, missing: bool, span: int) -> None:
        if missing:
            self._run += span
            self.bridged += span
        elif self._run:
            self.gaps[gap_bucket(self._run)] += 1
            self._run = 0

    # -- holes ---------------------------------------------------------------------------------------
    def _instrument(self, inst: int, h: _Held, inc: FloatArray, missing: bool) -> None:
        hist = self.history[inst]
        hole = self._holes[inst]
        if h.s.carrier and self.integrated[inst] and hole is not None and hole.after == 0 and not missing:
            hist.write(np.full(3, np.nan), h.span)  # the carrier: part of the hole, their total known
            hole.items.append(h)
            hole.n += h.span
            hole.total = np.array(inc, dtype=float)
            hole.carrier = h
            h.holes += 1
            return
        if missing:
            if hole is not None and hole.after > 0:  # a new hole: the last one has its after-window
                self._close(inst, final=True)
                hole = None
            if hole is None:
                hole = self._holes[inst] = _Hole(hist.n)
                self._opened[inst] = hist.n
            hist.write(self._row(inc, h.s), h.span)  # (NaN where missing; the axes that came are kept)
            hole.items.append(h)
            hole.n += h.span
            h.holes += 1
            return
        hist.write(self._row(inc, h.s), h.span)
        if hole is not None:
            hole.after += h.span
            if hole.after >= self._k(hole.n):
                self._close(inst)

    def _close(self, inst: int, final: bool = False) -> bool:
        """Bridge instrument ``inst``'s open hole; False when it waits for the law's history."""
        hole = self._holes[inst]
        assert hole is not None
        hist = self.history[inst]
        n, k = hole.n, self._k(hole.n)
        ka = min(hole.after, k)
        kb = max(0, min(k, hole.row - hist.oldest))  # (a hole that began before the ring's oldest row: none)
        var, positions = self._law(inst, n, kb, ka)
        if positions < MIN_POSITIONS and not final and hist.n - self._opened[inst] < self.max_hold_rows:
            return False  # the law needs more of the stream (its start): the hole waits
        B = hist.get(hole.row - kb, hole.row).mean(axis=0) if kb else None
        A = hist.get(hole.row + n, hole.row + n + ka).mean(axis=0) if ka else None
        if B is None and A is None:  # nothing came on either side (a stream of one hole): no motion
            B = np.zeros(3)
        rows = np.array(np.broadcast_to(interpolated(B, A, n, kb, ka, at=np.arange(n) + 0.5), (n, 3)))
        persists = True
        if hole.total is not None:  # integrated: the rows add up to the total the carrier brought
            assert hole.carrier is not None
            got = sum(rows[r : r + h.span].sum(axis=0) * self._scale(h) for r, h in self._offsets(hole))
            rows += (hole.total - got) / n  # (the counter's samples: every row one nominal period)
            var = var / 4.0  # only how the total is spread over the hole is left
            persists = False
            hole.carrier.recovers = True
        came = hist.get(hole.row, hole.row + n)
        hist.fill(hole.row, np.where(np.isnan(came), rows, came))
        for r, h in self._offsets(hole):
            value = rows[r : r + h.span].sum(axis=0) * self._scale(h)
            inc = h.s.dtheta if inst == GYRO else h.s.dv
            missing = np.ones(3, dtype=bool) if h is hole.carrier else np.isnan(inc)
            inc = value if h is hole.carrier else np.where(missing, value, inc)
            if inst == GYRO:
                h.s.dtheta = inc
            else:
                h.s.dv = inc
            h.var[3 * inst : 3 * inst + 3] += np.where(missing, var * (h.span / n), 0.0)
            h.persists = h.persists and persists
            h.bridged = True
            h.holes -= 1
        self._holes[inst] = None
        return True

    @staticmethod
    def _offsets(hole: _Hole) -> list[tuple[int, _Held]]:
        """Each of the hole's samples with its first row in the hole."""
        out, r = [], 0
        for h in hole.items:
            out.append((r, h))
            r += h.span
        return out

    def _law(self, inst: int, n: int, kb: int, ka: int) -> tuple[FloatArray, int]:
        """``V(n)`` of instrument ``inst`` (module docstring), at least ``n`` floors."""
        hist = self.history[inst]
        var, positions = hist.law(n, kb, ka)
        m = n
        while positions < MIN_POSITIONS and m > 1:  # longer than the history can measure: grown as n^3
            m //= 2
            k = self._k(m)
            v, p = hist.law(m, min(k, kb), min(k, ka))
            if p >= MIN_POSITIONS:
                var, positions = v * (n / m) ** 3, p
        if positions < MIN_POSITIONS:  # a stream too short for the law: its steps, conservatively
            steps = hist.first_differences()
            if steps is not None:
                var = np.maximum(var, n * steps)
        return np.maximum(var, n * self.floor[inst]), positions

    # -- out -----------------------------------------------------------------------------------------
    def _release(self) -> list[Sample]:
        for inst in (GYRO, ACCEL):  # a hole that waited for the law's history may be bridged now
            hole = self._holes[inst]
            if hole is not None and hole.after >= self._k(hole.n):
                self._close(inst)
        out: list[Sample] = []
        held = self._held
        while held and held[0].holes == 0:
            h = held.popleft()
            s = h.s
            if h.bridged:
                s.bridge_var = h.var
                s.persists = h.persists
            s.recovers = h.recovers
            out.append(s)
        return out
