"""The front ends of feed profiles by the link they read: the registry.

A feed profile names the link its IMU speaks (``link = "can"`` by default; ``link = "serial"``: a
serial IMU's datagrams, the line's reads as :class:`~sdins.protocol.serial.port.Chunk` items). The
service asks :func:`front_end` for the profile's front end and never names a class: a new kind of IMU
(or link) is a new module whose class meets :class:`~.front_end.FeedFront`, and one
:func:`register_front_end` call.

>>> sorted(FRONT_ENDS)
['can', 'serial']
"""

from __future__ import annotations

from collections.abc import Callable

from sdins.protocol.feeds.names import is_link_name

from .feed_setup import FeedSetup
from .front_end import FeedFront, FrontEnd, Read
from .front_feed import CanFeedFront
from .front_serial import SerialFeedFront

__all__ = ["FRONT_ENDS", "FeedFront", "FrontEnd", "FrontFactory", "Read", "front_end", "register_front_end"]


#: ``factory(setup, native_ids) -> FeedFront`` by the link a profile names (``native_ids``: the
#: contract's 11-bit IDs, the service's own on a shared bus).
FrontFactory = Callable[[FeedSetup, set[int]], FeedFront]
FRONT_ENDS: dict[str, FrontFactory] = {"can": CanFeedFront, "serial": SerialFeedFront}


def register_front_end(link: str, factory: FrontFactory) -> None:
    """Add the front end of the profiles that name ``link`` (ValueError if one is registered)."""
    if not is_link_name(link):
        raise ValueError(f"a link is a lowercase name (letters, digits, '-'), got {link!r}")
    if link in FRONT_ENDS:
        raise ValueError(f"link {link!r} has a front end already ({FRONT_ENDS[link]!r})")
    FRONT_ENDS[link] = factory


def front_end(setup: FeedSetup, native_ids: set[int]) -> FeedFront:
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
