"""Shared fixtures and helpers for the sdins test suite."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.units import RAD_TO_ARCSEC


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator: every test that draws random numbers is repeatable."""
    return np.random.default_rng(20261213)


def arcsec(x: float | np.ndarray) -> float | np.ndarray:
    return x * RAD_TO_ARCSEC
