"""The filter interface and the one factory: what the service and the tools ask of an erection filter,
whichever the config asks for (the paper's, told the sway, or the adaptive bank that finds it).

>>> from sdins.filter_service.config import ErectionConfig, preset
>>> f = erection_filter(ErectionConfig())
>>> est = f.step((0.0, 0.0))
>>> est.x.shape, est.P.shape, f.sway() is None, erection_filter(preset("adaptive")).sway() is not None
((12,), (12, 12), True, True)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .adaptive import AdaptiveErectionFilter, AdaptiveErectionFilterBatch, SwayIdentified
from .config import ErectionConfig
from .erection import ErectionFilter, ErectionFilterBatch, Estimate

FloatArray = NDArray[np.floating[Any]]


class OneRunFilter(Protocol):
    """One run's erection filter (filterpy's letters: ``x``, ``P``; one ``step`` an epoch)."""

    config: ErectionConfig

    @property
    def epoch(self) -> int: ...

    @property
    def t_s(self) -> float: ...

    @property
    def x(self) -> FloatArray:
        """The state, shape (12,), SI (``model.STATE_NAMES``)."""
        ...

    @property
    def P(self) -> FloatArray:
        """Its covariance, shape (12, 12), SI."""
        ...

    def estimate(self) -> Estimate: ...

    def reset(self) -> None: ...

    def prepare(self) -> None:
        """Compute ahead what the next epoch needs (between epochs, off a frame's latency path)."""
        ...

    def predict(self, q_extra: ArrayLike | None = None) -> Estimate:
        """An epoch with no reading."""
        ...

    def step(
        self,
        y: ArrayLike,
        q_extra: ArrayLike | None = None,
        r_extra: ArrayLike | None = None,
        *,
        on_mean: Callable[[FloatArray], None] | None = None,
    ) -> Estimate:
        """An epoch with the integrator readings ``y = (m1, m2)``, m/s; ``on_mean(x)`` once x is known."""
        ...

    def zero_states(self, states: slice) -> FloatArray:
        """Set ``x[states]`` to zero (fed back); returns what was there."""
        ...

    def sway(self) -> SwayIdentified | None:
        """The sway the filter found (None: it was told the sway)."""
        ...


def erection_filter(config: ErectionConfig | None = None) -> OneRunFilter:
    """The one-run filter the config asks for: :class:`AdaptiveErectionFilter` when
    ``sway_model == "adaptive"``, else :class:`ErectionFilter`."""
    config = config if config is not None else ErectionConfig()
    return AdaptiveErectionFilter(config) if config.sway_model == "adaptive" else ErectionFilter(config)


def erection_filter_batch(
    config: ErectionConfig | None = None, n_runs: int = 1
) -> ErectionFilterBatch | AdaptiveErectionFilterBatch:
    """The batch filter the config asks for (see :func:`erection_filter`)."""
    config = config if config is not None else ErectionConfig()
    if config.sway_model == "adaptive":
        return AdaptiveErectionFilterBatch(config, n_runs)
    return ErectionFilterBatch(config, n_runs)


def sway_in_use(filt: OneRunFilter, config: ErectionConfig) -> tuple[float, float, float]:
    """The sway the filter works with (fn Hz, tau s, sigma_v m/s): the config's, or the adaptive
    filter's identified one, its sigma_v taken at +1 sigma (a lost stretch is not under-charged)."""
    w = filt.sway()
    if w is not None:
        return w.fn_hz, w.tau_s, w.sigma_v_mps * w.sigma_v_factor
    return config.sway_freq_hz, config.sway_tau_s, config.sigma_sway_mps
