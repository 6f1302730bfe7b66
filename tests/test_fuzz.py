"""Fuzzing the service's receive path (``ErectionService.handle``: classifier, E2E, pairing, strapdown,
filter, outputs): hypothesis draws each batch's plan (seed and mix), numpy makes its frames.

- a fast part in ``make test`` (30 batches of 2,000 frames) and 10^6 frames behind ``-m slow``
  (100 batches of 10,000; CI runs it after ``make test``): no exception escapes, every frame is
  counted once, every epoch is finite with a symmetric positive definite covariance, and its output
  frames encode;
- good data around bad: hostile frames that must be rejected, inserted anywhere in a clean stream,
  change no estimate and are all counted as rejected.
"""

from __future__ import annotations

from dataclasses import dataclass

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from sdins.emulator.frames import FrameSource
from sdins.emulator.scenario import load_scenario
from sdins.filter_service.kalman import is_positive_definite
from sdins.filter_service.results import EpochResult, ErectFrames
from sdins.filter_service.service import ErectionService
from sdins.protocol.codec import Codec
from sdins.protocol.contract import Command
from sdins.protocol.e2e import e2e_crc
from sdins.protocol.receive import FrameClass

CODEC = Codec.load()
IDS = np.array(sorted(CODEC.by_id))
E2E_IDS = [fid for fid in IDS.tolist() if CODEC.by_id[fid].e2e]
CONTROL_ID = CODEC["ERECT_Control"].frame_id
# A failing plan is reproducible (derandomize) and small already (a seed and three fractions): no shrinking,
# which costs minutes on batches of thousands of frames.
FAST_PHASES = (Phase.explicit, Phase.generate)
SLOW_OK = [HealthCheck.too_slow, HealthCheck.data_too_large]


@dataclass(frozen=True)
class Plan:
    """One batch: how much of it is a clean IMU stream and how the rest is made."""

    seed: int
    good: float  # fraction of frames taken from a clean 100 Hz stream, in order
    mutate: float  # of the rest: mutated copies of clean frames
    control: float  # of the rest: ERECT_Control frames (valid CRC, any command, or junk)


plans = st.builds(
    Plan,
    seed=st.integers(0, 2**32 - 1),
    good=st.floats(0.0, 0.95),
    mutate=st.floats(0.0, 1.0),
    control=st.floats(0.0, 0.05),
)


def _mutated(rng: np.random.Generator, clean: can.Message) -> can.Message:
    data = bytearray(clean.data)
    how = rng.integers(0, 7)
    arb, ext, fd, remote, error = clean.arbitration_id, False, False, False, False
    if how == 0:  # flipped bits, CRC kept
        for _ in range(int(rng.integers(1, 4))):
            data[int(rng.integers(0, len(data)))] ^= 1 << int(rng.integers(0, 8))
    elif how == 1:  # flipped bits and a CRC made to match: accepted garbage (huge counts, any tag)
        for _ in range(int(rng.integers(1, 4))):
            data[int(rng.integers(1, len(data)))] ^= 1 << int(rng.integers(0, 8))
        if CODEC.by_id[arb].e2e:
            data[0] = e2e_crc(arb, bytes(data))
    elif how == 2:  # truncated or extended
        n = int(rng.integers(0, 9))
        data = (data + bytearray(rng.integers(0, 256, 8, dtype=np.uint8).tobytes()))[:n]
    elif how == 3:  # another contract ID
        arb = int(rng.choice(IDS))
    elif how == 4:  # the same bytes in an extended, FD, remote or error frame
        k = rng.integers(0, 4)
        ext, fd, remote, error = k == 0, k == 1, k == 2, k == 3
        if fd:
            data = data + bytearray(64 - len(data))
    elif how == 5:  # all ones / all zeros
        data = bytearray(b"\xff" * len(data)) if rng.random() < 0.5 else bytearray(len(data))
    # how == 6: an exact replay of a clean frame (REPEATED or out of order)
    return can.Message(
        arbitration_id=arb,
        data=None if remote else bytes(data),
        dlc=len(data),
        is_extended_id=ext,
        is_fd=fd,
        is_remote_frame=remote,
        is_error_frame=error,
        check=False,
    )


