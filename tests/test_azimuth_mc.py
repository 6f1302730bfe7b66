"""The azimuth on long runs (``-m slow``): gyrocompassing brings alpha's sigma from the 1,800 arcsec prior
to its floor eps / (Omega cos L) over tens of minutes; the estimate follows that sigma.

Two Monte Carlos: the batch filter over the independent truth (emulator/paper_truth.py) for 1,800 s, and
the emulator -> service path (frames, pairing, strapdown, the service's body angles) for 900 s.
"""

from __future__ import annotations

import numpy as np
import pytest

from sdins.emulator.paper_truth import PaperTruthParams, simulate_paper_truth
from sdins.emulator.scenario import load_scenario
from sdins.filter_service.config import ErectionConfig
from sdins.filter_service.erection import ErectionFilterBatch
from sdins.filter_service.model import ALPHA, azimuth_floor_rad
from sdins.protocol.units import DEG_TO_RAD, RAD_TO_ARCSEC
from sdins.tools.harness import run_scenario

pytestmark = pytest.mark.slow

# the sigma of alpha at these times (arcsec): 1,400 at 120 s, 220 at 300 s, 47 at 600 s, ~26 at 1,800 s
EXPECTED_SIGMA = {120: 1400.0, 300: 220.0, 600: 47.0, 1800: 26.0}


def test_batch_azimuth_follows_its_sigma_to_the_floor() -> None:
    n_runs, T = 500, 1800
    truth = simulate_paper_truth(PaperTruthParams(substeps=4), n_runs, T, seed=31)
    batch = ErectionFilterBatch(ErectionConfig(), n_runs)
    for i in range(1, T + 1):
        batch.step(truth.readings[:, i])
        if i in EXPECTED_SIGMA or i == 900:
            P = batch.P_shared
            sigma = float(np.sqrt(P[ALPHA, ALPHA]))
            err = batch.x[:, ALPHA] - truth.theta[:, i, ALPHA]
            ratio = float(np.sqrt(np.mean(err**2))) / sigma
            # 500 runs: an RMS scatters by ~3 % (1-sigma); 0.9-1.1 is more than 3 of those
            assert 0.9 <= ratio <= 1.1, f"alpha at {i} s: RMS / sigma {ratio:.2f}"
            assert np.mean(np.abs(err) > 3 * sigma) <= 0.01, f"alpha at {i} s: beyond 3 sigma"
            if i in EXPECTED_SIGMA:
                assert sigma * RAD_TO_ARCSEC == pytest.approx(EXPECTED_SIGMA[i], rel=0.05), f"sigma at {i} s"
    floor = azimuth_floor_rad(batch.P_shared, 36.5 * DEG_TO_RAD)
    assert np.sqrt(batch.P_shared[ALPHA, ALPHA]) / floor == pytest.approx(1.0, abs=0.02)  # at the floor by 1,800 s


def test_service_azimuth_follows_its_sigma_over_900_s() -> None:
    """30 runs of the baseline pad through the emulator's frames and the service, 900 s each (a 20 Hz IMU
    keeps it to a few seconds a run)."""
    sc = load_scenario("baseline").replace(rate_hz=20.0)
    at = (120, 300, 600, 900)
    err, sig, conv = [], [], []
    for seed in range(30):
        run = run_scenario(sc, seed=200 + seed, duration_s=900.0)
        idx = [t - 1 for t in at]
        err.append(run.errors()[idx, ALPHA])
        sig.append(run.sigmas()[idx, ALPHA])
        conv.append([run.epochs[i].azimuth_converged for i in idx])
    e, s = np.array(err), np.array(sig)
    ratio = np.sqrt(np.mean(e**2, axis=0) / np.mean(s**2, axis=0))
    # 30 runs: an RMS scatters by ~13 % (1-sigma); the band is 2.5 of those
    for t, r in zip(at, ratio, strict=True):
        assert 0.67 <= r <= 1.33, f"alpha at {t} s: RMS / sigma {r:.2f}"
    assert np.mean(np.abs(e) > 3 * s) <= 0.05
    conv_a = np.array(conv)
    assert not conv_a[:, :3].any() and conv_a[:, 3].all()  # converged by 900 s (29 arcsec), not by 600 s (47)


def test_a_900_s_demo_at_90x_with_the_adaptive_filter(tmp_path) -> None:
    """``sdins demo`` runs long at a high real-time factor (a 20 Hz IMU, 90x: 900 s in about 15 s), two
    processes over the pty link; the summary says where the azimuth is heading and the sway found."""
    import subprocess
    import sys

    out = tmp_path / "demo"
    cmd = [
        sys.executable,
        "-m",
        "sdins.tools.cli",
        "demo",
        "--duration",
        "900",
        "--speed",
        "90",
        "--rate",
        "20",
        "--preset",
        "adaptive",
        "--scenario",
        "baseline",
        "--out",
        str(out),
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    from sdins.tools.summary import load_jsonl

    rows = load_jsonl(out / "demo.jsonl")
    assert len(rows) == 900  # every epoch of the 900 s arrived over the link
    last = rows[-1]
    assert last["azimuth"]["converged"] and last["azimuth"]["floor_arcsec"] == pytest.approx(25.7, abs=0.1)
    sway = last["sway"]  # the baseline pad's: 0.25 Hz, 200 s
    assert sway["fn_hz"] == pytest.approx(0.25, abs=0.0125) and 200.0 / 2.5 < sway["tau_s"] < 200.0 * 2.5
    summary = (out / "summary.md").read_text()
    assert "heading to a sigma of 25.7 arcsec" in summary and "sway identified: fn 0.25" in summary
