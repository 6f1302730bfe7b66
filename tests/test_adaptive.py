"""The adaptive erection filter (filter_service/adaptive/): it is the plain filter when told the truth,
its grid, bad input, a small seeded Monte Carlo, and the service's report of the sway it found.

The Monte Carlo holding every goal of the issue on pads drawn from the ranges is tests/test_adaptive_mc.py
(``-m slow``).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from sdins.emulator.paper_truth import PaperTruthParams, simulate_paper_truth
from sdins.emulator.scenario import load_scenario
from sdins.filter_service.adaptive import (
    AdaptiveErectionFilter,
    AdaptiveErectionFilterBatch,
    SwayGrid,
    fold_frequency,
)
from sdins.filter_service.config import ErectionConfig, ServiceConfig, preset
from sdins.filter_service.erection import ErectionFilter, ErectionFilterBatch
from sdins.filter_service.filters import erection_filter, erection_filter_batch
from sdins.filter_service.model import BETA, GAMMA, STATE_NAMES
from sdins.filter_service.results import ErectFrames
from sdins.protocol.errors import FilterError
from sdins.protocol.units import GRAVITY_MPS2, MICRO_G_TO_MPS2, RAD_TO_ARCSEC
from sdins.tools.harness import run_scenario
from sdins.tools.metrics import run_filter

ADAPTIVE = preset("adaptive")


def told(fn: float, tau: float, sigma: float) -> ErectionConfig:
    """The adaptive filter with ranges that hold one value each: the matched plain filter."""
    return ADAPTIVE.replace(
        adaptive_fn_min_hz=fn,
        adaptive_fn_max_hz=fn,
        adaptive_tau_min_s=tau,
        adaptive_tau_max_s=tau,
        adaptive_sigma_min_mps=sigma,
        adaptive_sigma_max_mps=sigma,
    )


@pytest.mark.slow  # over 8 s: make test-slow (make test stays under its 5 min)
def test_told_the_truth_it_is_the_plain_filter() -> None:
    truth = simulate_paper_truth(PaperTruthParams(sway_freq_hz=0.3, sway_tau_s=50.0, sigma_sway_mps=0.3), 1, 60, seed=4)
    plain = ErectionFilter(ErectionConfig(sway_freq_hz=0.3, sway_tau_s=50.0, sigma_sway_mps=0.3))
    adaptive = AdaptiveErectionFilter(told(0.3, 50.0, 0.3))
    assert adaptive.n_models == 1
    for i in range(1, 61):
        a, b = plain.step(truth.readings[0, i]), adaptive.step(truth.readings[0, i])
        sd = a.sigma
        # the one kernel (filter_service.riccati) on Phi44, Q44 in closed form where the plain model takes
        # them from a matrix exponential: they differ in the last bits, so agreement to 1e-9 of each sigma
        np.testing.assert_array_less(np.abs(a.x - b.x) / sd, 1e-9)
        np.testing.assert_array_less(np.abs(a.P - b.P) / np.outer(sd, sd), 1e-9)
        assert a.nis == pytest.approx(b.nis, rel=1e-8), f"epoch {i}"


@pytest.mark.slow  # over 8 s: make test-slow (make test stays under its 5 min)
def test_batch_told_the_truth_is_the_plain_batch() -> None:
    truth = simulate_paper_truth(PaperTruthParams(), 50, 40, seed=5)
    plain, adaptive = ErectionFilterBatch(ErectionConfig(), 50), AdaptiveErectionFilterBatch(told(0.25, 200.0, 0.5), 50)
    for i in range(1, 41):
        plain.step(truth.readings[:, i])
        adaptive.step(truth.readings[:, i])
    sd = np.sqrt(np.diag(plain.P_shared))
    np.testing.assert_array_less(np.abs(plain.x - adaptive.x) / sd, 1e-9)
    np.testing.assert_array_less(np.abs(adaptive.P - plain.P_shared) / np.outer(sd, sd), 1e-9)


def test_factories_pick_by_the_config() -> None:
    assert type(erection_filter(ErectionConfig())) is ErectionFilter
    assert type(erection_filter(ADAPTIVE)) is AdaptiveErectionFilter
    assert type(erection_filter_batch(ADAPTIVE, 3)) is AdaptiveErectionFilterBatch


def test_frequencies_fold_below_nyquist() -> None:
    assert fold_frequency(0.6, 1.0) == pytest.approx(0.4)
    assert fold_frequency(0.3, 0.5) == pytest.approx(0.3)  # Nyquist 1 Hz: not folded
    g = SwayGrid.from_config(ADAPTIVE)
    fn, tau, sig = g.axes
    # 0.05-0.6 Hz sampled at 1 Hz is 0.05-0.5 Hz (0.5-0.6 are aliases of 0.4-0.5)
    assert fn[0] == pytest.approx(0.05) and fn[-1] == pytest.approx(0.5)
    assert np.max(np.diff(fn)) <= ADAPTIVE.adaptive_fn_step_hz + 1e-12
    assert tau[0] == pytest.approx(10.0) and tau[-1] == pytest.approx(1000.0)
    assert sig[0] == pytest.approx(0.05) and sig[-1] == pytest.approx(2.0)
    assert g.n_models == fn.size * tau.size * sig.size
    assert np.exp(g.log_prior).sum() == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("change", "text"),
    [
        ({"adaptive_tau_min_s": 500.0, "adaptive_tau_max_s": 100.0}, "adaptive_tau_min_s must be <= adaptive_tau_max"),
        ({"adaptive_sigma_min_mps": 0.0}, "adaptive_sigma_min_mps"),
        ({"sway_model": "guess"}, "sway_model must be one of given, adaptive"),
        ({"accel_bias_ug": -1.0}, "accel_bias_ug"),
    ],
)
def test_bad_adaptive_config_is_refused(change: dict[str, object], text: str) -> None:
    with pytest.raises(ValueError, match=text):
        ADAPTIVE.replace(**change)


def test_bad_reading_leaves_the_state_unchanged() -> None:
    f = AdaptiveErectionFilter(ADAPTIVE)
    f.step((0.01, -0.02))
    x, P, epoch, alive = f.x, f.P, f.epoch, int(f.bank.alive.sum())
    for bad in ((float("nan"), 0.0), (0.0, float("inf")), (1.0,), "ab"):
        with pytest.raises(ValueError, match="reading y must"):
            f.step(bad)
    with pytest.raises(ValueError, match="q_extra must be 12 finite variances"):
        f.step((0.0, 0.0), q_extra=np.full(12, -1.0))
    with pytest.raises(ValueError, match="r_extra must be 2 finite variances"):
        f.step((0.0, 0.0), r_extra=[float("nan"), 0.0])
    assert f.epoch == epoch and int(f.bank.alive.sum()) == alive
    np.testing.assert_array_equal(f.x, x)
    np.testing.assert_array_equal(f.P, P)
    # finite but absurd (no wire carries it): the update overflows; refused, every model as it was
    with pytest.raises(FilterError, match="non-finite state; filter state unchanged"):
        f.step((1e200, 0.0))
    assert f.epoch == epoch and int(f.bank.alive.sum()) == alive
    np.testing.assert_array_equal(f.x, x)
    assert f.step((0.02, -0.02)).epoch == epoch + 1  # and it goes on from there
    batch = AdaptiveErectionFilterBatch(ADAPTIVE, 3)
    with pytest.raises(ValueError, match=r"non-finite in run\(s\) \[1\]"):
        batch.step([[0.0, 0.0], [float("nan"), 0.0], [0.0, 0.0]])
    assert batch.epoch == 0


def test_on_mean_gives_the_estimate_before_its_covariance_bit_for_bit() -> None:
    # a service sends the estimate from on_mean: it must be the x the step then returns, exactly, at every
    # epoch (pruned models and all), and nothing is called when the reading is refused
    f = AdaptiveErectionFilter(ADAPTIVE)
    rng = np.random.default_rng(11)
    got: list[np.ndarray] = []
    for _ in range(12):
        est = f.step(rng.normal(0.0, 0.01, 2), on_mean=got.append)
        assert len(got) == f.epoch and np.array_equal(got[-1], est.x), (f.epoch, got[-1] - est.x)
    assert int(f.bank.alive.sum()) < f.n_models  # the bank was pruned on the way
    with pytest.raises(ValueError, match="reading y must"):
        f.step((float("nan"), 0.0), on_mean=got.append)
    assert len(got) == 12


def test_prepared_ahead_is_the_same_epoch_bit_for_bit() -> None:
    # a service prepares the next epoch between epochs (covariances, and the states predicted ahead);
    # the estimate must be the one computed without it, exactly, also when the states are fed back
    # after it was prepared (the prediction is then stale and must not be used), at a predict-only epoch
    # and at one with extras; preparing changes nothing one can read
    rng = np.random.default_rng(12)
    readings = rng.normal(0.0, 0.01, (16, 2))
    plain, ahead = AdaptiveErectionFilter(ADAPTIVE), AdaptiveErectionFilter(ADAPTIVE)
    for i, y in enumerate(readings):
        x_before, mean_before = ahead.x, ahead.bank.mean(0)
        ahead.prepare()
        np.testing.assert_array_equal(ahead.x, x_before)
        np.testing.assert_array_equal(ahead.bank.mean(0), mean_before)
        if i % 4 == 1:  # fed back after the prepare: the prediction ahead is stale
            plain.zero_states(slice(0, 3))
            ahead.zero_states(slice(0, 3))
        if i == 6:
            a, b = plain.predict(), ahead.predict()
        elif i == 9:
            a, b = plain.step(y, r_extra=[1e-6, 2e-6]), ahead.step(y, r_extra=[1e-6, 2e-6])
        else:
            a, b = plain.step(y), ahead.step(y)
        assert np.array_equal(a.x, b.x) and np.array_equal(a.P, b.P), (i, a.x - b.x)
        assert (a.nis is None and b.nis is None) or a.nis == b.nis, i
        assert np.array_equal(plain.bank.alive, ahead.bank.alive), i
    assert int(ahead.bank.alive.sum()) < ahead.n_models  # pruned on the way


def test_feedback_moves_every_model() -> None:
    """An error-state reset: the mixture's tilt taken out of every model, the covariance unchanged."""
    truth = simulate_paper_truth(PaperTruthParams(theta0_deg=(0.3, 0.4, -0.2)), 1, 20, seed=6)
    f = AdaptiveErectionFilter(ADAPTIVE)
    for i in range(1, 21):
        f.step(truth.readings[0, i])
    P = f.P
    theta = f.zero_states(slice(0, 3))
    assert np.all(np.abs(theta[1:]) > 1e-3)  # a tilt of 0.4 / -0.2 deg was there
    np.testing.assert_allclose(f.x[:3], 0.0, atol=1e-15)
    # the models' spread about the mixture is the same, recomputed: equal to rounding
    np.testing.assert_allclose(f.P, P, rtol=1e-12, atol=0.0)


