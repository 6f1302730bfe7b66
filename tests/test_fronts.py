"""filter_service.fronts: a feed profile's front end found by the link it names; a new front end is a
class meeting ``FrontEnd`` and one registry entry, and the service needs no change to read it: a CAN
front end of the test's own, and one for a made-up link that is no CAN bus at all."""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest
from acme_imu import USER_DBC, USER_PROFILE

from sdins.emulator.frames import FrameSource
from sdins.emulator.scenario import load_scenario
from sdins.filter_service import fronts
from sdins.filter_service.feed import FeedSampler
from sdins.filter_service.feed_setup import FeedSetup, feed_filter_config
from sdins.filter_service.front_end import Read
from sdins.filter_service.front_feed import CanFeedFront
from sdins.filter_service.links import ItemListener, link_of
from sdins.filter_service.live import End, run_live
from sdins.filter_service.samples import Sample
from sdins.filter_service.service import ErectionService
from sdins.filter_service.sink import Recorder
from sdins.protocol.codec import Codec
from sdins.protocol.feeds import FeedDecoder, Reading, load_profile
from sdins.protocol.units import RAD_TO_ARCSEC
from sdins.tools.harness import run_scenario


class TappedFront(CanFeedFront):
    """A front end of the test's own: the CAN profile's, keeping every frame it was given."""

    def __init__(self, setup: FeedSetup, native_ids: set[int]) -> None:
        super().__init__(setup, native_ids)
        self.tapped: list[can.Message] = []

    def read(self, item: object) -> Read:
        assert isinstance(item, can.Message)
        self.tapped.append(item)
        return super().read(item)


@pytest.fixture
def tap_link() -> Iterator[str]:
    """The link 'can-tap' registered for the test (and removed after it)."""
    fronts.register_front_end("can-tap", TappedFront)
    try:
        yield "can-tap"
    finally:
        del fronts.FRONT_ENDS["can-tap"]


def _acme(tmp_path: Path, link: str | None) -> Path:
    (tmp_path / "acme.dbc").write_text(USER_DBC)
    text = USER_PROFILE if link is None else f'link = "{link}"\n' + USER_PROFILE
    (tmp_path / "acme.toml").write_text(text)
    return tmp_path / "acme.toml"


def test_a_profile_names_the_can_link_by_default(tmp_path: Path) -> None:
    p = load_profile(_acme(tmp_path, None))
    assert p.link == "can"
    assert type(ErectionService(feed_filter_config(p), feed=FeedSetup(p)).front) is CanFeedFront


def test_a_link_with_no_front_end_is_refused_naming_both(tmp_path: Path) -> None:
    p = load_profile(_acme(tmp_path, "rs-485"))
    with pytest.raises(ValueError, match=r"'acme': no front end reads link 'rs-485' \(registered: can, serial\)"):
        ErectionService(feed_filter_config(p), feed=FeedSetup(p))


@pytest.mark.parametrize("link", ["CAN", "", "can bus"])
def test_a_link_that_is_no_name_is_refused_with_the_key(tmp_path: Path, link: str) -> None:
    with pytest.raises(ValueError, match=r"acme.*link.*lowercase name"):
        load_profile(_acme(tmp_path, link))


def test_registering_a_link_twice_or_a_bad_name_is_refused() -> None:
    with pytest.raises(ValueError, match="has a front end already"):
        fronts.register_front_end("can", CanFeedFront)
    with pytest.raises(ValueError, match="lowercase name"):
        fronts.register_front_end("Serial", CanFeedFront)


