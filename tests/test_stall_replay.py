"""A loaded host's reading of an arrival-timed feed, replayed deterministically: the frames of a 40 s
J1939 recording (1 % dropped) stamped as a service that starts late, reads in clumps and stalls would
stamp them. The two failures of issue #21 that the loaded stall grid (tests/test_stall.py) showed now
and then, reproduced without a loaded host (before the fix: a 3 s late start gave 4386 samples of
4000, 787 lost, 399 early; 24 ms clumps gave 4001)."""

from __future__ import annotations

import math
from pathlib import Path

import can
import pytest
from feed_runs import replay_feed

from sdins.protocol.record import replay
from sdins.tools.cli import main

STALLS = ((17.0, 0.3), (22.0, 1.0), (28.0, 3.0))  # (s after the first frame, stopped s), as the grid's
BURST_GAP_S = 2e-5  # frames read together come this far apart


def _read_as(frames: list[can.Message], start_s: float, clump_s: float) -> list[can.Message]:
    """``frames`` as a loaded service reads them: nothing before ``start_s`` (it was starting), then in
    clumps of ``clump_s`` (0: as they come), and stopped for each of :data:`STALLS`."""
    t0, last, out = frames[0].timestamp, -math.inf, []
    for m in frames:
        t = max(m.timestamp - t0, start_s)
        for at_s, stall_s in STALLS:
            if at_s <= t < at_s + stall_s:
                t = at_s + stall_s
        if clump_s > 0:
            t = math.ceil(t / clump_s) * clump_s
        t = max(t, last + BURST_GAP_S)
        last = t
        out.append(
            can.Message(timestamp=t0 + t, arbitration_id=m.arbitration_id, data=m.data, is_extended_id=m.is_extended_id)
        )
    return out


@pytest.fixture(scope="module")
def j1939_frames(tmp_path_factory: pytest.TempPathFactory) -> list[can.Message]:
    blf = tmp_path_factory.mktemp("stall_replay") / "j1939.blf"
    args = ["emulate", "--bus", "virtual:stall_replay", "--feed", "j1939", "--scenario", "pad-default"]
    args += ["--seed", "1", "--duration", "40", "--drop", "0.01", "--fast", "--record", str(blf), "--quiet"]
    assert main(args) == 0
    return list(replay(blf))


def test_a_service_that_starts_3_s_late_invents_no_sample(j1939_frames: list[can.Message], tmp_path: Path) -> None:
    epochs, service = replay_feed(_read_as(j1939_frames, 3.0, 0.0), "j1939", tmp_path / "late.jsonl")
    assert service.n_samples == 4000, epochs[-1]["feed"]


def test_a_service_reading_in_clumps_invents_no_sample(j1939_frames: list[can.Message], tmp_path: Path) -> None:
    epochs, service = replay_feed(_read_as(j1939_frames, 0.0, 0.024), "j1939", tmp_path / "clumps.jsonl")
    assert service.n_samples == 4000, epochs[-1]["feed"]


@pytest.mark.xfail(
    strict=True,
    reason="#21: a frame lost in a clump joins two samples (a repeat by time and data); read late and in "
    "clumps, the line runs 225 ppm off the held pace and takes 9 readings for early, 20 for lost "
    "(measured: 3999 of 4000)",
)
def test_a_late_start_read_in_clumps_invents_no_sample(j1939_frames: list[can.Message], tmp_path: Path) -> None:
    """Both at once: the start's queue read at once, then clumps (the first points of the line are a
    clump's, its pace not held yet)."""
    epochs, service = replay_feed(_read_as(j1939_frames, 3.0, 0.024), "j1939", tmp_path / "both.jsonl")
    assert service.n_samples == 4000, epochs[-1]["feed"]


def test_read_on_time_the_same_stalls_invent_nothing(j1939_frames: list[can.Message], tmp_path: Path) -> None:
    """The control: the same recording and stalls, read without the late start and the clumps."""
    epochs, service = replay_feed(_read_as(j1939_frames, 0.0, 0.0), "j1939", tmp_path / "on_time.jsonl")
    assert service.n_samples == 4000, epochs[-1]["feed"]
