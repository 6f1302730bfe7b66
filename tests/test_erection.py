"""filter_service.erection: the scalar and batch filters, their API and their handling of bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sdins.filter_service import ErectionConfig, ErectionFilter, ErectionFilterBatch
from sdins.filter_service.model import ALPHA, BETA, GAMMA, N_STATES, STATE_NAMES


def _readings(rng: np.random.Generator, n_runs: int, n_epochs: int) -> np.ndarray:
    # Realistic quantized integrator readings: a gravity ramp plus sway, on the 0.02 m/s grid.
    t = np.arange(1, n_epochs + 1)
    ramp = rng.normal(0, 0.08, (n_runs, 1, 2)) * t[None, :, None]
    sway = rng.normal(0, 0.5, (n_runs, n_epochs, 2))
    return np.round((ramp + sway) / 0.02) * 0.02


@pytest.mark.parametrize("config", [ErectionConfig(), ErectionConfig(drift_model="wiener", sway_tau_s=20.0)])
def test_batch_equals_scalar_runs(config: ErectionConfig, rng: np.random.Generator) -> None:
    n_runs, n_epochs = 6, 80
    y = _readings(rng, n_runs, n_epochs)
    batch = ErectionFilterBatch(config, n_runs)
    singles = [ErectionFilter(config) for _ in range(n_runs)]
    for i in range(n_epochs):
        if i == 40:  # a missing epoch in every run
            batch.predict()
            for f in singles:
                f.predict()
            continue
        batch.step(y[:, i])
        for k, f in enumerate(singles):
            f.step(y[k, i])
    for k, f in enumerate(singles):  # one kernel (filter_service.riccati) carries both: equal to the bit
        np.testing.assert_array_equal(batch.x[k], f.x, err_msg=f"run {k}")
        np.testing.assert_array_equal(batch.P[k], f.P, err_msg=f"run {k}")
    assert batch.epoch == singles[0].epoch == n_epochs


def test_batch_with_per_run_covariance_equals_scalar_runs(rng: np.random.Generator) -> None:
    config = ErectionConfig()
    n_runs, n_epochs = 4, 50
    base = ErectionFilter(config).model.P0
    factors = np.array([0.5, 1.0, 2.0, 4.0])
    P0 = base[None] * factors[:, None, None] ** 2
    batch = ErectionFilterBatch(config, n_runs, P0=P0)
    assert not batch.shared_covariance
    singles = []
    for k in range(n_runs):
        f = ErectionFilter(config)
        f._P = P0[k].copy()
        singles.append(f)
    y = _readings(rng, n_runs, n_epochs)
    for i in range(n_epochs):
        batch.step(y[:, i])
        for k, f in enumerate(singles):
            f.step(y[k, i])
    for k, f in enumerate(singles):  # (the same kernel, run by run)
        np.testing.assert_array_equal(batch.x[k], f.x, err_msg=f"run {k}")
        np.testing.assert_array_equal(batch.P[k], f.P, err_msg=f"run {k}")


def test_estimate_fields_and_named_views() -> None:
    f = ErectionFilter()
    est = f.step((0.02, -0.04))
    assert est.x.shape == (N_STATES,) and est.P.shape == (N_STATES, N_STATES)
    assert est.epoch == 1 and est.t_s == 1.0 and est.updated
    assert est.beta_rad == est.x[BETA] and est.gamma_rad == est.x[GAMMA] and est.alpha_rad == est.x[ALPHA]
    assert est.sigma_beta_rad == pytest.approx(math.sqrt(est.P[BETA, BETA]), rel=1e-15)
    assert est.nis is not None and est.nis >= 0.0
    assert STATE_NAMES[BETA] == "beta"
    with pytest.raises(ValueError, match="read-only"):
        est.x[BETA] = 99.0  # an estimate cannot be changed behind the filter's back
    with pytest.raises(ValueError, match="read-only"):
        est.P[0, 0] = 0.0
    pred = f.predict()
    assert not pred.updated and pred.epoch == 2


def test_filter_converges_on_a_noiseless_tilt() -> None:
    # A frame tilted by beta = 100 arcsec, gamma = -200 arcsec, no sway, no quantization noise to speak of:
    # m1 = g beta t, m2 = -g gamma t. The estimate converges to the tilt within a few arcsec.
    cfg = ErectionConfig(sigma_sway_mps=1e-4, quantum_mps=1e-6)
    beta, gamma = 100 / 206264.806, -200 / 206264.806
    f = ErectionFilter(cfg)
    for i in range(1, 61):
        est = f.step((9.806 * beta * i, -9.806 * gamma * i))
    assert est.beta_rad == pytest.approx(beta, abs=1 / 206264.806)
    assert est.gamma_rad == pytest.approx(gamma, abs=1 / 206264.806)


@pytest.mark.parametrize("bad", [(math.nan, 0.0), (0.0, math.inf), (-math.inf, 1.0)], ids=["nan", "inf", "-inf"])
def test_non_finite_reading_is_refused_and_state_untouched(bad: tuple[float, float]) -> None:
    f = ErectionFilter()
    f.step((0.02, 0.0))
    x, P, epoch = f.x, f.P, f.epoch
    with pytest.raises(ValueError, match="finite"):
        f.step(bad)
    assert f.epoch == epoch
    np.testing.assert_array_equal(f.x, x)
    np.testing.assert_array_equal(f.P, P)
    f.step((0.04, 0.0))  # and the filter goes on
    assert f.epoch == epoch + 1


@pytest.mark.parametrize("bad", [(1.0,), (1.0, 2.0, 3.0), "ab", None, [[1.0, 2.0]]])
def test_malformed_reading_is_refused(bad: object) -> None:
    f = ErectionFilter()
    with pytest.raises(ValueError, match="reading y"):
        f.step(bad)  # type: ignore[arg-type]
    assert f.epoch == 0


def test_batch_refuses_non_finite_rows_and_changes_no_run() -> None:
    b = ErectionFilterBatch(ErectionConfig(), 3)
    b.step(np.zeros((3, 2)))
    x = b.x
    y = np.zeros((3, 2))
    y[1, 0] = math.nan
    with pytest.raises(ValueError, match=r"run\(s\) \[1\]"):
        b.step(y)
    np.testing.assert_array_equal(b.x, x)
    assert b.epoch == 1
    with pytest.raises(ValueError, match="shape"):
        b.step(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="n_runs"):
        ErectionFilterBatch(ErectionConfig(), 0)
    with pytest.raises(ValueError, match="P0"):
        ErectionFilterBatch(ErectionConfig(), 2, P0=np.eye(3))


def test_reset_returns_to_the_prior() -> None:
    f = ErectionFilter()
    for _ in range(5):
        f.step((0.1, 0.1))
    f.reset()
    assert f.epoch == 0
    np.testing.assert_array_equal(f.x, np.zeros(12))
    np.testing.assert_array_equal(f.P, f.model.P0)
