"""The IMU's clock as the host sees it through arrival times: a lower envelope that a stall cannot fool.

Sample ``j`` leaves the IMU at ``c + P j`` on the host's clock and is read ``d_j >= 0`` later: the
adapter's latency, the host's scheduling, a stall of the service (garbage collection, another process,
a USB latency timer) and the queue that builds behind it. ``P`` is the IMU's period on the host's
clock (a crystal's error and an emulator's real-time factor are in it). Delays only ever push an
arrival up, so the line under the points ``(j, a_j)`` is the clock, whatever the host did:

- **the line** is the one of Moon, Skelly and Towsley's linear program (S. B. Moon, P. Skelly,
  D. Towsley, "Estimation and removal of clock skew from network delay measurements", IEEE INFOCOM
  1999): below every point and closest to them on average, i.e. the edge of their lower convex hull
  across the mean ``j``. A stall, the burst after it and a loaded host only add points above it.
  A reading followed sooner than the IMU can send the next (a burst's, a late start's queue, a clump
  a loaded host reads at once) is provably late: only the last of such a run is a point. While the
  slope is bounded (the pace held), the line is the LP's under that bound: the supporting line of
  the hull at the bounded slope.
- **a loss** is a step: every reading after it is one period (for a counted feed, one counter cycle)
  later than the line says, for good; a stall is a spike: the readings queued behind it come
  together and their delay falls back as the queue drains. So a reading's losses are final only once
  a window of later arrivals has come (:meth:`ArrivalClock.place`): the least delay over them, in
  whole periods, is what was lost before it, and while that least delay is among the newest readings
  (a queue still draining) the answer waits. A burst is late, never lost. A point joins the line
  once its index is final, so losses not yet found cannot tilt the line.
- **a duplicate** is a reading that arrives earlier than the line allows for the next sample
  (:meth:`ArrivalClock.is_early`): no IMU sent it.

>>> clock = ArrivalClock(0.01, window_s=0.5)
>>> arrivals = [0.01 * j + 0.001 * (j % 4) + (0.3 if j == 100 else 0.0) for j in range(300)]
>>> [clock.place(j, a) for j, a in enumerate(arrivals)][-3:]  # a 300 ms stall at sample 100: late, not lost
[297, 298, 299]
>>> round(clock.period_s, 6), round(clock.max_delay_s, 3)
(0.01, 0.3)
"""

from __future__ import annotations

import logging
import math
from collections import deque
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

LINE_SLACK = 0.1  # of a period: how far the line may sit above the floor when losses are counted
EARLY_PERIODS = 0.5  # a reading this many periods before the line's next slot was never sent: a duplicate
MIN_SPAN_SAMPLES = 50  # the line judges (early readings, losses) once its points span this many samples
MIN_SPAN_S = 0.5  # ... and this long
PERIOD_RANGE = (1.0 / 64.0, 4.0)  # the period on the host's clock, as a multiple of the nominal one
PACE_STEP = 0.25  # the stream's pace (nominal / host period: an emulator's --speed) is a multiple of this ...
PACE_SNAP = 0.03  # ... when the first readings say within this of one (else the line's own, not held)
PACE_READINGS = 1024  # the first readings whose spacing says the pace (once this many came) ...
PACE_SKIP = 0.5  # ... leaving out this share of them (the frames queued while the service started) ...
PACE_WINDOW = 64  # ... over windows of this many readings (a loaded host reads in clumps)
FIT_SPAN_S = 30.0  # the line is the LP's over about this much of the newest arrivals
MAX_DRIFT = 5e-4  # then the period stays within this of the paced one (a crystal is within 1e-4)
MAX_HULL = 4096  # hull vertices kept (the oldest half dropped beyond: the line then follows a drifting clock)
NEWEST_SHARE = 0.25  # a least delay in this newest share of the window may be a queue still draining
MAX_WAIT_WINDOWS = 16.0  # ... for at most this many windows' worth of readings (a bound on what is kept)
REBUILD_PERIODS = 0.01  # the pending readings' order is made again when the slope moved this much over them
QUARTER = 0.25
STEADY = (0.5, 1.5)  # readings in the newest window, as a share of what the clock says: a steady stream
RESTART_WINDOWS = 4.0  # a steady stream kept out of the line for this many windows: the line starts again


