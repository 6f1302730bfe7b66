"""Python's cyclic garbage collector kept off the live service's clock.

CPython's collector runs when allocations pass a threshold, in whichever thread allocated last, and
holds the GIL while it runs. With numpy, scipy, numba and python-can loaded a process tracks some
10^5-10^6 objects. Measured on a 2-core VM: a young collection took 0.1-0.4 ms and a full one
50-100 ms. Each lands on the latency path of whatever frame was being handled, an epoch's closing
frame among them.

:class:`PacedCollector` moves the collections to where the loop has time to spare:

- on entry it collects once, then freezes the objects alive out of the collector
  (:func:`gc.freeze`: the imports, the compiled kernels, the model), and turns automatic collection
  off;
- the loop calls :meth:`PacedCollector.collect` where it can wait: after an epoch's outputs. That is
  a full collection of what was made since the freeze (about 0.4 ms), at most once per
  ``interval_s``;
- on exit the collector is as it was. Nested or concurrent users, such as two services in one
  test process, share one freeze: the last to leave restores it.

Reference counting still frees at once everything that is not in a cycle. Only cyclic garbage waits
for the next paced collection.

The emulator keeps automatic collection. It was measured side by side at a paced 1 kHz: with the
collector off and paced, the send p99 got worse (0.84-0.91 ms against 0.52-0.60 ms). The worst case
was 22-62 ms either way, so it does not come from the collector.
"""

from __future__ import annotations

import gc
import math
import threading
import time
from types import TracebackType

_lock = threading.Lock()
_users = 0
_was_enabled = True


class PacedCollector:
    """Automatic garbage collection off while in use; :meth:`collect` at the loop's quiet moments.

    Parameters
    ----------
    interval_s : float, s
        The shortest time between two collections that :meth:`collect` runs.
    """

    def __init__(self, interval_s: float = 0.5) -> None:
        if not (isinstance(interval_s, (int, float)) and math.isfinite(interval_s) and interval_s > 0):
            raise ValueError(f"interval_s must be a finite number of seconds > 0, got {interval_s!r}")
        self.interval_s = float(interval_s)
        self.collections = 0
        self.longest_s = 0.0  # the longest collection run by collect()
        self.total_s = 0.0
        self._last = time.monotonic()
        self._active = False

    def __enter__(self) -> PacedCollector:
        global _users, _was_enabled
        with _lock:
            if _users == 0:
                _was_enabled = gc.isenabled()
                gc.collect()
                gc.freeze()
                gc.disable()
            _users += 1
        self._active = True
        self._last = time.monotonic()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        global _users
        if not self._active:
            return
        self._active = False
        with _lock:
            _users -= 1
            if _users == 0:
                gc.unfreeze()
                if _was_enabled:
                    gc.enable()

    def due(self, after_s: float | None = None) -> bool:
        """True when the last collection is at least ``after_s`` (default ``interval_s``) old."""
        return time.monotonic() - self._last >= (self.interval_s if after_s is None else after_s)

    def collect(self, after_s: float | None = None) -> bool:
        """A full collection if one is due (:meth:`due`); True when it ran."""
        if not self._active or not self.due(after_s):
            return False
        t0 = time.perf_counter()
        gc.collect()
        took = time.perf_counter() - t0
        self._last = time.monotonic()
        self.collections += 1
        self.total_s += took
        self.longest_s = max(self.longest_s, took)
        return True
