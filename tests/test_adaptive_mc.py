"""The adaptive filter's goals, held by a Monte Carlo on pads drawn from the ranges (``-m slow``).

Truth: the independent simulator (emulator/paper_truth.py, RK4 at 10 substeps, exact OU sway), never
the filter's discretisation. 1000 runs per pad: an RMS over 1000 runs scatters by about 2.2 %
(1-sigma), small beside the goal's band 0.75-1.25, which is held as it is.
"""

from __future__ import annotations

import pytest

from sdins.emulator.paper_truth import PaperTruthParams
from sdins.filter_service.config import ErectionConfig, preset
from sdins.tools.mismatch import ISSUE_PADS, SCORE_EPOCHS, draw_pads, pad_label, run_pads

pytestmark = pytest.mark.slow

N_RUNS = 1000
PADS = [(pad_label(p), p) for p in draw_pads(12, seed=2026)] + [ISSUE_PADS[0], ISSUE_PADS[3]]
# the corners of the ranges too (where a grid is coarsest relative to the pad: the slowest, the
# quietest, the broadest)
CORNERS = (
    PaperTruthParams(sway_freq_hz=0.06, sway_tau_s=900.0, sigma_sway_mps=0.05),
    PaperTruthParams(sway_freq_hz=0.05, sway_tau_s=10.0, sigma_sway_mps=2.0),
    PaperTruthParams(sway_freq_hz=0.6, sway_tau_s=1000.0, sigma_sway_mps=2.0),
)
PADS += [(pad_label(p), p) for p in CORNERS]


@pytest.fixture(scope="module")
def results():
    return run_pads(PADS, {"adaptive": preset("adaptive"), "baseline": ErectionConfig()}, N_RUNS, seed=7)


@pytest.mark.parametrize("index", range(len(PADS)), ids=[name for name, _ in PADS])
def test_adaptive_goals_on_a_pad(results, index: int) -> None:
    r = results[index]
    s = r.scores["adaptive"]
    ratio = s.rms_arcsec / r.matched.rms_arcsec  # (epochs, beta/gamma)
    baseline_pad = r.pad == PaperTruthParams()
    for e, epoch in enumerate(SCORE_EPOCHS):
        limit = 1.05 if baseline_pad else (1.3 if epoch == 30 else 1.15)
        assert ratio[e].max() <= limit, f"{r.name}: RMS {ratio[e].max():.2f}x the matched filter's at {epoch} s"
        if epoch >= 60:
            c = s.consistency[e]
            assert 0.75 <= c.min() and c.max() <= 1.25, f"{r.name}: RMS/sigma {c} at {epoch} s"
    assert s.beyond_3_sigma[-1] <= 0.03, f"{r.name}: {s.beyond_3_sigma[-1]:.1%} of runs beyond 3 sigma at 120 s"


def test_the_baseline_is_overconfident_where_the_adaptive_is_not(results) -> None:
    """The issue's finding, measured here again: told the wrong sway, the baseline's sigma lies."""
    tau20 = next(r for r in results if r.name == "tau 20 s")
    assert tau20.scores["baseline"].consistency[-1].max() > 1.5
    assert tau20.scores["baseline"].beyond_3_sigma[-1] > 0.15
    assert tau20.scores["adaptive"].consistency[-1].max() < 1.25
