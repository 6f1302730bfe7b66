"""The erection filter's one-run epoch, compiled, using the model's structure.

:func:`filter_service.kalman.predict` and :func:`~filter_service.kalman.correct_selected` are the
reference (dense, any shape, any batch). This module computes the same epoch for one run with what
the 12-state model guarantees:

- ``Phi`` is constant but for the four entries ``Phi34 = C(t_i) Phi44 - C(t_{i-1})`` (eq. 34), and
  sparse (43 of 144 entries non-zero at most): ``Phi P Phi'`` runs over the non-zero pattern only;
- ``G Q G'`` is constant but for the sway input reaching the integrators through ``C(t_i)``;
- ``H`` selects m1, m2 (eq. 44): ``S`` and ``P H'`` are slices of ``P``, no product by ``H``;
- ``P`` is symmetric: the upper triangle is computed and mirrored (exactly symmetric output).

The Joseph form is expanded as in :func:`~filter_service.kalman.correct_selected`:
``(I-KH)P(I-KH)' + KRK' = P - KHP - (KHP)' + K S K'``.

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

from .model import M1, M2, N1, N2, N3, N4, N_STATES, ErectionModel

FloatArray = NDArray[np.floating[Any]]
IntArray = NDArray[np.intp]


# The kernels keep the GIL (no ``nogil``): an epoch takes microseconds, and a service thread that let
# the GIL go would wait for it to come back (up to the switch interval, 5 ms) behind the bus's threads.
#
# The kernel's one float buffer: Phi (work: its four C(t) entries are rewritten each epoch), the
# constant part of G Q G', two work areas, the model's scalars and the epoch's q_extra.
_NN = N_STATES * N_STATES
_PHI, _Q, _WORK, _WORK2, _K = 0, _NN, 2 * _NN, 3 * _NN, 4 * _NN
_PAR = _K + 2 * N_STATES
_A, _QS, _R11, _R12, _R22, _WN, _DT = range(_PAR, _PAR + 7)
_QX = _PAR + 7
_BUF_SIZE = _QX + N_STATES


@njit(cache=True)
def _sparse_rows_times(phi: FloatArray, nz: IntArray, B: FloatArray, out: FloatArray) -> None:  # pragma: no cover
    """``out = phi @ B`` over the non-zeros of phi: row i of out is a combination of rows of B
    (a contiguous inner loop)."""
    n = B.shape[1]
    for i in range(out.shape[0]):
        for j in range(n):
            out[i, j] = 0.0
        for t in range(1, nz[i, 0] + 1):
            k = nz[i, t]
            f = phi[i, k]
            for j in range(n):
                out[i, j] += f * B[k, j]


@njit(cache=True)
def _predict(
    x: FloatArray, P: FloatArray, buf: FloatArray, nz: IntArray, xp: FloatArray, Pp: FloatArray, i_epoch: int
) -> None:  # pragma: no cover - compiled
    """Epoch ``i_epoch - 1 -> i_epoch``'s prediction into ``xp, Pp`` (eq. 48, 50)."""
    n = x.shape[0]
    phi = buf[_PHI : _PHI + n * n].reshape((n, n))
    q = buf[_Q : _Q + n * n].reshape((n, n))
    A = buf[_WORK : _WORK + n * n].reshape((n, n))
    K2 = buf[_WORK2 : _WORK2 + n * n].reshape((n, n))
    a, qs, wn, dt = buf[_A], buf[_QS], buf[_WN], buf[_DT]
    c, s = math.cos(wn * (i_epoch * dt)), math.sin(wn * (i_epoch * dt))
    cp, sp = math.cos(wn * ((i_epoch - 1) * dt)), math.sin(wn * ((i_epoch - 1) * dt))
    # Phi34 = C(t_i) Phi44 - C(t_i-1)  (eq. 34), Phi44 = a I4
    phi[M1, N1] = a * c - cp
    phi[M1, N2] = a * s - sp
    phi[M2, N3] = a * c - cp
    phi[M2, N4] = a * s - sp
    for i in range(n):  # x = Phi x  (eq. 48), over the non-zeros of each row of Phi
        acc = 0.0
        for t in range(1, nz[i, 0] + 1):
            k = nz[i, t]
            acc += phi[i, k] * x[k]
        xp[i] = acc
    _sparse_rows_times(phi, nz, P, A)  # A = Phi P
    for i in range(n):  # At = A'
        for j in range(n):
            K2[i, j] = A[j, i]
    _sparse_rows_times(phi, nz, K2, Pp)  # Pp = Phi A' = (A Phi')' = Phi P Phi'
    for i in range(n):  # P = Phi P Phi' + G Q G'  (eq. 50), symmetrised from the upper triangle
        Pp[i, i] += q[i, i] + buf[_QX + i]
        for j in range(i + 1, n):
            v = Pp[i, j] + q[i, j]
            Pp[i, j] = v
            Pp[j, i] = v
    # G Q G' gains C Q44 (m-n blocks) and C Q44 C' (m-m block), Q44 = qs I4
    Pp[M1, N1] += qs * c
    Pp[M1, N2] += qs * s
    Pp[M2, N3] += qs * c
    Pp[M2, N4] += qs * s
    Pp[N1, M1] = Pp[M1, N1]
    Pp[N2, M1] = Pp[M1, N2]
    Pp[N3, M2] = Pp[M2, N3]
    Pp[N4, M2] = Pp[M2, N4]
    Pp[M1, M1] += qs * (c * c + s * s)
    Pp[M2, M2] += qs * (c * c + s * s)


