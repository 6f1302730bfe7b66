"""What every front end offers the service: a link's items in, timed body-axis samples out.

A link (a CAN bus, a serial line, a recording of either, or a link of a user's own) yields items: CAN
frames, a serial line's reads (:class:`~sdins.protocol.serial.port.Chunk`), or whatever the user's
link carries. The service hands each item to its front end when the front end :meth:`~FrontEnd.takes`
it, and never asks which kind it is: the contract's own (:class:`~.front_native.NativeFront`) or a
feed profile's (a :class:`FeedFront`, found by its link in the registry: :mod:`.fronts`).
"""

from __future__ import annotations

from typing import Generic, NamedTuple, Protocol, TypeVar

from sdins.protocol.feeds.profile import Profile
from sdins.protocol.feeds.reading import Reading
from sdins.protocol.json_types import JsonObject

from .feed import FeedSampler
from .feed_setup import FeedSetup
from .samples import Sample

R = TypeVar("R")  # what a front end reads an item into (a feed's Reading; the contract's frame values)


class Read(NamedTuple, Generic[R]):
    """What one item of its link gave a front end (:meth:`FrontEnd.read`).

    Attributes
    ----------
    readings : list
        What it completed, in order, for :meth:`FrontEnd.samples` (a feed's: Readings, in sensor axes
        and SI).
    frames : int
        The profile's frames (a serial line's datagrams) found in it: the service's ``frames_total``.
    refused : int
        Of them refused (a wrong DLC, CRC, value, a bad checksum): its ``frames_rejected``.
    time_s : float, s
        When it came (the host's clock, or the recording's): a reading's time, for the stale check.

    A named tuple: one is made for every item of a link, on the frame's latency path.
    """

    readings: list[R]
    frames: int = 0
    refused: int = 0
    time_s: float = 0.0


class FrontEnd(Protocol[R]):
    """One IMU's link items in (CAN frames, a serial line's reads, or a link of a user's own), timed
    body-axis samples out: the contract's own (:class:`~.front_native.NativeFront`) or a feed
    profile's (:class:`FeedFront`). The service calls it without knowing which: items it :meth:`takes`
    are :meth:`read` (and counted), and while the service runs what they gave is placed on the time
    base by :meth:`samples`."""

    def takes(self, item: object) -> bool:
        """True for an item this front end reads (a CAN feed's: not the contract's own IDs)."""
        ...

    def read(self, item: object) -> Read[R]:
        """One item: what it completed, and what it held of the profile's frames."""
        ...

    def samples(self, readings: list[R]) -> list[Sample]:
        """What items gave, on the IMU's time base (a sample with something lost, and those after
        it, once bridged)."""
        ...

    def reset(self) -> None:
        """A new stream (RESET): the time base starts again; the counts go on."""
        ...

    def flush_readings(self) -> list[Sample]:
        """The end of the stream: the readings still being assembled."""
        ...

    def flush_losses(self) -> list[Sample]:
        """... then the last losses, found now."""
        ...


class FeedFront(FrontEnd[Reading], Protocol):
    """A feed profile's front end (:class:`~.front_feed.CanFeedFront`, :class:`~.front_serial.SerialFeedFront`,
    or a user's, registered for its link in :mod:`.fronts`): its items read into
    :class:`~sdins.protocol.feeds.reading.Reading` s, placed by a :class:`~.feed.FeedSampler`,
    levelled coarsely before the fine filter starts."""

    setup: FeedSetup
    sampler: FeedSampler  # the samples' time base (the coarse levelling reads how they round)
    other_frames: int  # frames of other nodes: counted, never a fault

    @property
    def profile(self) -> Profile:
        """The profile it reads (of its own link's kind)."""
        ...

    def seen(self) -> int:
        """What came on its link that is not the profile's frames (other nodes' frames, a line's
        bytes): with the frames, what came at all; a feed with none of its own is FAULT
        no_feed_frames, not stale_input."""
        ...

    def line_problem(self, now: float, after_s: float) -> str | None:
        """Why the link is not the feed's once things came for ``after_s`` and none was its (a wrong
        baud rate, profile or rate), or None."""
        ...

    def no_frames_text(self, received: int) -> str:
        """Why no sample came although ``received`` frames did (FAULT no_feed_frames)."""
        ...

    def summary(self) -> JsonObject:
        """The front end's part of the JSON's ``feed``."""
        ...


class Decoder(Protocol):
    """What a feed front end's decoder gives at the stream's end: the readings it still assembles."""

    def flush(self) -> list[Reading]: ...


D = TypeVar("D", bound=Decoder)


class SampledFront(Generic[D]):
    """What a feed profile's front ends share (CAN, serial): their ``decoder``'s readings placed on
    the ``sampler``'s time base, and the stream's end. Each sets both and its own profile."""

    setup: FeedSetup
    decoder: D
    sampler: FeedSampler

    def samples(self, readings: list[Reading]) -> list[Sample]:
        """The readings on the IMU's time base (an imputed sample first where some were lost)."""
        return self.sampler.add_many(readings)

    def reset(self) -> None:
        """A new stream (RESET): the time base starts again; the counts go on."""
        self.sampler = FeedSampler(self.sampler.profile, self.setup.mount)

    def flush_readings(self) -> list[Sample]:
        """The end of the stream: the readings still being assembled, as far as they came."""
        return self.samples(self.decoder.flush())

    def flush_losses(self) -> list[Sample]:
        """... then the last losses, found now (an arrival-timed feed's)."""
        return self.sampler.flush()
