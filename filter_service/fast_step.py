"""The erection filter's epoch, compiled, for one run and for a batch of runs: the buffer of one
:class:`~filter_service.model.ErectionModel`'s constants around the one kernel of :mod:`.riccati`.

:func:`filter_service.kalman.predict` and :func:`~filter_service.kalman.correct_selected` are the
reference (dense, any shape, any batch), the tests' oracle.

>>> import numpy as np
>>> from sdins.filter_service.config import ErectionConfig
>>> from sdins.filter_service.model import ErectionModel
>>> from sdins.filter_service.kalman import correct_selected, predict
>>> m = ErectionModel(ErectionConfig())
>>> k = StepKernel(m)
>>> x, P, y, S, nis, ok = k.step(np.zeros(12), m.P0, 1, 1e-3, -2e-3)
>>> phi, q = m.transition(1)
>>> xr, Pr = predict(np.zeros(12), m.P0, phi, q, symmetrize=False)
>>> xr, Pr, S, y = correct_selected(xr, Pr, np.array([1e-3, -2e-3]), slice(6, 8), m.R)
>>> sd = np.sqrt(np.diag(Pr))
>>> bool(ok), float(np.max(np.abs(x - xr) / sd)) < 1e-12, float(np.max(np.abs(P - Pr) / np.outer(sd, sd))) < 1e-12
(True, True, True)
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .model import N_STATES, ErectionModel
from .riccati import correct_state, joseph, nis_of, phi_pattern, propagate_covariance, propagate_state, set_phi34

FloatArray = NDArray[np.floating[Any]]
IntArray = NDArray[np.intp]


# The kernel's one float buffer: Phi (work: its four C(t) entries are rewritten each epoch), the
# constant part of G Q G', two work areas, the gain, the model's scalars and the epoch's q_extra.
_NN = N_STATES * N_STATES
_PHI, _Q, _WORK, _WORK2, _K = 0, _NN, 2 * _NN, 3 * _NN, 4 * _NN
_PAR = _K + 2 * N_STATES
_A, _QS, _R11, _R12, _R22, _WN, _DT = range(_PAR, _PAR + 7)
_QX = _PAR + 7
_BUF_SIZE = _QX + N_STATES


@njit(cache=True)
def _predict_cov(
    buf: FloatArray, nz: IntArray, P: FloatArray, Pp: FloatArray, i_epoch: int
) -> None:  # pragma: no cover - compiled
    """Epoch ``i_epoch``'s ``Phi`` into the buffer and ``Pp = Phi P Phi' + G Q G'`` (eq. 50)."""
    n = P.shape[0]
    phi = buf[_PHI : _PHI + n * n].reshape((n, n))
    q = buf[_Q : _Q + n * n].reshape((n, n))
    A = buf[_WORK : _WORK + n * n].reshape((n, n))
    At = buf[_WORK2 : _WORK2 + n * n].reshape((n, n))
    a, qs, wn, dt = buf[_A], buf[_QS], buf[_WN], buf[_DT]
    c, s = math.cos(wn * (i_epoch * dt)), math.sin(wn * (i_epoch * dt))
    cp, sp = math.cos(wn * ((i_epoch - 1) * dt)), math.sin(wn * ((i_epoch - 1) * dt))
    set_phi34(phi, a, c, s, cp, sp)
    propagate_covariance(phi, nz, P, q, buf[_QX : _QX + n], qs, c, s, A, At, Pp)


@njit(cache=True)
def _finite(x: FloatArray, P: FloatArray) -> bool:  # pragma: no cover - compiled
    """True when the sum over ``x`` (12,) and ``P`` (12, 12) is finite: no NaN or inf in them, and no
    entry so large that a product with it would overflow (an unusable covariance)."""
    total = 0.0
    n = x.shape[0]
    for i in range(n):
        total += x[i]
        for j in range(n):
            total += P[i, j]
    return math.isfinite(total)


@njit(cache=True)
def _finite_runs(x: FloatArray, P: FloatArray) -> bool:  # pragma: no cover - compiled
    """:func:`_finite` of runs ``x`` (N, 12) that share one ``P`` (12, 12)."""
    total = 0.0
    for r in range(x.shape[0]):
        for i in range(x.shape[1]):
            total += x[r, i]
    return math.isfinite(total) and _finite(x[0], P)