@njit(cache=True)
def _correct(
    xp: FloatArray,
    Pp: FloatArray,
    buf: FloatArray,
    y_out: FloatArray,
    S_out: FloatArray,
    z1: float,
    z2: float,
    r_extra1: float,
    r_extra2: float,
) -> float:  # pragma: no cover - compiled
    """The update of ``xp, Pp`` in place by the two levels ``z1, z2`` (Joseph form); returns the NIS."""
    n = xp.shape[0]
    A = buf[_WORK : _WORK + n * n].reshape((n, n))
    K = buf[_K : _K + 2 * n].reshape((n, 2))
    s11 = Pp[M1, M1] + buf[_R11] + r_extra1  # S = H P H' + R
    s12 = Pp[M1, M2] + buf[_R12]
    s22 = Pp[M2, M2] + buf[_R22] + r_extra2
    det = s11 * s22 - s12 * s12
    i11, i12, i22 = s22 / det, -s12 / det, s11 / det  # S^-1
    y1 = z1 - xp[M1]  # y = z - H x
    y2 = z2 - xp[M2]
    for i in range(n):  # K = P H' S^-1  (eq. 51)
        h1, h2 = Pp[i, M1], Pp[i, M2]
        K[i, 0] = h1 * i11 + h2 * i12
        K[i, 1] = h1 * i12 + h2 * i22
    for i in range(n):  # x = x + K y  (eq. 49)
        xp[i] += K[i, 0] * y1 + K[i, 1] * y2
    for i in range(n):  # Joseph (eq. 52): P - K H P - (K H P)' + K S K'
        ki1, ki2 = K[i, 0], K[i, 1]
        ksi1 = ki1 * s11 + ki2 * s12
        ksi2 = ki1 * s12 + ki2 * s22
        hi1, hi2 = Pp[i, M1], Pp[i, M2]
        for j in range(i, n):
            A[i, j] = (
                Pp[i, j]
                - (ki1 * Pp[j, M1] + ki2 * Pp[j, M2])
                - (hi1 * K[j, 0] + hi2 * K[j, 1])
                + (ksi1 * K[j, 0] + ksi2 * K[j, 1])
            )
    for i in range(n):
        for j in range(i, n):
            Pp[i, j] = A[i, j]
            Pp[j, i] = A[i, j]
    y_out[0], y_out[1] = y1, y2
    S_out[0, 0], S_out[0, 1], S_out[1, 0], S_out[1, 1] = s11, s12, s12, s22
    return (s22 * y1 * y1 - 2.0 * s12 * y1 * y2 + s11 * y2 * y2) / det  # y' S^-1 y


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
    ``update``); returns ``(nis, finite)``. ``nz[i, 0]`` is the count and ``nz[i, 1:]`` the columns
    of the non-zeros of row i of Phi."""
    _predict(x, P, buf, nz, x_out, P_out, i_epoch)
    nis = math.nan
    if update:
        nis = _correct(x_out, P_out, buf, y_out, S_out, z1, z2, r_extra1, r_extra2)
    n = x.shape[0]
    total = 0.0  # any NaN or inf makes the sum non-finite
    for i in range(n):
        total += x_out[i]
        for j in range(n):
            total += P_out[i, j]
    return nis, math.isfinite(total)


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
        pattern = model.phi_const != 0.0
        pattern[M1, N1] = pattern[M1, N2] = pattern[M2, N3] = pattern[M2, N4] = True
        self._nz = np.zeros((N_STATES, N_STATES + 1), dtype=np.intp)
        for i in range(N_STATES):
            cols = np.flatnonzero(pattern[i])
            self._nz[i, 0] = cols.size
            self._nz[i, 1 : cols.size + 1] = cols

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


_empty = np.empty
#: The compiled epoch: ``nis, ok = epoch_kernel(x, P, buf, nz, x_out, P_out, y_out, S_out, i, update, z1, z2,
#: r_extra1, r_extra2)`` with ``buf, nz = StepKernel.buffers`` (what :meth:`StepKernel.step` calls).
epoch_kernel = _kernel
