"""A serial profile's front end: a serial IMU's bytes in, timed body-axis samples out.

The bytes of each read (whatever the port had) go to the profile's
:class:`~sdins.protocol.serial.codec.SerialDecoder`, which finds the datagrams by their header and
checksum and counts every other byte by kind; the readings take the same
:class:`~.feed.FeedSampler` as a CAN feed's (the datagram counter where the profile has one, the
arrival clock otherwise), so a serial IMU is levelled, erected and reported as a CAN one is. A CAN
frame is never this front end's: on a serial link there are none.

In the service's counts a datagram is a frame: ``frames_total`` counts the datagrams found (good or
with a bad checksum), ``frames_rejected`` those with a bad checksum and those refused for their
content (an invalid status on both groups, a value beyond the profile's limits).
"""

from __future__ import annotations

from sdins.protocol.json_types import JsonObject
from sdins.protocol.serial.codec import SerialDecoder
from sdins.protocol.serial.profile import SerialProfile

from .feed import FeedSampler
from .feed_setup import FeedSetup
from .front_end import Read, SampledFront


class SerialFeedFront(SampledFront[SerialDecoder]):
    """The front end of a serial feed profile.

    Parameters
    ----------
    setup : FeedSetup
        The profile (a :class:`~sdins.protocol.serial.profile.SerialProfile`) and its mounting.
    native_ids : set of int
        Unused (a serial line carries no contract frames).
    """

    def __init__(self, setup: FeedSetup, native_ids: set[int]) -> None:
        if not isinstance(setup.profile, SerialProfile):
            p = setup.profile
            raise ValueError(f"feed profile {p.name!r} is not a serial profile (link {p.link!r})")
        self.setup = setup
        self.profile: SerialProfile = setup.profile
        self.decoder = SerialDecoder(self.profile)
        self.sampler = FeedSampler(self.profile, setup.mount)
        self.other_frames = 0  # (no other node on a serial line)
        self.bytes = 0  # the line's bytes read
        self.first_s: float | None = None  # when the first came (s, the reads' time)

    def takes(self, item: object) -> bool:
        """True for a read of the line (a :class:`~sdins.protocol.serial.port.Chunk`, or a
        ``(time, bytes)`` pair); a CAN frame never is (a serial line carries none)."""
        return isinstance(item, tuple) and len(item) == 2 and isinstance(item[1], bytes | bytearray | memoryview)

    def read(self, item: object) -> Read:
        """One read's bytes (module docstring): the readings they completed, the datagrams found
        (checked or not) and those refused."""
        assert isinstance(item, tuple)
        t, data = float(item[0]), item[1]
        if not self.bytes and data:
            self.first_s = t
        self.bytes += len(data)
        c = self.decoder.counts
        found0 = c["datagrams"] + c["bad_checksum"]
        refused0 = c["bad_checksum"] + c["datagrams"] - c["samples"]
        readings = self.decoder.feed(data, t)
        found = c["datagrams"] + c["bad_checksum"] - found0
        refused = c["bad_checksum"] + c["datagrams"] - c["samples"] - refused0
        return Read(readings, found, refused, t)

    def seen(self) -> int:
        """The line's bytes so far (its datagrams are the service's ``frames_total``)."""
        return self.bytes

    def line_problem(self, now: float, after_s: float) -> str | None:
        """Why the line is not the feed's: bytes came for ``after_s`` since the first, and not one good
        datagram (a wrong baud rate, profile or rate looks like this), or the datagrams' counter says
        the unit runs at another rate than the profile's (``--rate``); None otherwise."""
        found = self.decoder.rate_found()
        if found is not None:
            rate, step, want = found
            field = self.decoder.clock.field if self.decoder.clock is not None else "clock"
            return (
                f"the datagrams of serial profile {self.profile.name!r} come at {rate:g} Hz, not the "
                f"{self.profile.rate_hz:g} Hz of --rate: their {field} steps by {step}, "
                f"not {want} (give --rate {rate:g})"
            )
        if self.first_s is None or now - self.first_s < after_s or self.decoder.counts["datagrams"]:
            return None
        return self.no_frames_text(0)

    def no_frames_text(self, received: int) -> str:
        """Why no sample came although ``received`` datagrams (or none) did (FAULT no_feed_frames)."""
        c = self.decoder.counts
        seen = ", ".join(f"{k} {v}" for k, v in sorted(c.items()) if v) or "nothing"
        return (
            f"no datagram of serial profile {self.profile.name!r} (header {self.profile.layout.header.hex()}, "
            f"{self.profile.layout.length} bytes) in what came: {seen} (a wrong --feed, --rate or baud rate?)"
        )

    def summary(self) -> JsonObject:
        """The front end's part of the JSON's ``feed``: the bytes and datagrams by kind, the samples'
        time base and the clock."""
        return {
            "profile": self.profile.name,
            "link": "serial",
            "frames": dict(self.decoder.counts),
            "other_frames": 0,
            "samples": dict(self.sampler.stats) | self.sampler.bridge.summary(),
            "clock": self.sampler.clock_state(),
        }
