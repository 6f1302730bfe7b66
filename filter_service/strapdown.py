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
from numpy.typing import NDArray

from sdins.protocol.attitude import earth_rate_0, orthonormalize, rotvec_to_mat
from sdins.protocol.units import DEG_TO_RAD

FloatArray = NDArray[np.floating[Any]]
RENORMALIZE_EVERY = 100  # samples between orthonormalisation steps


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
        full = rotvec_to_mat(dtheta_b)  # expm([dtheta]) per sample
        half = rotvec_to_mat(0.5 * dtheta_b)
        mat: FloatArray = self.mat_12
        m1, m2 = float(self.m[0]), float(self.m[1])
        out = np.empty((dv_b.shape[0], 2))
        earth, earth_half = self._earth_step, self._earth_half
        per_sample = None
        if durations_s is not None:
            d = np.asarray(durations_s, dtype=float)
            if d.shape != (dv_b.shape[0],) or not np.all(np.isfinite(d)) or np.any(d < 0):
                raise ValueError(f"durations_s must be {dv_b.shape[0]} finite spans >= 0 s; strapdown state unchanged")
            w_d = -self.omega_ie_0 * d[:, None]
            per_sample = (rotvec_to_mat(w_d), rotvec_to_mat(0.5 * w_d))
        for j in range(dv_b.shape[0]):
            if per_sample is not None:
                earth, earth_half = per_sample[0][j], per_sample[1][j]
            dv_1 = earth_half @ mat @ half[j] @ dv_b[j]  # the frame at mid-sample
            m1 += float(dv_1[2])
            m2 += float(dv_1[1])
            mat = earth @ mat @ full[j]
            out[j, 0], out[j, 1] = m1, m2
            self.samples += 1
            if self.samples % RENORMALIZE_EVERY == 0:
                mat = orthonormalize(mat)
        self.mat_12 = mat
        self.m = np.array([m1, m2])
        return out
