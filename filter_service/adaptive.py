"""Adaptive erection on a pad whose sway nobody measured: a bank of sway models weighted by the
likelihood of their innovations (multiple-model adaptive estimation).

The filter is not told the sway's centre frequency fn, correlation time tau or RMS velocity sigma_v,
only ranges (``ErectionConfig.adaptive_*``). It runs the paper's 12-state filter for every model of a
grid over those ranges, all at once, and weights each model by the probability of the readings it
predicted (Bayes over the models, a log-uniform prior in tau and sigma_v, uniform in fn):

- ``log w_k(t_i) = log w_k(t_{i-1}) - (y_k' S_k^-1 y_k + log det S_k) / 2`` (up to a constant);
- the estimate is the mixture: ``x = sum_k w_k x_k``,
  ``P = sum_k w_k (P_k + (x_k - x)(x_k - x)')`` -- the spread between the models is in the sigma;
- a model whose likelihood falls ``PRUNE_NATS`` below the best run's is dropped for that run. A true
  model falls that far behind a rival with probability at most ``exp(-PRUNE_NATS)`` (the likelihood
  ratio is a martingale under the truth: Ville's inequality), so nothing of the Bayes answer is lost.

Each model's covariance does not depend on the readings: one Riccati recursion per model serves every
run of a batch, and per run only the 12 states of each model still alive are carried.

Sampling at ``dt`` cannot tell fn from its aliases ``k/dt +- fn``: the grid covers the ranges folded
into ``[0, 1/(2 dt)]`` and reports fn there.

>>> from sdins.filter_service.config import preset
>>> f = AdaptiveErectionFilter(preset("adaptive"))
>>> est = f.step((0.0, 0.0))
>>> est.x.shape, est.P.shape, f.n_models > 500
((12,), (12, 12), True)
"""

from __future__ import annotations

import math
import types
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numba import njit, prange
from numpy.typing import ArrayLike, NDArray

from .config import ErectionConfig
from .erection import ErectionFilter, ErectionFilterBatch, Estimate, _reading
from .model import M1, M2, N_STATES, ErectionModel

FloatArray = NDArray[np.floating[Any]]
BoolArray = NDArray[np.bool_]

#: A model whose log-likelihood is this far below the best model's is dropped (for that run).
PRUNE_NATS = 25.0
#: Share of the posterior on the models at an edge of a range above which the sway is reported as
#: possibly outside the ranges (and the sigma not one to stand behind).
EDGE_MASS = 0.5


def fold_frequency(fn_hz: float, dt_s: float) -> float:
    """The frequency in ``[0, 1/(2 dt)]`` that sampling at ``dt`` cannot tell from ``fn_hz``.

    >>> fold_frequency(0.6, 1.0), fold_frequency(0.25, 1.0), fold_frequency(1.1, 1.0)
    (0.4, 0.25, 0.1)
    """
    fs = 1.0 / dt_s
    f = math.fmod(abs(fn_hz), fs)
    return round(min(f, fs - f), 12)


def _folded_range(lo: float, hi: float, dt_s: float) -> tuple[float, float]:
    """The smallest and largest folded frequency of ``[lo, hi]`` (folding is a continuous triangle
    wave: its extremes are at the ends or at a multiple of the Nyquist frequency inside)."""
    nyquist = 0.5 / dt_s
    points = [lo, hi] + [k * nyquist for k in range(math.ceil(lo / nyquist), math.floor(hi / nyquist) + 1)]
    folded = [fold_frequency(f, dt_s) for f in points if lo <= f <= hi]
    return min(folded), max(folded)


def _log_grid(lo: float, hi: float, per_decade: float) -> FloatArray:
    if hi <= lo:
        return np.array([lo])
    n = max(2, math.ceil(math.log10(hi / lo) * per_decade) + 1)
    return np.geomspace(lo, hi, n)


@dataclass(frozen=True)
class SwayGrid:
    """The bank's models: one (fn, tau, sigma_v) per model, and its prior weight.

    Attributes
    ----------
    fn_hz, tau_s, sigma_v_mps : ndarray, shape (K,)
    log_prior : ndarray, shape (K,)
    axes : tuple of three ndarrays
        The grid's values along fn, tau and sigma_v (K is the product of their lengths).
    """

    fn_hz: FloatArray
    tau_s: FloatArray
    sigma_v_mps: FloatArray
    log_prior: FloatArray
    axes: tuple[FloatArray, FloatArray, FloatArray]

    @classmethod
    def from_config(cls, config: ErectionConfig) -> SwayGrid:
        """The grid over the config's ranges: fn every ``adaptive_fn_step_hz`` (folded below Nyquist),
        tau and sigma_v log-spaced at ``adaptive_per_decade`` values per decade."""
        lo, hi = _folded_range(config.adaptive_fn_min_hz, config.adaptive_fn_max_hz, config.dt_s)
        if hi > lo:
            n = max(2, math.ceil((hi - lo) / config.adaptive_fn_step_hz) + 1)
            fn = np.linspace(lo, hi, n)
        else:
            fn = np.array([lo])
        tau = _log_grid(config.adaptive_tau_min_s, config.adaptive_tau_max_s, config.adaptive_per_decade)
        sig = _log_grid(config.adaptive_sigma_min_mps, config.adaptive_sigma_max_mps, config.adaptive_per_decade)
        f, t, s = (a.ravel() for a in np.meshgrid(fn, tau, sig, indexing="ij"))
        k = f.size
        return cls(f, t, s, np.full(k, -math.log(k)), (fn, tau, sig))

    @property
    def n_models(self) -> int:
        return int(self.fn_hz.size)


