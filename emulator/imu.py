"""The IMU on the pad: exact body truth, the IMU error model, and pulse quantization with carry.

Sample ``k`` covers ``[k T, (k+1) T)`` (``T = 1 / rate_hz``); its increments are the integrals over that
interval and its truth is the body's state at the interval's end, ``t = (k+1) T``.

Truth models (``Scenario.mode``):

- ``paper``: the body is held at its initial misalignment; the gyros see the earth rate in body axes
  plus the drift; the accelerometers see gravity in body axes plus the paper's translational sway
  velocity on the body's z (v1) and y (v2) axes.
- ``pad``: the body rocks about the east and north axes and twists about the vertical, each a
  damped-harmonic random rotation angle ``rho``; the attitude is exact,
  ``mat_0b(t) = expm([rho(t)]) mat_0b(0)`` (no small-angle model); the translational sway velocity
  (and an optional vibration band) acts in the level frame.

Each damped-harmonic process ``x = n_a cos(wn t) + n_b sin(wn t)`` has its shaping states sampled
exactly (Ornstein-Uhlenbeck transition). The gyro increment is the rotation vector of the body's
rotation over the sample relative to the earth, plus the earth rate, drift and angle random walk; the
accelerometer increment is the specific force rotated into the body at mid-sample, integrated.
Both are pulse-quantized with carry: the counts emitted up to sample k are ``round(S_k / q)`` of the
running integral ``S_k``, so ``|sum(counts) q - S_k| <= q / 2`` at every sample.

Nothing here imports :mod:`filter_service`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sdins.protocol.attitude import angles_from_mat_0b, earth_rate_0, mat_0b_from_angles, mat_to_rotvec, rotvec_to_mat
from sdins.protocol.units import (
    DEG_TO_RAD,
    GRAVITY_MPS2,
    MERU_TO_RAD_S,
    MICRO_G_TO_MPS2,
    SQRT_SECONDS_PER_HOUR,
    TWO_PI,
    WIENER_DRIFT_FRACTION,
)

from .scenario import Scenario

FloatArray = NDArray[np.floating[Any]]
COUNT_LIMIT = 32767  # int16 increments on the wire
N_STREAMS = 9
# seed streams: the first four as emulator.paper_truth, so the same seed gives the same draws
S_THETA, S_DRIFT0, S_WALK, S_SWAY, S_ROCK, S_GYRO_NOISE, S_ACCEL_NOISE, S_VIB, S_FAULTS = range(N_STREAMS)


def seed_streams(seed: int | np.random.SeedSequence | None) -> list[np.random.Generator]:
    """Independent generators for each noise source (the first four as in ``paper_truth``)."""
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return [np.random.default_rng(s) for s in ss.spawn(N_STREAMS)]


class ShapingStates:
    """Independent Ornstein-Uhlenbeck states ``n' = -n/tau + w`` sampled exactly on a fixed step.

    Parameters
    ----------
    sigma : float
        Stationary 1-sigma of every state.
    tau_s : float, s
    step_s : float, s
    n : int
        Number of states.
    rng : numpy Generator
        Draws the stationary start, then one normal per state and step.
    """

    def __init__(self, sigma: float, tau_s: float, step_s: float, n: int, rng: np.random.Generator) -> None:
        # imported when a run is set up (scipy.signal costs ~0.6 s): not at every CLI start, and not at the
        # first sample, when a receiver already waits for the stream
        from scipy.signal import lfilter

        self._lfilter = lfilter
        self.a = math.exp(-step_s / tau_s)
        self.b = sigma * math.sqrt(-math.expm1(-2.0 * step_s / tau_s))
        self.state = rng.normal(0.0, sigma, n)
        self.rng = rng
        self.n = n

    def advance(self, steps: int) -> FloatArray:
        """The states at the next ``steps`` steps, shape (steps, n); the last becomes the state."""
        xi = self.rng.standard_normal((steps, self.n))
        out, _ = self._lfilter([self.b], [1.0, -self.a], xi, axis=0, zi=(self.a * self.state)[None, :])
        self.state = out[-1].copy()
        return out


def harmonic(states: FloatArray, wn_t: FloatArray) -> FloatArray:
    """``n_a cos(wn t) + n_b sin(wn t)`` for state pairs (a, b): (m, 2p) states -> (m, p) values."""
    c, s = np.cos(wn_t)[:, None], np.sin(wn_t)[:, None]
    return states[:, 0::2] * c + states[:, 1::2] * s


@dataclass(frozen=True)
class ImuSamples:
    """A chunk of consecutive samples.

    Attributes
    ----------
    k : ndarray, shape (M,), int64
        Sample numbers since the emulator started.
    t_end_s : ndarray, shape (M,), s
    dtheta_rad : ndarray, shape (M, 3)
        Measured angle increments (errors included) before quantization, body axes.
    dv_mps : ndarray, shape (M, 3)
        Measured velocity increments before quantization, body axes.
    gyro_counts, accel_counts : ndarray, shape (M, 3), int64
        Pulse counts with carry.
    gyro_saturated, accel_saturated : ndarray, shape (M,), bool
    truth_angles_rad : ndarray, shape (M, 3)
        The body's exact (alpha, beta, gamma) at the sample's end.
    truth_drift_rad_s : ndarray, shape (M, 3)
        The gyro drift in body axes at the sample's end.
    """

    k: NDArray[np.int64]
    t_end_s: FloatArray
    dtheta_rad: FloatArray
    dv_mps: FloatArray
    gyro_counts: NDArray[np.int64]
    accel_counts: NDArray[np.int64]
    gyro_saturated: NDArray[np.bool_]
    accel_saturated: NDArray[np.bool_]
    truth_angles_rad: FloatArray
    truth_drift_rad_s: FloatArray


class _Quantizer:
    """Pulse quantization with carry of a running integral (per axis)."""

    def __init__(self, q: float, limit: int | None) -> None:
        self.q = q
        self.limit = limit
        self.integral = np.zeros(3)  # S: running integral of the increments
        self.emitted = np.zeros(3, dtype=np.int64)  # sum of the counts sent

    def __call__(self, inc: FloatArray) -> tuple[Any, Any]:
        S = self.integral + np.cumsum(inc, axis=0)
        total = np.floor(S / self.q + 0.5).astype(np.int64)
        counts = np.diff(np.vstack([self.emitted[None, :], total]), axis=0)
        saturated = np.zeros(inc.shape[0], dtype=bool)
        if self.limit is not None and np.abs(counts).max(initial=0) > self.limit:
            # rare: clip to the wire's range, and carry what did not fit into the next samples
            emitted = self.emitted.copy()
            for j in range(inc.shape[0]):
                want = total[j] - emitted
                counts[j] = np.clip(want, -self.limit - 1, self.limit)
                saturated[j] = bool(np.any(counts[j] != want))
                emitted += counts[j]
            self.emitted = emitted
        else:
            self.emitted = total[-1].copy()
        self.integral = S[-1].copy()
        return counts, saturated


class ImuEmulator:
    """Generates the IMU's samples and the body's truth for a scenario.

    Parameters
    ----------
    scenario : Scenario
    seed : int or SeedSequence
    count_limit : int or None
        Largest count per sample (the wire's int16); None for library use with very fine quanta.
    """

    def __init__(
        self,
        scenario: Scenario,
        seed: int | np.random.SeedSequence | None = 0,
        count_limit: int | None = COUNT_LIMIT,
    ) -> None:
        self.scenario = sc = scenario
        self.T = sc.period_s
        self.k_next = 0
        rngs = seed_streams(seed)
        self._rngs = rngs
        #: the wire faults' generator: a stream of its own, so faults change none of the IMU's draws
        self.fault_rng = rngs[S_FAULTS]
        lat = sc.latitude_deg * DEG_TO_RAD
        self.omega_ie_0 = earth_rate_0(lat)
        self.g_up_0 = np.array([GRAVITY_MPS2, 0.0, 0.0])  # specific force of a body at rest

        m = sc.misalignment
        if m.random_sigma_deg > 0:
            theta0 = rngs[S_THETA].normal(0.0, m.random_sigma_deg * DEG_TO_RAD, 3)
        else:
            theta0 = np.array([m.alpha_deg, m.beta_deg, m.gamma_deg]) * DEG_TO_RAD
        self.theta0 = theta0
        self.mat_0b0 = mat_0b_from_angles(*theta0)

        imu = sc.imu
        self.sigma_d = imu.gyro_drift_sigma_meru * MERU_TO_RAD_S
        self.drift = rngs[S_DRIFT0].normal(0.0, self.sigma_d, 3)  # body axes, rad/s
        self.wiener = imu.gyro_drift_model == "wiener"
        self.walk_sd = math.sqrt(WIENER_DRIFT_FRACTION * self.sigma_d**2 * self.T)
        self.arw_sd = imu.gyro_arw_deg_rt_h * DEG_TO_RAD / SQRT_SECONDS_PER_HOUR * math.sqrt(self.T)
        self.vrw_sd = imu.accel_vrw_mps_rt_h / SQRT_SECONDS_PER_HOUR * math.sqrt(self.T)
        self.accel_bias = np.asarray(imu.accel_bias_ug, dtype=float) * MICRO_G_TO_MPS2
        self.accel_scale = 1.0 + imu.accel_scale_ppm * 1e-6

        sw = sc.sway
        self.sway_wn = TWO_PI * sw.freq_hz
        self.sway = ShapingStates(sw.sigma_mps, sw.tau_s, self.T, 4, rngs[S_SWAY])  # n1..n4
        self._v_prev = harmonic(self.sway.state[None, :], np.array([0.0]))[0]  # (v1, v2) at t = 0

        self.pad = sc.mode == "pad"
        rock = (sc.rocking.twist, sc.rocking.east, sc.rocking.north)  # rotation about x0, y0, z0
        self.rock_on = self.pad and any(r.sigma_deg > 0 for r in rock)
        if self.rock_on:
            self.rock_wn = np.array([TWO_PI * r.freq_hz for r in rock])
            # a generator of its own per axis: axes sharing one would interleave their draws by chunk, and
            # the same seed would give another pad depending on how many samples are asked for at once
            axis_rngs = rngs[S_ROCK].spawn(len(rock))
            self.rock = [
                ShapingStates(r.sigma_deg * DEG_TO_RAD, r.tau_s, self.T / 2, 2, g)
                for r, g in zip(rock, axis_rngs, strict=True)
            ]
            self._rho_prev = self._rho_values([s.state[None, :] for s in self.rock], np.array([0.0]))[0]
        vib = sc.vibration
        self.vib_on = self.pad and vib.rms_mps > 0
        if self.vib_on:
            r = rngs[S_VIB]
            self.vib_f = r.uniform(vib.low_hz, vib.high_hz, (3, vib.tones))
            self.vib_phase = r.uniform(0.0, TWO_PI, (3, vib.tones))
            self.vib_amp = vib.rms_mps * math.sqrt(2.0 / vib.tones)
        self._gyro_q = _Quantizer(imu.gyro_quantum_rad, count_limit)
        self._accel_q = _Quantizer(imu.accel_quantum_mps, count_limit)

    # -- processes ----------------------------------------------------------------------------------
    def _rho_values(self, states: list[FloatArray], t: FloatArray) -> FloatArray:
        return np.stack([harmonic(s, self.rock_wn[i] * t)[:, 0] for i, s in enumerate(states)], axis=-1)

    def _vibration(self, t: FloatArray) -> FloatArray:
        arg = TWO_PI * self.vib_f[None, :, :] * t[:, None, None] + self.vib_phase[None, :, :]
        return self.vib_amp * np.sin(arg).sum(axis=-1)

    # -- generation ---------------------------------------------------------------------------------
    def generate(self, m: int) -> ImuSamples:
        """The next ``m`` samples."""
        if m < 1:
            raise ValueError(f"need at least one sample, got {m}")
        T = self.T
        k = np.arange(self.k_next, self.k_next + m, dtype=np.int64)
        t_end = (k + 1) * T
        t_start = k * T

        # body attitude at sample boundaries (and mid-samples for the accelerometers)
        if self.rock_on:
            t_half = self.k_next * T + np.arange(1, 2 * m + 1) * (T / 2)
            rho = self._rho_values([s.advance(2 * m) for s in self.rock], t_half)
            rho = np.vstack([self._rho_prev[None, :], rho])  # (2m + 1, 3), rad, frame-0 axes
            self._rho_prev = rho[-1].copy()
            mat_0b = rotvec_to_mat(rho) @ self.mat_0b0
            mat_bound, mat_mid = mat_0b[0::2], mat_0b[1::2]
            rel = np.swapaxes(mat_bound[:-1], -1, -2) @ mat_bound[1:]  # body rotation over each sample
            dtheta_body = mat_to_rotvec(rel)
        else:
            mat_bound = np.broadcast_to(self.mat_0b0, (m + 1, 3, 3))
            mat_mid = mat_bound[1:]
            dtheta_body = np.zeros((m, 3))
        mat_b0_mid = np.swapaxes(mat_mid, -1, -2)

        # gyro: earth rate in body axes + body rotation + drift + angle random walk
        earth = mat_b0_mid @ (self.omega_ie_0 * T)
        d0 = self.drift
        if self.wiener:
            walk = self._rngs[S_WALK].standard_normal((m, 3)) * self.walk_sd
            d_path = d0 + np.cumsum(walk, axis=0)
        else:
            d_path = np.broadcast_to(d0, (m, 3))
        d_prev = np.vstack([d0[None, :], d_path[:-1]])
        drift_int = 0.5 * T * (d_prev + d_path)  # drift linear within the sample
        self.drift = d_path[-1].copy()
        dtheta = dtheta_body + earth + drift_int
        if self.arw_sd > 0:
            dtheta = dtheta + self._rngs[S_GYRO_NOISE].standard_normal((m, 3)) * self.arw_sd

        # accelerometers: gravity (specific force up) + sway velocity change (+ vibration)
        n = self.sway.advance(m)
        v = harmonic(n, self.sway_wn * t_end)  # (m, 2): v1 (z), v2 (y)
        v_all = np.vstack([self._v_prev[None, :], v])
        self._v_prev = v[-1].copy()
        dv_sway = np.diff(v_all, axis=0)
        if self.pad:
            f0 = np.empty((m, 3))
            f0[:, 0] = GRAVITY_MPS2 * T
            f0[:, 1] = dv_sway[:, 1]  # east
            f0[:, 2] = dv_sway[:, 0]  # north
            if self.vib_on:
                vib = self._vibration(np.concatenate([t_start[:1], t_end]))
                f0 += np.diff(vib, axis=0)
            dv = (mat_b0_mid @ f0[:, :, None])[:, :, 0]
        else:
            dv = np.broadcast_to(np.swapaxes(self.mat_0b0, 0, 1) @ (self.g_up_0 * T), (m, 3)).copy()
            dv[:, 1] += dv_sway[:, 1]  # v2 on body y
            dv[:, 2] += dv_sway[:, 0]  # v1 on body z
        dv = dv * self.accel_scale + self.accel_bias * T
        if self.vrw_sd > 0:
            dv = dv + self._rngs[S_ACCEL_NOISE].standard_normal((m, 3)) * self.vrw_sd

        gyro_counts, gyro_sat = self._gyro_q(dtheta)
        accel_counts, accel_sat = self._accel_q(dv)
        self.k_next += m
        return ImuSamples(
            k=k,
            t_end_s=t_end,
            dtheta_rad=dtheta,
            dv_mps=dv,
            gyro_counts=gyro_counts,
            accel_counts=accel_counts,
            gyro_saturated=gyro_sat,
            accel_saturated=accel_sat,
            truth_angles_rad=angles_from_mat_0b(np.asarray(mat_bound[1:])),
            truth_drift_rad_s=np.asarray(d_path).copy(),
        )
