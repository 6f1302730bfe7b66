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

import time
from typing import TYPE_CHECKING, Protocol

from sdins.protocol.contract import State
from sdins.protocol.receive import ReceiveClassifier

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


class EventRoute:
    """The service's side of the route out (a base of :class:`~.service.ErectionService`): its sinks,
    the events pushed to them in order, and the run's last epoch. The service's attributes it reads
    are declared here, and set by the service."""

    sinks: list[Sink]
    max_epochs: int | None  # the run's last epoch (None: no last)
    epochs_closed: int  # epochs closed (and sent to the sinks) since the service was made
    events: list[tuple[str, str]]  # (kind, text) found between epochs: every one, in order
    rx: ReceiveClassifier
    state: State

    if TYPE_CHECKING:  # (a declaration for the type checker: the service's is InputHealth's property)

        @property
        def faults(self) -> list[str]: ...

    def attach(self, sink: Sink) -> None:
        """One more output: it is given every event from now on (none from before)."""
        self.sinks.append(sink)

    def detach(self, sink: Sink) -> None:
        """An output given nothing more (ValueError if it was not attached)."""
        self.sinks.remove(sink)

    def _emit(self, event: Event) -> None:
        for sink in self.sinks:
            sink.on_event(event)

    @property
    def done(self) -> bool:
        """True once :attr:`max_epochs` epochs closed: items and the stream's end are left alone."""
        return self.max_epochs is not None and self.epochs_closed >= self.max_epochs

    def _closed(self, result: EpochResult) -> None:
        """An epoch closed and scored: counted, and to the sinks."""
        self.epochs_closed += 1
        self._emit(EpochClosed(result))

    def report(self, kind: str, detail: str) -> None:
        """A state change found between epochs (by the service, or by its run loop: a lost link, no
        input): kept in :attr:`events`, and to the sinks as a :class:`~.events.ServiceEvent`."""
        self.events.append((kind, detail))
        frames = self.rx.summary()
        self._emit(ServiceEvent(kind, detail, self.state, tuple(self.faults), frames, self.epochs_closed, time.time()))