@njit(cache=True)
def _kernel(
    x: FloatArray,
    P: FloatArray,
    buf: FloatArray,
    nz: IntArray,
    x_out: FloatArray,
    P_out: FloatArray,
    y_out: FloatArray,
    S_out: FloatArray,
    i_epoch: int,
    update: bool,
    z1: float,
    z2: float,
    r_extra1: float,
    r_extra2: float,
) -> tuple[float, bool]:  # pragma: no cover - compiled
    """Epoch ``i_epoch - 1 -> i_epoch`` into ``x_out, P_out`` (and ``y_out, S_out`` when
    ``update``); returns ``(nis, finite)``. ``nz`` is Phi's pattern (:func:`.riccati.phi_pattern`)."""
    n = x.shape[0]
    _predict_cov(buf, nz, P, P_out, i_epoch)
    propagate_state(buf[_PHI : _PHI + n * n].reshape((n, n)), nz, x, x_out)  # x = Phi x  (eq. 48)
    nis = math.nan
    if update:
        K = buf[_K : _K + 2 * n].reshape((n, 2))
        A = buf[_WORK : _WORK + n * n].reshape((n, n))
        s11, s12, s22, det = joseph(P_out, buf[_R11] + r_extra1, buf[_R12], buf[_R22] + r_extra2, K, A)
        y1, y2 = correct_state(x_out, K, z1, z2)
        y_out[0], y_out[1] = y1, y2
        S_out[0, 0], S_out[0, 1], S_out[1, 0], S_out[1, 1] = s11, s12, s12, s22
        nis = nis_of(y1, y2, s11, s12, s22, det)
    return nis, _finite(x_out, P_out)


@njit(cache=True)
def _batch_shared(
    x: FloatArray,
    P: FloatArray,
    buf: FloatArray,
    nz: IntArray,
    x_out: FloatArray,
    P_out: FloatArray,
    y_out: FloatArray,
    S_out: FloatArray,
    i_epoch: int,
    update: bool,
    z: FloatArray,
) -> bool:  # pragma: no cover - compiled
    """:func:`_kernel` for runs ``x`` (shape (N, 12)) that share one covariance ``P`` (12, 12): the
    covariance and gain once, each run's state as :func:`_kernel` computes a run's; returns ``finite``."""
    n = P.shape[0]
    _predict_cov(buf, nz, P, P_out, i_epoch)
    phi = buf[_PHI : _PHI + n * n].reshape((n, n))
    for r in range(x.shape[0]):
        propagate_state(phi, nz, x[r], x_out[r])  # x = Phi x  (eq. 48)
    if update:
        K = buf[_K : _K + 2 * n].reshape((n, 2))
        A = buf[_WORK : _WORK + n * n].reshape((n, n))
        s11, s12, s22, _ = joseph(P_out, buf[_R11], buf[_R12], buf[_R22], K, A)
        S_out[0, 0], S_out[0, 1], S_out[1, 0], S_out[1, 1] = s11, s12, s12, s22
        for r in range(x.shape[0]):
            y1, y2 = correct_state(x_out[r], K, z[r, 0], z[r, 1])
            y_out[r, 0], y_out[r, 1] = y1, y2
    return _finite_runs(x_out, P_out)


@njit(cache=True)
def _batch_each(
    x: FloatArray,
    P: FloatArray,
    buf: FloatArray,
    nz: IntArray,
    x_out: FloatArray,
    P_out: FloatArray,
    y_out: FloatArray,
    S_out: FloatArray,
    i_epoch: int,
    update: bool,
    z: FloatArray,
) -> bool:  # pragma: no cover - compiled
    """:func:`_kernel` for each run of ``x`` (N, 12) with its own covariance ``P`` (N, 12, 12);
    returns ``finite`` (of them all)."""
    ok = True
    for r in range(x.shape[0]):
        z1, z2 = (z[r, 0], z[r, 1]) if update else (0.0, 0.0)
        _, fin = _kernel(x[r], P[r], buf, nz, x_out[r], P_out[r], y_out[r], S_out[r], i_epoch, update, z1, z2, 0.0, 0.0)
        ok = ok and fin
    return ok