def _consistency(config: ErectionConfig, pad: PaperTruthParams, n_runs: int, seed: int) -> dict[int, tuple]:
    truth = simulate_paper_truth(pad, n_runs, 120, seed=seed)
    matched = run_filter(
        ErectionConfig(sway_freq_hz=pad.sway_freq_hz, sway_tau_s=pad.sway_tau_s, sigma_sway_mps=pad.sigma_sway_mps),
        truth,
    )
    batch = AdaptiveErectionFilterBatch(config, n_runs)
    out = {}
    for i in range(1, 121):
        batch.step(truth.readings[:, i])
        if i in (60, 120):
            err = batch.x[:, :3] - truth.theta[:, i]
            sigma = np.sqrt(np.diagonal(batch.P_theta(), axis1=1, axis2=2))
            rms = np.sqrt(np.mean(err**2, axis=0))
            out[i] = (
                rms / matched.rms[i],
                rms / np.sqrt(np.mean(sigma**2, axis=0)),
                np.mean(np.abs(err[:, 1:]) > 3 * sigma[:, 1:]),
            )
    return out


ISSUE_PADS = [PaperTruthParams(sway_tau_s=20.0), PaperTruthParams(sway_freq_hz=0.15, sigma_sway_mps=1.0)]


@pytest.mark.slow  # 20 s: make test-slow (make test stays under its 5 min)
@pytest.mark.parametrize("pad", ISSUE_PADS, ids=["tau-20", "fn-0.15-sigma-1"])
def test_small_monte_carlo_on_a_pad_the_baseline_gets_wrong(pad: PaperTruthParams) -> None:
    """300 seeded runs on the issue's pads: as good as the filter told the sway, and honest about it."""
    for epoch, (ratio, consistency, beyond) in _consistency(ADAPTIVE, pad, 300, seed=21).items():
        for k in (BETA, GAMMA):
            assert ratio[k] <= 1.15, f"{STATE_NAMES[k]} at {epoch} s: RMS {ratio[k]:.2f}x the matched filter's"
            # RMS/sigma over 300 runs scatters by ~4 % (1-sigma); the goal's band is 0.75-1.25
            assert 0.75 <= consistency[k] <= 1.25, f"{STATE_NAMES[k]} at {epoch} s: RMS/sigma {consistency[k]:.2f}"
        assert beyond <= 0.03, f"{beyond:.1%} of runs beyond 3 sigma at {epoch} s"


