"""Discrete Kalman filter as pure functions (eq. 48-52), broadcasting over leading run axes.

``x`` has shape ``(..., n)`` and ``P`` shape ``(..., n, n)``; ``P`` may also be a single ``(n, n)``
covariance shared by every run of a batch (the Riccati recursion does not depend on the data), in
which case the gain is computed once and applied to all rows of ``x``.

>>> x, P = predict(np.zeros(1), np.eye(1), np.eye(1), 0.5 * np.eye(1))
>>> x, P, S, y = correct(x, P, np.array([1.0]), np.eye(1), np.eye(1))
>>> float(x[0]), float(P[0, 0]), float(S[0, 0])
(0.6, 0.6, 2.5)
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def _matvec(a: FloatArray, v: FloatArray) -> FloatArray:
    """``a @ v`` over leading axes: a (..., n, m), v (..., m) -> (..., n)."""
    return (a @ v[..., None])[..., 0]


def predict(
    x: FloatArray, P: FloatArray, Phi: FloatArray, Q: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Propagate one epoch.

    Parameters
    ----------
    x : ndarray, shape (..., n)
    P : ndarray, shape (n, n) or (..., n, n)
    Phi : ndarray, shape (n, n)
    Q : ndarray, shape (n, n)
        ``G Q G'`` of the step.

    Returns
    -------
    x, P : the predicted state and covariance, new arrays.
    """
    x = x @ Phi.T  # x = Phi x  (eq. 48)
    P = Phi @ P @ Phi.T + Q  # P = Phi P Phi' + G Q G'  (eq. 50)
    return x, 0.5 * (P + np.swapaxes(P, -1, -2))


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
    K = PHt @ np.linalg.inv(S)  # K = P H' S^-1  (eq. 51)
    x = x + _matvec(K, y)  # x = x + K y  (eq. 49)
    A = np.eye(P.shape[-1]) - K @ H
    P = A @ P @ np.swapaxes(A, -1, -2) + K @ R @ np.swapaxes(K, -1, -2)  # Joseph (eq. 52)
    return x, 0.5 * (P + np.swapaxes(P, -1, -2)), S, y


def nis(y: FloatArray, S: FloatArray) -> FloatArray:
    """Normalised innovation squared ``y' S^-1 y``, shape (...)."""
    return np.einsum("...i,...i->...", y, _matvec(np.linalg.inv(S), y))
