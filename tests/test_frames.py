"""emulator.frames: the frames of each sample in the contract's order, valid E2E, the same frames
however the samples are asked for, and the seed deciding everything."""

from __future__ import annotations

from collections import Counter

import can

from sdins.emulator.frames import FrameSource
from sdins.emulator.scenario import Faults, load_scenario
from sdins.protocol.codec import Codec
from sdins.protocol.contract import COUNTER_MODULO, SAMPLE_TAG_MODULO
from sdins.protocol.receive import FrameClass, ReceiveClassifier

CODEC = Codec.load()
NAME = {CODEC[n].frame_id: n for n in CODEC.messages}


def _names(frames: list) -> list[str]:  # type: ignore[type-arg]
    return [NAME[f.arbitration_id] for f in frames]


def test_each_sample_in_the_contracts_order() -> None:
    # IMU_Status, then the increments; every 10th sample the truth and the running sums come first
    frames = FrameSource(load_scenario("baseline"), CODEC, seed=1).next(30)
    by_k: dict[int, list[str]] = {}
    for f in frames:
        by_k.setdefault(f.k, []).append(NAME[f.arbitration_id])
    plain = ["IMU_Status", "IMU_DeltaVelocity", "IMU_DeltaAngle"]
    tenth = [
        "EMU_Truth",
        "EMU_TruthAzimuth",
        "EMU_TruthDrift",
        "IMU_VelocityAccum",
        "IMU_AngleAccum",
        "IMU_Status",
        "IMU_DeltaVelocity",
        "IMU_DeltaAngle",
    ]
    for k in range(30):
        assert by_k[k] == (tenth if (k + 1) % 10 == 0 else plain), f"sample {k}: {by_k[k]}"


def test_every_frame_decodes_with_valid_e2e_and_tags() -> None:
    frames = FrameSource(load_scenario("pad-default"), CODEC, seed=2).next(500)
    rx = ReceiveClassifier(CODEC)
    for f in frames:
        r = rx.classify(can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False))
        assert r.frame_class in (FrameClass.OK, FrameClass.UNPROTECTED), (NAME[f.arbitration_id], r.frame_class)
        if r.values is not None and "SampleTag" in r.values:
            assert r.values["SampleTag"] == f.k % SAMPLE_TAG_MODULO
        if r.values is not None and "Counter" in r.values:
            assert 0 <= r.values["Counter"] < COUNTER_MODULO
    assert Counter(_names(frames))["IMU_DeltaAngle"] == 500


def test_the_same_frames_however_the_samples_are_asked_for() -> None:
    # the pad's truth (sway, rocking, vibration), the IMU errors and the per-frame faults: the same
    # frames for the same seed, however many samples each call asks for (the emulator asks 0.1 s, a
    # test or the harness otherwise)
    sc = load_scenario("pad-default").replace(faults=Faults(drop_rate=0.05, duplicate_rate=0.02, bad_crc_rate=0.02))
    whole = FrameSource(sc, CODEC, seed=3).next(700)
    parts = FrameSource(sc, CODEC, seed=3)
    pieces = [f for m in (1, 99, 250, 17, 333) for f in parts.next(m)]
    assert [(f.k, f.arbitration_id, f.data) for f in pieces] == [(f.k, f.arbitration_id, f.data) for f in whole]


def test_with_reordering_the_chunks_change_the_order_not_the_frames() -> None:
    sc = load_scenario("baseline").replace(faults=Faults(reorder_rate=0.05))
    whole = FrameSource(sc, CODEC, seed=6).next(400)
    parts = FrameSource(sc, CODEC, seed=6)
    pieces = [f for _ in range(4) for f in parts.next(100)]
    assert sorted((f.k, f.arbitration_id) for f in pieces) == sorted((f.k, f.arbitration_id) for f in whole)
    assert sum(a.k != b.k or a.arbitration_id != b.arbitration_id for a, b in zip(whole, pieces, strict=True)) > 0


def test_the_seed_decides_and_faults_do_not_change_the_imus_draws() -> None:
    sc = load_scenario("pad-default")
    a = FrameSource(sc, CODEC, seed=4).next(200)
    b = FrameSource(sc, CODEC, seed=4).next(200)
    c = FrameSource(sc, CODEC, seed=5).next(200)
    assert [f.data for f in a] == [f.data for f in b] and [f.data for f in a] != [f.data for f in c]
    lossy = FrameSource(sc.replace(faults=Faults(drop_rate=0.3)), CODEC, seed=4).next(200)
    kept = {(f.k, f.arbitration_id): f.data for f in lossy}
    assert 0 < len(kept) < len(a)
    assert all(kept[(f.k, f.arbitration_id)] == f.data for f in a if (f.k, f.arbitration_id) in kept)
