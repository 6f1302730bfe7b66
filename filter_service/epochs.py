"""Where epochs end: counted in samples (the contract's stream) or on time (a feed profile's).

A clock cuts each sample into the pieces the strapdown carries and says which piece ends an epoch.
Both do it the same way for the service (:meth:`pieces`); they differ in what the stream is:

- :class:`CountedEpochs`: a stream of one fixed period that divides the epoch, ``N = dt / T``
  samples each; epoch ``i`` closes with sample ``i N - 1``, at ``t_i = i dt``. Lost data may still be
  recovered by the IMU's running sums, so its noise stays uncharged until a sync or a baseline.
- :class:`TimedEpochs`: samples of their own durations (a feed's); a sample across an epoch's end is
  split there, its increments shared in proportion to time (the rates are constant over a sample), so
  ``t_s`` is exact. A feed has no running sums: what was imputed is charged at every epoch's end, and
  the estimate is fed back into the strapdown (frame 1 stays within the paper's small angles).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sdins.protocol.attitude import mat_0b_from_angles

from .body import in_domain
from .filters import OneRunFilter
from .model import ALPHA, DRIFT, GAMMA, THETA
from .samples import Sample
from .strapdown import Strapdown

FloatArray = NDArray[np.floating[Any]]
EPOCH_EDGE = 1e-9  # of an epoch: a sample ending this close before a boundary ends the epoch
STRAPDOWN_BATCH = 8  # samples carried through the strapdown at once (and at every epoch's end)
FEEDBACK_DRIFT_SIGN = 1.0  # theta' = -[w0] theta - d: a drift d in frame 1 is the gyros' excess rate


def samples_per_epoch(dt_s: float, period_s: float | None) -> int:
    """``N = dt / T``, the stream's samples in an epoch; ValueError unless the period divides the epoch."""
    if period_s is None or period_s <= 0:
        raise ValueError("the IMU's sample period is unknown")
    n = dt_s / period_s
    if abs(n - round(n)) > 1e-6 or round(n) < 1:
        raise ValueError(f"the epoch ({dt_s} s) is not a whole number of samples of {period_s} s")
    return round(n)


class CountedEpochs:
    """Epochs of ``n`` samples (the contract's stream; its sums may recover what was lost).

    Parameters
    ----------
    n : int
        Samples per epoch.
    """

    timed = False  # the samples are all one period long (the strapdown's)
    charges_each_epoch = False  # the IMU's running sums may still recover what was lost
    feeds_back = False  # frame (1) is the paper's: carried by the gyros alone

    def __init__(self, n: int) -> None:
        if n < 1:
            raise ValueError(f"an epoch must hold at least one sample, got {n}")
        self.samples_per_epoch = n
        self._count = 0

    def pieces(self, s: Sample, bias_rad_s: FloatArray | None = None) -> list[tuple[Sample, bool]]:
        """The sample whole, and True when it closes an epoch."""
        self._count += 1
        return [(s, self._count % self.samples_per_epoch == 0)]


class TimedEpochs:
    """Epochs of ``dt_s`` on the feed's time (samples of their own durations).

    Parameters
    ----------
    dt_s : float, s
        The epoch.
    period_s : float, s
        The feed's nominal sample period (for the faults' "half an epoch lost").
    """

    timed = True  # each sample has its duration
    charges_each_epoch = True  # a feed has no running sums: what was imputed stays off
    feeds_back = True  # the estimate goes into the strapdown after every epoch

    def __init__(self, dt_s: float, period_s: float) -> None:
        if not dt_s > 0.0 or not period_s > 0.0:
            raise ValueError(f"the epoch and the period must be > 0 s, got {dt_s} s and {period_s} s")
        self.dt_s = dt_s
        self.samples_per_epoch = max(1, round(dt_s / period_s))
        self.t_s = 0.0  # feed time since sample 0's start, s
        self._epochs = 0  # epochs closed

    def pieces(self, s: Sample, bias_rad_s: FloatArray | None = None) -> list[tuple[Sample, bool]]:
        """The sample cut at every epoch's end within it, the gyro bias taken off: ``(piece, closes)``."""
        dt = self.dt_s
        d = s.duration_s
        dth = s.dtheta if bias_rad_s is None else s.dtheta - bias_rad_s * d
        dv = s.dv
        var = s.bridge_var  # (a bridged sample's variance is cut with it, in proportion to time)
        out: list[tuple[Sample, bool]] = []
        while d > 0.0:
            boundary = (self._epochs + 1) * dt
            left = boundary - self.t_s
            if d < left - EPOCH_EDGE * dt:
                out.append((_piece(s, dth, dv, d, var, s.recovers), False))
                self.t_s += d
                break
            f = left / d if d > 0 else 1.0
            last = d - left <= 1e-12 * dt
            out.append((_piece(s, dth * f, dv * f, left, None if var is None else var * f, s.recovers and last), True))
            dth, dv, d = dth * (1.0 - f), dv * (1.0 - f), d - left
            var = None if var is None else var * (1.0 - f)
            self.t_s = boundary
            self._epochs += 1
            if last:
                break
        return out