class SwayIdentified(NamedTuple):
    """The sway the readings point to: posterior mean and 1-sigma over the bank's models (tau and
    sigma_v in log: ``tau_s`` is the geometric mean, ``tau_factor`` its 1-sigma factor).

    ``at_edge`` is True when more than half the posterior sits on an edge of a range that is not
    the grid's only value: the pad may sway outside the ranges given.
    """

    fn_hz: float
    fn_sigma_hz: float
    tau_s: float
    tau_factor: float
    sigma_v_mps: float
    sigma_v_factor: float
    models_alive: int
    at_edge: bool

    def as_dict(self) -> dict[str, Any]:
        return {k: (round(v, 6) if isinstance(v, float) else v) for k, v in self._asdict().items()}


# --- compiled kernels -----------------------------------------------------------------------------


def _riccati_py(  # pragma: no cover
    P, out_P, Kg, Si, logdet, models, phi8, q8, a, qs, c, s, cp, sp, r11, r12, r22, update, qx
):
    """One epoch of every listed model's covariance: predict (``Phi P Phi' + G Q G'``, eq. 50) and,
    when ``update``, the Joseph-form correction (eq. 52) with the gain (eq. 51) kept for the runs."""
    n = 12
    for j in prange(models.size):
        k = models[j]
        phi = np.zeros((n, n))
        phi[:8, :8] = phi8
        for i in range(8, 12):
            phi[i, i] = a[k]
        p34a = a[k] * c[k] - cp[k]
        p34b = a[k] * s[k] - sp[k]
        phi[M1, 8] = p34a  # Phi34 = C(t_i) Phi44 - C(t_i-1)  (eq. 34)
        phi[M1, 9] = p34b
        phi[M2, 10] = p34a
        phi[M2, 11] = p34b
        q = np.zeros((n, n))
        q[:8, :8] = q8
        for i in range(8, 12):
            q[i, i] = qs[k]
        q[M1, 8] = q[8, M1] = qs[k] * c[k]
        q[M1, 9] = q[9, M1] = qs[k] * s[k]
        q[M2, 10] = q[10, M2] = qs[k] * c[k]
        q[M2, 11] = q[11, M2] = qs[k] * s[k]
        q[M1, M1] += qs[k]
        q[M2, M2] += qs[k]
        for i in range(n):
            q[i, i] += qx[i]
        pk = P[k]
        tmp = phi @ pk
        pp = tmp @ phi.T + q  # P = Phi P Phi' + G Q G'  (eq. 50)
        if not update:
            out_P[k] = 0.5 * (pp + pp.T)
            continue
        s11 = pp[M1, M1] + r11  # S = H P H' + R
        s12 = pp[M1, M2] + r12
        s22 = pp[M2, M2] + r22
        det = s11 * s22 - s12 * s12
        i11, i12, i22 = s22 / det, -s12 / det, s11 / det
        Si[k, 0, 0], Si[k, 0, 1], Si[k, 1, 0], Si[k, 1, 1] = i11, i12, i12, i22
        logdet[k] = math.log(det)
        kk = np.empty((n, 2))
        for i in range(n):
            kk[i, 0] = pp[i, M1] * i11 + pp[i, M2] * i12  # K = P H' S^-1  (eq. 51)
            kk[i, 1] = pp[i, M1] * i12 + pp[i, M2] * i22
        Kg[k] = kk
        # Joseph (eq. 52) expanded for H selecting m: P - K H P - (K H P)' + K S K'
        out = np.empty((n, n))
        for i in range(n):
            for m in range(n):
                khp = kk[i, 0] * pp[M1, m] + kk[i, 1] * pp[M2, m]
                khp_t = kk[m, 0] * pp[M1, i] + kk[m, 1] * pp[M2, i]
                ks0 = kk[i, 0] * s11 + kk[i, 1] * s12
                ks1 = kk[i, 0] * s12 + kk[i, 1] * s22
                out[i, m] = pp[i, m] - khp - khp_t + ks0 * kk[m, 0] + ks1 * kk[m, 1]
        out_P[k] = 0.5 * (out + out.T)


