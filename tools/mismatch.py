"""Filters on pads that sway otherwise than they were told: the baseline (told the paper's sway) and the
adaptive filter (told only ranges) against the matched filter (told the pad's true sway), scored over
a Monte Carlo of the independent truth (:mod:`sdins.emulator.paper_truth`).

>>> pads = draw_pads(3, seed=1)
>>> len(pads), all(0.05 <= p.sway_freq_hz <= 0.6 and 10 <= p.sway_tau_s <= 1000 for p in pads)
(3, True)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sdins.emulator.paper_truth import PaperTruth, PaperTruthParams, simulate_paper_truth
from sdins.filter_service.adaptive import AdaptiveErectionFilterBatch
from sdins.filter_service.config import ErectionConfig, preset
from sdins.filter_service.filters import erection_filter_batch
from sdins.filter_service.model import BETA, GAMMA
from sdins.protocol.units import RAD_TO_ARCSEC

FloatArray = NDArray[np.floating[Any]]

#: The epochs (s at dt = 1 s) the goals are set at.
SCORE_EPOCHS: tuple[int, ...] = (30, 60, 120)

#: The issue's pads: the paper's sway but for one parameter.
ISSUE_PADS: tuple[tuple[str, PaperTruthParams], ...] = (
    ("as the filter assumes", PaperTruthParams()),
    ("fn 0.15 Hz", PaperTruthParams(sway_freq_hz=0.15)),
    ("fn 0.2 Hz", PaperTruthParams(sway_freq_hz=0.2)),
    ("tau 20 s", PaperTruthParams(sway_tau_s=20.0)),
    ("sigma_v 1.0 m/s", PaperTruthParams(sigma_sway_mps=1.0)),
)


def matched_config(pad: PaperTruthParams) -> ErectionConfig:
    """The plain filter told the pad's true sway."""
    return ErectionConfig(sway_freq_hz=pad.sway_freq_hz, sway_tau_s=pad.sway_tau_s, sigma_sway_mps=pad.sigma_sway_mps)


def draw_pads(n: int, seed: int, config: ErectionConfig | None = None) -> list[PaperTruthParams]:
    """``n`` pads drawn from the adaptive ranges: fn uniform, tau and sigma_v log-uniform (off any grid)."""
    c = preset("adaptive") if config is None else config
    rng = np.random.default_rng(seed)

    def log_uniform(lo: float, hi: float) -> float:
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))

    return [
        PaperTruthParams(
            sway_freq_hz=round(float(rng.uniform(c.adaptive_fn_min_hz, c.adaptive_fn_max_hz)), 4),
            sway_tau_s=round(log_uniform(c.adaptive_tau_min_s, c.adaptive_tau_max_s), 2),
            sigma_sway_mps=round(log_uniform(c.adaptive_sigma_min_mps, c.adaptive_sigma_max_mps), 4),
        )
        for _ in range(n)
    ]


@dataclass(frozen=True)
class Score:
    """One filter on one pad, at :data:`SCORE_EPOCHS`.

    Attributes
    ----------
    rms_arcsec : ndarray, shape (E, 2)
        RMS over the runs of the beta and gamma error.
    consistency : ndarray, shape (E, 2)
        That RMS over the RMS of the reported sigma (1: honest; > 1: overconfident).
    beyond_3_sigma : ndarray, shape (E,)
        Share of runs with beta or gamma outside 3 sigma.
    """

    rms_arcsec: FloatArray
    consistency: FloatArray
    beyond_3_sigma: FloatArray


def score(config: ErectionConfig, truth: PaperTruth, epochs: tuple[int, ...] = SCORE_EPOCHS) -> Score:
    """Run the filter ``config`` asks for over every run of ``truth`` and score it."""
    n_runs, T = truth.readings.shape[:2]
    if max(epochs) >= T:
        raise ValueError(f"the truth has {T - 1} epochs; scoring needs {max(epochs)}")
    f = erection_filter_batch(config, n_runs)
    rms, cons, beyond = [], [], []
    for i in range(1, max(epochs) + 1):
        f.step(truth.readings[:, i])
        if i not in epochs:
            continue
        if isinstance(f, AdaptiveErectionFilterBatch):
            var = np.diagonal(f.P_theta(), axis1=1, axis2=2)
        else:
            var = np.broadcast_to(np.diag(f.P_shared)[:3], (n_runs, 3))
        err = (f.x[:, :3] - truth.theta[:, i])[:, [BETA, GAMMA]]
        sigma = np.sqrt(var[:, [BETA, GAMMA]])
        r = np.sqrt(np.mean(err**2, axis=0))
        rms.append(r * RAD_TO_ARCSEC)
        cons.append(r / np.sqrt(np.mean(sigma**2, axis=0)))
        beyond.append(float(np.mean(np.any(np.abs(err) > 3.0 * sigma, axis=1))))
    return Score(np.array(rms), np.array(cons), np.array(beyond))


@dataclass(frozen=True)
class PadResult:
    name: str
    pad: PaperTruthParams
    matched: Score
    scores: dict[str, Score]  # by filter name


def run_pads(
    pads: list[tuple[str, PaperTruthParams]], filters: dict[str, ErectionConfig], n_runs: int, seed: int
) -> list[PadResult]:
    """Every filter and the matched one on the same truth of each pad (one seed stream per pad)."""
    out = []
    for j, (name, pad) in enumerate(pads):
        truth = simulate_paper_truth(pad, n_runs, max(SCORE_EPOCHS), seed=np.random.SeedSequence([seed, j]))
        matched = score(matched_config(pad), truth)
        out.append(PadResult(name, pad, matched, {k: score(c, truth) for k, c in filters.items()}))
    return out


def table_markdown(results: list[PadResult]) -> str:
    """The issue's table, one row per pad and filter: RMS at 30/60/120 s, RMS over sigma and the share
    beyond 3 sigma at 120 s, and the RMS over the matched filter's at each time."""
    head = (
        "| pad | filter | RMS beta/gamma at 30 s | 60 s | 120 s | x matched at 30 / 60 / 120 s (worse axis) "
        "| RMS / sigma at 120 s | beyond 3 sigma at 120 s |"
    )
    lines = [head, "|" + "---|" * 8]
    for r in results:
        for name, s in [("matched", r.matched), *r.scores.items()]:
            ratio = np.max(s.rms_arcsec / r.matched.rms_arcsec, axis=1)
            rms = " | ".join(f"{a:.1f} / {b:.1f}" for a, b in s.rms_arcsec)
            lines.append(
                f"| {r.name} | {name} | {rms} | {' / '.join(f'{v:.2f}' for v in ratio)} "
                f"| {s.consistency[-1, 0]:.2f} / {s.consistency[-1, 1]:.2f} | {s.beyond_3_sigma[-1]:.0%} |"
            )
    return "\n".join(lines)


def pad_label(pad: PaperTruthParams) -> str:
    return f"fn {pad.sway_freq_hz:g} Hz, tau {pad.sway_tau_s:g} s, sigma_v {pad.sigma_sway_mps:g} m/s"