def _piece(s: Sample, dth: FloatArray, dv: FloatArray, d: float, var: FloatArray | None, recovers: bool) -> Sample:
    """A piece of sample ``s`` (what a bridge owes of it, and whether its end takes a running sum's loss back)."""
    if var is None and not recovers:
        return Sample(s.index, dth, dv, duration_s=d)
    return Sample(s.index, dth, dv, duration_s=d, bridge_var=var, persists=s.persists, recovers=recovers)


class Carrier:
    """Frame (1) carried over the stream's samples by the strapdown, cut where the clock ends epochs.

    Parameters
    ----------
    clock : CountedEpochs or TimedEpochs
    strapdown : Strapdown
    gyro_bias_b : ndarray, shape (3,), rad/s, optional
        Taken off every gyro increment of a timed stream (a feed's coarse bias; zeros by default).
    """

    def __init__(
        self, clock: CountedEpochs | TimedEpochs, strapdown: Strapdown, gyro_bias_b: FloatArray | None = None
    ) -> None:
        self.clock = clock
        self.strapdown = strapdown
        self.gyro_bias_b: FloatArray = np.zeros(3) if gyro_bias_b is None else np.array(gyro_bias_b, dtype=float)
        self._pending: list[Sample] = []  # cut, not yet through the strapdown
        #: Called with each piece a bridge owes something for, before the epoch it is in closes.
        self.on_bridged: Callable[[Sample], None] | None = None

    def carry(self, s: Sample) -> Iterator[None]:
        """Carry one sample; yields at each epoch's end within it, the frame carried up to that end."""
        for piece, closes in self.clock.pieces(s, self.gyro_bias_b if self.clock.timed else None):
            if self.on_bridged is not None and (piece.bridge_var is not None or piece.recovers):
                self.on_bridged(piece)
            self._pending.append(piece)
            if closes:
                self.flush()
                yield
        if len(self._pending) >= STRAPDOWN_BATCH:
            self.flush()

    def flush(self) -> None:
        """Carry the frame over the samples cut since the last flush (batched: cheaper)."""
        if self._pending:
            batch, self._pending = self._pending, []
            durations = np.array([s.duration_s for s in batch]) if self.clock.timed else None
            self.strapdown.process(np.array([s.dtheta for s in batch]), np.array([s.dv for s in batch]), durations)

    def feed_back(self, filt: OneRunFilter) -> bool:
        """After an epoch, the estimated tilt and drift go into the strapdown (frame 1 turned onto the
        estimate of frame 0, the drift taken off the gyros) and their states back to zero: frame (1)
        stays within the paper's small angles however far a poor gyro would carry it. False when the
        tilt is out of the small angles' domain (nothing is fed back)."""
        theta = np.asarray(filt.x[ALPHA : GAMMA + 1])
        if not in_domain(theta):
            return False
        mat_12 = self.strapdown.mat_12
        drift_1 = filt.zero_states(DRIFT)
        self.gyro_bias_b = self.gyro_bias_b + FEEDBACK_DRIFT_SIGN * (mat_12.T @ drift_1)
        filt.zero_states(THETA)
        self.strapdown.start_at(mat_0b_from_angles(*theta) @ mat_12)
        return True
