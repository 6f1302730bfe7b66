"""The strapdown computational frame (1): carried by the gyro increments with earth-rate
compensation (paper eq. 8), and the velocity-integrator readings m1 (z1) and m2 (y1).

``dD21/dt = D21 [w2] - [w0] D21`` with ``D21 = mat_12`` (body to frame 1), ``w2`` the gyro rate and
``w0`` the earth rate in frame 0, integrated exactly for rates constant over a sample:
``mat_12 <- expm(-[w0] T) mat_12 expm([dtheta])``. Body velocity increments are turned into frame 1
at mid-sample and summed: ``m1 += dv_1[z]``, ``m2 += dv_1[y]``.

A level body at rest, aligned with frame 0: the gyros see the earth rate, the accelerometers 1 g up,
and frame (1) stays level, so m1 and m2 stay zero:

>>> sd = Strapdown(latitude_deg=36.5, period_s=0.01)
>>> m = sd.process(np.tile(sd.omega_ie_0 * 0.01, (100, 1)), np.tile([0.09806, 0.0, 0.0], (100, 1)))
>>> m.shape, float(abs(m[-1]).max()) < 1e-15
((100, 2), True)
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from sdins.protocol.attitude import earth_rate_0, orthonormalize, rotvec_to_mat
from sdins.protocol.units import DEG_TO_RAD

FloatArray = NDArray[np.floating[Any]]
RENORMALIZE_EVERY = 100  # samples between orthonormalisation steps
SMALL_ANGLE2 = 1e-8  # rad^2: below, Rodrigues' coefficients from their series (as attitude.rotvec_to_mat)


@njit(cache=True)
def _rodrigues(x: float, y: float, z: float, out: FloatArray) -> None:  # pragma: no cover
    """``out = expm([v])`` for ``v = (x, y, z)`` rad: ``I + a [v] + b [v]^2`` with ``[v]^2 = v v' - |v|^2 I``."""
    t2 = x * x + y * y + z * z
    if t2 < SMALL_ANGLE2:
        a = 1.0 - t2 / 6.0 + t2 * t2 / 120.0
        b = 0.5 - t2 / 24.0 + t2 * t2 / 720.0
    else:
        t = math.sqrt(t2)
        a = math.sin(t) / t
        b = (1.0 - math.cos(t)) / t2
    out[0, 0] = 1.0 + b * (x * x - t2)
    out[0, 1] = -a * z + b * x * y
    out[0, 2] = a * y + b * x * z
    out[1, 0] = a * z + b * x * y
    out[1, 1] = 1.0 + b * (y * y - t2)
    out[1, 2] = -a * x + b * y * z
    out[2, 0] = -a * y + b * x * z
    out[2, 1] = a * x + b * y * z
    out[2, 2] = 1.0 + b * (z * z - t2)


@njit(cache=True)
def _carry(
    mat: FloatArray,
    m: FloatArray,
    dtheta: FloatArray,
    dv: FloatArray,
    durations: FloatArray,
    omega: FloatArray,
    earth: FloatArray,
    earth_half: FloatArray,
    samples: int,
    out: FloatArray,
) -> int:  # pragma: no cover
    """:meth:`Strapdown.process`'s loop over the samples (``mat`` and ``m`` updated in place; ``durations``
    empty: every sample one period, ``earth`` and ``earth_half`` its earth-rate turns). Returns the count
    of samples carried so far."""
    full, half, tmp = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    e, eh = earth.copy(), earth_half.copy()
    per_sample = durations.shape[0] > 0
    m1, m2 = m[0], m[1]
    for j in range(dv.shape[0]):
        if per_sample:
            d = durations[j]
            _rodrigues(-omega[0] * d, -omega[1] * d, -omega[2] * d, e)
            _rodrigues(-0.5 * omega[0] * d, -0.5 * omega[1] * d, -0.5 * omega[2] * d, eh)
        _rodrigues(dtheta[j, 0], dtheta[j, 1], dtheta[j, 2], full)  # expm([dtheta])
        _rodrigues(0.5 * dtheta[j, 0], 0.5 * dtheta[j, 1], 0.5 * dtheta[j, 2], half)
        h0 = half[0, 0] * dv[j, 0] + half[0, 1] * dv[j, 1] + half[0, 2] * dv[j, 2]
        h1 = half[1, 0] * dv[j, 0] + half[1, 1] * dv[j, 1] + half[1, 2] * dv[j, 2]
        h2 = half[2, 0] * dv[j, 0] + half[2, 1] * dv[j, 1] + half[2, 2] * dv[j, 2]
        g0 = mat[0, 0] * h0 + mat[0, 1] * h1 + mat[0, 2] * h2
        g1 = mat[1, 0] * h0 + mat[1, 1] * h1 + mat[1, 2] * h2
        g2 = mat[2, 0] * h0 + mat[2, 1] * h1 + mat[2, 2] * h2
        m1 += eh[2, 0] * g0 + eh[2, 1] * g1 + eh[2, 2] * g2  # dv_1 = earth_half mat half dv: the frame at mid-sample
        m2 += eh[1, 0] * g0 + eh[1, 1] * g1 + eh[1, 2] * g2
        for r in range(3):  # mat = earth mat full
            for c in range(3):
                tmp[r, c] = mat[r, 0] * full[0, c] + mat[r, 1] * full[1, c] + mat[r, 2] * full[2, c]
        for r in range(3):
            for c in range(3):
                mat[r, c] = e[r, 0] * tmp[0, c] + e[r, 1] * tmp[1, c] + e[r, 2] * tmp[2, c]
        out[j, 0], out[j, 1] = m1, m2
        samples += 1
        if samples % RENORMALIZE_EVERY == 0:  # mat = 1.5 mat - 0.5 mat mat' mat (orthonormalize)
            for r in range(3):
                for c in range(3):
                    tmp[r, c] = mat[r, 0] * mat[c, 0] + mat[r, 1] * mat[c, 1] + mat[r, 2] * mat[c, 2]
            for r in range(3):
                for c in range(3):
                    full[r, c] = tmp[r, 0] * mat[0, c] + tmp[r, 1] * mat[1, c] + tmp[r, 2] * mat[2, c]
            for r in range(3):
                for c in range(3):
                    mat[r, c] = 1.5 * mat[r, c] - 0.5 * full[r, c]
    m[0], m[1] = m1, m2
    return samples


