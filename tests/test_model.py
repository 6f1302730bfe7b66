"""filter_service.model: Van Loan discretisation against the paper's corrected closed forms."""

from __future__ import annotations

import math

import mpmath as mp
import numpy as np
import pytest

from sdins.filter_service.config import ErectionConfig
from sdins.filter_service.model import (
    BETA,
    DRIFT,
    GAMMA,
    MEAS,
    SWAY,
    THETA,
    ErectionModel,
    skew,
    van_loan,
)
from sdins.protocol.units import DEG_TO_RAD, EARTH_RATE_RAD_S, GRAVITY_MPS2

mp.mp.dps = 40  # the closed forms cancel catastrophically at w dt ~ 7e-5 in double precision


def _closed_forms(latitude_deg: float, dt: float, *, printed_eq33: bool = False) -> dict[str, np.ndarray]:
    """Eq. 30-33 (eq. 33 corrected unless ``printed_eq33``) evaluated with 40-digit arithmetic."""
    lat = mp.mpf(latitude_deg) * mp.pi / 180
    om = mp.mpf(EARTH_RATE_RAD_S)
    w0 = [om * mp.sin(lat), mp.mpf(0), om * mp.cos(lat)]
    W = mp.matrix([[0, -w0[2], w0[1]], [w0[2], 0, -w0[0]], [-w0[1], w0[0], 0]])
    W2 = W * W
    eye = mp.eye(3)
    w = mp.sqrt(sum(c**2 for c in w0))
    dt = mp.mpf(dt)
    x = w * dt
    g = mp.mpf(GRAVITY_MPS2)
    Gm = mp.matrix([[0, g, 0], [0, 0, -g]])
    phi11 = eye - mp.sin(x) / w * W + (1 - mp.cos(x)) / w**2 * W2  # eq. 30
    phi12 = -dt * eye + (1 - mp.cos(x)) / w**2 * W - (dt / w**2 - mp.sin(x) / w**3) * W2  # eq. 31
    phi31 = -Gm * phi12  # eq. 32
    coeff_w = mp.sin(x) / w**3 if printed_eq33 else dt / w**2 - mp.sin(x) / w**3
    phi32 = Gm * (-(dt**2) / 2 * eye + coeff_w * W - (dt**2 / (2 * w**2) - (1 - mp.cos(x)) / w**4) * W2)
    to_np = lambda m: np.array(m.tolist(), dtype=float)  # noqa: E731
    return {"phi11": to_np(phi11), "phi12": to_np(phi12), "phi31": to_np(phi31), "phi32": to_np(phi32)}


def _blocks(model: ErectionModel) -> dict[str, np.ndarray]:
    phi = model.phi_const
    return {
        "phi11": phi[THETA, THETA],
        "phi12": phi[THETA, DRIFT],
        "phi31": phi[MEAS, THETA],
        "phi32": phi[MEAS, DRIFT],
    }


def _rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


@pytest.mark.parametrize(("latitude_deg", "dt_s"), [(36.5, 1.0), (0.0, 1.0), (90.0, 1.0), (-45.0, 0.1), (36.5, 10.0)])
def test_expm_blocks_equal_corrected_closed_forms(latitude_deg: float, dt_s: float) -> None:
    # 1e-10 relative to each block's largest element: the tolerance; expm in double is ~1e-15.
    model = ErectionModel(ErectionConfig(latitude_deg=latitude_deg, dt_s=dt_s))
    closed = _closed_forms(latitude_deg, dt_s)
    for name, block in _blocks(model).items():
        assert _rel_err(block, closed[name]) <= 1e-10, f"{name} at lat {latitude_deg}, dt {dt_s}"


def test_expm_blocks_match_closed_forms_in_their_small_terms() -> None:
    # The [w0] and [w0]^2 terms are 1e-5 and 1e-9 of the blocks; check them separately, to 1e-6
    # relative, so a wrong sign or factor in a small term cannot hide under the block norm.
    model = ErectionModel(ErectionConfig())
    closed = _closed_forms(36.5, 1.0)
    for name, block in _blocks(model).items():
        diff = block - closed[name]
        off = ~np.isclose(np.abs(closed[name]), np.max(np.abs(closed[name])), rtol=1e-3)
        small = np.abs(closed[name][off])
        assert np.all(np.abs(diff[off]) <= 1e-6 * small + 1e-24), name


