"""Every docstring example of the sdins package runs, one test per module (on the installed package:
``sdins.protocol.codec`` and so on, never a second copy of a module under its folder's name)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import sdins

MODULES = sorted(m.name for m in pkgutil.walk_packages(sdins.__path__, "sdins."))


def test_every_subpackage_is_walked() -> None:
    for name in ("sdins.protocol.codec", "sdins.emulator.frames", "sdins.filter_service.kalman", "sdins.tools.cli"):
        assert name in MODULES


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, report=True)
    assert result.failed == 0, f"{result.failed} of {result.attempted} docstring examples of {name} failed (above)"
