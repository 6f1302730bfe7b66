"""A feed's own frames judged before they are believed: odd frames added 10 us after real ones in a
60 s pad-default recording (what a real bus carries: a J1939 sensor's "not available" while it starts,
other nodes of the same PGN, random data on the feed's own identifiers, wrong lengths, remote frames)
level within 3.5 sigma of the clean replay, every odd frame counted by kind, no more epochs than the
clean replay."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import can
import numpy as np
import pytest
from feed_runs import replay_feed

from sdins.filter_service.service import ErectionService
from sdins.protocol.feeds import FeedDecoder, load_profile
from sdins.protocol.feeds.decode import FRAME_CLASSES
from sdins.protocol.record import replay
from sdins.tools.cli import main

SHARE = 0.05  # of the feed's frames, each followed by an odd one
LATE_S = 1e-5  # the odd frame 10 us after its real one


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[can.Message]]:
    out = {}
    for profile in ("j1939", "xsens-mti"):
        blf = tmp_path_factory.mktemp("odd") / f"{profile}.blf"
        assert (
            main(
                [
                    "emulate",
                    "--bus",
                    f"virtual:odd_{profile}",
                    "--feed",
                    profile,
                    "--scenario",
                    "pad-default",
                    "--seed",
                    "5",
                    "--duration",
                    "60",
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


def _level(frames: list[can.Message], profile: str, tmp: Path) -> tuple[list[dict], ErectionService]:  # type: ignore[type-arg]
    return replay_feed(frames, profile, tmp / "out.jsonl")


def _with(frames: list[can.Message], profile: str, make, rng: np.random.Generator) -> tuple[list[can.Message], int]:  # type: ignore[no-untyped-def]
    """``frames`` with an odd frame (``make(real, rng)``) 10 us after 5 % of the feed's frames."""
    out, added = [], 0
    dec = FeedDecoder(load_profile(profile))
    for m in frames:
        out.append(m)
        if dec.message_for(m) is not None:  # a feed's frame (not the emulator's truth side channel)
            if rng.uniform() < SHARE:
                odd = make(m, rng)
                odd.timestamp = m.timestamp + LATE_S
                out.append(odd)
                added += 1
    return out, added


def _check_level(got: list[dict], clean: list[dict]) -> None:  # type: ignore[type-arg]
    assert len(got) <= len(clean), (len(got), len(clean))  # no more epochs than the stream had
    g, c = got[-1], clean[-1]
    assert g["epoch"] == c["epoch"] == 60
    for axis in ("beta", "gamma"):
        d = g["est_arcsec"][axis] - c["est_arcsec"][axis]
        assert abs(d) < 3.5 * c["sigma_arcsec"][axis], (axis, d, c["sigma_arcsec"][axis])
    assert not g["faults"], g["faults"]
    # junk is not a loss: nothing bridged that the clean stream did not, and the same sigma (to 1 %)
    assert g["feed"]["samples"].get("bridged", 0) == c["feed"]["samples"].get("bridged", 0), g["feed"]["samples"]
    for axis in ("beta", "gamma"):
        assert g["sigma_arcsec"][axis] == pytest.approx(c["sigma_arcsec"][axis], rel=0.01), axis


def test_j1939_not_available_frames_of_the_locked_source_are_counted_and_never_read(
    recordings: dict[str, list[can.Message]], tmp_path: Path, rng: np.random.Generator
) -> None:
    clean, _ = _level(recordings["j1939"], "j1939", tmp_path)

    def not_available(m: can.Message, _: np.random.Generator) -> can.Message:
        return can.Message(arbitration_id=m.arbitration_id, data=b"\xff" * 8, is_extended_id=True)

    frames, added = _with(recordings["j1939"], "j1939", not_available, rng)
    got, svc = _level(frames, "j1939", tmp_path)
    assert svc.front is not None and svc.front.decoder.counts["not_available"] == added > 200, svc.front.decoder.counts
    assert got[-1]["feed"]["frames"]["samples"] == clean[-1]["feed"]["frames"]["samples"] == 6000
    _check_level(got, clean)