def test_a_front_end_registered_for_a_new_link_carries_a_whole_run(tmp_path: Path, tap_link: str) -> None:
    """The made-up ACME-1 on the link 'can-tap': the service builds the registered front end, every
    frame of the IMU's goes through it, and the pad levels as on the shipped CAN front end."""
    p = load_profile(_acme(tmp_path, tap_link))
    sc = dataclasses.replace(load_scenario("baseline"), rate_hz=1.0 / p.period_s)
    r = run_scenario(sc, 1, 61, config=feed_filter_config(p), feed=FeedSetup(p), jitter_s=0.002)
    front = r.service.front
    assert isinstance(front, TappedFront)
    ids = {m.frame_id for m in p.db.messages}
    own = sum(1 for m in front.tapped if m.arbitration_id in ids)
    assert own == 2 * 61 * 50  # two frames a sample, 50 Hz, 61 s: all of them through the new front end
    assert r.epochs[-1].feed is not None and r.epochs[-1].feed["frames"]["samples"] == 61 * 50
    e, s = r.errors()[59, 1:], r.sigmas()[59, 1:]
    # the same bound as the CAN front end's end-to-end test (tests/test_feeds.py): 3.5 sigma, 30 arcsec
    assert np.all(np.abs(e) < 3.5 * s), f"beta, gamma error {e * RAD_TO_ARCSEC} vs sigma {s * RAD_TO_ARCSEC}"
    assert np.all(s * RAD_TO_ARCSEC < 30.0) and not r.epochs[-1].faults


@dataclass(frozen=True)
class UdpReading:
    """An item of a made-up link that is no CAN bus: one sample's reading in a UDP datagram of its own."""

    time_s: float
    reading: Reading


class UdpFront:
    """A front end for the link 'acme-udp', written from the interface alone (no class of the service's
    is its base): its items are :class:`UdpReading`, the sampler the service's own."""

    def __init__(self, setup: FeedSetup, native_ids: set[int]) -> None:
        self.setup, self.profile = setup, setup.profile
        self.sampler = FeedSampler(setup.profile, setup.mount)
        self.other_frames = 0
        self.items = 0

    def takes(self, item: object) -> bool:
        return isinstance(item, UdpReading)

    def read(self, item: object) -> Read:
        assert isinstance(item, UdpReading)
        self.items += 1
        return Read([item.reading], 1, 0, item.time_s)

    def samples(self, readings: list[Reading]) -> list[Sample]:
        return self.sampler.add_many(readings)

    def reset(self) -> None:
        self.sampler = FeedSampler(self.profile, self.setup.mount)

    def flush_readings(self) -> list[Sample]:
        return []

    def flush_losses(self) -> list[Sample]:
        return self.sampler.flush()

    def seen(self) -> int:
        return 0

    def line_problem(self, now: float, after_s: float) -> str | None:
        return None

    def no_frames_text(self, received: int) -> str:
        return f"no UDP reading in {received}"

    def summary(self) -> dict[str, Any]:
        return {
            "profile": self.profile.name,
            "link": "acme-udp",
            "items": self.items,
            "samples": dict(self.sampler.stats),
        }


def test_a_front_end_for_a_link_that_is_not_can_carries_a_whole_run_with_no_change_to_the_service(
    tmp_path: Path,
) -> None:
    """The ACME-1's readings as the items of a made-up UDP link, through a front end registered for
    it: the service reads them without knowing the link, and gives the epochs it gives the same
    readings off the CAN bus (the samples are the same: bit for bit)."""
    frames_feed = load_profile(_acme(tmp_path, None))
    p = dataclasses.replace(frames_feed, link="acme-udp")
    sc = dataclasses.replace(load_scenario("pad-default"), rate_hz=1.0 / p.period_s)
    codec = Codec.load()
    msgs = []
    for fr in FrameSource(sc, codec, 3, feed=frames_feed).next(round(31 / p.period_s)):
        m = can.Message(arbitration_id=fr.arbitration_id, data=fr.data, is_extended_id=fr.extended)
        m.timestamp = (fr.k + 1) * p.period_s
        msgs.append(m)
    dec = FeedDecoder(frames_feed)
    readings = [r for m in msgs if dec.message_for(m) is not None for r in dec.feed(m)] + dec.flush()
    fronts.register_front_end("acme-udp", UdpFront)
    try:
        udp = ErectionService(feed_filter_config(p), feed=FeedSetup(p))
        assert isinstance(udp.front, UdpFront)
        got = [e for r in readings for e in udp.handle(UdpReading(r.arrival_s, r))] + udp.finish()
    finally:
        del fronts.FRONT_ENDS["acme-udp"]
    can_service = ErectionService(feed_filter_config(frames_feed), feed=FeedSetup(frames_feed))
    want = [e for m in msgs if dec.message_for(m) is not None for e in can_service.handle(m)] + can_service.finish()
    assert len(got) == len(want) == 31 and udp.front.items == len(readings)
    for a, b in zip(got, want, strict=True):
        assert np.array_equal(a.est_body_rad, b.est_body_rad) and np.array_equal(a.sigma_body_rad, b.sigma_body_rad)
    assert got[-1].feed is not None and got[-1].feed["link"] == "acme-udp"
    with pytest.raises(ValueError, match="no front end takes it"):
        can_service.handle(UdpReading(0.0, readings[0]))


