"""Adaptive erection on a pad whose sway nobody measured: a bank of sway models weighted by the
likelihood of their innovations (multiple-model adaptive estimation).

The filter is not told the sway's centre frequency fn, correlation time tau or RMS velocity sigma_v,
only ranges (``ErectionConfig.adaptive_*``). It runs the paper's 12-state filter for every model of a
grid over those ranges, all at once, and weights each model by the probability of the readings it
predicted (Bayes over the models, a log-uniform prior in tau and sigma_v, uniform in fn):

- ``log w_k(t_i) = log w_k(t_{i-1}) - (y_k' S_k^-1 y_k + log det S_k) / 2`` (up to a constant);
- the estimate is the mixture: ``x = sum_k w_k x_k``,
  ``P = sum_k w_k (P_k + (x_k - x)(x_k - x)')`` -- the spread between the models is in the sigma;
- a model whose likelihood falls ``PRUNE_NATS`` below the best run's is dropped for that run. A true
  model falls that far behind a rival with probability at most ``exp(-PRUNE_NATS)`` (the likelihood
  ratio is a martingale under the truth: Ville's inequality), so nothing of the Bayes answer is lost.

Each model's covariance does not depend on the readings: one Riccati recursion per model serves every
run of a batch, and per run only the 12 states of each model still alive are carried.

Sampling at ``dt`` cannot tell fn from its aliases ``k/dt +- fn``: the grid covers the ranges folded
into ``[0, 1/(2 dt)]`` and reports fn there.

>>> from sdins.filter_service.config import preset
>>> f = AdaptiveErectionFilter(preset("adaptive"))
>>> est = f.step((0.0, 0.0))
>>> est.x.shape, est.P.shape, f.n_models > 500
((12,), (12, 12), True)
"""

from __future__ import annotations

from .bank import SwayBank
from .estimator import AdaptiveErectionFilter, AdaptiveErectionFilterBatch
from .grid import EDGE_MASS, PRUNE_NATS, SwayGrid, SwayIdentified, fold_frequency

__all__ = [
    "EDGE_MASS",
    "PRUNE_NATS",
    "AdaptiveErectionFilter",
    "AdaptiveErectionFilterBatch",
    "SwayBank",
    "SwayGrid",
    "SwayIdentified",
    "fold_frequency",
]
