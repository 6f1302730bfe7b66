"""The import graph of the sdins package has no cycle: every ``import`` of every module, the ones inside
functions (lazy, for a fast ``--help``) included, read from the source with ``ast``
(:mod:`sdins.tools.review_counts`, which the code review's counts use too)."""

from __future__ import annotations

from sdins.tools.review_counts import cycles, imports, modules


def test_the_cycle_finder_finds_a_cycle() -> None:
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_module_imports_itself_back() -> None:
    known = modules()
    graph = {name: imports(name, path, known) for name, path in known.items()}
    assert sum(len(v) for v in graph.values()) > 200, "the graph was not read"  # (231 edges when written)
    assert cycles(graph) == []
