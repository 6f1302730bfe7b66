"""Fuzzing every shipped feed profile's receive path: a clean recording's frames mixed with mutated
frames on the feed's own identifiers (bits flipped, random data), frames of other sources or IDs,
remote frames and wrong lengths.

- 120 s of pad-default through the whole service with a fifth of the frames odd:
  every frame counted in one class, and the level within 3.5 sigma of the clean run's;
- 10^6 frames per profile through the decoder and the sampler: no exception, every frame counted,
  never more samples than the clean stream had, bounded state.

Both behind ``-m slow`` (about 3 min; CI runs them after ``make test``), as the native path's 10^6.
(xsens-mti, no CRC, is the one a fifth of odd frames moves most: within 3.5 sigma at 120 s, not yet
at 60 s, where the level is 5 sigma off its clean run's.)
"""

from __future__ import annotations

import copy
from pathlib import Path

import can
import numpy as np
import pytest
from feed_runs import replay_feed

from sdins.filter_service.feed import FeedSampler
from sdins.filter_service.service import ErectionService
from sdins.protocol.codec import Codec
from sdins.protocol.feeds import SHIPPED, FeedDecoder, load_profile
from sdins.protocol.feeds.decode import FRAME_CLASSES
from sdins.protocol.record import replay
from sdins.tools.cli import main

ODD = 0.2  # of the frames in the service run: odd ones
SECONDS = 120


@pytest.fixture(scope="module")
def clean(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[can.Message]]:
    """Each profile's 120 s of pad-default, recorded (the feed's frames and the emulator's truth)."""
    out = {}
    for profile in SHIPPED:
        blf = tmp_path_factory.mktemp("fuzz") / f"{profile}.blf"
        assert (
            main(
                [
                    "emulate",
                    "--bus",
                    f"virtual:fuzz_{profile}",
                    "--feed",
                    profile,
                    "--scenario",
                    "pad-default",
                    "--seed",
                    "11",
                    "--duration",
                    str(SECONDS),
                    "--fast",
                    "--record",
                    str(blf),
                    "--quiet",
                ]
            )
            == 0
        )
        out[profile] = list(replay(blf))
    return out