@pytest.mark.slow  # over 8 s: make test-slow (make test stays under its 5 min)
def test_service_reports_the_sway_it_found_and_converges_only_inside_the_ranges(tmp_path) -> None:
    sc = load_scenario("tau-20")
    run = run_scenario(sc, seed=2, duration_s=150.0, via="virtual", config=ADAPTIVE, out=str(tmp_path / "a.jsonl"))
    last = run.epochs[-1]
    assert last.sway is not None
    assert last.sway["fn_hz"] == pytest.approx(0.25, abs=0.0125)  # within one grid step of the pad's
    assert 20.0 / 2.5 < last.sway["tau_s"] < 20.0 * 2.5, last.sway  # tau within its factor, and said so
    assert last.sway["tau_factor"] > 1.0 and not last.sway["at_edge"]
    assert last.state.name == "CONVERGED"
    line = json.loads((tmp_path / "a.jsonl").read_text().splitlines()[-1])
    assert set(line["sway"]) >= {"fn_hz", "fn_sigma_hz", "tau_s", "tau_factor", "sigma_v_mps", "sigma_v_factor"}
    errors = run.errors()[-1] * RAD_TO_ARCSEC
    sigmas = run.sigmas()[-1] * RAD_TO_ARCSEC
    assert np.all(np.abs(errors[1:]) < 3 * sigmas[1:]), (errors, sigmas)

    # told a range that leaves the pad out (tau 200-1000 s on a tau-20 pad): the sway is at the range's
    # edge, and the service does not stand behind its sigma
    narrow = ADAPTIVE.replace(adaptive_tau_min_s=200.0)
    run = run_scenario(sc, seed=2, duration_s=150.0, config=narrow)
    assert run.epochs[-1].sway is not None and run.epochs[-1].sway["at_edge"]
    assert all(e.state.name != "CONVERGED" for e in run.epochs[20:])


