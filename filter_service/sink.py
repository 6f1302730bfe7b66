"""Where the service's outputs go, one way: the interface the run loops' outputs implement.

The service pushes to its sink and never reads from it: an epoch's estimate as soon as the filter
has the mean (before the sigma, the faults and the rest of the epoch), and the events it finds between
epochs. The epochs' results are what :meth:`~.service.ErectionService.handle` returns; the sink's
owner sends them on (their frames encoded by :class:`~.results.ErectFrames`).
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.floating[Any]]


class Sink(Protocol):
    """The service's outputs (``outputs.Outputs``; a test's recorder)."""

    def estimate(self, epoch: int, est_body_rad: FloatArray) -> None:
        """Epoch ``epoch``'s estimate of the body's angles (alpha, beta, gamma), rad, at once."""
        ...

    def event(self, kind: str, detail: str) -> None:
        """A state change found between epochs (a feed's window it cannot level): its kind and a sentence."""
        ...