def _random(rng: np.random.Generator) -> can.Message:
    fd = rng.random() < 0.05
    dlc = 64 if fd else int(rng.integers(0, 9))
    ext = rng.random() < 0.1
    known = rng.random() < 0.5
    arb = int(rng.integers(0, 1 << 29)) if ext else int(rng.choice(IDS) if known else rng.integers(0, 0x800))
    remote = (not fd) and rng.random() < 0.05
    return can.Message(
        arbitration_id=arb,
        is_extended_id=ext,
        is_fd=fd,
        is_remote_frame=remote,
        is_error_frame=rng.random() < 0.02,
        dlc=dlc,
        data=None if remote else rng.integers(0, 256, dlc, dtype=np.uint8).tobytes(),
        check=False,
    )


def _control(rng: np.random.Generator) -> can.Message:
    data = bytearray(rng.integers(0, 256, 8, dtype=np.uint8).tobytes())
    if rng.random() < 0.5:  # a well-formed command (mostly START, so the stream keeps running)
        cmd = int(rng.choice([Command.START] * 6 + [Command.RESET, Command.STOP, 9]))
        data = bytearray(CODEC["ERECT_Control"].encode({"Command": cmd}, counter=int(rng.integers(0, 15))))
        data[0] = e2e_crc(CONTROL_ID, bytes(data))
    return can.Message(arbitration_id=CONTROL_ID, data=bytes(data), is_extended_id=False)


def _batch(plan: Plan, n: int) -> list[can.Message]:
    rng = np.random.default_rng(plan.seed)
    sc = load_scenario("baseline")
    source = FrameSource(sc, CODEC, seed=plan.seed)
    clean: list[can.Message] = []
    recent: list[can.Message] = []  # the last clean frames sent, models for the mutations
    out: list[can.Message] = []
    while len(out) < n:
        if rng.random() < plan.good:
            if not clean:
                clean = [
                    can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False)
                    for f in source.next(100)
                ][::-1]
            out.append(clean.pop())
            recent = [*recent[-49:], out[-1]]
        elif rng.random() < plan.control:
            out.append(_control(rng))
        elif rng.random() < plan.mutate and recent:
            out.append(_mutated(rng, recent[int(rng.integers(0, len(recent)))]))
        else:
            out.append(_random(rng))
    return out


def _check_epoch(r: EpochResult, service: ErectionService) -> None:
    x, P = r.x, service.filter.P  # the filter's covariance is this epoch's until the next closes
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(P)), f"epoch {r.epoch}: non-finite state"
    assert np.array_equal(P, P.T), f"epoch {r.epoch}: P not symmetric"
    for msg in ErectFrames(service.codec).frames(r):  # the outputs encode whatever the state (saturated)
        assert len(msg.data) == 8


def _fuzz(plan: Plan, n: int) -> None:
    frames = _batch(plan, n)
    service = ErectionService()
    epochs = 0
    for i, msg in enumerate(frames):
        msg.timestamp = i * 1e-3
        for r in service.handle(msg):
            _check_epoch(r, service)
            epochs += 1
        service.tick(msg.timestamp)
    for r in service.finish():
        _check_epoch(r, service)
    rx = service.rx
    assert rx.total + service.control.frames == n, "a frame went uncounted"
    assert sum(rx.counts.values()) == rx.total
    assert rx.counts[FrameClass.MALFORMED] == 0
    P = np.asarray(service.filter.P)
    if service.filter.epoch > 0:  # P0 is singular (m1 = m2 = 0 known); one epoch of noise makes P definite
        d = np.sqrt(np.diag(P))
        assert is_positive_definite(P), (
            f"covariance lost positive definiteness: correlation eigenvalues {np.linalg.eigvalsh(P / np.outer(d, d))}"
        )
    else:
        assert np.linalg.eigvalsh(P).min() >= 0.0