def test_accelerometer_bias_floor_in_the_level_sigma() -> None:
    """A 50 micro-g bias is a tilt of b/g (10.5 arcsec) that no filter separates: with the IMU's figure
    in the config the reported sigma includes it (root-sum-square), and the error stays inside it."""
    base = load_scenario("baseline")
    bias_ug = 50.0
    biased = base.replace(imu=dataclasses.replace(base.imu, accel_bias_ug=(0.0, bias_ug, -bias_ug)))
    floor_arcsec = bias_ug * MICRO_G_TO_MPS2 / GRAVITY_MPS2 * RAD_TO_ARCSEC
    clean = run_scenario(base, seed=3, duration_s=120.0)
    plain = run_scenario(biased, seed=3, duration_s=120.0)  # the same draws, the bias added
    told_bias = run_scenario(biased, seed=3, duration_s=120.0, config=ErectionConfig(accel_bias_ug=bias_ug))
    # what the bias does to the estimate: the same seed's error moves by b/g on each level axis
    shift = (plain.errors()[-1] - clean.errors()[-1]) * RAD_TO_ARCSEC
    np.testing.assert_allclose(np.abs(shift[1:]), floor_arcsec, rtol=0.1)  # 10 %: the filter's response to a tilt
    s_plain = plain.sigmas()[-1] * RAD_TO_ARCSEC
    s_told = told_bias.sigmas()[-1] * RAD_TO_ARCSEC
    assert np.all(s_plain[1:] < floor_arcsec)  # without it the sigma claims less than the bias alone
    np.testing.assert_allclose(s_told[1:], np.hypot(s_plain[1:], floor_arcsec), rtol=1e-9)
    err = told_bias.errors()[-1] * RAD_TO_ARCSEC
    assert np.all(np.abs(err[1:]) < 3 * s_told[1:]), (err, s_told)
    # CONVERGED at 10 arcsec is out of reach with a 10.5 arcsec floor: the service does not claim it
    assert floor_arcsec > ServiceConfig().converged_arcsec
    assert all(e.state.name != "CONVERGED" for e in told_bias.epochs)
    assert any(e.state.name == "CONVERGED" for e in plain.epochs)


