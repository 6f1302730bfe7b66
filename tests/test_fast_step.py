"""filter_service.fast_step: the compiled one-run epoch against filterpy and against the pure functions."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from sdins.filter_service import ErectionFilter
from sdins.filter_service.config import PRESETS, ErectionConfig
from sdins.filter_service.fast_step import StepKernel
from sdins.filter_service.kalman import correct_selected, predict
from sdins.filter_service.model import MEAS, N_STATES, STATE_NAMES, ErectionModel
from sdins.protocol.errors import FilterError

# Both sides do the same arithmetic in a different order: round-off only, ~1e-15 of each scale, and the
# issue's bar is 1e-9. m1, m2 start known (sigma 0): 1 mm/s is their scale.
TOL = 1e-9


def _scale(model: ErectionModel) -> np.ndarray:
    return np.sqrt(np.diag(model.P0)) + 1e-3


def _assert_close(name: str, got: np.ndarray, want: np.ndarray, scale: np.ndarray) -> None:
    err = np.abs(got - want) / (scale if got.ndim == 1 else np.outer(scale, scale))
    worst = np.unravel_index(int(np.argmax(err)), err.shape)
    label = "/".join(STATE_NAMES[i] for i in worst)
    assert err.max() < TOL, f"{name}[{label}] differs by {err.max():.2e} of its scale (bar {TOL:g})"


# the presets the plain filter runs (adaptive's bank is checked against its own references in test_adaptive.py)
@pytest.mark.parametrize("name", sorted(n for n, c in PRESETS.items() if c.sway_model == "given"))
def test_step_equals_filterpy_on_every_preset(name: str, rng: np.random.Generator) -> None:
    config = PRESETS[name]
    f = ErectionFilter(config)
    model = f.model
    kf = KalmanFilter(dim_x=12, dim_z=2)
    kf.x, kf.P, kf.H, kf.R = np.zeros(12), model.P0.copy(), model.H, model.R
    scale = _scale(model)
    for i in range(1, 201):
        z = rng.normal(0.0, 0.05, 2)
        kf.F, kf.Q = model.transition(i)
        kf.predict()
        kf.update(z)
        est = f.step(z)
        _assert_close(f"x at epoch {i}", est.x, kf.x, scale)
        _assert_close(f"P at epoch {i}", est.P, kf.P, scale)
        assert est.innovation is not None and est.S is not None and est.nis is not None
        np.testing.assert_allclose(est.innovation, kf.y, rtol=0, atol=TOL * 1e-3)
        np.testing.assert_allclose(est.S, kf.S, rtol=0, atol=TOL * float(kf.S.max()))
        assert est.nis == pytest.approx(float(kf.y @ np.linalg.solve(kf.S, kf.y)), rel=TOL)


def test_predict_and_extra_noise_equal_the_pure_functions(rng: np.random.Generator) -> None:
    # Missing epochs, q_extra and r_extra as the service adds them, on a model whose Phi pattern
    # differs from the baseline's (Wiener drift, other latitude and rate).
    config = ErectionConfig(drift_model="wiener", latitude_deg=-33.0, dt_s=0.1)
    f = ErectionFilter(config)
    model = f.model
    x, P = np.zeros(12), model.P0.copy()
    scale = _scale(model)
    for i in range(1, 301):
        phi, q = model.transition(i)
        q_extra = rng.uniform(0, 1e-10, N_STATES) if i % 7 == 0 else None
        r_extra = rng.uniform(0, 1e-6, 2) if i % 5 == 0 else None
        qq = q if q_extra is None else q + np.diag(q_extra)
        if i % 4 == 0:
            est = f.predict(q_extra)
            x, P = predict(x, P, phi, qq)
            assert not est.updated
        else:
            z = rng.normal(0.0, 0.05, 2)
            est = f.step(z, q_extra, r_extra)
            R = model.R if r_extra is None else model.R + np.diag(r_extra)
            x, P = predict(x, P, phi, qq, symmetrize=False)
            x, P, S, y = correct_selected(x, P, z, MEAS, R)
            assert est.S is not None and est.innovation is not None
            np.testing.assert_allclose(est.S, S, rtol=0, atol=TOL * float(S.max()))
            np.testing.assert_allclose(est.innovation, y, rtol=0, atol=TOL * 1e-3)
        _assert_close(f"x at epoch {i}", est.x, x, scale)
        _assert_close(f"P at epoch {i}", est.P, P, scale)
        assert np.array_equal(est.P, est.P.T), f"P not exactly symmetric at epoch {i}"


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_the_sparse_pattern_covers_every_non_zero_of_phi(name: str) -> None:
    model = ErectionModel(PRESETS[name])
    kernel = StepKernel(model)
    for i in (1, 2, 17, 1000):
        phi, _ = model.transition(i)
        nz = {(r, c) for r in range(N_STATES) for c in kernel._nz[r, 1 : kernel._nz[r, 0] + 1]}
        missing = [(STATE_NAMES[r], STATE_NAMES[c]) for r, c in zip(*np.nonzero(phi), strict=True) if (r, c) not in nz]
        assert not missing, f"epoch {i}: Phi entries outside the kernel's pattern: {missing}"
    assert kernel.phi_nonzeros < N_STATES * N_STATES // 3  # the structure the kernel exploits (43 of 144)


def test_a_non_finite_result_is_refused_and_the_state_kept() -> None:
    f = ErectionFilter()
    f.step((1e-3, 0.0))
    x, P = f.x, f.P
    huge = np.full(N_STATES, 1e308)  # finite input, inf covariance after the sum
    with pytest.raises(FilterError, match="non-finite state; filter state unchanged"):
        f.step((0.0, 0.0), q_extra=huge)
    with pytest.raises(FilterError, match="non-finite state; filter state unchanged"):
        f.predict(q_extra=huge)
    assert f.epoch == 1 and np.array_equal(f.x, x) and np.array_equal(f.P, P)
    # the refused epoch's q_extra does not linger in the kernel's buffer: the next epochs equal a fresh filter's
    g = ErectionFilter()
    g.step((1e-3, 0.0))
    for _ in range(3):
        assert np.array_equal(f.step((2e-3, 1e-3)).P, g.step((2e-3, 1e-3)).P)


def test_estimates_handed_out_are_read_only_and_never_change() -> None:
    f = ErectionFilter()
    est = f.step((1e-3, 0.0))
    x_then = est.x.copy()
    with pytest.raises(ValueError, match="read-only"):
        est.x[0] = 1.0
    with pytest.raises(AttributeError):
        est.epoch = 5  # type: ignore[misc]
    f.step((5e-3, 1e-3))
    assert np.array_equal(est.x, x_then)
