"""Shared fixtures and helpers for the sdins test suite."""

from __future__ import annotations

import numpy as np
import pytest

from sdins.protocol.units import RAD_TO_ARCSEC


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator: every test that draws random numbers is repeatable."""
    return np.random.default_rng(20261213)


def arcsec(x: float | np.ndarray) -> float | np.ndarray:
    return x * RAD_TO_ARCSEC


@pytest.fixture(autouse=True)
def own_state_dir(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    """Freshness files (protocol/secoc.py) in a folder of the test's, never the user's ~/.local/state."""
    monkeypatch.setenv("SDINS_STATE_DIR", str(tmp_path_factory.mktemp("state")))


@pytest.fixture(autouse=True)
def no_leaked_virtual_buses():  # type: ignore[no-untyped-def]
    """Fail a test that leaves a python-can virtual bus open (every bus must be shut down)."""
    from can.interfaces import virtual

    before = {k: len(v) for k, v in virtual.channels.items()}
    yield
    after = {k: len(v) for k, v in virtual.channels.items()}
    leaked = {k: n - before.get(k, 0) for k, n in after.items() if n > before.get(k, 0)}
    assert not leaked, f"virtual bus(es) left open: {leaked}"