@pytest.mark.slow  # (make test's budget)
def test_the_azimuth_reports_its_own_state_on_a_long_run() -> None:
    """Gyrocompassing: alpha's sigma falls for many minutes after the level has converged. The service says
    where it is heading (the floor sigma_dy / (Omega cos L), 25.7 arcsec for 0.1 meru at 36.5 deg) and
    when it is within ``azimuth_converged_ratio`` of it, in the JSON and on ERECT_AzimuthState."""
    sc = load_scenario("baseline").replace(rate_hz=10.0)  # a 10 Hz IMU: 900 s in a few seconds
    run = run_scenario(sc, seed=5, duration_s=900.0)
    floor = np.array([e.azimuth_floor_rad for e in run.epochs]) * RAD_TO_ARCSEC
    sigma = run.sigmas()[:, 0] * RAD_TO_ARCSEC
    conv = np.array([e.azimuth_converged for e in run.epochs])
    assert floor[-1] == pytest.approx(25.7, abs=0.1)
    ratio = ServiceConfig().azimuth_converged_ratio
    np.testing.assert_array_equal(conv, sigma <= ratio * floor)  # no fault in this run
    assert not conv[:300].any() and conv[-1]  # 223 arcsec at 300 s; 29 at 900 s
    assert sigma[299] == pytest.approx(222.8, rel=0.02) and sigma[-1] == pytest.approx(29.3, rel=0.02)
    err = run.errors()[-1, 0] * RAD_TO_ARCSEC
    assert abs(err) < 3 * sigma[-1], (err, sigma[-1])
    last = run.epochs[-1]
    js = last.to_json()["azimuth"]
    assert js["converged"] is True and js["heading_known"] is True
    assert js["floor_arcsec"] == pytest.approx(floor[-1]) and js["sigma_arcsec"] == pytest.approx(sigma[-1])
    decoded = dict(run.service.codec.decode_frame(m) for m in ErectFrames(run.service.codec).frames(last))
    v = next(values for c, values in decoded.items() if c.name == "ERECT_AzimuthState")
    assert v["AzimuthConverged"] == 1 and v["HeadingKnown"] == 1
    assert v["FLOOR_ALPHA"] == pytest.approx(floor[-1], abs=0.005)  # 0.01 arcsec per count


