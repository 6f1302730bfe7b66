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