@njit(cache=True)
def _predict_run(x, xp, ll, alive, r, phi8, a, c, s, cp, sp, wk, pred, Spred):  # pragma: no cover
    """Run ``r``'s alive models: ``xp = Phi x`` (eq. 48; ``xp`` may be ``x``), their weights before the
    reading (``wk``, normalised) and the mixture's predicted reading ``pred[r]`` with the models'
    spread part of its covariance ``Spred[r]`` (:func:`_update_run` adds the models' own S_k)."""
    n_models = ll.shape[1]
    # the predictive mixture of the reading, with the weights before this reading
    lmax = -np.inf
    for k in range(n_models):
        if alive[r, k] and ll[r, k] > lmax:
            lmax = ll[r, k]
    wsum = 0.0
    yh0 = 0.0
    yh1 = 0.0
    e00 = 0.0
    e01 = 0.0
    e11 = 0.0
    old = np.empty(12)  # one scratch per run (not per model: an allocation is dearer than the epoch)
    for k in range(n_models):
        if not alive[r, k]:
            continue
        xk = x[r, k]
        for i in range(12):
            old[i] = xk[i]
        xo = xp[r, k]
        for i in range(8):
            acc = 0.0
            for j in range(8):
                acc += phi8[i, j] * old[j]
            xo[i] = acc
        xo[M1] += (a[k] * c[k] - cp[k]) * old[8] + (a[k] * s[k] - sp[k]) * old[9]
        xo[M2] += (a[k] * c[k] - cp[k]) * old[10] + (a[k] * s[k] - sp[k]) * old[11]
        for i in range(8, 12):
            xo[i] = a[k] * old[i]
        w = math.exp(ll[r, k] - lmax)
        wk[k] = w
        wsum += w
        yh0 += w * xo[M1]
        yh1 += w * xo[M2]
        e00 += w * xo[M1] * xo[M1]
        e01 += w * xo[M1] * xo[M2]
        e11 += w * xo[M2] * xo[M2]
    for k in range(n_models):
        if alive[r, k]:
            wk[k] /= wsum
    yh0 /= wsum
    yh1 /= wsum
    pred[r, 0] = yh0
    pred[r, 1] = yh1
    # sum w (S_k + yk yk') - yh yh' : the S_k added by _update_run
    Spred[r, 0, 0] = e00 / wsum - yh0 * yh0
    Spred[r, 0, 1] = Spred[r, 1, 0] = e01 / wsum - yh0 * yh1
    Spred[r, 1, 1] = e11 / wsum - yh1 * yh1


@njit(cache=True)
def _add_model_s(alive, r, Si, wk, Spred):  # pragma: no cover
    """The models' own part of run ``r``'s predicted-reading covariance: ``Spred[r] += sum w_k S_k``."""
    for k in range(alive.shape[1]):
        if not alive[r, k]:
            continue
        w = wk[k]
        det_i = Si[k, 0, 0] * Si[k, 1, 1] - Si[k, 0, 1] * Si[k, 1, 0]
        Spred[r, 0, 0] += w * Si[k, 1, 1] / det_i  # S_k = inverse of Si_k
        Spred[r, 0, 1] -= w * Si[k, 0, 1] / det_i
        Spred[r, 1, 0] -= w * Si[k, 1, 0] / det_i
        Spred[r, 1, 1] += w * Si[k, 0, 0] / det_i


@njit(cache=True)
def _update_run(x, ll, alive, r, z, Kg, Si, logdet, prune, pred, Spred, innov, nis):  # pragma: no cover
    """Run ``r``'s reading ``z[r]`` on its predicted alive models (:func:`_predict_run`'s ``xp``, ``pred``
    and ``Spred`` with :func:`_add_model_s`'s part): the innovation, ``x = x + K y`` (eq. 49), the
    log-likelihood, the mixture's innovation and NIS, and the pruning."""
    n_models = ll.shape[1]
    best = -np.inf
    for k in range(n_models):
        if not alive[r, k]:
            continue
        xk = x[r, k]
        y0 = z[r, 0] - xk[M1]  # y = z - H x
        y1 = z[r, 1] - xk[M2]
        for i in range(12):
            xk[i] += Kg[k, i, 0] * y0 + Kg[k, i, 1] * y1  # x = x + K y  (eq. 49)
        q = y0 * (Si[k, 0, 0] * y0 + Si[k, 0, 1] * y1) + y1 * (Si[k, 1, 0] * y0 + Si[k, 1, 1] * y1)
        ll[r, k] += -0.5 * (q + logdet[k])  # log N(y; 0, S_k)
        if ll[r, k] > best:
            best = ll[r, k]
    v0 = z[r, 0] - pred[r, 0]
    v1 = z[r, 1] - pred[r, 1]
    innov[r, 0] = v0
    innov[r, 1] = v1
    d = Spred[r, 0, 0] * Spred[r, 1, 1] - Spred[r, 0, 1] * Spred[r, 1, 0]
    nis[r] = (v0 * v0 * Spred[r, 1, 1] - 2.0 * v0 * v1 * Spred[r, 0, 1] + v1 * v1 * Spred[r, 0, 0]) / d
    for k in range(n_models):
        if alive[r, k] and ll[r, k] < best - prune:
            alive[r, k] = False


def _runs_epoch_py(  # pragma: no cover
    x, ll, alive, z, phi8, a, c, s, cp, sp, Kg, Si, logdet, update, prune, pred, Spred, innov, nis
):
    """One epoch of every run's alive models, in place: :func:`_predict_run` then, with ``update``,
    :func:`_update_run`."""
    n_runs, n_models = ll.shape
    for r in prange(n_runs):
        wk = np.empty(n_models)
        _predict_run(x, x, ll, alive, r, phi8, a, c, s, cp, sp, wk, pred, Spred)
        if update:
            _add_model_s(alive, r, Si, wk, Spred)
            _update_run(x, ll, alive, r, z, Kg, Si, logdet, prune, pred, Spred, innov, nis)


