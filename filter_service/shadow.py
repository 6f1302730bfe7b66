"""The share of the level's sigma that a feed's losses added: a shadow of the filter, started the first
time a bridge owes something (:mod:`.bridge`), stepped on the same readings without what the bridges
owed; ``1 - sigma_shadow / sigma`` for beta and gamma goes into the JSON's ``feed.samples.sigma_share``.
A clean stream never starts it: its results are what they were.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sdins.protocol.errors import FilterError

from .body import body_sigma
from .closer import Context
from .filters import OneRunFilter
from .model import BETA, DRIFT, GAMMA, THETA
from .results import EpochResult

FloatArray = NDArray[np.floating[Any]]


class LossShadow:
    """The filter as if no loss had been charged (module docstring)."""

    def __init__(self) -> None:
        self.filter: OneRunFilter | None = None

    def start(self, filt: OneRunFilter) -> None:
        """A bridge owes the open epoch something: the shadow starts as ``filt`` is now (once)."""
        if self.filter is None:
            self.filter = copy.deepcopy(filt)

    def fed_back(self) -> None:
        """The filter's tilt and drift were fed back into the strapdown: the shadow's too."""
        if self.filter is not None:
            self.filter.zero_states(THETA)
            self.filter.zero_states(DRIFT)

    def share(
        self,
        result: EpochResult,
        m: FloatArray,
        updated: bool,
        extras: tuple[FloatArray | None, FloatArray | None],
        mat_12: FloatArray,
        ctx: Context,
    ) -> None:
        """The epoch's step for the shadow (the reading ``m``, and ``extras``: what is owed other than
        the bridges'), and the share of the sigma into ``result.feed["samples"]``."""
        shadow = self.filter
        if shadow is None:
            return
        q_extra, r_extra = extras
        try:
            est = shadow.step(m, q_extra, r_extra) if updated else shadow.predict(q_extra)
        except FilterError:  # (a shadow gone non-finite says nothing: it is let go)
            self.filter = None
            return
        sigma = body_sigma(est.x, est.P, mat_12)
        for floor in (ctx.tilt_floor_rad, ctx.level_floor_rad):
            if floor > 0.0:
                sigma = np.hypot(sigma, floor)
        if result.feed is not None and "samples" in result.feed:
            with_loss = result.sigma_body_rad
            result.feed["samples"]["sigma_share"] = {
                name: round(max(0.0, 1.0 - float(sigma[i] / with_loss[i])), 4) if with_loss[i] > 0 else 0.0
                for i, name in ((BETA, "beta"), (GAMMA, "gamma"))
            }
