"""filter_service.front_native: the contract's own frames behind the same ``FrontEnd`` interface as a feed
profile's. The service's IMU front end is it when no feed is given; it takes the IMU's frames by ID,
reads each through the contract's E2E check (a repeat is not used, a corrupted one refused), and pairs
what passed into samples. A loop written against the interface alone gets the same samples from it as
from a feed's front end gets from the same pad."""

from __future__ import annotations

import dataclasses
from typing import Any

import can
import numpy as np

from sdins.emulator.frames import FrameSource
from sdins.emulator.scenario import load_scenario
from sdins.filter_service.feed_setup import FeedSetup, feed_filter_config
from sdins.filter_service.front_end import FrontEnd
from sdins.filter_service.front_native import IMU_MESSAGES, NativeFront
from sdins.filter_service.samples import Sample
from sdins.filter_service.service import ErectionService
from sdins.protocol.codec import Codec
from sdins.protocol.feeds import load_profile
from sdins.protocol.receive import ReceiveClassifier
from sdins.protocol.units import GRAVITY_MPS2


def _frames(n: int, feed: Any = None, seed: int = 4) -> list[can.Message]:
    sc = load_scenario("pad-default")
    if feed is not None:
        sc = dataclasses.replace(sc, rate_hz=1.0 / feed.period_s)
    out = []
    for fr in FrameSource(sc, Codec.load(), seed, feed=feed).next(n):
        m = can.Message(arbitration_id=fr.arbitration_id, data=fr.data, is_extended_id=fr.extended)
        m.timestamp = (fr.k + 1) * sc.period_s
        out.append(m)
    return out


def _samples_through(front: FrontEnd[Any], items: list[can.Message]) -> tuple[list[Sample], int, int]:
    """A loop that knows the interface and nothing else: (samples, frames, refused)."""
    samples: list[Sample] = []
    frames = refused = 0
    for item in items:
        if not front.takes(item):
            continue
        r = front.read(item)
        frames, refused = frames + r.frames, refused + r.refused
        samples += front.samples(r.readings)
    return samples + front.flush_readings() + front.flush_losses(), frames, refused


def _native() -> tuple[NativeFront, list[str]]:
    codec = Codec.load()
    told: list[str] = []
    front = NativeFront.from_codec(codec, None, 1.0, 5.0, ReceiveClassifier(codec), lambda: told.append("refused"))
    return front, told


def test_the_service_s_imu_front_end_is_the_contract_s_own_without_a_feed() -> None:
    service = ErectionService()
    assert service.imu is service.native and service.front is None
    p = load_profile("j1939")
    fed = ErectionService(feed_filter_config(p), feed=FeedSetup(p))
    assert fed.imu is fed.front and fed.imu is not fed.native


def test_it_takes_the_imu_s_frames_and_no_other_of_the_contract() -> None:
    codec = Codec.load()
    front, _ = _native()
    imu = {codec[n].frame_id for n in IMU_MESSAGES}
    frames = _frames(30)
    for m in frames:
        assert front.takes(m) == (m.arbitration_id in imu), f"0x{m.arbitration_id:03X}"
    assert {m.arbitration_id for m in frames} - imu, "the emulator's truth frames are among them"
    assert not front.takes(codec.encode_frame("ERECT_Control", {"Command": 1}, counter=0))
    assert not front.takes((0.0, b"\x00"))  # (a serial line's read is no frame of the contract's)


def test_through_the_interface_alone_its_samples_are_those_the_service_runs_on() -> None:
    """100 samples of the pad: the interface's loop gives one sample each, in order, and the service fed
    the same frames closes its epochs on them (so the loop and the service read alike)."""
    frames = _frames(100)
    front, told = _native()
    samples, n_frames, refused = _samples_through(front, frames)
    assert [s.index for s in samples] == list(range(100))
    assert refused == 0 and not told and n_frames == sum(front.takes(m) for m in frames)
    service = ErectionService()
    results = [r for m in frames for r in service.handle(m)] + service.finish()
    assert service.n_samples == 100 and len(results) == 1  # (100 samples at 100 Hz: one 1 s epoch)


