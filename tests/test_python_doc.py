"""docs/python.md's examples run as written (doctest over the page's fenced examples)."""

from __future__ import annotations

import doctest
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_python_pages_examples_run() -> None:
    result = doctest.testfile(
        str(ROOT / "docs" / "python.md"),
        module_relative=False,
        optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE,
    )
    assert result.attempted > 20, "the page's examples were not read"
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples of docs/python.md failed (above)"


def test_the_public_names_are_the_ones_that_load() -> None:
    import sdins.filter_service as fs
    import sdins.protocol as pr

    for module in (fs, pr):
        assert sorted(module.__all__) == sorted(module._EXPORTS), module.__name__  # type: ignore[attr-defined]
        for name in module.__all__:
            assert getattr(module, name) is not None, (module.__name__, name)
