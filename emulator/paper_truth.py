"""Truth simulator for the paper's model, written independently of the filter's discretisation.

It imports nothing of :mod:`filter_service`. Where the filter discretises the continuous model once
with a matrix exponential (Van Loan), this simulator

- samples each sway shaping process (eq. 19-24) exactly at a fine internal step ``h = dt / substeps``
  with the Ornstein-Uhlenbeck transition ``n <- exp(-h/tau) n + sigma_v sqrt(1 - exp(-2h/tau)) xi``,
- integrates the attitude error (eq. 15) and the gravity leak ``int g beta``, ``-int g gamma``
  (eq. 25-27) with classical Runge-Kutta 4 at the same step, the drift entering as a path (constant,
  or a Wiener path sampled at the internal step and linear in between),
- forms the integrator outputs ``m(t_i) = int_0^t_i Gm theta dt + v(t_i) - v(0)`` and quantizes them
  by rounding to the nearest quantum, half away from zero (eq. 45-46).

Beyond the paper, for trade studies of IMU grades (all 0 by default, and then no draw changes): the
gyros' angle random walk (white rate noise, its integral over each internal step added to theta), the
accelerometers' velocity random walk (added to m) and a random-constant accelerometer bias per run
(``b t`` added to m: the tilt ``b / g`` no reading separates).

>>> truth = simulate_paper_truth(PaperTruthParams(theta0_deg=(0.5, 0.5, 0.5)), 2, 3, seed=1)
>>> truth.theta.shape, truth.readings.shape
((2, 4, 3), (2, 4, 2))
>>> bool(np.all(truth.readings[:, 0] == 0.0))
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sdins.protocol.attitude import earth_rate_0
from sdins.protocol.fields import check_fields, num
from sdins.protocol.units import (
    DEG_TO_RAD,
    GRAVITY_MPS2,
    MERU_TO_RAD_S,
    MICRO_G_TO_MPS2,
    SQRT_SECONDS_PER_HOUR,
    TWO_PI,
    WIENER_DRIFT_FRACTION,
)

FloatArray = NDArray[np.floating[Any]]


@dataclass(frozen=True)
class PaperTruthParams:
    """Physical parameters of the paper-model pad and IMU.

    Parameters
    ----------
    latitude_deg : float, deg
    sigma_misalignment_deg : float, deg
        1-sigma of the initial angles when ``theta0_deg`` is None.
    sigma_drift_meru : float, meru
        1-sigma of the initial drift (per axis); the Wiener drift's density is 1/100 of its square.
    sigma_sway_mps : float, m/s
    quantum_mps : float, m/s
    sway_freq_hz : float, Hz
    sway_tau_s : float, s
    dt_s : float, s
        Readout period.
    drift_model : {"constant", "wiener"}
    theta0_deg : tuple of 3 floats, deg, optional
        Fixed initial (alpha, beta, gamma); drawn from N(0, sigma) per run when None.
    substeps : int
        Internal integration steps per readout period.
    gyro_arw_deg_rt_h : float, deg/sqrt(h)
        Angle random walk of each gyro.
    accel_vrw_mps_rt_h : float, m/s/sqrt(h)
        Velocity random walk of each horizontal accelerometer.
    accel_bias_ug : float, micro-g
        1-sigma of each horizontal accelerometer's bias, drawn per run.
    """

    latitude_deg: float = num(36.5, "deg", ge=-90.0, le=90.0)
    sigma_misalignment_deg: float = num(0.5, "deg", ge=0.0)
    sigma_drift_meru: float = num(0.1, "meru", ge=0.0)
    sigma_sway_mps: float = num(0.5, "m/s", ge=0.0)
    quantum_mps: float = num(0.02, "m/s", gt=0.0)
    sway_freq_hz: float = num(0.25, "Hz", ge=0.0)
    sway_tau_s: float = num(200.0, "s", gt=0.0)
    dt_s: float = num(1.0, "s", gt=0.0)
    drift_model: str = "constant"
    theta0_deg: tuple[float, float, float] | None = None
    substeps: int = num(10, "", ge=1, integer=True)
    gyro_arw_deg_rt_h: float = num(0.0, "deg/sqrt(h)", ge=0.0)
    accel_vrw_mps_rt_h: float = num(0.0, "m/s/sqrt(h)", ge=0.0)
    accel_bias_ug: float = num(0.0, "micro-g", ge=0.0)

    def __post_init__(self) -> None:
        check_fields(self)
        if self.drift_model not in ("constant", "wiener"):
            raise ValueError(f"drift_model must be 'constant' or 'wiener', got {self.drift_model!r}")
        if self.theta0_deg is not None and len(self.theta0_deg) != 3:
            raise ValueError(f"theta0_deg must be (alpha, beta, gamma) in deg, got {self.theta0_deg!r}")


@dataclass(frozen=True)
class PaperTruth:
    """True states and readings at the readout epochs ``t_i = i dt``, i = 0..n_epochs.

    Attributes
    ----------
    t : ndarray, shape (T,), s
    theta : ndarray, shape (N, T, 3), rad
        (alpha, beta, gamma) of frame 1 from frame 0.
    drift : ndarray, shape (N, T, 3), rad/s
        Gyro drift in frame 1.
    m : ndarray, shape (N, T, 2), m/s
        True integrator outputs (z1, y1), m(t_0) = 0.
    sway_state : ndarray, shape (N, T, 4), m/s
        Shaping states n1..n4.
    sway_velocity : ndarray, shape (N, T, 2), m/s
        v1 (on z1) and v2 (on y1).
    readings : ndarray, shape (N, T, 2), m/s
        ``m`` quantized to the quantum (eq. 45-46).
    """

    t: FloatArray
    theta: FloatArray
    drift: FloatArray
    m: FloatArray
    sway_state: FloatArray
    sway_velocity: FloatArray
    readings: FloatArray

    @property
    def quantization_error(self) -> FloatArray:
        """``readings - m``, shape (N, T, 2), m/s; uniform in [-q/2, q/2]."""
        return self.readings - self.m


def quantize(m: FloatArray, q: float) -> FloatArray:
    """Round to the nearest multiple of ``q``, half away from zero (paper eq. 45-46).

    >>> quantize(np.array([0.009, 0.01, -0.01, -0.011, 0.031]), 0.02)
    array([ 0.  ,  0.02, -0.02, -0.02,  0.04])
    """
    return np.sign(m) * q * np.floor(np.abs(m) / q + 0.5)


def _sway_velocity(n: FloatArray, wn_t: float) -> FloatArray:
    c, s = math.cos(wn_t), math.sin(wn_t)
    return np.stack([n[..., 0] * c + n[..., 1] * s, n[..., 2] * c + n[..., 3] * s], axis=-1)


def _integrate(
    theta: FloatArray,
    drift: FloatArray,
    n: FloatArray,
    T: int,
    w_ie_0: FloatArray,
    K: int,
    h: float,
    *,
    wiener: bool,
    walk_sd: float,
    arw_sd: float,
    vrw_sd: float,
    ou: tuple[float, float],
    rngs: tuple[np.random.Generator, ...],
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The tilt (eq. 15), the gravity integrals (eq. 25), the drift and the sway's shaping states over
    ``T`` readout instants, ``K`` RK4 substeps of ``h`` s each: arrays of shape (runs, T, 3 or 2 or 4)."""
    rng_walk, rng_arw, rng_vrw, rng_sway = rngs
    ou_a, ou_b = ou
    n_runs = theta.shape[0]
    g = GRAVITY_MPS2
    grav = np.zeros((n_runs, 2))  # int_0^t (g beta, -g gamma) dt
    walk_v = np.zeros((n_runs, 2))  # the velocity random walk so far, on (z1, y1)
    # -w x theta as a row product, theta @ [w x] (the skew matrix is antisymmetric): one small matmul
    w_cross = np.array([[0.0, -w_ie_0[2], w_ie_0[1]], [w_ie_0[2], 0.0, -w_ie_0[0]], [-w_ie_0[1], w_ie_0[0], 0.0]])
    g_level = np.array([g, -g])

    def rates(th: FloatArray, d: FloatArray) -> tuple[FloatArray, FloatArray]:
        dth = th @ w_cross - d  # eq. 15: -w_ie x theta - d
        dgrav = th[:, 1:3] * g_level  # eq. 25: (g beta, -g gamma)
        return dth, dgrav

    out_theta = np.empty((n_runs, T, 3))
    out_drift = np.empty((n_runs, T, 3))
    out_grav = np.empty((n_runs, T, 2))
    out_n = np.empty((n_runs, T, 4))
    out_theta[:, 0], out_drift[:, 0], out_grav[:, 0], out_n[:, 0] = theta, drift, grav, n
    for i in range(1, T):
        for _ in range(K):
            d0 = drift
            d1 = drift + walk_sd * rng_walk.standard_normal((n_runs, 3)) if wiener else drift
            dmid = 0.5 * (d0 + d1)
            k1t, k1g = rates(theta, d0)
            k2t, k2g = rates(theta + 0.5 * h * k1t, dmid)
            k3t, k3g = rates(theta + 0.5 * h * k2t, dmid)
            k4t, k4g = rates(theta + h * k3t, d1)
            theta = theta + h / 6.0 * (k1t + 2 * k2t + 2 * k3t + k4t)
            grav = grav + h / 6.0 * (k1g + 2 * k2g + 2 * k3g + k4g)
            drift = d1
            if arw_sd:  # white rate noise: its integral over the step, dtheta = -w dt
                theta = theta - arw_sd * rng_arw.standard_normal((n_runs, 3))
            if vrw_sd:
                walk_v = walk_v + vrw_sd * rng_vrw.standard_normal((n_runs, 2))
            n = ou_a * n + ou_b * rng_sway.standard_normal((n_runs, 4))
        out_theta[:, i], out_drift[:, i], out_grav[:, i], out_n[:, i] = theta, drift, grav + walk_v, n
    return out_theta, out_drift, out_grav, out_n