def test_a_corrupted_frame_is_refused_a_repeat_is_not_used_and_neither_costs_the_next() -> None:
    frames = [m for m in _frames(3) if m.arbitration_id == Codec.load()["IMU_DeltaVelocity"].frame_id]
    front, _ = _native()
    first = front.read(frames[0])
    assert first.frames == 1 and first.refused == 0 and first.readings[0][0] == "IMU_DeltaVelocity"
    again = front.read(frames[0])  # (the same frame twice: E2E's counter has not moved)
    assert again.frames == 1 and again.refused == 0 and again.readings == []
    bad = bytearray(frames[1].data)
    bad[0] ^= 0xFF  # (the CRC no longer matches)
    corrupted = can.Message(arbitration_id=frames[1].arbitration_id, data=bytes(bad), is_extended_id=False)
    got = front.read(corrupted)
    assert got.refused == 1 and got.readings == []
    assert front.read(frames[2]).readings, "the frame after a refused one is read"


def test_an_imu_status_it_cannot_use_is_told_to_the_service_once_by_kind() -> None:
    codec = Codec.load()
    front, told = _native()
    values = {"SampleIndex": 0, "SamplePeriod": 0.003, "Fault": 0, "GyroSaturated": 0, "AccelSaturated": 0}
    r = front.read(codec.encode_frame("IMU_Status", {**values, "Restarted": 0}, counter=0))
    assert r.refused == 0 and len(r.readings) == 1  # (E2E passed: its content is judged when paired)
    assert front.samples(r.readings) == [] and told == ["refused"]
    assert front.status_problems == {"period_not_dividing": 1}


def test_a_feed_s_front_end_and_the_contract_s_give_the_loop_samples_alike() -> None:
    """The same loop over a J1939 feed's frames (its front end from the registry): samples 0.. in order
    too, each with the sensor's velocity increments in body axes (finite, gravity's size)."""
    p = load_profile("j1939")
    fed = ErectionService(feed_filter_config(p), feed=FeedSetup(p))
    assert fed.front is not None
    samples, n_frames, refused = _samples_through(fed.front, _frames(200, feed=p))
    assert refused == 0 and n_frames == 400  # (two frames a sample)
    assert [s.index for s in samples] == list(range(len(samples))) and len(samples) >= 199
    dv = np.array([s.dv for s in samples])
    # the specific force over a sample, g T (the pad nearly still: its sway is mm/s), within the 1 % a
    # velocity count's rounding (1e-4 m/s of 0.098) and the sway's increments leave
    g_t = GRAVITY_MPS2 * p.period_s
    assert np.all(np.isfinite(dv)) and abs(float(np.median(np.linalg.norm(dv, axis=1))) - g_t) < 0.01 * g_t


def test_the_stale_input_check_counts_samples_not_frames() -> None:
    """Frames that pass E2E but give the filter no sample (an ``IMU_Status`` with another period,
    refused) are no input: the stale-input check says so ``stale_s`` after the last sample."""
    codec = Codec.load()
    service = ErectionService()
    stale_s = service.settings.stale_s
    frames = _frames(100)  # 1 s at 100 Hz
    for m in frames:
        service.handle(m)
    last = service._last_sample_time
    assert last is not None
    counter = 0
    for k in range(100, 200):  # 1 s more: a status frame each period, the stream's period doubled
        status = {"SampleIndex": k, "SamplePeriod": 0.02, "Restarted": 0, "Fault": 0}
        m = codec.encode_frame("IMU_Status", status | {"AccelSaturated": 0, "GyroSaturated": 0}, counter=counter)
        m.timestamp = (k + 1) * 0.01
        counter = (counter + 1) % 15  # (the alive counter: 0..14)
        service.handle(m)
    assert service.native.status_problems["period_changed"] > 50, service.native.status_problems
    assert service._last_sample_time == last, "no sample came after the last of the stream"
    now = 2.0
    assert now - last > stale_s, "the test runs longer than the check's time"
    assert service.tick(now), "the state changed"
    assert "stale_input" in service.faults, service.faults