def _odd(
    real: can.Message, profile_ids: list[int], sizes: dict[int, int], ext: bool, rng: np.random.Generator, j1939: bool
) -> can.Message:
    """One odd frame of a random kind, modelled on a real one."""
    kind = int(rng.integers(0, 6))
    data = bytearray(real.data)
    if kind == 0:  # a few bits flipped
        for _ in range(int(rng.integers(1, 9))):
            i = int(rng.integers(0, len(data) * 8))
            data[i // 8] ^= 1 << (i % 8)
        return can.Message(arbitration_id=real.arbitration_id, data=bytes(data), is_extended_id=ext)
    if kind == 1:  # random data on one of the feed's own identifiers, of its length
        fid = int(rng.choice(profile_ids))
        return can.Message(arbitration_id=fid, data=rng.bytes(sizes[fid]), is_extended_id=ext)
    if kind == 2:  # another source (J1939) or another node's identifier
        if j1939:
            sa = int(rng.integers(0, 0xFE))
            fid = (real.arbitration_id & ~0xFF) | sa
            return can.Message(arbitration_id=fid, data=rng.bytes(8), is_extended_id=True)
        return can.Message(arbitration_id=int(rng.integers(0, 0x7FF)), data=rng.bytes(8), is_extended_id=False)
    if kind == 3:  # a remote frame on our identifier
        return can.Message(arbitration_id=real.arbitration_id, is_remote_frame=True, dlc=len(data), is_extended_id=ext)
    if kind == 4:  # a wrong length
        n = int(rng.integers(0, 9))
        n = n if n != len(data) else (n + 1) % 9
        return can.Message(arbitration_id=real.arbitration_id, data=rng.bytes(n), is_extended_id=ext)
    return can.Message(arbitration_id=real.arbitration_id, data=rng.bytes(len(data)), is_extended_id=ext)  # junk


def _mixed(frames: list[can.Message], profile: str, share: float, rng: np.random.Generator) -> list[can.Message]:
    """``frames`` with an odd frame after a ``share`` of the feed's, 10 us later."""
    p = load_profile(profile)
    dec = FeedDecoder(p)
    sizes = {m.frame_id: m.length for m in p.db.messages}
    ids = sorted(sizes)
    ext = p.ids != "standard"
    out = []
    for m in frames:
        out.append(m)
        if dec.message_for(m) is not None and rng.uniform() < share / (1.0 - share):
            odd = _odd(m, ids, sizes, ext, rng, p.ids == "j1939")
            odd.timestamp = m.timestamp + 1e-5
            out.append(odd)
    return out


def _service_run(frames: list[can.Message], profile: str, tmp: Path) -> tuple[list[dict], ErectionService]:  # type: ignore[type-arg]
    return replay_feed(frames, profile, tmp / f"{profile}.jsonl")


@pytest.mark.slow
@pytest.mark.parametrize("profile", SHIPPED)
def test_a_fifth_of_odd_frames_leaves_the_level_and_every_frame_is_counted(
    profile: str, clean: dict[str, list[can.Message]], tmp_path: Path, rng: np.random.Generator
) -> None:
    base, svc0 = _service_run(clean[profile], profile, tmp_path)
    frames = _mixed(clean[profile], profile, ODD, rng)
    got, svc = _service_run(frames, profile, tmp_path)
    assert svc.front is not None and svc0.front is not None
    native = set(Codec.load().by_id)  # the contract's: the service's own classifier
    fed = sum(1 for m in frames if m.is_extended_id or m.arbitration_id not in native)
    assert sum(svc.front.decoder.counts[k] for k in FRAME_CLASSES) == fed, svc.front.decoder.counts  # each in one class
    assert svc.rx.total == len(frames) - fed  # and the rest in the contract's classes
    assert len(got) <= len(base) and got[-1]["epoch"] == base[-1]["epoch"] == SECONDS
    for axis in ("beta", "gamma"):
        d = got[-1]["est_arcsec"][axis] - base[-1]["est_arcsec"][axis]
        assert abs(d) < 3.5 * base[-1]["sigma_arcsec"][axis], (profile, axis, d, base[-1]["sigma_arcsec"][axis])
        # junk costs nothing: the sigma within 10 % of the clean run's (a real sample a junk frame took the
        # place of is bridged and charged: a few at most)
        assert got[-1]["sigma_arcsec"][axis] < 1.1 * base[-1]["sigma_arcsec"][axis], (profile, axis)
    print(
        profile,
        "sigma (beta, gamma) clean",
        [round(base[-1]["sigma_arcsec"][a], 2) for a in ("beta", "gamma")],
        "with odd frames",
        [round(got[-1]["sigma_arcsec"][a], 2) for a in ("beta", "gamma")],
        "odd frames:",
        {k: v for k, v in svc.front.decoder.counts.items() if k != "frames"},
        "sampler:",
        dict(svc.front.sampler.stats),
    )


@pytest.mark.slow
@pytest.mark.parametrize("profile", SHIPPED)
def test_1e6_fuzzed_frames_through_each_profiles_decoder(
    profile: str, clean: dict[str, list[can.Message]], rng: np.random.Generator
) -> None:
    """The clean recording's feed frames again and again (each pass later by its length) with 30 % odd
    ones, 10^6 frames in all: each one counted once, no more samples than the clean passes had."""
    p = load_profile(profile)
    dec, sampler = FeedDecoder(p), FeedSampler(p)
    one = [m for m in clean[profile] if dec.message_for(m) is not None]
    span = one[-1].timestamp - one[0].timestamp + p.period_s
    n, passes, samples = 0, 0, 0
    while n < 1_000_000:
        for orig in _mixed(one, profile, 0.3, rng):
            m = copy.copy(orig)  # (the recording's own frames stay as they are)
            m.timestamp = orig.timestamp + passes * span
            for r in dec.feed(m):
                samples += len(sampler.add(r))
            n += 1
        passes += 1
    for r in dec.flush():
        samples += len(sampler.add(r))
    c = dec.counts
    assert sum(c[k] for k in FRAME_CLASSES) == n, c  # every frame in one class
    assert sampler.next_index <= passes * SECONDS / p.period_s + passes, (sampler.next_index, passes)
    assert len(sampler.clock._pending) < 10 * SECONDS / p.period_s and len(sampler.clock._hull) <= 4096
    print(profile, f"{n} frames, {passes} passes:", dict(c), dict(sampler.stats))
