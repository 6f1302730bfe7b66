"""The front ends of feed profiles: what every one offers the service, and the registry by link.

A feed profile names the link its IMU speaks (``link = "can"`` by default; ``link = "serial"``: a
serial IMU's datagrams, whose front end also takes the line's bytes,
:meth:`~.front_serial.SerialFeedFront.chunk`). The service asks :func:`front_end` for the profile's
front end and never names a class:
a new kind of IMU is a new module whose class meets :class:`FrontEnd`, and one
:func:`register_front_end` call.

>>> sorted(FRONT_ENDS)
['can', 'serial']
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import can

from sdins.protocol.feeds import Reading
from sdins.protocol.feeds.names import is_link_name
from sdins.protocol.feeds.profile import Profile

from .feed import FeedSampler
from .feed_setup import FeedSetup
from .front_feed import CanFeedFront
from .front_serial import SerialFeedFront
from .samples import Sample


class FrontEnd(Protocol):
    """One IMU's frames in, timed body-axis samples out (:class:`~.front_feed.CanFeedFront`)."""

    setup: FeedSetup
    sampler: FeedSampler  # the samples' time base (the coarse levelling reads how they round)
    other_frames: int  # frames of other nodes: counted, never a fault

    @property
    def profile(self) -> Profile:
        """The profile it reads (of its own link's kind)."""
        ...

    def takes(self, msg: can.Message) -> bool:
        """True for a frame this front end reads (the contract's own IDs are the service's)."""
        ...

    def reset(self) -> None:
        """A new stream (RESET): the time base starts again; the counts go on."""
        ...

    def frame(self, msg: can.Message) -> tuple[list[Reading], bool]:
        """One frame: the readings it completed, and True when it was this IMU's frame refused."""
        ...

    def samples(self, readings: list[Reading]) -> list[Sample]:
        """The readings on the IMU's time base (an imputed sample first where some were lost)."""
        ...

    def flush_readings(self) -> list[Sample]:
        """The end of the stream: the readings still being assembled."""
        ...

    def flush_losses(self) -> list[Sample]:
        """... then the last losses, found now."""
        ...

    def no_frames_text(self, received: int) -> str:
        """Why no sample came although ``received`` frames did (FAULT no_feed_frames)."""
        ...

    def summary(self) -> dict[str, Any]:
        """The front end's part of the JSON's ``feed``."""
        ...


#: ``factory(setup, native_ids) -> FrontEnd`` by the link a profile names (``native_ids``: the
#: contract's 11-bit IDs, the service's own on a shared bus).
FrontFactory = Callable[[FeedSetup, set[int]], FrontEnd]
FRONT_ENDS: dict[str, FrontFactory] = {"can": CanFeedFront, "serial": SerialFeedFront}


def register_front_end(link: str, factory: FrontFactory) -> None:
    """Add the front end of the profiles that name ``link`` (ValueError if one is registered)."""
    if not is_link_name(link):
        raise ValueError(f"a link is a lowercase name (letters, digits, '-'), got {link!r}")
    if link in FRONT_ENDS:
        raise ValueError(f"link {link!r} has a front end already ({FRONT_ENDS[link]!r})")
    FRONT_ENDS[link] = factory


def front_end(setup: FeedSetup, native_ids: set[int]) -> FrontEnd:
    """The front end of ``setup``'s profile, by the link it names.

    Raises
    ------
    ValueError
        When no front end is registered for the link.
    """
    link = setup.profile.link
    factory = FRONT_ENDS.get(link)
    if factory is None:
        raise ValueError(
            f"feed profile {setup.profile.name!r}: no front end reads link {link!r} "
            f"(registered: {', '.join(sorted(FRONT_ENDS))})"
        )
    return factory(setup, native_ids)
