"""The bridge's law: one instrument's recent samples kept in a ring (:class:`History`), and the variance
of the bridge of ``n`` samples measured on them (:meth:`History.law`; :mod:`.bridge` says what it is).

>>> import numpy as np
>>> h = History(4096)
>>> h.write_many(np.random.default_rng(1).normal(0.0, 1e-5, (4096, 3)))  # a white increment of 1e-5 rad
>>> var, stretches = h.law(1, 1, 1)
>>> stretches, bool(np.all(np.abs(var / 1.5e-10 - 1) < 0.1))  # V(1) = 1.5 sigma^2 (its own and half of each side's)
(4094, True)
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.floating[Any]]

MIN_POSITIONS = 32  # stretches the law needs (fewer: the hole waits for more history, MAX_HOLD_S at most)
CACHE_SHARE = 1.0 / 16.0  # the law of one (n, k_b, k_a) is measured again after this share of the history
CLIP = 3.0  # robust sigmas the squared errors are winsorised at
_MEDIAN_CHI2_1 = 0.4549364231195724  # the median of a chi-square of one degree: median(z^2)
_CLIPPED_MEAN = 0.9950138  # E[min(z^2, CLIP^2)] of a standard normal z
GAP_BUCKETS = ((1, "1"), (9, "2-9"), (99, "10-99"), (999, "100-999"), (math.inf, "1000+"))


def robust_mean_square(e: FloatArray) -> FloatArray:
    """Per column of ``e`` (m, 3): the mean of ``e^2`` winsorised at :data:`CLIP` robust sigmas (the
    median's), scaled to be the variance of a normal ``e``; a stray value moves it by at most
    ``CLIP^2`` robust variances over ``m``."""
    e2 = e * e
    cap = (CLIP * CLIP / _MEDIAN_CHI2_1) * np.median(e2, axis=0)
    out: FloatArray = np.minimum(e2, cap).mean(axis=0) / _CLIPPED_MEAN
    return out


def gap_bucket(n: int) -> str:
    """The JSON's name of a gap of ``n`` samples' length class."""
    return next(name for top, name in GAP_BUCKETS if n <= top)


class History:
    """One instrument's recent samples, one row a stream sample (sensor axes, per nominal period): a
    ring, and the law measured on it.

    Parameters
    ----------
    rows : int
        The ring's length.
    """

    def __init__(self, rows: int) -> None:
        if rows < 8:
            raise ValueError(f"a history needs at least 8 rows, got {rows}")
        self.rows = rows
        self.x = np.zeros((rows, 3))
        self.nan = np.ones(rows, dtype=bool)  # not known yet (a hole not filled)
        self.bridged = np.zeros(rows, dtype=bool)  # a bridge's estimate (kept out of the law)
        self.n = 0  # rows written since the stream's start
        self._cache: dict[tuple[int, int, int], tuple[int, FloatArray, int]] = {}

    @property
    def oldest(self) -> int:
        """The oldest row still in the ring."""
        return max(0, self.n - self.rows)

    def write(self, x: FloatArray, span: int = 1) -> None:
        """``span`` rows of the value ``x`` (3,), NaN where not known."""
        if span == 1:
            i = self.n % self.rows
            self.x[i] = x
            self.nan[i] = x[0] != x[0] or x[1] != x[1] or x[2] != x[2]  # (NaN, without numpy's overhead)
            self.bridged[i] = False
            self.n += 1
            return
        self.write_many(np.broadcast_to(x, (span, 3)))

    def write_many(self, X: FloatArray) -> None:
        """Rows ``X`` (m, 3), at once (NaN where not known)."""
        m = X.shape[0]
        if m > self.rows:
            self.n += m - self.rows
            X, m = X[-self.rows :], self.rows
        i = self.n % self.rows
        first = min(m, self.rows - i)
        nan: NDArray[np.bool_] = np.asarray(np.isnan(X).any(axis=1))
        for (a, b), (c, d) in (((i, i + first), (0, first)), ((0, m - first), (first, m))):
            self.x[a:b] = X[c:d]
            self.nan[a:b] = nan[c:d]
            self.bridged[a:b] = False
        self.n += m

    def get(self, r0: int, r1: int) -> FloatArray:
        """Rows ``r0 .. r1 - 1`` (still in the ring), in order, (r1 - r0, 3)."""
        idx = np.arange(r0, r1) % self.rows
        out: FloatArray = self.x[idx]
        return out

    def fill(self, r0: int, X: FloatArray) -> None:
        """Rows from ``r0`` set to a bridge's estimate ``X`` (m, 3) (those already gone are skipped)."""
        rows = np.arange(r0, r0 + X.shape[0])
        keep = rows >= self.oldest
        idx = rows[keep] % self.rows
        self.x[idx] = X[keep]
        self.nan[idx] = False
        self.bridged[idx] = True

    def law(self, n: int, kb: int, ka: int) -> tuple[FloatArray, int]:
        """The variance (3,) of the bridge of ``n`` rows from ``kb`` before and ``ka`` after, measured on
        the ring (module docstring), and how many stretches it was measured on (0: none could be)."""
        key = (n, kb, ka)
        hit = self._cache.get(key)
        if hit is not None and self.n - hit[0] < max(1, round(CACHE_SHARE * self.rows)):
            return hit[1], hit[2]
        m = min(self.n, self.rows)
        idx = np.arange(self.n - m, self.n) % self.rows
        nan, bridged = self.nan[idx], self.bridged[idx]
        x = np.where(nan[:, None], 0.0, self.x[idx])
        J = np.arange(kb, m - n - ka + 1)
        if J.size == 0:
            return np.zeros(3), 0
        S = np.vstack([np.zeros((1, 3)), np.cumsum(x, axis=0)])
        B = (S[J] - S[J - kb]) / kb if kb else None
        A = (S[J + n + ka] - S[J + n]) / ka if ka else None
        e = S[J + n] - S[J] - (n * interpolated(B, A, n, kb, ka) if kb or ka else 0.0)  # (no side: no motion)
        lo, hi = J - kb, J + n + ka
        bad_any = np.concatenate([[0], np.cumsum(nan | bridged)])
        clean = bad_any[hi] - bad_any[lo] == 0
        if np.count_nonzero(clean) < MIN_POSITIONS:  # (a lossy stream: its bridged rows are estimates too)
            bad_nan = np.concatenate([[0], np.cumsum(nan)])
            clean = bad_nan[hi] - bad_nan[lo] == 0
        e = e[clean]
        if e.shape[0] == 0:
            return np.zeros(3), 0
        var = robust_mean_square(e)
        self._cache[key] = (self.n, var, int(e.shape[0]))
        return var, int(e.shape[0])

    def first_differences(self) -> FloatArray | None:
        """The robust mean square of the known rows' steps (3,) (None: fewer than three known rows):
        what a stream too short for the law is charged per row (``2 sigma^2`` of a white one, more
        than the law's ``1.5 sigma^2``)."""
        m = min(self.n, self.rows)
        idx = np.arange(self.n - m, self.n) % self.rows
        known = ~self.nan[idx]
        x = self.x[idx]
        d = (x[1:] - x[:-1])[known[1:] & known[:-1]]
        return robust_mean_square(d) if d.shape[0] >= 2 else None


def interpolated(
    B: FloatArray | None, A: FloatArray | None, n: int, kb: int, ka: int, at: FloatArray | float | None = None
) -> FloatArray:
    """The rate (per row) interpolated between the before-window's mean ``B`` and the after-window's
    ``A`` (their centres ``kb / 2`` before the hole and ``ka / 2`` after it), at ``at`` rows into the
    hole (its centre by default); one side only: that side's mean."""
    if B is None and A is None:
        raise ValueError("a bridge needs a sample on one side at least")
    if A is None:
        assert B is not None
        return B
    if B is None:
        return A
    pos = 0.5 * n if at is None else at
    lam = (np.asarray(pos) + 0.5 * kb) / (n + 0.5 * (kb + ka))
    if np.ndim(lam):
        lam = np.asarray(lam)[:, None]
    out: FloatArray = B + lam * (A - B)
    return out