class ArrivalClock:
    """The IMU's clock from arrival times (module docstring).

    Parameters
    ----------
    period_s : float, s
        The nominal period (the profile's); the line's slope until two points say otherwise.
    window_s : float, s
        How long a delay must last to be a loss: longer than the adapter's latency varies and than a
        queue behind a stall takes to drain.
    late_s : float, s, optional
        A point later than this above the line is a stalled one: it says nothing of the clock and is
        kept out of the line (by default ``window_s / 10``). When every point of a steady stream has
        been out for :data:`RESTART_WINDOWS` windows, the line is wrong (it was made in a stall): it
        starts again.
    """

    def __init__(self, period_s: float, window_s: float, late_s: float | None = None) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s must be > 0 s, got {period_s!r}")
        if not (math.isfinite(window_s) and window_s > 0):
            raise ValueError(f"window_s must be > 0 s, got {window_s!r}")
        self.nominal_s = period_s
        self.window_s = window_s
        self.late_s = window_s / 10.0 if late_s is None else late_s
        if not (math.isfinite(self.late_s) and self.late_s > 0):
            raise ValueError(f"late_s must be > 0 s, got {late_s!r}")
        self._out_since: float | None = None  # the first of a run of points kept out of the line
        self._out: deque[float] = deque()  # arrivals of that run, over the last RESTART_WINDOWS windows
        self.restarts = 0
        self._a_ref: float | None = None  # arrivals are kept relative to the first (an epoch time has 2e-7 s ulps)
        self._hull: list[tuple[int, float]] = []  # lower convex hull of (j, a - a_ref), j increasing
        self._n = 0
        self._sum_j = 0.0
        self._j_first = 0  # the line's first point's index (its span says when it is ready)
        self._j_start = 0  # the first reading's
        self._slope = period_s
        self._offset = 0.0  # the line: a - a_ref = offset + slope j
        self._paced: float | None = None  # the period the pace says, once the line was first ready
        self._paced_tried = False
        self._firsts: list[tuple[int, float]] = []  # the first readings' (base, y): the pace
        self._last: tuple[int, float] | None = None
        self.max_delay_s = 0.0
        self.last_delay_s = 0.0
        self.losses = 0  # found by place(), in units
        self._unit = 1
        self._pending: deque[tuple[int, float]] = deque()  # (base, y) not yet final
        self._mins: deque[tuple[float, float, int]] = deque()  # (y - p_used base, y, base): increasing
        self._p_used = period_s
        self._recent: deque[float] = deque()  # arrivals of the newest window

    # -- the line -----------------------------------------------------------------------------------
    @property
    def period_s(self) -> float:
        """The IMU's period on the host's clock, s."""
        return self._slope

    @property
    def ready(self) -> bool:
        """True once the line's points span enough samples and time to judge a reading by it."""
        if len(self._hull) < 2:
            return False
        span_j = self._hull[-1][0] - self._j_first
        return span_j >= MIN_SPAN_SAMPLES and span_j * self._slope >= MIN_SPAN_S

    def delay(self, j: float, a: float) -> float:
        """How late an arrival ``a`` is for sample ``j``, s (negative: earlier than the line allows)."""
        if self._a_ref is None:
            return 0.0
        return (a - self._a_ref) - (self._offset + self._slope * j)

    def slot(self, a: float) -> float:
        """The sample that the line says left the IMU at ``a`` (a reading at ``a`` is of it or an earlier one)."""
        if self._a_ref is None:
            return 0.0
        return ((a - self._a_ref) - self._offset) / self._slope

    def is_early(self, j: int, a: float) -> bool:
        """True when ``a`` is too early for sample ``j`` (by more than :data:`EARLY_PERIODS`): never sent."""
        return self.ready and self.delay(j, a) < -EARLY_PERIODS * self._slope

    def add(self, j: int, a: float) -> None:
        """A reading whose index ``j`` is known (a device's time) arrived at ``a``: a point of the line."""
        if self._a_ref is None:
            self._a_ref = a
            self._j_start = j
        if self._hull and j <= self._hull[-1][0]:
            raise ValueError(f"sample indices must increase: {j} after {self._hull[-1][0]}")
        self._add_point(j, a - self._a_ref)

    def _add_point(self, j: int, y: float) -> None:
        h = self._hull
        if h and j <= h[-1][0]:
            raise ValueError(f"sample indices must increase: {j} after {h[-1][0]}")
        d = y - (self._offset + self._slope * j)
        self.last_delay_s = d
        self.max_delay_s = max(self.max_delay_s, d)
        if self.ready and d > self.late_s:  # a stalled point: above the line, it can only tilt its end
            if not self._kept_out(y):
                return  # a stall's burst (or too short to tell)
            self.restarts += 1  # a steady stream all above the line: the line is wrong (made in a stall)
            run_s = y - (self._out_since or y)
            log.warning("arrival clock: %.1f s of steady readings above the line: it starts again", run_s)
            self._paced = None
            self._paced_tried = False
            self._firsts.clear()
            h.clear()
            self._n = 0
            self._sum_j = 0.0
            self._j_first = j
        self._out_since = None
        self._out.clear()
        if not h:
            self._j_first = j
        while len(h) >= 2:  # Andrew's monotone chain, the lower half: drop the vertices the new point is under
            (x1, y1), (x2, y2) = h[-2], h[-1]
            if (x2 - x1) * (y - y1) - (y2 - y1) * (j - x1) > 0:
                break
            h.pop()
        h.append((j, y))
        if len(h) > MAX_HULL:
            del h[: MAX_HULL // 2]
            self._j_first = h[0][0]
            self._n = 0
            self._sum_j = 0.0
        self._n += 1
        self._sum_j += j
        self._fit()

    def _kept_out(self, y: float) -> bool:
        """A point kept out of the line at ``y``; True when the run of them is a steady stream over
        :data:`RESTART_WINDOWS` windows (each window with :data:`STEADY` of what the clock says)."""
        W = self.window_s
        if self._out_since is None:
            self._out_since = y
        o = self._out
        o.append(y)
        span = RESTART_WINDOWS * W
        while o[0] < y - span:
            o.popleft()
        if y - self._out_since < span:
            return False
        lo, hi = STEADY
        n = int(RESTART_WINDOWS)
        counts = [0] * n
        for t in o:
            counts[min(n - 1, int((y - t) / W))] += 1
        expected = W / self._slope
        return all(lo * expected <= c <= hi * expected for c in counts)

    def _pace(self) -> float | None:
        """The paced period, snapped to a pace of a whole :data:`PACE_STEP` (None when no such pace is
        near): from the first readings' median spacing per sample, which a loss, a stall's burst or a
        duplicate 10 us after a reading hardly moves; else from the line (losses and duplicates not
        found yet in it make it a few per cent off)."""
        for spacing in (self._first_spacing(), self._slope):
            snapped = self._snap(spacing)
            if snapped is not None:
                return snapped
        log.warning(
            "arrival clock: the stream runs at %.3fx the profile's rate, not a multiple of %g: its period is not held",
            self.nominal_s / self._slope,
            PACE_STEP,
        )
        return None

    def _first_spacing(self) -> float:
        """The first readings' spacing per sample, s: the median over windows of :data:`PACE_WINDOW`
        readings of their time per sample, past the first :data:`PACE_SKIP` of them (a service that
        starts late reads a queue at once). A loaded host reads in clumps (a reading's own gap is then
        0 or several periods, and their median anything between: 6.75x for a 4x stream was seen); over
        a window the clumps average out, and the few windows with a loss, a burst or a duplicate are
        outvoted."""
        pts = self._firsts[int(PACE_SKIP * len(self._firsts)) :]
        k = min(PACE_WINDOW, len(pts) // 4)
        if k < 1:
            return 0.0
        rates = [(pts[i + k][1] - pts[i][1]) / (pts[i + k][0] - pts[i][0]) for i in range(len(pts) - k)]
        return float(np.median(rates))

    def _snap(self, spacing: float) -> float | None:
        if not spacing > 0:
            return None
        pace = self.nominal_s / spacing
        snapped = round(pace / PACE_STEP) * PACE_STEP
        if snapped > 0 and abs(pace / snapped - 1.0) < PACE_SNAP:
            return self.nominal_s / snapped
        return None

    def _fit(self) -> None:
        """The LP's line: the hull edge across the mean index (one point: the nominal slope through it)."""
        h = self._hull
        if len(h) == 1:
            self._slope = self.nominal_s
            self._offset = h[0][1] - self._slope * h[0][0]
            return
        mean_j = self._sum_j / self._n if self._n else h[-1][0]
        # the LP's edge across the mean, over the last FIT_SPAN_S at most (a line that follows a drifting clock)
        mean_j = max(mean_j, h[-1][0] - 0.5 * FIT_SPAN_S / self._slope)
        i0, i1 = 0, len(h) - 1  # the edge [i0, i1 = i0 + 1] with h[i0].j <= mean_j < h[i1].j
        while i1 - i0 > 1:
            mid = (i0 + i1) // 2
            if h[mid][0] <= mean_j:
                i0 = mid
            else:
                i1 = mid
        (x1, y1), (x2, y2) = h[i0], h[i1]
        if self._paced is None and not self._paced_tried and self.ready and len(self._firsts) >= PACE_READINGS:
            self._paced_tried = True
            self._paced = self._pace()
        lo, hi = self._slope_range()  # paced: losses not found yet tilt the newest edges; a clock only drifts
        slope = (y2 - y1) / (x2 - x1)
        if lo <= slope <= hi:
            self._slope, self._offset = slope, y1 - slope * x1
        else:  # the LP with its slope bounded: the line at the bound under the hull (through the vertex it touches)
            self._slope = min(max(slope, lo), hi)
            xs, ys = self._support(self._slope)
            self._offset = ys - self._slope * xs

    def _slope_range(self) -> tuple[float, float]:
        """The slopes the line may take, s per sample: the profile's period range, or once the pace is
        held the paced period within :data:`MAX_DRIFT`."""
        if self._paced is None:
            return PERIOD_RANGE[0] * self.nominal_s, PERIOD_RANGE[1] * self.nominal_s
        return self._paced * (1.0 - MAX_DRIFT), self._paced * (1.0 + MAX_DRIFT)

    def _support(self, slope: float) -> tuple[int, float]:
        """The hull's vertex that a line of ``slope`` under every point touches: the first whose next
        edge is at least as steep (the lower hull's edges steepen from left to right)."""
        h = self._hull
        lo, hi = 0, len(h) - 1
        while lo < hi:
            mid = (lo + hi) // 2
            (x1, y1), (x2, y2) = h[mid], h[mid + 1]
            if (y2 - y1) >= slope * (x2 - x1):
                hi = mid
            else:
                lo = mid + 1
        return h[lo]

    # -- losses -------------------------------------------------------------------------------------
    def place(self, base: int, a: float, unit: int = 1) -> int:
        """A reading arrived at ``a``; ``base`` is its index as if nothing had been lost (a count of
        readings; for a counted feed its counter's steps summed), increasing. Returns its sample index
        ``base + unit L``, with ``L`` the losses found so far (of ``unit`` samples each: 1, or a
        counter's cycle that the counter cannot see).

        The oldest readings' losses are made final here, ``window_s`` after they came and once the
        newest window of arrivals is a steady stream (:data:`STEADY`: not a stall's silence, not the
        burst after it): the least delay over them and every later reading, in whole ``unit`` periods,
        is what was lost before them. A least delay among the newest :data:`NEWEST_SHARE` of the window
        that says more were lost waits too (a queue still draining); both for
        :data:`MAX_WAIT_WINDOWS` windows at most."""
        if self._a_ref is None:
            self._a_ref = a
            self._j_start = base
        self._unit = unit
        y = a - self._a_ref
        last = self._last
        if self._paced is None and (last is None or base > last[0]) and len(self._firsts) < PACE_READINGS:
            self._firsts.append((base, y))
        self._last = (base, y)
        self._push(base, y)
        r = self._recent
        r.append(y)
        while r[0] < y - self.window_s:
            r.popleft()
        self._confirm(y)
        j = base + unit * self.losses
        d = y - (self._offset + self._slope * j)
        self.last_delay_s = d
        self.max_delay_s = max(self.max_delay_s, d)
        return j

    def _push(self, base: int, y: float) -> None:
        P = self._slope
        if self._pending and abs(P - self._p_used) * (base - self._pending[0][0]) > REBUILD_PERIODS * P:
            self._p_used = P  # the slope moved: the pending readings' order again
            self._mins.clear()
            for b, yy in self._pending:
                self._push_min(b, yy)
        self._pending.append((base, y))
        self._push_min(base, y)

    def _push_min(self, base: int, y: float) -> None:
        v = y - self._p_used * base
        m = self._mins
        while m and m[-1][0] >= v:
            m.pop()
        m.append((v, y, base))

    def _steady(self, now: float) -> bool:
        """True when the newest window of arrivals is a steady stream: in each of its quarters
        :data:`STEADY` of what the clock says came (neither a stall's silence nor the burst after it)."""
        lo, hi = STEADY
        W = self.window_s
        r = self._recent
        expected = W / self._slope
        if not lo * expected <= len(r) <= hi * expected or r[0] > now - (1.0 - QUARTER) * W:
            return False
        counts = [0, 0, 0, 0]
        for y in r:
            counts[min(3, int((now - y) / (QUARTER * W)))] += 1
        return min(counts) >= lo * QUARTER * expected

    def _confirm(self, now: float, end: float | None = None) -> None:
        pend, mins = self._pending, self._mins
        W = self.window_s
        full = end is not None or len(pend) * self._slope > MAX_WAIT_WINDOWS * W
        steady = None
        while pend and now - pend[0][1] >= W:
            base, y = pend[0]
            if steady is None:
                steady = self._steady(now)
            if self.ready and not steady and not full:
                return  # what came after it says nothing yet
            if self.ready:
                _, y_min, b_min = mins[0]  # the least delay over this reading and every later one
                unit_s = self._unit * self._slope
                late = y_min - (self._offset + self._slope * (b_min + self._unit * self.losses))
                found = max(0, math.floor(late / unit_s + LINE_SLACK))  # whole periods late: the rest is delay
                if found > 0 and y_min >= now - NEWEST_SHARE * W and not full:
                    return  # among the newest: perhaps a queue still draining
                if end is not None and y_min >= end - NEWEST_SHARE * W:
                    found = 0  # the stream's last readings: nothing after them tells a delay from a loss
                self.losses += found
            pend.popleft()
            if mins[0][2] == base:
                mins.popleft()
            if pend and pend[0][1] - y < self._slope_range()[0] * (pend[0][0] - base):
                continue  # the next came sooner than the IMU can send it: this one was late (a burst's)
            self._add_point(base + self._unit * self.losses, y)

    def flush(self) -> int:
        """The end of the stream: the readings still pending are made final now, when the newest
        window is a steady stream (a burst at the end says nothing of what was lost in it). Returns
        the losses found, in units."""
        if not self._pending:
            return self.losses
        now = self._pending[-1][1]
        if self.ready and self._steady(now):
            self._confirm(now + self.window_s, end=now)
        return self.losses

    def state(self) -> dict[str, Any]:
        """The clock for the JSON's ``feed``: the first sample's due time (the first arrival's clock),
        the period and its difference from the nominal one, the largest and the last delay seen (s), the
        losses it found (in units) and the readings whose losses are not final yet."""
        return {
            "offset_s": round((self._a_ref or 0.0) + self._offset + self._slope * self._j_start, 6)
            if self._a_ref is not None
            else None,
            "period_s": round(self._slope, 9),
            "pace": round(self.nominal_s / self._paced, 6) if self._paced else None,
            "period_ppm": round((self._slope / (self._paced or self.nominal_s) - 1.0) * 1e6, 1),
            "max_delay_s": round(self.max_delay_s, 6),
            "last_delay_s": round(self.last_delay_s, 6),
            "pending": len(self._pending),
            "restarts": self.restarts,
        }
