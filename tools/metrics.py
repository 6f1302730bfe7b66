"""Scoring a filter against truth: errors, time to a bound, RMS, NEES and its chi-square band.

>>> t = np.arange(6.0)
>>> time_to_bound(np.array([50.0, 8.0, 12.0, 9.0, 3.0, 2.0]), t, 10.0)
(1.0, 3.0)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from sdins.emulator.paper_truth import PaperTruth
from sdins.filter_service.config import ErectionConfig
from sdins.filter_service.erection import ErectionFilterBatch
from sdins.filter_service.model import BETA, GAMMA, N_STATES

FloatArray = NDArray[np.floating[Any]]


@dataclass(frozen=True)
class BatchResult:
    """Filter estimates over a truth batch, at epochs 0..K (epoch 0 is the prior).

    Attributes
    ----------
    t : ndarray, shape (T,), s
    x : ndarray, shape (N, T, 12)
    P : ndarray, shape (T, 12, 12)
        Shared covariance (every run starts from P0 and the Riccati recursion is data free).
    error : ndarray, shape (N, T, 3), rad
        Estimated minus true (alpha, beta, gamma).
    nis : ndarray, shape (N, T)
        Normalised innovation squared (NaN at epoch 0).
    """

    t: FloatArray
    x: FloatArray
    P: FloatArray
    error: FloatArray
    nis: FloatArray

    @property
    def sigma(self) -> FloatArray:
        """Filter 1-sigma of (alpha, beta, gamma), shape (T, 3), rad."""
        return np.sqrt(np.diagonal(self.P, axis1=1, axis2=2)[:, :3])

    @property
    def rms(self) -> FloatArray:
        """RMS over runs of the (alpha, beta, gamma) error, shape (T, 3), rad."""
        return np.sqrt(np.mean(self.error**2, axis=0))

    def nees_level(self) -> FloatArray:
        """NEES of (beta, gamma) per run and epoch, shape (N, T)."""
        idx = [BETA, GAMMA]
        p = self.P[:, idx][:, :, idx]
        e = self.error[:, :, 1:3]
        pinv = np.linalg.inv(p[1:])
        out = np.full(e.shape[:2], np.nan)
        out[:, 1:] = np.einsum("nti,tij,ntj->nt", e[:, 1:], pinv, e[:, 1:])
        return out


def run_filter(config: ErectionConfig, truth: PaperTruth) -> BatchResult:
    """Run the batch filter over every run of ``truth``'s readings."""
    n_runs, T = truth.readings.shape[:2]
    batch = ErectionFilterBatch(config, n_runs)
    x = np.zeros((n_runs, T, N_STATES))
    P = np.empty((T, N_STATES, N_STATES))
    P[0] = batch.P_shared
    nis = np.full((n_runs, T), np.nan)
    for i in range(1, T):
        innov, S = batch.step(truth.readings[:, i])
        x[:, i] = batch.x
        P[i] = batch.P_shared
        nis[:, i] = np.einsum("ni,ij,nj->n", innov, np.linalg.inv(S), innov)
    error = x[:, :, :3] - truth.theta
    return BatchResult(truth.t, x, P, error, nis)


def time_to_bound(err_abs: FloatArray, t: FloatArray, bound: float) -> tuple[float, float]:
    """First time inside ``bound``, and the time from which it stays inside to the end.

    Returns ``inf`` for a run that is never inside / does not stay inside.
    """
    inside = err_abs <= bound
    first = float(t[np.argmax(inside)]) if inside.any() else float("inf")
    if not inside[-1]:
        return first, float("inf")
    outside = np.flatnonzero(~inside)
    stays = float(t[0]) if outside.size == 0 else float(t[outside[-1] + 1])
    return first, stays


def settle_times(err_abs: FloatArray, t: FloatArray, bound: float) -> FloatArray:
    """Per-run time from which ``err_abs`` (N, T) stays inside ``bound``, shape (N,)."""
    return np.array([time_to_bound(row, t, bound)[1] for row in err_abs])


def nees_band(n_runs: int, dof: int = 2, level: float = 0.95) -> tuple[float, float]:
    """Two-sided chi-square band of the run-averaged NEES (``n_runs`` runs, ``dof`` states)."""
    lo, hi = stats.chi2.ppf([(1 - level) / 2, (1 + level) / 2], dof * n_runs)
    return float(lo / n_runs), float(hi / n_runs)
