"""filter_service/filters.py: one interface for the plain and the adaptive filter, one factory."""

from __future__ import annotations

import numpy as np
import pytest

from sdins.filter_service.adaptive import AdaptiveErectionFilter, AdaptiveErectionFilterBatch
from sdins.filter_service.config import ErectionConfig, preset
from sdins.filter_service.erection import ErectionFilter, ErectionFilterBatch
from sdins.filter_service.filters import erection_filter, erection_filter_batch


@pytest.mark.parametrize("name", ["baseline", "adaptive"])
def test_every_filter_gives_its_mean_to_on_mean_before_returning_it(name: str) -> None:
    """A service sends the estimate from ``on_mean``: the x it is given is the returned one, bit for bit,
    and the filter's epoch is already the new one when it is called."""
    f = erection_filter(preset(name))
    rng = np.random.default_rng(3)
    for _ in range(5):
        seen: list[tuple[int, np.ndarray]] = []
        est = f.step(rng.normal(0.0, 0.01, 2), on_mean=lambda x: seen.append((f.epoch, np.array(x))))  # noqa: B023
        assert len(seen) == 1 and seen[0][0] == est.epoch
        assert np.array_equal(seen[0][1], est.x)


def test_sway_is_none_when_told_and_the_identified_sway_when_found() -> None:
    plain, bank = erection_filter(ErectionConfig()), erection_filter(preset("adaptive"))
    assert type(plain) is ErectionFilter and type(bank) is AdaptiveErectionFilter
    bank.step((0.0, 0.0))
    assert plain.sway() is None
    found = bank.sway()
    assert found is not None and found.as_dict() == bank.identified().as_dict()


def test_the_batch_factory_honours_the_config() -> None:
    assert type(erection_filter_batch(ErectionConfig(), 4)) is ErectionFilterBatch
    assert type(erection_filter_batch(preset("adaptive"), 4)) is AdaptiveErectionFilterBatch
