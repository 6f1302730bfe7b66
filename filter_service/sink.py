"""Where the service's outputs go, one way: the interface every output implements.

The service pushes each :mod:`~.events` event, in order, to the sinks it was given
(``ErectionService(..., sinks=[...])``, or :meth:`~.service.ErectionService.attach` for one made after
it) and never reads from them; a sink never reads the service back (each event carries what it needs).
The CAN frames, the JSON lines, rerun, the status line and the monitor are sinks (:mod:`.outputs`);
so is a test's :class:`Recorder`.

>>> import numpy as np
>>> from .events import EstimateReady
>>> rec = Recorder()
>>> rec.on_event(EstimateReady(0, np.zeros(3), 1.0))
>>> [type(e).__name__ for e in rec.events], rec.results
(['EstimateReady'], [])
"""

from __future__ import annotations

from typing import Protocol

from .events import EpochClosed, EstimateReady, Event, ServiceEvent
from .results import EpochResult


class Sink(Protocol):
    """One of the service's outputs."""

    def on_event(self, event: Event) -> None:
        """One event, in the order the service found it (:mod:`.events`). It must not raise for an
        output's own trouble (a full bus, a closed viewer): it counts or logs it."""
        ...


class Recorder:
    """A sink that keeps every event, in order (a test's, a benchmark's, a library user's)."""

    def __init__(self) -> None:
        self.events: list[Event] = []

    def on_event(self, event: Event) -> None:
        self.events.append(event)

    @property
    def results(self) -> list[EpochResult]:
        """The epochs closed, in order."""
        return [e.result for e in self.events if isinstance(e, EpochClosed)]

    @property
    def estimates(self) -> list[EstimateReady]:
        """The estimates, in order."""
        return [e for e in self.events if isinstance(e, EstimateReady)]

    @property
    def said(self) -> list[ServiceEvent]:
        """The events between epochs, in order."""
        return [e for e in self.events if isinstance(e, ServiceEvent)]