def test_printed_eq33_is_wrong() -> None:
    # The paper prints sin(w dt)/w^3 [w0] in eq. 33; the integral of eq. 31 gives (dt/w^2 - sin/w^3).
    model = ErectionModel(ErectionConfig())
    printed = _closed_forms(36.5, 1.0, printed_eq33=True)["phi32"]
    corrected = _closed_forms(36.5, 1.0)["phi32"]
    expm_block = model.phi_const[MEAS, DRIFT]
    assert _rel_err(expm_block, corrected) <= 1e-10
    assert _rel_err(printed, expm_block) > 1e3  # the printed block is off by thousands of g*dt^2/2
    w, dt = EARTH_RATE_RAD_S, 1.0
    ratio = (math.sin(w * dt) / w**3) / ((w * dt - math.sin(w * dt)) / w**3)
    assert ratio > 1e8  # docs/model.md: "about 1e8 times too large"


def test_sway_blocks_are_eq35_and_eq38() -> None:
    cfg = ErectionConfig(sway_tau_s=20.0, sigma_sway_mps=0.3, dt_s=0.5)
    model = ErectionModel(cfg)
    a = math.exp(-cfg.dt_s / cfg.sway_tau_s)
    q = cfg.sigma_sway_mps**2 * (1 - math.exp(-2 * cfg.dt_s / cfg.sway_tau_s))
    np.testing.assert_allclose(model.phi44, a * np.eye(4), rtol=1e-12, atol=0)
    np.testing.assert_allclose(model.q44, q * np.eye(4), rtol=1e-12, atol=1e-20)


@pytest.mark.parametrize("i", [1, 2, 7, 100])
def test_time_varying_blocks_eq34_and_sway_input(i: int) -> None:
    cfg = ErectionConfig(sway_freq_hz=0.2)
    model = ErectionModel(cfg)
    phi, q = model.transition(i)
    wn = 2 * math.pi * cfg.sway_freq_hz

    def c_of(t: float) -> np.ndarray:
        c, s = math.cos(wn * t), math.sin(wn * t)
        return np.array([[c, s, 0, 0], [0, 0, c, s]])

    c_now, c_prev = c_of(i * cfg.dt_s), c_of((i - 1) * cfg.dt_s)
    np.testing.assert_allclose(phi[MEAS, SWAY], c_now @ model.phi44 - c_prev, rtol=0, atol=1e-15)
    np.testing.assert_allclose(q[MEAS, SWAY], c_now @ model.q44, rtol=0, atol=1e-15)
    np.testing.assert_allclose(q[MEAS, MEAS], c_now @ model.q44 @ c_now.T, rtol=1e-12, atol=1e-18)
    assert np.allclose(q, q.T, rtol=0, atol=0)
    assert np.all(np.linalg.eigvalsh(q) >= -1e-15)


def test_constant_drift_has_no_attitude_noise_and_wiener_has_eq41() -> None:
    q_const = ErectionModel(ErectionConfig()).transition(1)[1]
    assert np.all(q_const[0:6, :] == 0.0)
    model = ErectionModel(ErectionConfig(drift_model="wiener"))
    q = model.transition(1)[1]
    sigma_d = model.config.sigma_drift_meru * 7.2921e-8
    np.testing.assert_allclose(np.diag(q)[3:6], sigma_d**2 / 100 * 1.0, rtol=1e-9)
    # attitude integrates -d: Var(theta) = q dt^3 / 3, Cov(theta, d) = -q dt^2 / 2 (to first order)
    np.testing.assert_allclose(np.diag(q)[0:3], sigma_d**2 / 100 / 3, rtol=1e-4)
    np.testing.assert_allclose(q[0, 3], -(sigma_d**2) / 100 / 2, rtol=1e-4)


def test_measurement_and_initial_covariance() -> None:
    cfg = ErectionConfig(quantum_mps=0.01)
    model = ErectionModel(cfg)
    assert model.H.shape == (2, 12)
    assert model.H[0, 6] == 1.0 and model.H[1, 7] == 1.0 and model.H.sum() == 2.0
    np.testing.assert_allclose(model.R, 0.01**2 / 12 * np.eye(2), rtol=1e-15)
    sig = np.sqrt(np.diag(model.P0))
    np.testing.assert_allclose(sig[[0, BETA, GAMMA]], 0.5 * DEG_TO_RAD, rtol=1e-15)
    assert sig[6] == 0.0 and sig[7] == 0.0  # m1 = m2 = 0 known at start
    np.testing.assert_allclose(sig[8:], 0.5, rtol=1e-15)


def test_van_loan_scalar_ou() -> None:
    phi, q = van_loan(np.array([[-0.25]]), np.array([[3.0]]), 2.0)
    assert phi[0, 0] == pytest.approx(math.exp(-0.5), rel=1e-14)
    assert q[0, 0] == pytest.approx(3.0 / 0.5 * (1 - math.exp(-1.0)), rel=1e-12)


def test_skew_is_cross_product(rng: np.random.Generator) -> None:
    for _ in range(10):
        w, v = rng.normal(size=3), rng.normal(size=3)
        np.testing.assert_allclose(skew(w) @ v, np.cross(w, v), rtol=1e-14, atol=1e-15)
