"""A status line the library keeps and the command line shows: one interface, so that no library module
prints (the CLI's :class:`sdins.tools.cliutil.StderrProgress` writes it to stderr, a test may collect it).
"""

from __future__ import annotations

from typing import Protocol


class Progress(Protocol):
    """A one-line live status: each :meth:`show` replaces the last; :meth:`end` closes the line."""

    def show(self, text: str) -> None:
        """The status now (replaces what was shown)."""
        ...

    def end(self) -> None:
        """The status line is done (before another line is written, and at the end)."""
        ...
