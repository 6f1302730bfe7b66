"""The grid of sway models over the ranges a user can defend, and the sway it identifies (folded
below the Nyquist frequency: sampling at dt cannot tell fn from its aliases)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sdins.protocol.json_types import JsonObject

from ..config import ErectionConfig

FloatArray = NDArray[np.floating[Any]]
BoolArray = NDArray[np.bool_]


#: A model whose log-likelihood is this far below the best model's is dropped (for that run).
PRUNE_NATS = 25.0
#: Share of the posterior on the models at an edge of a range above which the sway is reported as
#: possibly outside the ranges (and the sigma not one to stand behind).
EDGE_MASS = 0.5


def fold_frequency(fn_hz: float, dt_s: float) -> float:
    """The frequency in ``[0, 1/(2 dt)]`` that sampling at ``dt`` cannot tell from ``fn_hz``.

    >>> fold_frequency(0.6, 1.0), fold_frequency(0.25, 1.0), fold_frequency(1.1, 1.0)
    (0.4, 0.25, 0.1)
    """
    fs = 1.0 / dt_s
    f = math.fmod(abs(fn_hz), fs)
    return round(min(f, fs - f), 12)


def _folded_range(lo: float, hi: float, dt_s: float) -> tuple[float, float]:
    """The smallest and largest folded frequency of ``[lo, hi]`` (folding is a continuous triangle
    wave: its extremes are at the ends or at a multiple of the Nyquist frequency inside)."""
    nyquist = 0.5 / dt_s
    points = [lo, hi] + [k * nyquist for k in range(math.ceil(lo / nyquist), math.floor(hi / nyquist) + 1)]
    folded = [fold_frequency(f, dt_s) for f in points if lo <= f <= hi]
    return min(folded), max(folded)


def _log_grid(lo: float, hi: float, per_decade: float) -> FloatArray:
    if hi <= lo:
        return np.array([lo])
    n = max(2, math.ceil(math.log10(hi / lo) * per_decade) + 1)
    return np.geomspace(lo, hi, n)


@dataclass(frozen=True)
class SwayGrid:
    """The bank's models: one (fn, tau, sigma_v) per model, and its prior weight.

    Attributes
    ----------
    fn_hz, tau_s, sigma_v_mps : ndarray, shape (K,)
    log_prior : ndarray, shape (K,)
    axes : tuple of three ndarrays
        The grid's values along fn, tau and sigma_v (K is the product of their lengths).
    """

    fn_hz: FloatArray
    tau_s: FloatArray
    sigma_v_mps: FloatArray
    log_prior: FloatArray
    axes: tuple[FloatArray, FloatArray, FloatArray]

    @classmethod
    def from_config(cls, config: ErectionConfig) -> SwayGrid:
        """The grid over the config's ranges: fn every ``adaptive_fn_step_hz`` (folded below Nyquist),
        tau and sigma_v log-spaced at ``adaptive_per_decade`` values per decade."""
        lo, hi = _folded_range(config.adaptive_fn_min_hz, config.adaptive_fn_max_hz, config.dt_s)
        if hi > lo:
            n = max(2, math.ceil((hi - lo) / config.adaptive_fn_step_hz) + 1)
            fn = np.linspace(lo, hi, n)
        else:
            fn = np.array([lo])
        tau = _log_grid(config.adaptive_tau_min_s, config.adaptive_tau_max_s, config.adaptive_per_decade)
        sig = _log_grid(config.adaptive_sigma_min_mps, config.adaptive_sigma_max_mps, config.adaptive_per_decade)
        f, t, s = (a.ravel() for a in np.meshgrid(fn, tau, sig, indexing="ij"))
        k = f.size
        return cls(f, t, s, np.full(k, -math.log(k)), (fn, tau, sig))

    @property
    def n_models(self) -> int:
        return int(self.fn_hz.size)


class SwayIdentified(NamedTuple):
    """The sway the readings point to: posterior mean and 1-sigma over the bank's models (tau and
    sigma_v in log: ``tau_s`` is the geometric mean, ``tau_factor`` its 1-sigma factor).

    ``at_edge`` is True when more than half the posterior sits on an edge of a range that is not
    the grid's only value: the pad may sway outside the ranges given.
    """

    fn_hz: float
    fn_sigma_hz: float
    tau_s: float
    tau_factor: float
    sigma_v_mps: float
    sigma_v_factor: float
    models_alive: int
    at_edge: bool

    def as_dict(self) -> JsonObject:
        return {k: (round(v, 6) if isinstance(v, float) else v) for k, v in self._asdict().items()}


# --- compiled kernels -----------------------------------------------------------------------------
