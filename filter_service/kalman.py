"""Discrete Kalman filter as pure functions (eq. 48-52), broadcasting over leading run axes: the
tests' oracle.

Dense and general (any ``n``, any ``H``), written straight from the equations so that it can be read
against them. No filter runs on it: the plain, batch and adaptive filters share the one compiled
kernel of :mod:`.riccati`, and the tests hold that kernel to these functions.

``x`` has shape ``(..., n)`` and ``P`` shape ``(..., n, n)``; ``P`` may also be a single ``(n, n)``
covariance shared by every run of a batch (the Riccati recursion does not depend on the data), in
which case the gain is computed once and applied to all rows of ``x``.

>>> x, P = predict(np.zeros(1), np.eye(1), np.eye(1), 0.5 * np.eye(1))
>>> x, P, S, y = correct(x, P, np.array([1.0]), np.eye(1), np.eye(1))
>>> round(float(x[0]), 12), round(float(P[0, 0]), 12), float(S[0, 0])
(0.6, 0.6, 2.5)
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.floating[Any]]


def check_extra(extra: ArrayLike | None, n: int, what: str) -> FloatArray | None:
    """A filter's extra variances (``q_extra``: ``n = 12`` on the process noise's diagonal; ``r_extra``:
    ``n = 2`` on R's), checked: None, or ``n`` finite variances >= 0 (SI); ValueError naming ``what``.

    >>> check_extra([0.0, 1e-6], 2, "r_extra").tolist()
    [0.0, 1e-06]
    """
    if extra is None:
        return None
    v = np.array(extra, dtype=float)
    if v.shape != (n,) or not np.all(np.isfinite(v)) or np.any(v < 0):
        raise ValueError(f"{what} must be {n} finite variances >= 0 (SI), got {extra!r}; filter state unchanged")
    return v


def _matvec(a: FloatArray, v: FloatArray) -> FloatArray:
    """``a @ v`` over leading axes: a (..., n, m), v (..., m) -> (..., n)."""
    return (a @ v[..., None])[..., 0]


def inv_small(S: FloatArray) -> FloatArray:
    """Inverse over leading axes; explicit for 1x1 and 2x2 (the erection filter's S is 2x2).

    >>> inv_small(np.array([[4.0, 1.0], [2.0, 1.0]]))
    array([[ 0.5, -0.5],
           [-1. ,  2. ]])
    """
    if S.shape == (2, 2):  # one run: Python floats beat eight numpy indexing calls
        (a, b), (c, d) = S.tolist()
        det = a * d - b * c
        return np.array([[d / det, -b / det], [-c / det, a / det]])
    k = S.shape[-1]
    if k == 1:
        return 1.0 / S
    if k == 2:
        a, b, c, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 0], S[..., 1, 1]
        det = a * d - b * c
        out = np.empty_like(S)
        out[..., 0, 0], out[..., 0, 1] = d / det, -b / det
        out[..., 1, 0], out[..., 1, 1] = -c / det, a / det
        return out
    return np.linalg.inv(S)


def predict(
    x: FloatArray, P: FloatArray, Phi: FloatArray, Q: FloatArray, *, symmetrize: bool = True
) -> tuple[FloatArray, FloatArray]:
    """Propagate one epoch.

    Parameters
    ----------
    x : ndarray, shape (..., n)
    P : ndarray, shape (n, n) or (..., n, n)
    Phi : ndarray, shape (n, n)
    Q : ndarray, shape (n, n)
        ``G Q G'`` of the step.
    symmetrize : bool
        Average P with its transpose (skip it when a :func:`correct` that does so follows).

    Returns
    -------
    x, P : the predicted state and covariance, new arrays.
    """
    x = x @ Phi.T  # x = Phi x  (eq. 48)
    P = Phi @ P @ Phi.T + Q  # P = Phi P Phi' + G Q G'  (eq. 50)
    return x, (0.5 * (P + P.mT) if symmetrize else P)


def correct(
    x: FloatArray, P: FloatArray, z: FloatArray, H: FloatArray, R: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Measurement update in the Joseph form.

    Parameters
    ----------
    x : ndarray, shape (..., n)
    P : ndarray, shape (n, n) or (..., n, n)
    z : ndarray, shape (..., k)
        Measurement.
    H : ndarray, shape (k, n)
    R : ndarray, shape (k, k)

    Returns
    -------
    x : ndarray, shape (..., n)
    P : ndarray, same shape as the input P
    S : ndarray, shape (k, k) or (..., k, k)
        Innovation covariance.
    y : ndarray, shape (..., k)
        Innovation ``z - H x``.
    """
    y = z - x @ H.T  # y = z - H x
    PHt = P @ H.T
    S = H @ PHt + R  # S = H P H' + R
    K = PHt @ inv_small(S)  # K = P H' S^-1  (eq. 51)
    x = x + _matvec(K, y)  # x = x + K y  (eq. 49)
    A = np.eye(P.shape[-1]) - K @ H
    P = A @ P @ A.mT + K @ R @ K.mT  # Joseph (eq. 52)
    return x, 0.5 * (P + P.mT), S, y


def correct_selected(
    x: FloatArray, P: FloatArray, z: FloatArray, idx: slice, R: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """:func:`correct` for an ``H`` that selects the states ``idx`` (the erection filter's m1, m2).

    Same result as ``correct(x, P, z, H, R)`` with ``H = I[idx]``, without the products by ``H``:
    the Joseph form expanded, ``(I-KH)P(I-KH)' + KRK' = P - KHP - (KHP)' + K S K'``, which holds for
    any gain ``K``.
    """
    S = P[..., idx, idx] + R  # S = H P H' + R
    PHt = P[..., :, idx]
    K = PHt @ inv_small(S)  # K = P H' S^-1  (eq. 51)
    y = z - x[..., idx]  # y = z - H x
    x = x + (y @ K.T if K.ndim == 2 else _matvec(K, y))  # x = x + K y  (eq. 49)
    KHP = K @ PHt.mT  # K H P (P symmetric)
    P = P - KHP - KHP.mT + K @ S @ K.mT  # Joseph (eq. 52)
    return x, 0.5 * (P + P.mT), S, y


def nis(y: FloatArray, S: FloatArray) -> FloatArray:
    """Normalised innovation squared ``y' S^-1 y``, shape (...)."""
    return np.sum(y * _matvec(inv_small(S), y), axis=-1)


def is_positive_definite(P: FloatArray) -> bool:
    """Whether a covariance is positive definite, judged at its own scales.

    The erection filter's variances span 1e-17 (the drifts, rad^2/s^2) to 1e2 (the sway, m^2/s^2):
    the eigenvalues of ``P`` itself are rounded at the scale of the largest, so a healthy ``P`` can
    show a smallest eigenvalue of -1e-17. The test is on the correlation matrix ``C = D P D`` with
    ``D = diag(P)^-1/2``: every variance > 0 and ``C`` has a Cholesky factor.

    Parameters
    ----------
    P : ndarray, shape (n, n)

    >>> P = np.diag([1e2, 5e-17]); P[0, 1] = P[1, 0] = 0.5 * np.sqrt(1e2 * 5e-17)
    >>> is_positive_definite(P)
    True
    >>> is_positive_definite(np.array([[1.0, 1.0], [1.0, 1.0]])), is_positive_definite(np.diag([1.0, 0.0]))
    (False, False)
    """
    P = np.asarray(P, dtype=float)
    if P.ndim != 2 or P.shape[0] != P.shape[1]:
        raise ValueError(f"expected a square covariance, got shape {P.shape}")
    d = np.diag(P)
    if not (np.all(np.isfinite(P)) and np.all(d > 0)):
        return False
    s = 1.0 / np.sqrt(d)
    try:
        np.linalg.cholesky(P * s[:, None] * s[None, :])
    except np.linalg.LinAlgError:
        return False
    return True
