"""The paper's 12-state discrete erection model (eq. 28-47), discretised exactly by Van Loan.

The model, its frames and the paper's misprints this corrects: ``docs/model.md``.

State order (eq. 28), SI units::

    x = [alpha, beta, gamma, dx, dy, dz, m1, m2, n1, n2, n3, n4]
         rad    rad   rad    rad/s (frame 1) m/s m/s  m/s (sway shaping)

Continuous model:

- attitude error (eq. 15): ``theta' = -[w0] theta - d``, ``w0 = Omega (sin lat, 0, cos lat)``;
- drift: ``d' = 0`` (random constant) or ``d' = w_d``, ``E{w_d w_d'} = sigma_d^2/100 I delta``;
- gravity leak (eq. 25): ``s' = Gm theta``, ``Gm = [[0, g, 0], [0, 0, -g]]``;
- sway (eq. 16-24): ``n' = -n/tau + w``, ``E{w w'} = 2 sigma_v^2/tau I delta``,
  ``v(t) = C(t) n(t)`` with ``C(t) = [[c, s, 0, 0], [0, 0, c, s]]``, ``c, s = cos, sin(wn t)``;
- integrators (eq. 26-27): ``m(t_i) = m(t_{i-1}) + s(t_i) - s(t_{i-1}) + v(t_i) - v(t_{i-1})``.

The time-invariant part (theta, d, s) and the sway shaping part (n) are discretised once with
:func:`van_loan`; per epoch only the ``C(t)`` blocks change: ``Phi34 = C(t_i) Phi44 - C(t_{i-1})``
(eq. 34) and the sway noise reaching the integrators, ``C(t_i) u``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import expm

from sdins.protocol.attitude import earth_rate_0
from sdins.protocol.units import (
    DEG_TO_RAD,
    EARTH_RATE_RAD_S,
    GRAVITY_MPS2,
    MERU_TO_RAD_S,
    SQRT_SECONDS_PER_HOUR,
    TWO_PI,
    WIENER_DRIFT_FRACTION,
)

from .config import ErectionConfig

FloatArray = NDArray[np.floating[Any]]

ALPHA, BETA, GAMMA, DX, DY, DZ, M1, M2, N1, N2, N3, N4 = range(12)
N_STATES = 12
STATE_NAMES: tuple[str, ...] = (
    "alpha",
    "beta",
    "gamma",
    "dx",
    "dy",
    "dz",
    "m1",
    "m2",
    "n1",
    "n2",
    "n3",
    "n4",
)
STATE_UNITS: tuple[str, ...] = ("rad",) * 3 + ("rad/s",) * 3 + ("m/s",) * 6
THETA = slice(ALPHA, GAMMA + 1)
DRIFT = slice(DX, DZ + 1)
MEAS = slice(M1, M2 + 1)
SWAY = slice(N1, N4 + 1)


def skew(w: FloatArray) -> FloatArray:
    """Skew matrix ``[w]`` of eq. 3, so that ``skew(w) @ v == np.cross(w, v)``.

    >>> skew(np.array([1.0, 2.0, 3.0])) @ np.array([4.0, 5.0, 6.0])
    array([-3.,  6., -3.])
    """
    wx, wy, wz = (float(c) for c in w)
    return np.array([[0.0, -wz, wy], [wz, 0.0, -wx], [-wy, wx, 0.0]])


def van_loan(a: FloatArray, gqg: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
    """Exact discretisation of ``x' = A x + w``, ``E{w w'} = GQG' delta`` over ``dt``.

    Parameters
    ----------
    a : ndarray, shape (n, n)
        Continuous dynamics matrix.
    gqg : ndarray, shape (n, n)
        Continuous noise spectral density ``G Qc G'``.
    dt : float, s
        Step.

    Returns
    -------
    phi : ndarray, shape (n, n)
        ``expm(A dt)``.
    q : ndarray, shape (n, n)
        ``int_0^dt expm(A s) GQG' expm(A s)' ds`` (symmetrised).

    >>> phi, q = van_loan(np.array([[-0.5]]), np.array([[1.0]]), 2.0)
    >>> round(float(phi[0, 0]), 12), round(float(q[0, 0]), 12)
    (0.367879441171, 0.864664716763)
    """
    n = a.shape[0]
    m = np.zeros((2 * n, 2 * n))
    m[:n, :n] = -a
    m[:n, n:] = gqg
    m[n:, n:] = a.T
    e = expm(m * dt)
    phi = e[n:, n:].T
    q = phi @ e[:n, n:]  # Qd = Phi F12 (Van Loan 1978)
    return phi, 0.5 * (q + q.T)


def azimuth_floor_rad(P: FloatArray, latitude_rad: float) -> float:
    """The 1-sigma the azimuth's gyrocompassing is heading to, rad: the east drift (dy: frame 0's y is
    east, the earth rate has no y component) cannot be told from an azimuth error, which turns the
    horizontal earth rate Omega cos L into an east rate; the floor is ``sigma_dy / (Omega cos L)``
    (infinite at a pole).

    >>> m = ErectionModel(ErectionConfig())
    >>> round(azimuth_floor_rad(m.P0, 36.5 * DEG_TO_RAD) / DEG_TO_RAD * 3600, 1)  # 0.1 meru at 36.5 deg
    25.7
    """
    horizontal = EARTH_RATE_RAD_S * math.cos(latitude_rad)
    if horizontal <= 0.0:
        return math.inf
    return math.sqrt(max(float(P[DY, DY]), 0.0)) / horizontal


class ErectionModel:
    """The discrete model for one configuration: constant blocks once, ``C(t)`` per epoch.

    Parameters
    ----------
    config : ErectionConfig

    Attributes
    ----------
    omega_ie_0 : ndarray, shape (3,), rad/s
        Earth rate in frame 0.
    phi_const : ndarray, shape (12, 12)
        Phi with the time-varying block Phi34 set to zero.
    q_const : ndarray, shape (12, 12)
        G Q G' with the time-varying sway cross blocks set to zero.
    H : ndarray, shape (2, 12)
        Measurement matrix (eq. 44): picks m1 and m2.
    R : ndarray, shape (2, 2), (m/s)^2
        ``q^2/12 I`` (eq. 47).
    P0 : ndarray, shape (12, 12)
        Initial covariance from the config's sigmas; m1 = m2 = 0 known.
    """

    def __init__(self, config: ErectionConfig) -> None:
        self.config = config
        self.dt = config.dt_s
        self.g = GRAVITY_MPS2
        self.omega_ie_0 = earth_rate_0(config.latitude_deg * DEG_TO_RAD)
        self.wn = TWO_PI * config.sway_freq_hz
        self.tau = config.sway_tau_s
        sigma_d = config.sigma_drift_meru * MERU_TO_RAD_S
        sigma_v = config.sigma_sway_mps

        # (theta, d, s): 8 states, time invariant.
        a8 = np.zeros((8, 8))
        a8[0:3, 0:3] = -skew(self.omega_ie_0)  # theta' = -[w0] theta - d  (eq. 15)
        a8[0:3, 3:6] = -np.eye(3)
        a8[6, BETA] = self.g  # s1' = g beta   (eq. 25-1)
        a8[7, GAMMA] = -self.g  # s2' = -g gamma (eq. 25-2)
        gqg8 = np.zeros((8, 8))
        if config.drift_model == "wiener":
            gqg8[3:6, 3:6] = WIENER_DRIFT_FRACTION * sigma_d**2 * np.eye(3)  # eq. 41
        arw = config.gyro_arw_deg_rt_h * DEG_TO_RAD / SQRT_SECONDS_PER_HOUR  # rad/sqrt(s)
        vrw = config.accel_vrw_mps_rt_h / SQRT_SECONDS_PER_HOUR  # m/s/sqrt(s)
        if arw > 0.0:
            gqg8[0:3, 0:3] += arw**2 * np.eye(3)  # theta' = ... + w_arw (not in the paper)
        if vrw > 0.0:
            gqg8[6:8, 6:8] += vrw**2 * np.eye(2)  # m' = ... + w_vrw (not in the paper)
        phi8, q8 = van_loan(a8, gqg8, self.dt)
        # expm leaves ~1e-26 round-off where eq. 28 has exact zeros and ones: pin them.
        phi8[0:6, 6:8] = 0.0
        phi8[3:6, 0:3] = 0.0
        phi8[3:6, 3:6] = np.eye(3)
        phi8[6:8, 6:8] = np.eye(2)

        # sway shaping n: 4 states, time invariant.
        a4 = -np.eye(4) / self.tau  # n' = -n/tau + w  (eq. 19-24)
        gqg4 = 2.0 * sigma_v**2 / self.tau * np.eye(4)  # eq. 21
        self.phi44, self.q44 = van_loan(a4, gqg4, self.dt)
        # Both are scalar multiples of I4 (four identical, independent shaping processes).
        self._phi44_s = float(self.phi44[0, 0])
        self._q44_s = float(self.q44[0, 0])

        phi = np.zeros((N_STATES, N_STATES))
        phi[0:8, 0:8] = phi8  # Phi11, Phi12, 0, I, Phi31, Phi32, I (eq. 30-33)
        phi[SWAY, SWAY] = self.phi44  # eq. 35
        q = np.zeros((N_STATES, N_STATES))
        q[0:8, 0:8] = q8
        q[SWAY, SWAY] = self.q44  # eq. 38
        self.phi_const = phi
        self.q_const = q

        self.H = np.zeros((2, N_STATES))
        self.H[0, M1] = 1.0
        self.H[1, M2] = 1.0
        self.R = config.quantum_mps**2 / 12.0 * np.eye(2)
        sigma0 = np.zeros(N_STATES)
        sigma0[THETA] = config.sigma_misalignment_deg * DEG_TO_RAD
        if config.sigma_azimuth_deg > 0.0:
            sigma0[0] = config.sigma_azimuth_deg * DEG_TO_RAD
        sigma0[DRIFT] = sigma_d
        sigma0[SWAY] = sigma_v
        self.P0 = np.diag(sigma0**2)

    def epoch_time(self, i: int) -> float:
        """Time of epoch ``i``, s: ``t_i = i dt`` with ``t_0 = 0`` the first sample."""
        return i * self.dt

    def transition(self, i: int) -> tuple[FloatArray, FloatArray]:
        """Phi and G Q G' from epoch ``i - 1`` to epoch ``i``.

        Returns
        -------
        phi : ndarray, shape (12, 12)
        q : ndarray, shape (12, 12)
        """
        wt_now, wt_prev = self.wn * self.epoch_time(i), self.wn * self.epoch_time(i - 1)
        c, s = math.cos(wt_now), math.sin(wt_now)
        cp, sp = math.cos(wt_prev), math.sin(wt_prev)
        a, qs = self._phi44_s, self._q44_s
        phi = self.phi_const.copy()
        # Phi34 = C(t_i) Phi44 - C(t_i-1)  (eq. 34), with Phi44 = a I4
        phi[M1, N1], phi[M1, N2] = a * c - cp, a * s - sp
        phi[M2, N3], phi[M2, N4] = a * c - cp, a * s - sp
        # the sway input u reaches m through C(t_i): G = [..; C(t_i); I4], so GQG' gains
        # C Q44 (m-n blocks) and C Q44 C' (m-m block), with Q44 = qs I4
        q = self.q_const.copy()
        q[M1, N1] = q[N1, M1] = qs * c
        q[M1, N2] = q[N2, M1] = qs * s
        q[M2, N3] = q[N3, M2] = qs * c
        q[M2, N4] = q[N4, M2] = qs * s
        q[M1, M1] += qs * (c * c + s * s)
        q[M2, M2] += qs * (c * c + s * s)
        return phi, q