def simulate_paper_truth(
    params: PaperTruthParams,
    n_runs: int,
    n_epochs: int,
    *,
    seed: int | np.random.SeedSequence | None = None,
) -> PaperTruth:
    """Simulate ``n_runs`` independent runs of ``n_epochs`` readout periods.

    Parameters
    ----------
    params : PaperTruthParams
    n_runs, n_epochs : int
    seed : int or SeedSequence
        Each noise source (initial angles, initial drift, drift walk, sway, and the grade's angle and
        velocity random walks and accelerometer bias) draws from its own child stream, so changing
        one model does not change the others' draws.

    Returns
    -------
    PaperTruth
    """
    if n_runs < 1 or n_epochs < 0:
        raise ValueError(f"need n_runs >= 1 and n_epochs >= 0, got {n_runs}, {n_epochs}")
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    # (children are keyed by index: the first four are the same whatever comes after them)
    rng_theta, rng_drift0, rng_walk, rng_sway, rng_arw, rng_vrw, rng_bias = (
        np.random.default_rng(s) for s in ss.spawn(7)
    )

    lat = params.latitude_deg * DEG_TO_RAD
    w_ie_0 = earth_rate_0(lat)
    wn = TWO_PI * params.sway_freq_hz
    tau = params.sway_tau_s
    sigma_v = params.sigma_sway_mps
    sigma_d = params.sigma_drift_meru * MERU_TO_RAD_S
    K = params.substeps
    h = params.dt_s / K

    if params.theta0_deg is None:
        theta = rng_theta.normal(0.0, params.sigma_misalignment_deg * DEG_TO_RAD, (n_runs, 3))
    else:
        theta = np.tile(np.asarray(params.theta0_deg, dtype=float) * DEG_TO_RAD, (n_runs, 1))
    drift = rng_drift0.normal(0.0, sigma_d, (n_runs, 3))
    n = rng_sway.normal(0.0, sigma_v, (n_runs, 4))  # stationary start
    ou_a = math.exp(-h / tau)
    ou_b = sigma_v * math.sqrt(-math.expm1(-2.0 * h / tau))
    walk_sd = math.sqrt(WIENER_DRIFT_FRACTION * sigma_d**2 * h)
    wiener = params.drift_model == "wiener"
    arw_sd = params.gyro_arw_deg_rt_h * DEG_TO_RAD / SQRT_SECONDS_PER_HOUR * math.sqrt(h)  # rad per step
    vrw_sd = params.accel_vrw_mps_rt_h / SQRT_SECONDS_PER_HOUR * math.sqrt(h)  # m/s per step
    bias = rng_bias.normal(0.0, params.accel_bias_ug * MICRO_G_TO_MPS2, (n_runs, 2)) if params.accel_bias_ug else None

    T = n_epochs + 1
    out_theta, out_drift, out_grav, out_n = _integrate(
        theta, drift, n, T, w_ie_0, K, h, wiener=wiener, walk_sd=walk_sd, arw_sd=arw_sd, vrw_sd=vrw_sd,
        ou=(ou_a, ou_b), rngs=(rng_walk, rng_arw, rng_vrw, rng_sway),
    )  # fmt: skip
    t = np.arange(T) * params.dt_s
    v = np.stack([_sway_velocity(out_n[:, i], wn * t[i]) for i in range(T)], axis=1)
    m = out_grav + v - v[:, :1]  # eq. 26-27 summed from t_0, m(t_0) = 0
    if bias is not None:
        m = m + bias[:, None, :] * t[None, :, None]  # a bias b on the integrators: b t
    return PaperTruth(
        t=t,
        theta=out_theta,
        drift=out_drift,
        m=m,
        sway_state=out_n,
        sway_velocity=v,
        readings=quantize(m, params.quantum_mps),
    )
