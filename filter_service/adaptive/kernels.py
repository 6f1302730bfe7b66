"""The compiled kernels of the bank: one model's Riccati recursion, an epoch of every run's alive
models, the mixture, the mean and the identified sway (each compiled for a batch across cores and for
one run on the calling thread)."""

from __future__ import annotations

import math
import types
from typing import Any

import numpy as np
from numba import njit, prange
from numpy.typing import NDArray

from ..model import M1, M2
from ..riccati import joseph, propagate_covariance, set_phi34

FloatArray = NDArray[np.floating[Any]]
BoolArray = NDArray[np.bool_]


def _riccati_py(  # pragma: no cover
    P, out_P, Kg, Si, logdet, models, phi_base, q_base, nz, a, qs, c, s, cp, sp, r11, r12, r22, update, qx
):
    """One epoch of every listed model's covariance through the filter's one kernel
    (:mod:`..riccati`): predict (``Phi P Phi' + G Q G'``, eq. 50) and, when ``update``, the Joseph-form
    correction (eq. 52) with the gain (eq. 51) kept for the runs. ``phi_base``, ``q_base`` hold the
    common 8-state block; each model's ``Phi44 = a_k I4``, ``Q44 = qs_k I4`` and ``Phi34`` are set here."""
    n = 12
    for j in prange(models.size):
        k = models[j]
        phi = phi_base.copy()
        q = q_base.copy()
        for i in range(8, 12):
            phi[i, i] = a[k]
            q[i, i] = qs[k]
        set_phi34(phi, a[k], c[k], s[k], cp[k], sp[k])
        A, At, pp = np.empty((n, n)), np.empty((n, n)), np.empty((n, n))
        propagate_covariance(phi, nz, P[k], q, qx, qs[k], c[k], s[k], A, At, pp)
        if update:
            kk = np.empty((n, 2))
            s11, s12, s22, det = joseph(pp, r11, r12, r22, kk, A)
            Si[k, 0, 0], Si[k, 0, 1], Si[k, 1, 0], Si[k, 1, 1] = s22 / det, -s12 / det, -s12 / det, s11 / det
            logdet[k] = math.log(det)
            Kg[k] = kk
        out_P[k] = pp


@njit(cache=True)
def _weights(ll, alive, r, w):  # pragma: no cover
    """Run ``r``'s model weights from their log-likelihoods, not normalised: ``w_k = exp(ll_k - max ll)``
    over the alive models (0 for the rest, so that the largest is 1 and none overflows); returns their
    sum. Every weighted sum of the bank starts here."""
    n_models = ll.shape[1]
    lmax = -np.inf
    for k in range(n_models):
        if alive[r, k] and ll[r, k] > lmax:
            lmax = ll[r, k]
    wsum = 0.0
    for k in range(n_models):
        if alive[r, k]:
            w[k] = math.exp(ll[r, k] - lmax)
            wsum += w[k]
        else:
            w[k] = 0.0
    return wsum


@njit(cache=True)
def _predict_run(x, xp, ll, alive, r, phi8, a, c, s, cp, sp, wk, pred, Spred):  # pragma: no cover
    """Run ``r``'s alive models: ``xp = Phi x`` (eq. 48; ``xp`` may be ``x``), their weights before the
    reading (``wk``, normalised) and the mixture's predicted reading ``pred[r]`` with the models'
    spread part of its covariance ``Spred[r]`` (:func:`_update_run` adds the models' own S_k)."""
    n_models = ll.shape[1]
    # the predictive mixture of the reading, with the weights before this reading
    wsum = _weights(ll, alive, r, wk)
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
        w = wk[k]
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
        wk = np.empty(n_models)
        wsum = _weights(ll, alive, r, wk)
        n_alive = 0
        for k in range(n_models):
            if alive[r, k]:
                n_alive += 1
        idx = np.empty(n_alive, dtype=np.int64)
        w = np.empty(n_alive)
        m = 0
        for k in range(n_models):
            if alive[r, k]:
                idx[m] = k
                w[m] = wk[k]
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
    wk = np.empty(n_models)
    wsum = _weights(ll, alive, r, wk)
    for i in range(12):
        out[i] = 0.0
    for k in range(n_models):
        if alive[r, k]:
            w = wk[k] / wsum
            for i in range(12):
                out[i] += w * x[r, k, i]


@njit(cache=True)
def _identify(ll, alive, r, fn, log_tau, log_sig, edges, out):  # pragma: no cover
    """Posterior mean and variance of fn, log tau, log sigma_v over run ``r``'s alive models, and the
    largest posterior share on one edge of a range (``edges[k, j]``: model k on edge j)."""
    n_models = ll.shape[1]
    wk = np.empty(n_models)
    wsum = _weights(ll, alive, r, wk)
    m = np.zeros(3)
    m2 = np.zeros(3)
    edge = np.zeros(edges.shape[1])
    for k in range(n_models):
        if not alive[r, k]:
            continue
        w = wk[k]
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
