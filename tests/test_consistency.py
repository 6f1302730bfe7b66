"""The filter against the independent truth: Monte Carlo RMS, NEES and the paper's sigma."""

from __future__ import annotations

import numpy as np
import pytest

from sdins.emulator.paper_truth import simulate_paper_truth
from sdins.protocol.units import RAD_TO_ARCSEC
from sdins.tools.cases import CASES, truth_params
from sdins.tools.metrics import nees_band, run_filter

N_RUNS = 1000  # >= 500 (the issue); the RMS of 1000 runs has a 2.2 % sampling error


@pytest.fixture(scope="module")
def baseline():  # type: ignore[no-untyped-def]
    truth = simulate_paper_truth(truth_params("baseline"), N_RUNS, 120, seed=101)
    return run_filter(CASES["baseline"].config, truth)


@pytest.mark.parametrize("t_s", [30, 45, 60])
@pytest.mark.parametrize(("name", "k"), [("beta", 1), ("gamma", 2)])
def test_baseline_rms_within_10_percent_of_sigma(baseline, t_s: int, name: str, k: int) -> None:  # type: ignore[no-untyped-def]
    ratio = baseline.rms[t_s, k] / baseline.sigma[t_s, k]
    assert 0.9 <= ratio <= 1.1, f"{name} at {t_s} s: RMS/sigma = {ratio:.3f}"


def test_baseline_mean_nees_inside_its_95_percent_band(baseline) -> None:  # type: ignore[no-untyped-def]
    lo, hi = nees_band(N_RUNS)
    nees = baseline.nees_level()[:, 1:].mean(axis=0)  # run-averaged NEES of (beta, gamma) per epoch
    for t_s in (30, 45, 60, 120):
        assert lo <= nees[t_s - 1] <= hi, f"NEES at {t_s} s = {nees[t_s - 1]:.3f}, band [{lo:.3f}, {hi:.3f}]"
    # epochs are correlated, so a consistent filter has ~95 % of them inside; require 90 %
    assert np.mean((nees >= lo) & (nees <= hi)) >= 0.9


def test_sigma_beta_at_45_s_matches_an_independent_implementation(baseline) -> None:  # type: ignore[no-untyped-def]
    sigma_beta = baseline.sigma[45, 1] * RAD_TO_ARCSEC
    assert 8.0 <= sigma_beta <= 10.5  # an independent implementation gave 9.2 arcsec


@pytest.mark.parametrize("case", ["wiener", "tau-20", "fn-0.2"])
def test_other_cases_are_consistent(case: str) -> None:
    # 500 runs: RMS sampling error 3.2 %; 12 % is about four of them.
    truth = simulate_paper_truth(truth_params(case), 500, 60, seed=202)
    res = run_filter(CASES[case].config, truth)
    for k in (1, 2):
        for t_s in (30, 60):
            ratio = res.rms[t_s, k] / res.sigma[t_s, k]
            assert 0.88 <= ratio <= 1.12, f"{case} angle {k} at {t_s} s: {ratio:.3f}"
