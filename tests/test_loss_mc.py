"""Honest under loss, Monte Carlo (``make test-slow``): two cells of ``sdins bench --only loss``'s table,
run as the bench runs them (tools/bench_loss.py), held to the issue's bars.

- j1939 on the rocking pad, 1 % of the frames lost, 40 seeds: RMS(error / sigma) of beta and gamma at
  60 and 120 s within 0.7-1.35 (40 runs: a sampling error of about 11 %, the bar 2.7 of those under 1
  and 3.2 over), at most 2 % of them beyond 3 sigma;
- the integrated STIM300, 3 % of its datagrams lost, 20 seeds: as honest, and its sigma at 120 s that
  of the lossless runs (running sums lose nothing).
"""

from __future__ import annotations

import numpy as np
import pytest

from sdins.tools.bench_loss import BAR, BEYOND_3, one_run, summarize

pytestmark = pytest.mark.slow


def _cell(profile: str, drop: float, seeds: int) -> dict[str, object]:
    runs = [one_run((profile, "pad-default", drop, False, 3000 + s)) for s in range(seeds)]
    cell = summarize(runs)
    print(profile, drop, cell)
    return cell


def _honest(cell: dict[str, object]) -> None:
    rms = cell["rms"]
    assert isinstance(rms, dict)
    values = [v for at in rms.values() for v in at.values()]
    assert all(BAR[0] <= v <= BAR[1] for v in values), rms
    assert isinstance(cell["beyond_3"], float) and cell["beyond_3"] <= BEYOND_3, cell


def test_j1939_with_1_percent_of_its_frames_lost_is_honest() -> None:
    _honest(_cell("j1939", 0.01, 40))


def test_the_integrated_stim300_loses_nothing_with_3_percent_of_its_datagrams_lost() -> None:
    lossy = _cell("stim300-integrated", 0.03, 20)
    _honest(lossy)
    clean = [one_run(("stim300-integrated", "pad-default", 0.0, False, 3000 + s)) for s in range(2)]
    ref = float(np.mean([r["sigma_120_arcsec"] for r in clean]))
    assert lossy["sigma_120_arcsec"] == pytest.approx(ref, rel=0.01)
