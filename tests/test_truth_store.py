"""The truth the service keeps to score its epochs: a truth that comes well ahead of its samples (a
serial line's side channel) still scores them, and the sample index's wrap aliases no key."""

from __future__ import annotations

import pytest

from sdins.filter_service.truth import KEEP_SAMPLES, TruthStore
from sdins.protocol.contract import TRUTH_SAMPLE_MODULO

TRUTH_HZ = 10.0  # the emulator's truth rate


def _add(store: TruthStore, index: int) -> None:
    key = index % TRUTH_SAMPLE_MODULO
    store.add("EMU_Truth", {"TruthSample": key, "TRUE_BETA": float(index), "TRUE_GAMMA": -float(index)})
    store.add("EMU_TruthAzimuth", {"TruthSample": key, "TRUE_ALPHA": 0.0})
    store.add("EMU_TruthDrift", {"TruthSample": key, "TRUE_DX": 0.0, "TRUE_DY": 0.0, "TRUE_DZ": 0.0})


@pytest.mark.parametrize("rate_hz", [100.0, 250.0, 500.0, 1000.0, 2000.0])
def test_a_truth_far_ahead_of_its_samples_still_scores_them(rate_hz: float) -> None:
    """Truth kept back as far as half the TruthSample modulo allows (16 s at 2000 Hz, 327 s at 100 Hz),
    across a wrap of the index: the oldest still scores its sample; one more half-modulo of truth and it
    is gone, never mistaken for a newer sample with the same key."""
    every = round(rate_hz / TRUTH_HZ)
    store = TruthStore()
    start = 3 * TRUTH_SAMPLE_MODULO - 7 * every  # (across a wrap of the sample index)
    ahead = (KEEP_SAMPLES - 1) // every  # truths ahead of the sample being scored
    assert ahead * every / rate_hz >= 16.0  # (at least a 40 s demo's at 2.5x; on CAN it comes in the stream)
    for k in range(ahead + 1):
        _add(store, start + k * every)
    truth, lag = store.at((start + 3) % TRUTH_SAMPLE_MODULO)  # (3 samples after the oldest truth)
    assert truth is not None and (truth["beta"], lag) == (float(start), 3)
    _add(store, start + KEEP_SAMPLES + every)  # (half a modulo past it: the oldest goes)
    truth, _ = store.at((start + 3) % TRUTH_SAMPLE_MODULO)
    assert truth is None


def test_an_emulator_restarted_from_sample_0_replaces_the_old_truth() -> None:
    store = TruthStore()
    for k in range(100):
        _add(store, 30000 + 25 * k)
    _add(store, 0)  # (a new run: its index starts again)
    assert store.at(30000)[0] is None and store.at(0)[0] is not None
