"""A host with every core busy, replayed deterministically: the service runs in time slices at a bounded
frame rate, the emulator blocks on a full pseudo-terminal while the service is stopped, the service
starts late and stalls (kill -STOP) as the grid of tests/test_stall.py does. The frames of a 40 s
recording of each arrival-timed profile are stamped as that host reads them; the arrival clock must
invent no sample (issue #21: a loaded host's start queue, drained at the service's speed, made a young
line of the wrong slope, and the losses it found fed on themselves).

The model, per frame: the emulator sends it at its due time, or once the service has read the frame
``PTY_FRAMES`` before it (the link's buffer is full), and the service reads it when it is scheduled
(slices of ``ON_S`` on average, off for ``OFF_S``, one in twenty five times longer) and has read the one
before, one frame per ``1 / FRAME_RATE`` s. At 6,000 frames/s scheduled about half the time, the
service has about twice bosch-mm7's 1,320 frames/s at 4x: what a 2-core host with both cores kept busy
by another process gave the service here."""

from __future__ import annotations

import math
from pathlib import Path

import can
import numpy as np
import pytest
from feed_runs import replay_feed

from sdins.protocol.record import replay
from sdins.tools.cli import main

STALLS = ((12.0, 0.1), (17.0, 0.3), (22.0, 1.0), (28.0, 3.0))  # (stream s, stopped wall s): the grid's
START_S = 1.0  # the service reads its first frame this long after the emulator sent it
FRAME_RATE = 6000.0  # frames/s the service reads while it is scheduled
ON_S, OFF_S = 0.02, 0.02  # mean scheduled and descheduled spans, s (exponential)
LONG_OFF = (0.05, 5.0)  # (share, factor): descheduled this many times longer
PTY_FRAMES = 150  # frames the pseudo-terminal holds (4 KiB of SLCAN lines)
SENDER_LATE = (0.1, 0.01)  # (share, mean s): the emulator's own sends late (it is loaded too)


def read_loaded(frames: list[can.Message], speed: float, rng: np.random.Generator) -> list[can.Message]:
    """``frames`` (a recording at 1x) as the model's service reads them at ``speed``."""
    t0 = frames[0].timestamp
    due = [(m.timestamp - t0) / speed for m in frames]
    stalls = [(at / speed, s) for at, s in STALLS]
    read = [0.0] * len(frames)
    t, on_until, sent = START_S, START_S + rng.exponential(ON_S), -math.inf
    for i, d in enumerate(due):
        late = rng.exponential(SENDER_LATE[1]) if rng.random() < SENDER_LATE[0] else 0.0
        sent = max(d + late, sent + 2e-5, read[i - PTY_FRAMES] if i >= PTY_FRAMES else -math.inf)
        t = max(t, sent)
        while True:  # stopped, or descheduled: later
            moved = False
            for at, s in stalls:
                if at <= t < at + s:
                    t, moved = at + s, True
            if t >= on_until:
                t += rng.exponential(OFF_S) * (LONG_OFF[1] if rng.random() < LONG_OFF[0] else 1.0)
                on_until, moved = t + rng.exponential(ON_S), True
            if not moved:
                break
        read[i] = t
        t += 1.0 / FRAME_RATE
    return [
        can.Message(timestamp=t0 + r, arbitration_id=m.arbitration_id, data=m.data, is_extended_id=m.is_extended_id)
        for r, m in zip(read, frames, strict=True)
    ]


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[can.Message]]:
    out = {}
    for profile in ("j1939", "bosch-mm7"):
        blf = tmp_path_factory.mktemp("loaded") / f"{profile}.blf"
        args = ["emulate", "--bus", f"virtual:loaded_{profile}", "--feed", profile, "--scenario", "pad-default"]
        args += ["--seed", "1", "--duration", "40", "--fast", "--record", str(blf), "--quiet"]
        assert main(args) == 0
        out[profile] = list(replay(blf))
    return out


def _samples(recordings: dict[str, list[can.Message]], profile: str, speed: float, seed: int, out: Path) -> None:
    """Replay the model's reading and check it: every sample the IMU sent processed, none invented, and
    the 3 s stall seen as a delay (the model ran as meant)."""
    frames = read_loaded(recordings[profile], speed, np.random.default_rng(seed))
    epochs, service = replay_feed(frames, profile, out)
    feed = epochs[-1]["feed"] if epochs else {}
    assert service.n_samples == 4000, feed
    assert len(epochs) == 40 and feed["clock"]["max_delay_s"] >= 3.0, feed


@pytest.mark.parametrize(
    ("profile", "speed", "seed"),
    [("j1939", 1.0, 1), ("j1939", 2.0, 1), ("j1939", 4.0, 0), ("bosch-mm7", 1.0, 1), ("bosch-mm7", 2.0, 1)],
)
def test_a_loaded_host_invents_no_sample(
    recordings: dict[str, list[can.Message]], profile: str, speed: float, seed: int, tmp_path: Path
) -> None:
    """One host each (``make test``); 16 each in the slow test below. Before the fix (`dfbd886`): 4,440
    of 4,000 (j1939 1x), 6,559 (j1939 4x), 4,304 (bosch-mm7 2x); j1939 2x and bosch-mm7 1x held."""
    _samples(recordings, profile, speed, seed, tmp_path / "e.jsonl")


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(10, 26))
@pytest.mark.parametrize("speed", [1.0, 2.0, 4.0])
@pytest.mark.parametrize("profile", ["j1939", "bosch-mm7"])
def test_a_loaded_host_invents_no_sample_over_16_hosts(
    recordings: dict[str, list[can.Message]], profile: str, speed: float, seed: int, tmp_path: Path
) -> None:
    _samples(recordings, profile, speed, seed, tmp_path / "e.jsonl")
