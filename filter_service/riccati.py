"""The erection filter's one compiled Riccati kernel: the predict (eq. 48, 50) and the Joseph-form
update (eq. 49, 51, 52), written once for every shape of filter.

The plain filter's run (:class:`~.fast_step.StepKernel`), the batch of runs
(:class:`~.erection.ErectionFilterBatch`, through :mod:`.fast_step`) and every model of the adaptive
bank (:mod:`.adaptive.kernels`) propagate and correct through these functions, so that one epoch
computes the same numbers, to the bit, whichever filter carries it. :mod:`.kalman` (dense, any
shape, broadcasting) is kept as the tests' oracle, and only that.

What the 12-state model guarantees, and these use:

- ``Phi`` is constant but for the four entries ``Phi34 = C(t_i) Phi44 - C(t_{i-1})`` (eq. 34), and
  sparse (43 of 144 entries non-zero at most): ``Phi P Phi'`` runs over the non-zero pattern only
  (``nz[i, 0]`` is row i's count, ``nz[i, 1:]`` its columns: :func:`phi_pattern`);
- ``G Q G'`` is a constant part plus the sway input reaching the integrators through ``C(t_i)``,
  ``Q44 = qs I4``;
- ``H`` selects m1, m2 (eq. 44): ``S`` and ``P H'`` are slices of ``P``, no product by ``H``;
- ``P`` is symmetric: the upper triangle is computed and mirrored (an exactly symmetric result).

The Joseph form is expanded as ``(I-KH)P(I-KH)' + KRK' = P - KHP - (KHP)' + K S K'``, which holds
for any gain ``K``.

>>> import numpy as np
>>> from sdins.filter_service.config import ErectionConfig
>>> from sdins.filter_service.kalman import correct_selected, predict
>>> from sdins.filter_service.model import ErectionModel
>>> m = ErectionModel(ErectionConfig())
>>> phi, q = m.transition(1)
>>> c, s = np.cos(m.wn * m.dt), np.sin(m.wn * m.dt)  # C(t_1)
>>> nz = phi_pattern(m.phi_const)
>>> A, At, Pp, K = np.empty((12, 12)), np.empty((12, 12)), np.empty((12, 12)), np.empty((12, 2))
>>> propagate_covariance(phi, nz, m.P0, m.q_const, np.zeros(12), m.q44[0, 0], c, s, A, At, Pp)
>>> s11, s12, s22, det = joseph(Pp, m.R[0, 0], m.R[0, 1], m.R[1, 1], K, A)
>>> xr, Pr = predict(np.zeros(12), m.P0, phi, q, symmetrize=False)
>>> _, Pr, S, _ = correct_selected(xr, Pr, np.zeros(2), slice(6, 8), m.R)
>>> sd = np.sqrt(np.diag(Pr))
>>> float(np.max(np.abs(Pp - Pr) / np.outer(sd, sd))) < 1e-12, bool(np.array_equal(Pp, Pp.T))
(True, True)
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .model import M1, M2, N1, N2, N3, N4, N_STATES

FloatArray = NDArray[np.floating[Any]]
IntArray = NDArray[np.intp]

# The kernels keep the GIL (no ``nogil``): an epoch takes microseconds, and a service thread that let
# the GIL go would wait for it to come back (up to the switch interval, 5 ms) behind the bus's threads.
# The adaptive bank's parallel kernel calls them from inside its own ``prange``.


def phi_pattern(phi_const: FloatArray) -> IntArray:
    """The rows' non-zero columns of every epoch's ``Phi``: those of ``phi_const``, the sway's own
    diagonal (``Phi44``) and the four ``Phi34`` entries that change with the epoch.

    Parameters
    ----------
    phi_const : ndarray, shape (12, 12)

    Returns
    -------
    nz : ndarray of intp, shape (12, 13)
        ``nz[i, 0]`` the count of row i's non-zeros, ``nz[i, 1:1 + count]`` their columns, ascending.
    """
    pattern = np.asarray(phi_const) != 0.0
    if pattern.shape != (N_STATES, N_STATES):
        raise ValueError(f"phi_const must have shape (12, 12), got {pattern.shape}")
    for i in (N1, N2, N3, N4):
        pattern[i, i] = True
    pattern[M1, N1] = pattern[M1, N2] = pattern[M2, N3] = pattern[M2, N4] = True
    nz = np.zeros((N_STATES, N_STATES + 1), dtype=np.intp)
    for i in range(N_STATES):
        cols = np.flatnonzero(pattern[i])
        nz[i, 0] = cols.size
        nz[i, 1 : cols.size + 1] = cols
    return nz


@njit(cache=True)
def sparse_rows_times(phi: FloatArray, nz: IntArray, B: FloatArray, out: FloatArray) -> None:  # pragma: no cover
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
def set_phi34(phi: FloatArray, a: float, c: float, s: float, cp: float, sp: float) -> None:  # pragma: no cover
    """The epoch's four entries of ``Phi``: ``Phi34 = C(t_i) Phi44 - C(t_i-1)`` (eq. 34), ``Phi44 = a I4``;
    ``c, s`` are ``cos, sin(wn t_i)`` and ``cp, sp`` those of ``t_i-1``."""
    phi[M1, N1] = a * c - cp
    phi[M1, N2] = a * s - sp
    phi[M2, N3] = a * c - cp
    phi[M2, N4] = a * s - sp


@njit(cache=True)
def propagate_state(phi: FloatArray, nz: IntArray, x: FloatArray, xp: FloatArray) -> None:  # pragma: no cover
    """``xp = Phi x`` (eq. 48), over the non-zeros of each row of Phi."""
    for i in range(x.shape[0]):
        acc = 0.0
        for t in range(1, nz[i, 0] + 1):
            k = nz[i, t]
            acc += phi[i, k] * x[k]
        xp[i] = acc


@njit(cache=True)
def propagate_covariance(
    phi: FloatArray,
    nz: IntArray,
    P: FloatArray,
    q: FloatArray,
    qx: FloatArray,
    qs: float,
    c: float,
    s: float,
    A: FloatArray,
    At: FloatArray,
    Pp: FloatArray,
) -> None:  # pragma: no cover - compiled
    """``Pp = Phi P Phi' + G Q G'`` (eq. 50), symmetric; ``q`` is G Q G''s constant part, ``qx`` an extra
    on its diagonal, ``qs`` the sway's ``Q44 = qs I4`` that reaches m through ``C(t_i) = (c, s)``;
    ``A, At`` are work areas, shape (12, 12)."""
    n = P.shape[0]
    sparse_rows_times(phi, nz, P, A)  # A = Phi P
    for i in range(n):  # At = A'
        for j in range(n):
            At[i, j] = A[j, i]
    sparse_rows_times(phi, nz, At, Pp)  # Pp = Phi A' = (A Phi')' = Phi P Phi'
    for i in range(n):  # P = Phi P Phi' + G Q G'  (eq. 50), symmetrised from the upper triangle
        Pp[i, i] += q[i, i] + qx[i]
        for j in range(i + 1, n):
            v = Pp[i, j] + q[i, j]
            Pp[i, j] = v
            Pp[j, i] = v
    # G Q G' gains C Q44 (m-n blocks) and C Q44 C' (m-m block)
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
def joseph(
    Pp: FloatArray, r11: float, r12: float, r22: float, K: FloatArray, A: FloatArray
) -> tuple[float, float, float, float]:  # pragma: no cover - compiled
    """The gain into ``K`` (shape (12, 2)) and the Joseph-form update of ``Pp`` in place (``A`` a work
    area); returns ``S``'s entries and determinant ``(s11, s12, s22, det)``."""
    n = Pp.shape[0]
    s11 = Pp[M1, M1] + r11  # S = H P H' + R
    s12 = Pp[M1, M2] + r12
    s22 = Pp[M2, M2] + r22
    det = s11 * s22 - s12 * s12
    i11, i12, i22 = s22 / det, -s12 / det, s11 / det  # S^-1
    for i in range(n):  # K = P H' S^-1  (eq. 51)
        h1, h2 = Pp[i, M1], Pp[i, M2]
        K[i, 0] = h1 * i11 + h2 * i12
        K[i, 1] = h1 * i12 + h2 * i22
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
    return s11, s12, s22, det


@njit(cache=True)
def correct_state(xp: FloatArray, K: FloatArray, z1: float, z2: float) -> tuple[float, float]:  # pragma: no cover
    """``y = z - H x`` and ``x = x + K y`` (eq. 49) in place; returns ``y``."""
    y1 = z1 - xp[M1]  # y = z - H x
    y2 = z2 - xp[M2]
    for i in range(xp.shape[0]):  # x = x + K y  (eq. 49)
        xp[i] += K[i, 0] * y1 + K[i, 1] * y2
    return y1, y2


@njit(cache=True)
def nis_of(y1: float, y2: float, s11: float, s12: float, s22: float, det: float) -> float:  # pragma: no cover
    """``y' S^-1 y`` for the 2-vector ``y`` and ``S = [[s11, s12], [s12, s22]]`` of determinant ``det``."""
    return (s22 * y1 * y1 - 2.0 * s12 * y1 * y2 + s11 * y2 * y2) / det