def _mixture_py(x, ll, alive, P, xm, Pm, full):  # pragma: no cover
    """Per run: ``x = sum w_k x_k``, ``P = sum w_k (P_k + (x_k - x)(x_k - x)')``; with ``full`` False only
    the first three states' block of P. (The upper triangle, mirrored: P is symmetric.)"""
    n_runs, n_models = ll.shape
    nb = 12 if full else 3
    for r in prange(n_runs):
        lmax = -np.inf
        n_alive = 0
        for k in range(n_models):
            if alive[r, k]:
                n_alive += 1
                if ll[r, k] > lmax:
                    lmax = ll[r, k]
        idx = np.empty(n_alive, dtype=np.int64)
        w = np.empty(n_alive)
        wsum = 0.0
        m = 0
        for k in range(n_models):
            if alive[r, k]:
                idx[m] = k
                w[m] = math.exp(ll[r, k] - lmax)
                wsum += w[m]
                m += 1
        mean = np.zeros(12)
        for m in range(n_alive):
            w[m] /= wsum
            k = idx[m]
            for i in range(12):
                mean[i] += w[m] * x[r, k, i]
        pm = np.zeros((nb, nb))
        d = np.empty(nb)
        for m in range(n_alive):
            k = idx[m]
            wm = w[m]
            for i in range(nb):
                d[i] = x[r, k, i] - mean[i]
            for i in range(nb):
                wdi = wm * d[i]
                for j in range(i, nb):
                    pm[i, j] += wm * P[k, i, j] + wdi * d[j]
        for i in range(nb):
            for j in range(i + 1, nb):
                pm[j, i] = pm[i, j]
        xm[r] = mean
        Pm[r, :nb, :nb] = pm


def _twin(py_func: Any, variant: str) -> Any:
    """A copy of ``py_func`` under its own name, so that each compiled variant has its own disk cache.

    numba keys a function's cache files by its module, qualified name and line, not by the jit options
    (numba issue #6845): the serial and the parallel compilation of one function would share one index,
    and whichever was saved last would be loaded for both (a service's one-run step then wakes the
    parallel pool at every epoch: 10 ms instead of 1 after an idle 10 ms).
    """
    twin = types.FunctionType(
        py_func.__code__,
        py_func.__globals__,
        f"{py_func.__name__}_{variant}",
        py_func.__defaults__,
        py_func.__closure__,
    )
    twin.__qualname__ = f"{py_func.__qualname__}_{variant}"
    twin.__doc__ = py_func.__doc__
    return twin


# Each kernel compiled twice: across cores for a batch (called from one thread at a time), and on the
# calling thread for one run (a service's thread, beside others: numba's pools are not re-entrant). The
# one-run kernels keep the GIL: they take microseconds, and a thread that lets the GIL go waits for it
# to come back (up to the interpreter's switch interval, 5 ms) while the bus's threads hold it.
_riccati_par = njit(cache=True, nogil=True, parallel=True)(_twin(_riccati_py, "par"))
_riccati_one = njit(cache=True)(_twin(_riccati_py, "one"))
_runs_epoch_par = njit(cache=True, nogil=True, parallel=True)(_twin(_runs_epoch_py, "par"))
_runs_epoch_one = njit(cache=True)(_twin(_runs_epoch_py, "one"))
_mixture_par = njit(cache=True, nogil=True, parallel=True)(_twin(_mixture_py, "par"))
_mixture_one = njit(cache=True)(_twin(_mixture_py, "one"))


@njit(cache=True)
def _mean(x, ll, alive, r, out):  # pragma: no cover
    """Run ``r``'s mixture mean ``x = sum w_k x_k`` alone (what an estimate needs before its covariance;
    the same sums in the same order as :func:`_mixture_py`'s mean)."""
    n_models = ll.shape[1]
    lmax = -np.inf
    for k in range(n_models):
        if alive[r, k] and ll[r, k] > lmax:
            lmax = ll[r, k]
    wsum = 0.0
    for k in range(n_models):
        if alive[r, k]:
            wsum += math.exp(ll[r, k] - lmax)
    for i in range(12):
        out[i] = 0.0
    for k in range(n_models):
        if alive[r, k]:
            w = math.exp(ll[r, k] - lmax) / wsum
            for i in range(12):
                out[i] += w * x[r, k, i]


@njit(cache=True)
def _identify(ll, alive, r, fn, log_tau, log_sig, edges, out):  # pragma: no cover
    """Posterior mean and variance of fn, log tau, log sigma_v over run ``r``'s alive models, and the
    largest posterior share on one edge of a range (``edges[k, j]``: model k on edge j)."""
    n_models = ll.shape[1]
    lmax = -np.inf
    for k in range(n_models):
        if alive[r, k] and ll[r, k] > lmax:
            lmax = ll[r, k]
    wsum = 0.0
    m = np.zeros(3)
    m2 = np.zeros(3)
    edge = np.zeros(edges.shape[1])
    for k in range(n_models):
        if not alive[r, k]:
            continue
        w = math.exp(ll[r, k] - lmax)
        wsum += w
        v0, v1, v2 = fn[k], log_tau[k], log_sig[k]
        m[0] += w * v0
        m[1] += w * v1
        m[2] += w * v2
        m2[0] += w * v0 * v0
        m2[1] += w * v1 * v1
        m2[2] += w * v2 * v2
        for j in range(edges.shape[1]):
            if edges[k, j]:
                edge[j] += w
    for i in range(3):
        out[i] = m[i] / wsum
        out[3 + i] = max(m2[i] / wsum - out[i] * out[i], 0.0)
    out[6] = edge.max() / wsum if edges.shape[1] else 0.0


