"""Time on a machine that may be slow or busy: the one slack factor and a wait on something observable."""

from __future__ import annotations

import os
import time
from collections.abc import Callable

# -- time on a machine that may be slow or busy ---------------------------------------------------------
#: The one slack factor every wall-clock bound in the tests goes through (as python-can's tests scale
#: theirs): a bound that holds on a quiet machine, times this. SDINS_TEST_SLACK sets it (e.g. 10 on an
#: emulated CPU); tools/loaded_test.sh runs the suite with every core busy at its default.
SLACK = float(os.environ.get("SDINS_TEST_SLACK", "4"))


def wall_s(seconds: float) -> float:
    """A wall-clock bound or time-out of ``seconds`` on a quiet machine, with :data:`SLACK`."""
    return seconds * SLACK


def wait_until(predicate: Callable[[], bool], what: str, timeout_s: float = 10.0, poll_s: float = 0.005) -> None:
    """Wait until ``predicate()`` (something observable: a count, a file's content, a drained queue),
    at most ``wall_s(timeout_s)``; fail naming ``what`` otherwise. Never a sleep in place of a
    synchronisation: the wait ends as soon as the thing is true."""
    deadline = time.monotonic() + wall_s(timeout_s)
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {wall_s(timeout_s):.1f} s waiting for {what}")
        time.sleep(poll_s)