class StepKernel:
    """The compiled epoch of one :class:`~filter_service.model.ErectionModel`.

    Not thread-safe: one kernel per filter (its buffer holds work areas).

    Parameters
    ----------
    model : ErectionModel
    """

    def __init__(self, model: ErectionModel) -> None:
        self.model = model
        buf = np.zeros(_BUF_SIZE)
        buf[_PHI : _PHI + _NN] = model.phi_const.ravel()
        buf[_Q : _Q + _NN] = model.q_const.ravel()
        R = model.R
        buf[_A], buf[_QS] = model.phi44[0, 0], model.q44[0, 0]
        buf[_R11], buf[_R12], buf[_R22] = R[0, 0], 0.5 * (R[0, 1] + R[1, 0]), R[1, 1]
        buf[_WN], buf[_DT] = model.wn, model.dt
        self._buf = buf
        self._nz = phi_pattern(model.phi_const)

    @property
    def phi_nonzeros(self) -> int:
        """Entries of ``Phi`` the products run over (the rest are structural zeros)."""
        return int(self._nz[:, 0].sum())

    @property
    def buffers(self) -> tuple[FloatArray, IntArray]:
        """The kernel's constants and work area, and Phi's sparsity pattern: the arguments
        :func:`epoch_kernel` takes after ``x`` and ``P`` (for a caller that calls it directly)."""
        return self._buf, self._nz

    def step(
        self,
        x: FloatArray,
        P: FloatArray,
        i: int,
        z1: float,
        z2: float,
        q_extra: FloatArray | None = None,
        r_extra1: float = 0.0,
        r_extra2: float = 0.0,
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, float, bool]:
        """Epoch ``i - 1 -> i`` with the reading ``(z1, z2)``, m/s.

        Parameters
        ----------
        x : ndarray, shape (12,)
        P : ndarray, shape (12, 12), symmetric
        i : int
            The epoch reached.
        z1, z2 : float, m/s
        q_extra : ndarray, shape (12,), optional
            Added to the diagonal of G Q G'.
        r_extra1, r_extra2 : float, (m/s)^2
            Added to the diagonal of R.

        Returns
        -------
        x : ndarray, shape (12,), new
        P : ndarray, shape (12, 12), new
        y : ndarray, shape (2,), m/s
            Innovation.
        S : ndarray, shape (2, 2), (m/s)^2
        nis : float
        ok : bool
            False when the result is not finite (the caller keeps its old state).
        """
        x_out, P_out, y_out, S_out = _empty(N_STATES), _empty((N_STATES, N_STATES)), _empty(2), _empty((2, 2))
        buf = self._buf
        if q_extra is None:
            nis, ok = _kernel(x, P, buf, self._nz, x_out, P_out, y_out, S_out, i, True, z1, z2, r_extra1, r_extra2)
        else:
            buf[_QX:] = q_extra
            try:
                nis, ok = _kernel(x, P, buf, self._nz, x_out, P_out, y_out, S_out, i, True, z1, z2, r_extra1, r_extra2)
            finally:
                buf[_QX:] = 0.0
        return x_out, P_out, y_out, S_out, nis, ok

    def predict(
        self, x: FloatArray, P: FloatArray, i: int, q_extra: FloatArray | None = None
    ) -> tuple[FloatArray, FloatArray, bool]:
        """Epoch ``i - 1 -> i`` with no reading; returns ``x, P, ok``."""
        x_out, P_out = _empty(N_STATES), _empty((N_STATES, N_STATES))
        if q_extra is not None:
            self._buf[_QX:] = q_extra
        try:
            _, ok = _kernel(x, P, self._buf, self._nz, x_out, P_out, x_out, P_out, i, False, 0.0, 0.0, 0.0, 0.0)
        finally:
            self._buf[_QX:] = 0.0
        return x_out, P_out, ok

    def batch(
        self, x: FloatArray, P: FloatArray, i: int, z: FloatArray | None
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, bool]:
        """Epoch ``i - 1 -> i`` of N runs, with their readings ``z`` or none (``None``: a predict).

        Parameters
        ----------
        x : ndarray, shape (N, 12)
        P : ndarray, shape (12, 12) shared by the runs, or (N, 12, 12)
        i : int
        z : ndarray, shape (N, 2), m/s, or None

        Returns
        -------
        x : ndarray, shape (N, 12), new
        P : ndarray, shape of the input P, new
        y : ndarray, shape (N, 2), m/s
            Innovations (undefined after a predict).
        S : ndarray, shape (2, 2) shared, or (N, 2, 2), (m/s)^2
        ok : bool
            False when any result is not finite.
        """
        x = np.ascontiguousarray(x, dtype=np.float64)
        P = np.ascontiguousarray(P, dtype=np.float64)
        n = x.shape[0]
        update = z is not None
        zz = np.zeros((n, 2)) if z is None else np.ascontiguousarray(z, dtype=np.float64)
        x_out, P_out, y_out = _empty_like(x), _empty_like(P), _empty((n, 2))
        S_out = _empty((2, 2)) if P.ndim == 2 else _empty((n, 2, 2))
        run = _batch_shared if P.ndim == 2 else _batch_each
        ok = run(x, P, self._buf, self._nz, x_out, P_out, y_out, S_out, i, update, zz)
        return x_out, P_out, y_out, S_out, ok


_empty = np.empty
_empty_like = np.empty_like
#: The compiled epoch: ``nis, ok = epoch_kernel(x, P, buf, nz, x_out, P_out, y_out, S_out, i, update, z1, z2,
#: r_extra1, r_extra2)`` with ``buf, nz = StepKernel.buffers`` (what :meth:`StepKernel.step` calls).
epoch_kernel = _kernel
