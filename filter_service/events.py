"""What the service tells its sinks, in the order it happens: one typed event each.

An epoch gives two: :class:`EstimateReady` as soon as the filter has the mean (before the sigma, the
faults and the rest of the epoch: the estimate's latency is the filter's, not the close's), then
:class:`EpochClosed` with the whole :class:`~.results.EpochResult`. Between epochs, a
:class:`ServiceEvent` says what changed (a command obeyed or refused, a lost link, no input, a feed's
window it cannot level). Each event carries what a sink needs, so that no sink reads the service back.

>>> import numpy as np
>>> from sdins.protocol.contract import State
>>> e = ServiceEvent("control", "START obeyed", State.ALIGNING, ("link_lost",), {"OK": 3}, epochs=0, time_s=1.5)
>>> e.kind, e.state.name, e.faults
('control', 'ALIGNING', ('link_lost',))
>>> EstimateReady(4, np.zeros(3), None).epoch
4
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sdins.protocol.contract import State
from sdins.protocol.json_types import JsonObject

from .results import EpochResult

FloatArray = NDArray[np.floating[Any]]

__all__ = ["EpochClosed", "EstimateReady", "Event", "ServiceEvent"]


@dataclass(frozen=True)
class EstimateReady:
    """An epoch's estimate of the body's angles, the moment the filter has its mean.

    Attributes
    ----------
    epoch : int
    est_body_rad : ndarray, shape (3,), rad
        The body's angles (alpha, beta, gamma).
    sample_time_s : float or None, s
        When the epoch's closing sample arrived (its frame's or read's time stamp, the host's clock;
        None when no sample of the epoch arrived): the estimate's latency is measured from it.
    """

    epoch: int
    est_body_rad: FloatArray
    sample_time_s: float | None


@dataclass(frozen=True)
class EpochClosed:
    """An epoch closed: its result, sigma, faults, state and counts (the truth scored into it)."""

    result: EpochResult

    @cached_property
    def _json(self) -> JsonObject:
        return self.result.to_json()  # (once, however many sinks write it)

    def record(self, link: JsonObject | None = None) -> JsonObject:
        """The epoch's JSON line (:meth:`~.results.EpochResult.to_json`), built once for every sink that
        writes it, with the link's counts (``"link"``) where the sink has them; a new dict each call."""
        out = dict(self._json)
        if link is not None:
            out["link"] = link
        return out


@dataclass(frozen=True)
class ServiceEvent:
    """A state change between epochs.

    Attributes
    ----------
    kind : str
        ``control``, ``control_refused``, ``link_lost``, ``link_restored``, ``stale_input``,
        ``no_feed_frames``, ``coarse_level``, ``bus_off``.
    detail : str
        A sentence that says what happened.
    state : State
        The service's state after it.
    faults : tuple of str
        The faults in force after it.
    frames : dict of str to int
        The receiver's counts by class, as of now.
    epochs : int
        Epochs closed so far.
    time_s : float, s
        When it was said (the host's clock, Unix time).
    """

    kind: str
    detail: str
    state: State
    faults: tuple[str, ...]
    frames: dict[str, int]
    epochs: int
    time_s: float


#: Everything a sink is given.
Event = EstimateReady | EpochClosed | ServiceEvent
