"""A CAN feed profile's front end: one IMU's frames in, timed body-axis samples out.

A front end turns what the link carries into :class:`~.pairing.Sample` s (body axes, with their
durations and their losses counted): here the frames of a feed profile (:mod:`sdins.protocol.feeds`),
judged and grouped by its :class:`~sdins.protocol.feeds.FeedDecoder`, placed on the IMU's time base by
a :class:`~.feed.FeedSampler`. Every frame is counted once: the profile's (read or refused, by kind in
the decoder's counts) or another node's (``other_frames``). The service owns what comes after: the
coarse levelling, the strapdown and the epochs.
"""

from __future__ import annotations

from typing import Any

import can
from can.typechecking import CanFilter

from sdins.protocol.feeds import FeedDecoder, FeedProfile
from sdins.protocol.json_types import JsonObject

from .feed import FeedSampler
from .feed_setup import FeedSetup
from .front_end import Read, SampledFront


class CanFeedFront(SampledFront[FeedDecoder]):
    """The front end of a CAN feed profile.

    Parameters
    ----------
    setup : FeedSetup
        The profile, its mounting and J1939 source.
    native_ids : set of int
        The contract's 11-bit IDs (control, the emulator's truth): not the feed's, the service's own.
    """

    def __init__(self, setup: FeedSetup, native_ids: set[int]) -> None:
        if not isinstance(setup.profile, FeedProfile):
            raise ValueError(f"feed profile {setup.profile.name!r} is not a CAN profile (link {setup.profile.link!r})")
        self.setup = setup
        self.profile: FeedProfile = setup.profile
        self.decoder = FeedDecoder(self.profile, setup.j1939_source)
        self.sampler = FeedSampler(self.profile, setup.mount)
        self.other_frames = 0  # frames neither the profile's nor the contract's: counted, never a fault
        self._native_ids = frozenset(native_ids)

    def can_filters(self) -> list[CanFilter]:
        """The profile's frames as python-can receive filters (:meth:`FeedDecoder.can_filters`)."""
        return self.decoder.can_filters()

    def takes(self, item: object) -> bool:
        """True for a CAN frame this front end reads (not one of the contract's 11-bit IDs)."""
        return isinstance(item, can.Message) and (
            bool(item.is_extended_id) or item.arbitration_id not in self._native_ids
        )

    def read(self, item: object) -> Read:
        """One frame: the readings it completed; refused when it was the profile's own frame and not
        taken (a wrong DLC, CRC, source or value; the decoder counts why)."""
        assert isinstance(item, can.Message)
        before = self.decoder.counts["frames"]
        readings = self.decoder.feed(item)
        refused = 0
        if self.decoder.counts["frames"] == before:
            if self.decoder.message_for(item) is None:
                self.other_frames += 1
            else:
                refused = 1
        return Read(readings, 1, refused, float(item.timestamp))

    def seen(self) -> int:
        """Other nodes' frames it was given (its own are the service's ``frames_total``)."""
        return self.other_frames

    def line_problem(self, now: float, after_s: float) -> str | None:
        """None: a CAN bus carries other nodes' frames too, and its own are found by ID."""
        return None

    def no_frames_text(self, received: int) -> str:
        """Why no sample came although ``received`` frames did (FAULT no_feed_frames)."""
        own = {k: v for k, v in self.decoder.counts.items() if k not in ("frames", "unknown_id")}
        why = ", ".join(f"{k} {v}" for k, v in own.items())
        return (
            f"no frame of feed profile {self.profile.name!r} ({', '.join(self.profile.messages)}) in the first "
            f"{received} frames received ({self.other_frames} of other nodes; of its own refused: {why or 'none'})"
        )

    def summary(self) -> JsonObject:
        """The front end's part of the JSON's ``feed``: the frames by kind, the samples' time base, the
        clock, the J1939 source locked and the frame a sample starts with."""
        out: dict[str, Any] = {
            "profile": self.profile.name,
            "frames": dict(self.decoder.counts),
            "other_frames": self.other_frames,
            "samples": dict(self.sampler.stats) | self.sampler.bridge.summary(),
            "clock": self.sampler.clock_state(),
        }
        if self.decoder.source is not None and self.profile.ids == "j1939":
            out["j1939_source"] = self.decoder.source
        if self.profile.group == "arrival" and len(self.profile.messages) > 1:
            out["leader"] = self.decoder.leader  # the message a sample starts with (None: not learnt yet)
        return out
