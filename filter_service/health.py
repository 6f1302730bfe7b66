"""What the service says of its input between epochs: the stale-input check, the link's loss, and a
line that is not the feed's (:class:`InputHealth`, the base of :class:`~.service.ErectionService`,
whose state it reads and sets: the faults, the state and why).
"""

from __future__ import annotations

from sdins.protocol.contract import State

from .config import ServiceConfig
from .faults import Fault
from .fronts import FeedFront
from .ledger import EpochLedger


class InputHealth:
    """The input's health between epochs (the module docstring): the service's attributes it reads and
    sets are declared here, and set by :class:`~.service.ErectionService`."""

    settings: ServiceConfig
    front: FeedFront | None
    ledger: EpochLedger
    running: bool
    state: State
    feed_problem: str | None  # why a feed's stream is not taken (FAULT no_feed_frames)
    link_down: str | None  # why the link is down (FAULT link_lost), None while it is up
    no_input_reported: bool  # the stale check said no sample came at all (once)
    _faults: set[Fault]
    _first_tick: float | None
    _last_sample_time: float | None

    # -- time ---------------------------------------------------------------------------------------
    def tick(self, now: float) -> bool:
        """Stale-input check at time ``now`` (the frames' time base); True when the state changed.

        Before any sample came, ``stale_s`` after the first tick without one is a FAULT ``stale_input``
        too (and :attr:`no_input_reported` is set once), so that a service on a silent bus says so.
        """
        if not self.running:
            return False
        if self._last_sample_time is None:
            if self._first_tick is None:
                self._first_tick = now
            if not self.no_input_reported and now - self._first_tick > self.settings.stale_s:
                self.no_input_reported = True
                self.state = State.FAULT
                self._faults.add(Fault.STALE_INPUT)
                seen = 0 if self.front is None else self.front.seen() + self.ledger.counts.frames_total
                if self.front is not None and seen > 0:
                    self._faults.add(Fault.NO_FEED_FRAMES)
                    self.feed_problem = self.front.no_frames_text(seen)
                return True
            return False
        if now - self._last_sample_time > self.settings.stale_s and self.state is not State.FAULT:
            self.state = State.FAULT
            self._faults.add(Fault.STALE_INPUT)
            return True
        return False

    def refuse_line(self, why: str) -> None:
        """The link is not the feed's (:meth:`wrong_line` said why): FAULT ``no_feed_frames``, and the
        run ends without a level (its caller ends it)."""
        self._faults.add(Fault.NO_FEED_FRAMES)
        self.feed_problem = why
        self.state = State.FAULT

    def wrong_line(self, now: float, after_s: float) -> str | None:
        """Why the link is not the feed's (its front end's :meth:`~.front_end.FeedFront.line_problem`:
        a serial line's bytes for ``after_s`` and not one good datagram), or None."""
        return None if self.front is None else self.front.line_problem(now, after_s)

    @property
    def faults(self) -> list[str]:
        """The faults in force: the last epoch's, and those raised between epochs."""
        faults = self._faults | ({Fault.LINK_LOST} if self.link_down is not None else set())
        return sorted(f.value for f in faults)

    def lose_link(self, why: str) -> None:
        """The link is gone (FAULT link_lost until :meth:`restore_link`); the state is kept."""
        self.link_down = why
        self.state = State.FAULT

    def restore_link(self) -> None:
        """The link is back: the next epochs say whether the stream is sound again."""
        self.link_down = None