@settings(max_examples=30, deadline=None, derandomize=True, phases=FAST_PHASES, suppress_health_check=SLOW_OK)
@given(plans)
def test_fuzzed_frames_all_counted_and_the_filter_stays_sound(plan: Plan) -> None:
    _fuzz(plan, 2_000)


@pytest.mark.slow
@settings(max_examples=100, deadline=None, derandomize=True, phases=FAST_PHASES, suppress_health_check=SLOW_OK)
@given(plans)
def test_1e6_fuzzed_frames_all_counted_and_the_filter_stays_sound(plan: Plan) -> None:
    _fuzz(plan, 10_000)  # 100 batches: 10^6 frames


# -- good data around bad -----------------------------------------------------------------------------
def _clean_stream() -> list[can.Message]:
    source = FrameSource(load_scenario("baseline"), CODEC, seed=4)
    return [
        can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False) for f in source.next(1500)
    ]  # 15 s at 100 Hz


CLEAN = _clean_stream()


def _hostile(kind: int, near: can.Message, prev_same_id: can.Message | None) -> can.Message:
    """A frame the receive path must reject, modelled on the clean frame ``near``."""
    data = bytes(near.data)
    fid = near.arbitration_id
    if kind == 0 and CODEC.by_id[fid].e2e:  # one flipped payload bit: CRC-8 detects every single-bit error
        b = bytearray(data)
        b[1 + (fid % 7)] ^= 0x10
        return can.Message(arbitration_id=fid, data=bytes(b), is_extended_id=False)
    if kind in (0, 1):  # (an unprotected truth frame has no CRC to catch a flipped bit)
        return can.Message(arbitration_id=fid, data=data[:5], is_extended_id=False)  # wrong DLC
    if kind == 2:
        return can.Message(arbitration_id=fid, is_remote_frame=True, dlc=8, is_extended_id=False)
    if kind == 3:
        return can.Message(arbitration_id=fid, data=data, is_extended_id=True)  # same bytes, extended ID
    if kind == 4:
        return can.Message(arbitration_id=0x7F0, data=data, is_extended_id=False)  # not in the contract
    if kind == 5 and prev_same_id is not None and CODEC.by_id[fid].e2e:  # (a truth frame has no counter)
        return can.Message(arbitration_id=fid, data=bytes(prev_same_id.data), is_extended_id=False)  # replay
    return can.Message(arbitration_id=fid, is_error_frame=True, data=data, is_extended_id=False)


def _run(frames: list[can.Message]) -> tuple[list[EpochResult], ErectionService]:
    service = ErectionService()
    out: list[EpochResult] = []
    for msg in frames:
        out += service.handle(msg)
    return out + service.finish(), service


CLEAN_EPOCHS, _ = _run(CLEAN)


@pytest.mark.slow  # (make test's budget)
@settings(max_examples=25, deadline=None, derandomize=True, phases=FAST_PHASES, suppress_health_check=SLOW_OK)
@given(st.lists(st.tuples(st.integers(0, len(CLEAN) - 1), st.integers(0, 6)), min_size=1, max_size=200))
def test_rejected_frames_anywhere_change_no_estimate(inserts: list[tuple[int, int]]) -> None:
    where: dict[int, list[int]] = {}
    for pos, kind in inserts:
        where.setdefault(pos, []).append(kind)
    frames: list[can.Message] = []
    last_by_id: dict[int, can.Message] = {}
    for i, msg in enumerate(CLEAN):
        frames.append(msg)
        for kind in where.get(i, []):
            frames.append(_hostile(kind, msg, last_by_id.get(msg.arbitration_id)))
        last_by_id[msg.arbitration_id] = msg
    epochs, service = _run(frames)
    assert len(epochs) == len(CLEAN_EPOCHS)
    for got, want in zip(epochs, CLEAN_EPOCHS, strict=True):
        assert np.array_equal(got.x, want.x), f"epoch {want.epoch} changed"
    counts = service.rx.counts
    accepted = sum(n for cls, n in counts.items() if cls.accepted)
    assert service.rx.total == len(frames)
    assert accepted == len(CLEAN), f"clean frames refused or hostile ones accepted: {dict(counts)}"
    assert service.rx.total - accepted == len(inserts)