def test_rerun_timelines_of_the_sway_found_and_the_azimuth(tmp_path) -> None:
    """``sdins filter --preset adaptive --rerun FILE.rrd``: the identified sway and the azimuth's state
    are timelines (read back with the rerun CLI; no viewer)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    from sdins.emulator.emulate import Emulator
    from sdins.protocol.transport import open_bus

    rec = tmp_path / "in.log"
    bus = open_bus("virtual:adaptive_rerun")
    try:
        Emulator(load_scenario("tau-20"), bus, seed=1, speed=None, record=rec).run(12.0)
    finally:
        bus.shutdown()
    rrd = tmp_path / "run.rrd"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "sdins.tools.cli",
            "filter",
            "--replay",
            str(rec),
            "--preset",
            "adaptive",
            "--rerun",
            str(rrd),
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    rerun_exe = Path(sys.executable).parent / "rerun"
    printed = subprocess.run(
        [str(rerun_exe), "rrd", "print", str(rrd)],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
        env={**os.environ, "RERUN_ANALYTICS": "0"},
    ).stdout
    paths = (
        "/sway/fn_hz/estimate",
        "/sway/tau_s/plus_1_sigma",
        "/sway/sigma_v_mps/minus_1_sigma",
        "/sway/models_alive",
        "/azimuth/sigma_arcsec",
        "/azimuth/floor_arcsec",
        "/azimuth/converged",
    )
    for path in paths:
        assert path in printed, path


def test_a_lost_stretch_is_charged_with_the_sway_found_not_the_papers() -> None:
    """Samples lost for a while: the readings' extra variance comes from the sway the adaptive filter
    identified (a tau-20 pad's: far more than the paper's 200 s sway would say over 3 s)."""
    from sdins.filter_service.filters import sway_in_use
    from sdins.filter_service.service import ErectionService

    sc = load_scenario("tau-20")
    run = run_scenario(sc, seed=2, duration_s=60.0, config=ADAPTIVE)
    svc: ErectionService = run.service
    w = run.epochs[-1].sway
    assert w is not None
    fn, tau, sigma_v = sway_in_use(svc.filter, svc.config)
    assert (fn, tau) == (pytest.approx(w["fn_hz"]), pytest.approx(w["tau_s"]))
    assert sigma_v == pytest.approx(w["sigma_v_mps"] * w["sigma_v_factor"])
    gap = 300  # 3 s at 100 Hz
    extra = svc._gap_noise(gap)
    paper = ErectionService()._gap_noise(gap)
    assert extra[6] > 1.5 * paper[6], (extra[6], paper[6])


def test_the_serial_and_parallel_kernels_have_caches_of_their_own() -> None:
    """numba keys its disk cache by a function's module, qualified name and line, not by the jit options
    (numba issue #6845): compiled from one function, the one-run kernel would load the parallel one
    from the cache (or the reverse), whichever was saved last. Each variant is compiled from a copy
    under its own name."""
    from sdins.filter_service.adaptive import kernels

    for name in ("_riccati", "_runs_epoch", "_mixture"):
        one, par = getattr(kernels, f"{name}_one"), getattr(kernels, f"{name}_par")
        assert one.py_func.__qualname__ != par.py_func.__qualname__, name
        assert one.py_func.__code__ is par.py_func.__code__, f"{name}: the two variants run the same code"
        assert par.targetoptions.get("parallel") and not one.targetoptions.get("parallel"), name


def test_a_config_that_asks_for_adaptive_gets_it_or_a_clear_error_from_every_constructor() -> None:
    cfg = preset("adaptive")
    with pytest.raises(ValueError, match=r"sway_model = 'adaptive': use sdins\.filter_service\.erection_filter"):
        ErectionFilter(cfg)
    with pytest.raises(ValueError, match="AdaptiveErectionFilterBatch"):
        ErectionFilterBatch(cfg, 3)
    assert isinstance(erection_filter(cfg), AdaptiveErectionFilter)  # the factories give the bank
    assert isinstance(erection_filter_batch(cfg, 3), AdaptiveErectionFilterBatch)


def test_preset_adaptive_with_a_feed_runs_the_bank_on_the_feeds_grade(tmp_path: Path) -> None:
    from sdins.tools.cli import main

    blf, out = tmp_path / "j.blf", tmp_path / "a.jsonl"
    assert (
        main(
            [
                "emulate",
                "--bus",
                "virtual:ad_feed",
                "--feed",
                "j1939",
                "--scenario",
                "pad-default",
                "--duration",
                "12",
                "--fast",
                "--record",
                str(blf),
                "--quiet",
            ]
        )
        == 0
    )
    assert (
        main(["filter", "--replay", str(blf), "--feed", "j1939", "--preset", "adaptive", "--out", str(out), "--quiet"])
        == 0
    )
    last = [json.loads(x) for x in out.read_text().splitlines() if '"epoch"' in x][-1]
    assert last["sway"] is not None and last["sway"]["models_alive"] > 1, last.get("sway")
    assert last["feed"]["profile"] == "j1939"
