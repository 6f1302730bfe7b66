"""The truth the service keeps to score its epochs: a truth that comes well ahead of its samples (a
serial line's side channel) still scores them, and the sample index's wrap aliases no key."""

from __future__ import annotations

import pytest

from sdins.filter_service.truth import KEEP, TruthStore
from sdins.protocol.contract import TRUTH_SAMPLE_MODULO

TRUTH_HZ = 10.0  # the emulator's truth rate


def _add(store: TruthStore, index: int) -> None:
    key = index % TRUTH_SAMPLE_MODULO
    store.add("EMU_Truth", {"TruthSample": key, "TRUE_BETA": float(index), "TRUE_GAMMA": -float(index)})
    store.add("EMU_TruthAzimuth", {"TruthSample": key, "TRUE_ALPHA": 0.0})
    store.add("EMU_TruthDrift", {"TruthSample": key, "TRUE_DX": 0.0, "TRUE_DY": 0.0, "TRUE_DZ": 0.0})


@pytest.mark.parametrize("rate_hz", [100.0, 250.0, 500.0, 1000.0, 2000.0])
def test_a_truth_20_s_ahead_of_its_samples_still_scores_them(rate_hz: float) -> None:
    every = round(rate_hz / TRUTH_HZ)
    store = TruthStore()
    start = 3 * TRUTH_SAMPLE_MODULO - 7 * every  # (across a wrap of the sample index)
    ahead = int(20.0 * TRUTH_HZ)  # truths 20 s ahead of the sample being scored
    assert ahead < KEEP
    for k in range(ahead + 1):
        _add(store, start + k * every)
    truth, lag = store.at((start + 3) % TRUTH_SAMPLE_MODULO)  # (3 samples after the oldest truth)
    assert truth is not None and (truth["beta"], lag) == (float(start), 3)
    assert KEEP * every < TRUTH_SAMPLE_MODULO  # (the keys kept span less than the modulo: none aliases)