_warm = False


def _warm_kernel() -> None:
    """Load the compiled loop (from numba's cache, or compiled) once per process, before a first sample
    waits on it."""
    global _warm
    if not _warm:
        _carry(
            np.eye(3),
            np.zeros(2),
            np.zeros((1, 3)),
            np.zeros((1, 3)),
            np.empty(0),
            np.zeros(3),
            np.eye(3),
            np.eye(3),
            0,
            np.empty((1, 2)),
        )
        _warm = True


class Strapdown:
    """Frame (1) and the integrator sums.

    Parameters
    ----------
    latitude_deg : float, deg
    period_s : float, s
        IMU sample period.
    """

    def __init__(self, latitude_deg: float, period_s: float) -> None:
        if not (math.isfinite(latitude_deg) and abs(latitude_deg) <= 90):
            raise ValueError(f"latitude_deg must satisfy |latitude| <= 90 deg, got {latitude_deg!r}")
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s must be > 0 s, got {period_s!r}")
        lat = latitude_deg * DEG_TO_RAD
        self.omega_ie_0 = earth_rate_0(lat)
        self.period_s = period_s
        self._earth_step = rotvec_to_mat(-self.omega_ie_0 * period_s)  # expm(-[w0] T)
        self._earth_half = rotvec_to_mat(-self.omega_ie_0 * period_s / 2)
        _warm_kernel()
        self.reset()

    def reset(self) -> None:
        """Frame (1) is the body frame again, and m1 = m2 = 0 (the first sample's start)."""
        self.mat_12: FloatArray = np.eye(3)
        self.m = np.zeros(2)  # (m1, m2), m/s
        self.samples = 0

    def start_at(self, mat_12: FloatArray) -> None:
        """Frame (1) starts at ``mat_12`` (body to frame 1): a coarse levelling's attitude, so that
        frame (1) is near frame (0) whatever the body's tilt, heading or mounting."""
        mat = np.asarray(mat_12, dtype=float)
        if mat.shape != (3, 3) or not np.allclose(mat @ mat.T, np.eye(3), atol=1e-9):
            raise ValueError(f"mat_12 must be a rotation, shape (3, 3), got {mat!r}")
        self.mat_12 = orthonormalize(mat)

    def process(self, dtheta_b: FloatArray, dv_b: FloatArray, durations_s: FloatArray | None = None) -> FloatArray:
        """Carry the frame over consecutive samples.

        Parameters
        ----------
        dtheta_b : ndarray, shape (M, 3), rad
            Gyro angle increments in body axes.
        dv_b : ndarray, shape (M, 3), m/s
            Accelerometer velocity increments in body axes.
        durations_s : ndarray, shape (M,), s, optional
            Each sample's span (a feed whose samples are not all one period); ``period_s`` by default.

        Returns
        -------
        ndarray, shape (M, 2), m/s
            (m1, m2) after each sample.
        """
        dtheta_b = np.asarray(dtheta_b, dtype=float)
        dv_b = np.asarray(dv_b, dtype=float)
        if dtheta_b.ndim != 2 or dtheta_b.shape[1] != 3 or dv_b.shape != dtheta_b.shape:
            raise ValueError(f"expected increments of shape (M, 3), got {dtheta_b.shape} and {dv_b.shape}")
        if not (np.all(np.isfinite(dtheta_b)) and np.all(np.isfinite(dv_b))):
            raise ValueError("increments must be finite; strapdown state unchanged")
        d = np.empty(0)
        if durations_s is not None:
            d = np.asarray(durations_s, dtype=float)
            if d.shape != (dv_b.shape[0],) or not np.all(np.isfinite(d)) or np.any(d < 0):
                raise ValueError(f"durations_s must be {dv_b.shape[0]} finite spans >= 0 s; strapdown state unchanged")
        out = np.empty((dv_b.shape[0], 2))
        mat, m = self.mat_12.copy(), self.m.copy()
        self.samples = _carry(
            mat,
            m,
            np.ascontiguousarray(dtheta_b),
            np.ascontiguousarray(dv_b),
            np.ascontiguousarray(d),
            self.omega_ie_0,
            self._earth_step,
            self._earth_half,
            self.samples,
            out,
        )
        self.mat_12, self.m = mat, m
        return out