class SwayBank:
    """The engine: every model's covariance (shared by the runs) and every run's alive models' states.

    Parameters
    ----------
    config : ErectionConfig
        Its ``adaptive_*`` ranges make the grid; the rest (latitude, drift, quantum, dt) is common.
    n_runs : int
    parallel : bool, optional
        Run the kernels on numba's pool across cores (default: when ``n_runs > 1``); one run's kernels
        stay on the calling thread.
    """

    def __init__(self, config: ErectionConfig, n_runs: int, *, parallel: bool | None = None) -> None:
        if isinstance(n_runs, bool) or not isinstance(n_runs, (int, np.integer)) or n_runs < 1:
            raise ValueError(f"n_runs must be a positive integer, got {n_runs!r}")
        self.config = config
        self.grid = SwayGrid.from_config(config)
        self.n_runs = int(n_runs)
        par = self.n_runs > 1 if parallel is None else parallel
        self._riccati = _riccati_par if par else _riccati_one
        self._runs_epoch = _runs_epoch_par if par else _runs_epoch_one
        self._mixture = _mixture_par if par else _mixture_one
        g = self.grid
        base = ErectionModel(config.replace(sigma_sway_mps=1.0))  # the sway-free part is common
        self.model = base
        self.dt = base.dt
        self._phi8 = np.ascontiguousarray(base.phi_const[:8, :8])
        self._q8 = np.ascontiguousarray(base.q_const[:8, :8])
        self._a = np.exp(-self.dt / g.tau_s)  # Phi44 = exp(-dt/tau) I4 (eq. 35)
        self._qs = g.sigma_v_mps**2 * -np.expm1(-2.0 * self.dt / g.tau_s)  # Q44 (eq. 38), exact OU
        self._wn = 2.0 * math.pi * g.fn_hz
        r = base.R
        self._r = (float(r[0, 0]), float(r[0, 1]), float(r[1, 1]))
        k = g.n_models
        P0 = np.zeros((k, N_STATES, N_STATES))
        P0[:] = base.P0
        for i in range(8, 12):
            P0[:, i, i] = g.sigma_v_mps**2
        self._P0 = P0
        self._log_tau, self._log_sig = np.log(g.tau_s), np.log(g.sigma_v_mps)
        edges = []  # a model on the low or high edge of a range that has more than one value
        for vals, axis in ((g.fn_hz, g.axes[0]), (g.tau_s, g.axes[1]), (g.sigma_v_mps, g.axes[2])):
            if axis.size > 1:
                edges += [vals == axis[0], vals == axis[-1]]
        self._edges = np.ascontiguousarray(np.stack(edges, axis=1) if edges else np.zeros((k, 0), dtype=np.bool_))
        self.reset()

    @property
    def n_models(self) -> int:
        return self.grid.n_models

    def reset(self) -> None:
        k = self.n_models
        self.P_models: FloatArray = self._P0.copy()
        self._P_spare: FloatArray = self._P0.copy()  # the next epoch's covariances are written here, then swapped
        self.x_models: FloatArray = np.zeros((self.n_runs, k, N_STATES))
        self.log_like = np.tile(self.grid.log_prior, (self.n_runs, 1))
        self.alive = np.ones((self.n_runs, k), dtype=np.bool_)
        self.epoch = 0
        self._mix: tuple[FloatArray, FloatArray] | None = None
        self._mix_full = False
        self._prepared: tuple[int, FloatArray, FloatArray, FloatArray, FloatArray] | None = None
        # one run: the next epoch's predicted states (:meth:`prepare`), written in a second buffer
        self._x_spare: FloatArray | None = np.zeros_like(self.x_models) if self.n_runs == 1 else None
        # (epoch, x, weights, predicted reading, its covariance's spread part, the whole covariance with
        # the prepared S_k, the prepared Si it was made with)
        self._ahead: tuple[int, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray] | None = None
        self._cs: tuple[int, tuple[FloatArray, FloatArray, FloatArray, FloatArray]] = (-1, ())  # type: ignore[assignment]

    def _cs_of(self, i: int) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """cos, sin of wn t_i and of wn t_(i-1) for every model (kept for the epoch they were made for)."""
        if self._cs[0] != i:
            t, tp = i * self.dt, (i - 1) * self.dt
            self._cs = (i, (np.cos(self._wn * t), np.sin(self._wn * t), np.cos(self._wn * tp), np.sin(self._wn * tp)))
        return self._cs[1]

    def models_in_use(self) -> NDArray[np.intp]:
        """Indices of the models alive in any run."""
        return np.flatnonzero(self.alive.any(axis=0))

    def _covariances(
        self, i: int, update: bool, q_extra: FloatArray | None, r_extra: tuple[float, float]
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        k = self.n_models
        c, s, cp, sp = self._cs_of(i)
        qx = np.zeros(N_STATES) if q_extra is None else q_extra
        r11, r12, r22 = self._r
        out, Kg, Si, logdet = self._P_spare, np.zeros((k, N_STATES, 2)), np.zeros((k, 2, 2)), np.zeros(k)
        self._riccati(
            self.P_models,
            out,
            Kg,
            Si,
            logdet,
            self.models_in_use(),
            self._phi8,
            self._q8,
            self._a,
            self._qs,
            c,
            s,
            cp,
            sp,
            r11 + r_extra[0],
            r12,
            r22 + r_extra[1],
            update,
            qx,
        )
        return out, Kg, Si, logdet

    def prepare(self) -> None:
        """Compute the next epoch's covariances and gains now (they do not depend on the readings) and,
        for one run, its predicted states ``x = Phi x`` and predicted reading: :meth:`advance` with a
        reading and no extras then only corrects the states. A service calls this between epochs, off
        the latency path."""
        if self._prepared is None or self._prepared[0] != self.epoch + 1:
            self._prepared = (self.epoch + 1, *self._covariances(self.epoch + 1, True, None, (0.0, 0.0)))
        if self.n_runs == 1 and (self._ahead is None or self._ahead[0] != self.epoch + 1):
            x, wk, pred, spread = self._predict_one(self.epoch + 1)
            Si = self._prepared[2]
            Spred = spread.copy()
            _add_model_s(self.alive, 0, Si, wk, Spred)  # with the covariances prepared
            self._ahead = (self.epoch + 1, x, wk, pred, spread, Spred, Si)

    def _predict_one(self, i: int) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """One run's epoch ``i`` predicted into the spare buffer: (x, weights, reading, its covariance's
        spread part); the states in :attr:`x_models` unchanged."""
        assert self._x_spare is not None
        c, s, cp, sp = self._cs_of(i)
        wk, pred, Spred = np.empty(self.n_models), np.empty((1, 2)), np.empty((1, 2, 2))
        _predict_run(
            self.x_models,
            self._x_spare,
            self.log_like,
            self.alive,
            0,
            self._phi8,
            self._a,
            c,
            s,
            cp,
            sp,
            wk,
            pred,
            Spred,
        )
        return self._x_spare, wk, pred, Spred

    def advance(
        self, z: FloatArray | None, q_extra: FloatArray | None = None, r_extra: tuple[float, float] = (0.0, 0.0)
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """One epoch for every run; ``z`` (N, 2) m/s, or None for a predict-only epoch.

        Returns the mixture's predicted reading (N, 2), its covariance (N, 2, 2), the innovation
        (N, 2) and the NIS (N,), the last two NaN for a predict-only epoch. The states change only
        when every number came out finite (else ``ValueError``, nothing changed).
        """
        i = self.epoch + 1
        update = z is not None
        prep, self._prepared = self._prepared, None
        if prep is not None and prep[0] == i and update and q_extra is None and r_extra == (0.0, 0.0):
            P_new, Kg, Si, logdet = prep[1:]
        else:
            P_new, Kg, Si, logdet = self._covariances(i, update, q_extra, r_extra)
        n = self.n_runs
        innov, nis = np.full((n, 2), np.nan), np.full(n, np.nan)
        zz = np.zeros((n, 2)) if z is None else z
        pred: FloatArray
        Spred: FloatArray
        if n == 1:
            # one run: predicted into the spare buffer (ahead, by prepare, or now), corrected there with
            # the weights on copies, all kept only when finite (the states need no copy)
            ahead, self._ahead = self._ahead, None
            if ahead is not None and ahead[0] == i:
                x_new, wk, pred, Spred, S_full, S_of = ahead[1:]
                if update and Si is S_of:  # the covariances prepared with it were used
                    Spred = S_full
                elif update:
                    Spred = Spred.copy()
                    _add_model_s(self.alive, 0, Si, wk, Spred)
            else:
                x_new, wk, pred, Spred = self._predict_one(i)
                if update:
                    _add_model_s(self.alive, 0, Si, wk, Spred)
            rows = np.flatnonzero(self.alive[0])
            ll, alive = self.log_like.copy(), self.alive.copy()
            if update:
                _update_run(x_new, ll, alive, 0, zz, Kg, Si, logdet, PRUNE_NATS, pred, Spred, innov, nis)
            if not (np.isfinite(ll[0, rows]).all() and np.isfinite(pred).all()):
                raise ValueError("filter update produced a non-finite state; filter state unchanged")
            self._x_spare, self.x_models = self.x_models, x_new
            self.log_like, self.alive = ll, alive
        else:  # a batch (readings checked finite) in place, as its states are large
            c, s, cp, sp = self._cs_of(i)
            pred, Spred = np.empty((n, 2)), np.empty((n, 2, 2))
            self._runs_epoch(
                self.x_models,
                self.log_like,
                self.alive,
                zz,
                self._phi8,
                self._a,
                c,
                s,
                cp,
                sp,
                Kg,
                Si,
                logdet,
                update,
                PRUNE_NATS,
                pred,
                Spred,
                innov,
                nis,
            )
        self._P_spare, self.P_models = self.P_models, P_new
        self.epoch = i
        self._mix = None
        return pred, Spred, innov, nis

    def mixture(self, full: bool = True) -> tuple[FloatArray, FloatArray]:
        """The mixture's x (N, 12) and P (N, 12, 12); with ``full`` False only P's (alpha, beta, gamma)
        block is filled (the rest zero), which is what a Monte Carlo scores."""
        if self._mix is None or (full and not self._mix_full):
            n = self.n_runs
            xm, Pm = np.empty((n, N_STATES)), np.zeros((n, N_STATES, N_STATES))
            self._mixture(self.x_models, self.log_like, self.alive, self.P_models, xm, Pm, full)
            self._mix, self._mix_full = (xm, Pm), full
        return self._mix

    def mean(self, run: int = 0) -> FloatArray:
        """Run ``run``'s mixture mean x, shape (12,), alone: the same numbers as :meth:`mixture`'s x,
        without the covariance's sums over every model's P (an estimate goes out before them)."""
        out = np.empty(N_STATES)
        _mean(self.x_models, self.log_like, self.alive, run, out)
        return out

    def shift(self, states: slice, by: FloatArray) -> None:
        """Subtract ``by`` (N, len(states)) from ``states`` of every model of every run (the mixture's
        estimate fed back: an error-state reset; the covariances are unchanged)."""
        self.x_models[:, :, states] -= by[:, None, :]
        self._mix = None
        self._ahead = None  # predicted from the states before the shift

    def identified(self, run: int = 0) -> SwayIdentified:
        """The sway the readings of ``run`` point to."""
        out = np.empty(7)
        _identify(self.log_like, self.alive, run, self.grid.fn_hz, self._log_tau, self._log_sig, self._edges, out)
        fn, lt, ls, v_fn, v_lt, v_ls, edge = out.tolist()
        return SwayIdentified(
            fn,
            math.sqrt(v_fn),
            math.exp(lt),
            math.exp(math.sqrt(v_lt)),
            math.exp(ls),
            math.exp(math.sqrt(v_ls)),
            int(self.alive[run].sum()),
            edge > EDGE_MASS,
        )


def _check_extra(extra: ArrayLike | None, n: int, what: str) -> FloatArray | None:
    if extra is None:
        return None
    v = np.array(extra, dtype=float)
    if v.shape != (n,) or not np.all(np.isfinite(v)) or np.any(v < 0):
        raise ValueError(f"{what} must be {n} finite variances >= 0 (SI), got {extra!r}; filter state unchanged")
    return v


_warm = False


def _warm_one_run_kernels() -> None:
    """Load the one-run kernels (compiled or from numba's cache) once per process, before a first
    reading waits on them."""
    global _warm
    if _warm:
        return
    tiny = SwayBank(
        ErectionConfig(
            sway_model="adaptive", adaptive_fn_max_hz=0.05, adaptive_tau_max_s=10.0, adaptive_sigma_max_mps=0.05
        ),
        1,
        parallel=False,
    )
    tiny.advance(np.zeros((1, 2)))
    tiny.mean(0)
    tiny.mixture()
    tiny.identified(0)
    _warm = True


class AdaptiveErectionFilter:
    """The erection filter for one run when the sway is not known: :class:`ErectionFilter`'s API
    (``step``, ``predict``, ``x``, ``P``, ``estimate``, ``zero_states``) over a :class:`SwayBank`.

    Parameters
    ----------
    config : ErectionConfig
        Its ``adaptive_*`` ranges; ``sway_freq_hz``, ``sway_tau_s`` and ``sigma_sway_mps`` are not used.
    """

    def __init__(self, config: ErectionConfig) -> None:
        self.config = config
        self.bank = SwayBank(config, 1, parallel=False)
        self.model = self.bank.model
        self._dt = self.bank.dt
        self.reset()

    @property
    def n_models(self) -> int:
        return self.bank.n_models

    def reset(self) -> None:
        self.bank.reset()
        self._x, self._P = self._mixture()
        _warm_one_run_kernels()
        self.bank.prepare()  # epoch 1's covariances now: the first reading is as quick as the rest

    def _mixture(self) -> tuple[FloatArray, FloatArray]:
        xm, Pm = self.bank.mixture(full=True)
        x, P = xm[0].copy(), Pm[0].copy()
        x.setflags(write=False)
        P.setflags(write=False)
        return x, P

    @property
    def epoch(self) -> int:
        return self.bank.epoch

    @property
    def t_s(self) -> float:
        return self.bank.epoch * self._dt

    @property
    def x(self) -> FloatArray:
        return self._x.copy()

    @property
    def P(self) -> FloatArray:
        return self._P.copy()

    def estimate(self) -> Estimate:
        return Estimate(self.epoch, self.t_s, self._x, self._P)

    def identified(self) -> SwayIdentified:
        """The sway identified so far (see :class:`SwayIdentified`)."""
        return self.bank.identified(0)

    def prepare(self) -> None:
        """Compute the next epoch's covariances and predicted states now (between epochs, off the latency
        path; see :meth:`SwayBank.prepare`)."""
        self.bank.prepare()

    def _advance(
        self,
        z: FloatArray | None,
        q_extra: FloatArray | None,
        r_extra: tuple[float, float],
        on_mean: Callable[[FloatArray], None] | None = None,
    ) -> Estimate:
        _, S, innov, nis = self.bank.advance(None if z is None else z[None, :], q_extra, r_extra)
        if on_mean is not None:
            on_mean(self.bank.mean(0))
        self._x, self._P = x, P = self._mixture()
        if z is None:
            return self.estimate()
        return Estimate(self.epoch, self.t_s, x, P, innov[0], S[0], float(nis[0]))

    def predict(self, q_extra: ArrayLike | None = None) -> Estimate:
        """Advance one epoch with no reading (the models' weights unchanged)."""
        return self._advance(None, _check_extra(q_extra, N_STATES, "q_extra"), (0.0, 0.0))

    def step(
        self,
        y: ArrayLike,
        q_extra: ArrayLike | None = None,
        r_extra: ArrayLike | None = None,
        *,
        on_mean: Callable[[FloatArray], None] | None = None,
    ) -> Estimate:
        """Advance one epoch and use the readings ``y = (m1, m2)``, m/s (see :meth:`ErectionFilter.step`).

        ``on_mean``, if given, is called with the new mixture mean x, shape (12,), as soon as it is known,
        before the covariance is summed over the models (a service sends its estimate then); it is the
        returned estimate's x, bit for bit."""
        z = _reading(y, (2,))
        if not np.all(np.isfinite(z)):
            raise ValueError(f"reading y must be finite, got {z.tolist()} m/s; filter state unchanged")
        qx = _check_extra(q_extra, N_STATES, "q_extra")
        rx = _check_extra(r_extra, 2, "r_extra")
        r = (0.0, 0.0) if rx is None else (float(rx[0]), float(rx[1]))
        return self._advance(z, qx, r, on_mean)

    def zero_states(self, states: slice) -> FloatArray:
        """Feed the mixture's ``x[states]`` back: every model's states move by it, the mixture's go to zero;
        returns the values that were there."""
        taken = self._x[states].copy()
        self.bank.shift(states, taken[None, :])
        self._x, self._P = self._mixture()
        return taken


class AdaptiveErectionFilterBatch:
    """N runs of the adaptive filter at once: :class:`ErectionFilterBatch`'s ``step``, ``x`` (N, 12) and
    ``P`` (N, 12, 12), one covariance per run (the mixture's weights differ between runs)."""

    def __init__(self, config: ErectionConfig, n_runs: int = 1) -> None:
        self.config = config
        self.bank = SwayBank(config, n_runs)
        self.model = self.bank.model
        self.n_runs = self.bank.n_runs

    @property
    def n_models(self) -> int:
        return self.bank.n_models

    def reset(self) -> None:
        self.bank.reset()

    @property
    def epoch(self) -> int:
        return self.bank.epoch

    @property
    def t_s(self) -> float:
        return self.bank.epoch * self.bank.dt

    @property
    def shared_covariance(self) -> bool:
        return False

    @property
    def x(self) -> FloatArray:
        return self.bank.mixture(full=False)[0].copy()

    @property
    def P(self) -> FloatArray:
        return self.bank.mixture(full=True)[1].copy()

    def P_theta(self) -> FloatArray:
        """The (alpha, beta, gamma) block of every run's P, shape (N, 3, 3): cheaper than ``P``."""
        return self.bank.mixture(full=False)[1][:, :3, :3].copy()

    def predict(self) -> None:
        self.bank.advance(None)

    def step(self, y: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Use every run's readings (N, 2), m/s; returns the innovations (N, 2) and their covariances
        (N, 2, 2) (the mixture's). ``ValueError`` naming the runs with a non-finite reading."""
        z = _reading(y, (self.n_runs, 2))
        bad = ~np.all(np.isfinite(z), axis=1)
        if bad.any():
            rows = np.flatnonzero(bad)
            raise ValueError(
                f"readings must be finite; non-finite in run(s) {rows[:10].tolist()}"
                f"{' ...' if rows.size > 10 else ''}; no run changed"
            )
        _, S, innov, _ = self.bank.advance(np.ascontiguousarray(z))
        return innov, S

    def identified(self, run: int) -> SwayIdentified:
        return self.bank.identified(run)


def erection_filter(config: ErectionConfig | None = None) -> ErectionFilter | AdaptiveErectionFilter:
    """The one-run filter the config asks for: :class:`AdaptiveErectionFilter` when
    ``sway_model == "adaptive"``, else :class:`ErectionFilter`."""
    config = config if config is not None else ErectionConfig()
    return AdaptiveErectionFilter(config) if config.sway_model == "adaptive" else ErectionFilter(config)


def erection_filter_batch(
    config: ErectionConfig | None = None, n_runs: int = 1
) -> ErectionFilterBatch | AdaptiveErectionFilterBatch:
    """The batch filter the config asks for (see :func:`erection_filter`)."""
    config = config if config is not None else ErectionConfig()
    if config.sway_model == "adaptive":
        return AdaptiveErectionFilterBatch(config, n_runs)
    return ErectionFilterBatch(config, n_runs)