def test_j1939_other_sources_and_random_data_from_the_locked_one_are_refused(
    recordings: dict[str, list[can.Message]], tmp_path: Path, rng: np.random.Generator
) -> None:
    """Other nodes of the same PGNs with random data, and 1 in 20 of them from the locked source address
    (a node misconfigured to it): refused by the source, by SAE J1939-71's ranges, by the profile's
    limits or by the clock (earlier than the next sample may come), every one counted."""
    clean, _ = _level(recordings["j1939"], "j1939", tmp_path)
    locked = 0

    def foreign(m: can.Message, r: np.random.Generator) -> can.Message:
        nonlocal locked
        sa = 0x80 if r.uniform() < 0.05 else int(r.choice([x for x in range(0xFE) if x != 0x80]))
        locked += sa == 0x80
        return can.Message(arbitration_id=(m.arbitration_id & ~0xFF) | sa, data=r.bytes(8), is_extended_id=True)

    frames, added = _with(recordings["j1939"], "j1939", foreign, rng)
    got, svc = _level(frames, "j1939", tmp_path)
    assert svc.front is not None
    counts = svc.front.decoder.counts
    assert counts["other_source"] == added - locked and locked >= 5, (counts, locked)
    judged = sum(counts[k] for k in ("not_available", "error_indicator", "reserved_value", "beyond_limits"))
    early = svc.front.sampler.stats["early"]
    feed = got[-1]["feed"]
    assert judged + early + counts["repeated_frame"] >= locked - 1, (counts, early)  # at most one got through
    assert feed["frames"]["samples"] - early <= 6000 + 1
    _check_level(got, clean)


def test_j1939_junk_of_every_kind_is_counted_and_harmless(
    recordings: dict[str, list[can.Message]], tmp_path: Path, rng: np.random.Generator
) -> None:
    clean, _ = _level(recordings["j1939"], "j1939", tmp_path)
    kinds: Counter[str] = Counter()

    def junk(m: can.Message, r: np.random.Generator) -> can.Message:
        k = str(r.choice(["wrong_dlc", "remote", "unknown_id"]))
        kinds[k] += 1
        if k == "wrong_dlc":
            return can.Message(arbitration_id=m.arbitration_id, data=r.bytes(5), is_extended_id=True)
        if k == "remote":
            return can.Message(arbitration_id=m.arbitration_id, is_remote_frame=True, dlc=8, is_extended_id=True)
        return can.Message(arbitration_id=0x18FEF100 | int(r.integers(0, 0xFE)), data=r.bytes(8), is_extended_id=True)

    frames, _ = _with(recordings["j1939"], "j1939", junk, rng)
    got, svc = _level(frames, "j1939", tmp_path)
    assert svc.front is not None
    counts = svc.front.decoder.counts
    assert counts["wrong_dlc"] == kinds["wrong_dlc"] and counts["unknown_id"] >= kinds["remote"] + kinds["unknown_id"]
    _check_level(got, clean)


@pytest.mark.slow  # (make test's budget)
def test_random_data_on_an_xsens_feeds_own_identifiers_makes_no_epoch_and_moves_no_level(
    recordings: dict[str, list[can.Message]], tmp_path: Path, rng: np.random.Generator
) -> None:
    """xsens-mti (no CRC, timed by its SampleTimeFine): random data on its SampleTime, DeltaV and DeltaQ
    identifiers. A time far ahead is not believed (it made 600,389 epochs of FAULT before), a second
    time for one sample keeps the one that follows the last, data twice keeps the first."""
    profile = "xsens-mti"
    clean, _ = _level(recordings[profile], profile, tmp_path)
    sizes = {m.frame_id: m.length for m in load_profile(profile).db.messages}  # the right length: decoded
    ids = sorted(sizes)

    def random_on_ours(m: can.Message, r: np.random.Generator) -> can.Message:
        fid = int(r.choice(ids))
        return can.Message(arbitration_id=fid, data=r.bytes(sizes[fid]), is_extended_id=False)

    frames, added = _with(recordings[profile], profile, random_on_ours, rng)
    got, svc = _level(frames, profile, tmp_path)
    assert svc.front is not None
    c = svc.front.decoder.counts
    print("xsens-mti with random frames:", dict(c), dict(svc.front.sampler.stats), "added", added)
    # every frame in one class: the clean stream's 18000 and the odd ones
    assert sum(c[k] for k in FRAME_CLASSES) == 18000 + added, c
    assert c["frames"] <= 18000 + 0.4 * added, c  # most odd ones refused outright, by kind
    assert [e["epoch"] for e in got] == [e["epoch"] for e in clean]  # not one epoch more
    # a random time frame between a sample's own splits it: its data then held for one sample (1 %)
    assert svc.front.sampler.stats["lost"] <= 2 and svc.front.sampler.stats["imputed"] <= 0.015 * 6000, (
        svc.front.sampler.stats
    )
    _check_level(got, clean)