class UdpLink:
    """A made-up link of the test's own (no base class): its reader pushes the :class:`UdpReading` s it
    was given to the listeners on a thread of its own, as a socket's reader would, then reads nothing."""

    def __init__(self, items: list[UdpReading]) -> None:
        self.items = items
        self.closed = 0
        self.recorded: list[float] = []

    def start(self, listeners: Sequence[ItemListener]) -> UdpLink:
        def push() -> None:
            for item in self.items:
                for x in listeners:
                    x.on_item(item)

        self._thread = threading.Thread(target=push, daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 1.0) -> None:
        self._thread.join(timeout)

    def recorder(self, path: str) -> UdpLink.Tape:
        return UdpLink.Tape(self.recorded)

    class Tape:
        def __init__(self, into: list[float]) -> None:
            self.into, self.closed = into, False

        def on_item(self, item: object) -> None:
            assert isinstance(item, UdpReading)
            self.into.append(item.time_s)

        def on_error(self, exc: Exception) -> None:
            raise AssertionError(f"the link reported an error: {exc}")

        def close(self) -> None:
            self.closed = True

    def stats(self) -> dict[str, Any]:
        return {"datagrams": len(self.items)}

    def kernel_drops(self) -> int | None:
        return None

    def close(self) -> None:
        self.closed += 1


def test_a_link_that_is_not_can_runs_live_through_its_front_end_with_no_change_to_the_loop(tmp_path: Path) -> None:
    """The made-up UDP link's items through the live loop (``run_live``, the reader on the link's own
    thread), recorded by the link's own recorder: the epochs are those of the same readings handed to
    the service directly (bit for bit), and the loop ends on the run's last epoch."""
    p = dataclasses.replace(load_profile(_acme(tmp_path, None)), link="acme-udp")
    sc = dataclasses.replace(load_scenario("pad-default"), rate_hz=1.0 / p.period_s)
    codec, frames_feed = Codec.load(), load_profile(_acme(tmp_path, None))
    dec = FeedDecoder(frames_feed)
    t0 = time.time()  # (the readings come now: the loop's stale-input check runs on the host's clock)
    readings = []
    for fr in FrameSource(sc, codec, 3, feed=frames_feed).next(round(12 / p.period_s)):
        m = can.Message(arbitration_id=fr.arbitration_id, data=fr.data, is_extended_id=fr.extended)
        m.timestamp = t0 + (fr.k + 1) * p.period_s
        if dec.message_for(m) is not None:
            readings += dec.feed(m)
    items = [UdpReading(r.arrival_s, r) for r in readings]
    fronts.register_front_end("acme-udp", UdpFront)
    try:
        direct = ErectionService(feed_filter_config(p), feed=FeedSetup(p))
        want = [e for item in items for e in direct.handle(item)]
        recorder = Recorder()
        live = ErectionService(feed_filter_config(p), feed=FeedSetup(p), sinks=[recorder])
        link = UdpLink(items)
        end = run_live(live, link, None, stop=threading.Event(), max_epochs=10, record_input="tape")
    finally:
        del fronts.FRONT_ENDS["acme-udp"]
    assert end.end is End.MAX_EPOCHS and len(want) >= 10, f"{end.end}, {len(want)} epochs handed directly"
    got = recorder.results
    assert len(got) == 10
    for a, b in zip(got, want[:10], strict=True):
        assert np.array_equal(a.est_body_rad, b.est_body_rad) and np.array_equal(a.sigma_body_rad, b.sigma_body_rad)
    assert link.recorded == [i.time_s for i in items[: len(link.recorded)]] and len(link.recorded) >= live.front.items
    assert link.closed == 0  # (the link passed in is the caller's to close)


def test_anything_that_is_no_link_is_refused_naming_what_is() -> None:
    with pytest.raises(TypeError, match="a str is no link: a python-can bus, a SerialReader or a Link"):
        link_of("vcan0")  # type: ignore[arg-type]
