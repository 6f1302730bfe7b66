"""filter_service.riccati: the one compiled Riccati kernel, held to the dense oracle (filter_service.kalman)
for every shape of filter that steps through it: the plain run, the batch, and each model of the adaptive
bank, on its threads and off them."""

from __future__ import annotations

import numpy as np
import pytest

from sdins.filter_service.adaptive.bank import SwayBank
from sdins.filter_service.config import ErectionConfig, preset
from sdins.filter_service.erection import ErectionFilterBatch
from sdins.filter_service.kalman import correct_selected, predict
from sdins.filter_service.model import MEAS, N_STATES, STATE_NAMES, ErectionModel
from sdins.filter_service.riccati import phi_pattern
from sdins.protocol.errors import FilterError

# The kernel and the oracle compute the same equations in another order (sparse sums, the Joseph form
# expanded, the upper triangle mirrored), and a bank's model takes Phi44, Q44 in closed form where the
# plain model takes a matrix exponential: agreement to 1e-9 of each sigma (the orders' rounding is
# ~1e-13 of it over these epochs).
TOL_SIGMA = 1e-9


def _oracle(model: ErectionModel, P: np.ndarray, i: int, update: bool) -> np.ndarray:
    phi, q = model.transition(i)
    _, Pp = predict(np.zeros(N_STATES), P, phi, q, symmetrize=not update)
    if update:
        _, Pp, _, _ = correct_selected(np.zeros(N_STATES), Pp, np.zeros(2), MEAS, model.R)
    return Pp


def _assert_close(what: str, got: np.ndarray, want: np.ndarray) -> None:
    sd = np.sqrt(np.diag(want))
    err = np.abs(got - want) / np.outer(sd, sd)
    r, c = np.unravel_index(int(np.argmax(err)), err.shape)
    assert err.max() < TOL_SIGMA, f"{what}: P[{STATE_NAMES[r]}, {STATE_NAMES[c]}] off by {err.max():.2e} sigma"


def test_every_model_of_the_adaptive_bank_steps_as_the_oracle_of_its_own_sway() -> None:
    config = preset("adaptive")
    bank = SwayBank(config, 1, parallel=False)
    g = bank.grid
    picks = np.unique(np.linspace(0, g.n_models - 1, 6).round().astype(int))  # the grid's corners and between
    models = [
        ErectionModel(
            config.replace(
                sway_freq_hz=float(g.fn_hz[k]),
                sway_tau_s=float(g.tau_s[k]),
                sigma_sway_mps=float(g.sigma_v_mps[k]),
                sway_model="given",
            )
        )
        for k in picks
    ]
    P = {int(k): bank.P_models[k].copy() for k in picks}
    for i in range(1, 31):
        update = i % 7 != 0  # a predict-only epoch now and then
        cov = bank._covariances(i, update, None, (0.0, 0.0))
        for k, model in zip(picks, models, strict=True):
            want = _oracle(model, P[int(k)], i, update)
            _assert_close(f"model {k} (fn {g.fn_hz[k]:.3f} Hz, tau {g.tau_s[k]:.0f} s) at epoch {i}", cov.P[k], want)
            assert np.array_equal(cov.P[k], cov.P[k].T), f"model {k} at epoch {i}: P not exactly symmetric"
            P[int(k)] = want
        bank.P_models, bank._P_spare = cov.P.copy(), bank.P_models


def test_the_banks_parallel_kernel_is_the_one_run_kernel_to_the_bit() -> None:
    config = preset("adaptive")
    one, par = SwayBank(config, 1, parallel=False), SwayBank(config, 1, parallel=True)
    for i in (1, 2, 3):
        a = one._covariances(i, True, None, (1e-6, 2e-6))
        b = par._covariances(i, True, None, (1e-6, 2e-6))
        for name in ("P", "K", "Si", "logdet"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=f"{name} at epoch {i}")
        one.P_models, par.P_models = a.P.copy(), b.P.copy()


@pytest.mark.parametrize("shared", [True, False])
def test_a_batch_predicts_and_corrects_as_the_oracle(shared: bool) -> None:
    config = ErectionConfig()
    model = ErectionModel(config)
    P0 = model.P0 if shared else model.P0[None] * np.array([1.0, 4.0])[:, None, None]
    batch = ErectionFilterBatch(config, 2, P0=P0)
    P = np.broadcast_to(P0, (2, N_STATES, N_STATES)).copy()
    for i in range(1, 21):
        update = i % 5 != 0
        if update:
            batch.step(np.zeros((2, 2)))
        else:
            batch.predict()
        for r in range(2):
            P[r] = _oracle(model, P[r], i, update)
            _assert_close(f"run {r} at epoch {i}", batch.P[r], P[r])
    assert batch.shared_covariance is shared


def test_phis_pattern_holds_the_epochs_entries_and_refuses_another_shape() -> None:
    model = ErectionModel(ErectionConfig())
    nz = phi_pattern(model.phi_const)
    for i in (1, 5, 333):
        phi, _ = model.transition(i)
        for r, c in zip(*np.nonzero(phi), strict=True):
            assert c in nz[r, 1 : nz[r, 0] + 1], f"epoch {i}: Phi[{STATE_NAMES[r]}, {STATE_NAMES[c]}] outside"
    with pytest.raises(ValueError, match=r"shape \(12, 12\), got \(3, 3\)"):
        phi_pattern(np.eye(3))


def test_a_batch_epoch_that_is_not_finite_is_refused_and_no_run_changes() -> None:
    config = ErectionConfig()
    model = ErectionModel(config)
    P0 = model.P0[None] * np.array([1.0, 1e300])[:, None, None]  # the second run's covariance overflows
    batch = ErectionFilterBatch(config, 2, P0=P0)
    with pytest.raises(FilterError, match="epoch 1: non-finite state; no run changed"):
        batch.step(np.zeros((2, 2)))
    assert batch.epoch == 0
    np.testing.assert_array_equal(batch.P, P0)
    np.testing.assert_array_equal(batch.x, np.zeros((2, N_STATES)))
