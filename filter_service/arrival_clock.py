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
- **the pace** (an emulator's ``--speed``; a real IMU's is 1) is the LP slope of the newest
  :data:`PACE_READINGS` readings once their newer half and newest quarter agree, snapped to a whole
  :data:`PACE_STEP`. Until then a service that starts late may still be draining its queue at its
  own speed (a steeper stream for seconds, on a loaded host), so the line is provisional: every
  reading but a queue's is a point as it comes, it judges early readings, and no loss is judged; the
  readings wait and are judged in order once the pace is held, against a line also under the
  readings the pace came from. A young line whose losses were believed fed on itself: 4,440 samples
  of 4,000 from a loaded host (tests/test_loaded_host.py).
- **a queue still draining** is not a loss: a least delay among the newest readings, one under the
  least delay a window before, or one at the end of a fall (:meth:`ArrivalClock._fell_into`) waits.

>>> clock = ArrivalClock(0.01, window_s=0.5)
>>> arrivals = [0.01 * j + 0.001 * (j % 4) + (0.3 if j == 100 else 0.0) for j in range(300)]
>>> [clock.place(j, a) for j, a in enumerate(arrivals)][-3:]  # a 300 ms stall at sample 100: late, not lost
[297, 298, 299]
>>> round(clock.period_s, 6), round(clock.max_delay_s, 3)
(0.01, 0.3)
"""

from __future__ import annotations

import bisect
import logging
import math
from collections import deque
from itertools import pairwise
from typing import Any

log = logging.getLogger(__name__)

LINE_SLACK = 0.1  # of a period: how far the line may sit above the floor when losses are counted
EARLY_PERIODS = 0.5  # a reading this many periods before the line's next slot was never sent: a duplicate
MIN_SPAN_SAMPLES = 50  # the line judges (early readings, losses) once its points span this many samples
MIN_SPAN_S = 0.5  # ... and this long
PERIOD_RANGE = (1.0 / 8.0, 4.0)  # the period on the host's clock, as a multiple of the nominal one (a
# reading sooner than the least after the one before is a queue's: a late start's, a drain's)
PACE_STEP = 0.25  # the stream's pace (nominal / host period: an emulator's --speed) is a multiple of this ...
PACE_SNAP = 0.03  # ... when the readings say within this of one (else the line's own, not held) ...
PACE_LOSS = 0.1  # ... or this much under the next one (the readings' losses, not found yet, slow them)
PACE_READINGS = 1024  # the newest readings whose spacing says the pace (tried every PACE_RECHECK readings) ...
PACE_RECHECK = 64
YOUNG_AGREE = 0.1  # until the pace is tried, the line judges while the newest readings' slope is its own within this
YOUNG_RECHECK = 16  # (asked again every this many readings) ...
YOUNG_SPAN_S = 1.0  # ... over the newest readings of this long
PACE_GIVE_UP = 8  # ... and after this many times as many readings, what they say (a stream that never settles)
FIT_SPAN_S = 30.0  # the line is the LP's over about this much of the newest arrivals
MAX_DRIFT = 5e-4  # then the period stays within this of the paced one (a crystal is within 1e-4)
MAX_HULL = 4096  # hull vertices kept (the oldest half dropped beyond: the line then follows a drifting clock)
NEWEST_SHARE = 0.25  # a least delay in this newest share of the window may be a queue still draining
DRAIN_UNITS = 0.5  # ... and so is a least delay this many units under the one a window before
DRAIN_RECHECK = 1.0 / 16.0  # (judged again after this share of a window)
FELL_SPAN = (0.5, 0.125)  # ... and so is one the readings from this to this share of a window before were over
FELL_UNITS = 0.25  # ... by this many units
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
        self._j_first = 0  # the line's first point's index and arrival (their span says when it is ready:
        self._y_first = 0.0  # in arrival time, which a burst read at once does not fill)
        self._j_start = 0  # the first reading's
        self._slope = period_s
        self._offset = 0.0  # the line: a - a_ref = offset + slope j
        self._paced: float | None = None  # the period the pace says, once the line was first ready
        self._paced_tried = False
        self._pace_seen = 0  # readings seen while the pace was not tried
        self._young_ok = False  # until then: the newest readings agree with the line's slope
        self._indexed = False  # the points' indices are known (add(): a device's time)
        self._seed: tuple[int, float] | None = None  # (base, y): the pace's least-delayed reading
        self._firsts: deque[tuple[int, float]] = deque(maxlen=PACE_READINGS)  # the newest readings' (base, y): the pace
        self._last: tuple[int, float] | None = None
        self.max_delay_s = 0.0
        self.last_delay_s = 0.0
        self.losses = 0  # found by place(), in units
        #: ``(base, units)``: losses found before the reading ``base``, in order (a sampler takes them).
        self.found: deque[tuple[int, int]] = deque()
        self.judged = -1  # the readings up to this base are final (their losses found)
        self._unit = 1
        self._pending: deque[tuple[int, float]] = deque()  # (base, y) not yet final
        self._mins: deque[tuple[float, float, int]] = deque()  # (y - p_used base, y, base): increasing
        self._p_used = period_s
        self._recent: deque[float] = deque()  # arrivals of the newest window
        self._recent_sorted = True  # ... in order (as a host's clock gives them, unless it steps back)
        self._history: deque[tuple[int, float]] = deque()  # (base, y) of the newest two windows (or YOUNG_SPAN_S)
        self._drain_cache: tuple[float, bool] | None = None
        self._fell_cache: tuple[int, bool] | None = None

    # -- the line -----------------------------------------------------------------------------------
    @property
    def period_s(self) -> float:
        """The IMU's period on the host's clock, s."""
        return self._slope

    @property
    def ready(self) -> bool:
        """True once the line can judge a reading: its points span enough samples and arrival time, and
        its slope is the stream's: the pace was tried (:data:`PACE_READINGS`), or until then the
        newest readings agree with it (:func:`_young_agrees`); or its points' indices are known
        (:meth:`add`: a device's time). A queue read at once after a late start
        (a loaded host drains it at its own speed) is a steeper stream for all a young line can tell,
        and losses found by it would feed on themselves."""
        if self._paced_tried and self._seed is not None:
            return True  # the line is under the readings the pace came from
        return self._spans() and (self._indexed or self._paced_tried or self._young_ok)

    def _spans(self) -> bool:
        """True when the line's points span :data:`MIN_SPAN_SAMPLES` and :data:`MIN_SPAN_S` of arrivals."""
        if len(self._hull) < 2:
            return False
        span_j = self._hull[-1][0] - self._j_first
        return span_j >= MIN_SPAN_SAMPLES and self._hull[-1][1] - self._y_first >= MIN_SPAN_S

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
        self._indexed = True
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
            if not self._kept_out(y) or not self._paced_tried:
                return  # a stall's burst (or too short to tell; or a provisional line's loss, judged later)
            self.restarts += 1  # a steady stream all above the line: the line is wrong (made in a stall)
            run_s = y - (self._out_since or y)
            log.warning("arrival clock: %.1f s of steady readings above the line: it starts again", run_s)
            self._paced = None
            self._paced_tried = False
            self._seed = None
            self._pace_seen = 0
            self._firsts.clear()
            h.clear()
            self._n = 0
            self._sum_j = 0.0
            self._j_first, self._y_first = j, y
        self._out_since = None
        self._out.clear()
        if not h:
            self._j_first, self._y_first = j, y
        while len(h) >= 2:  # Andrew's monotone chain, the lower half: drop the vertices the new point is under
            (x1, y1), (x2, y2) = h[-2], h[-1]
            if (x2 - x1) * (y - y1) - (y2 - y1) * (j - x1) > 0:
                break
            h.pop()
        h.append((j, y))
        if len(h) > MAX_HULL:
            del h[: MAX_HULL // 2]
            self._j_first, self._y_first = h[0]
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

    def _try_pace(self, final: bool = False) -> None:
        """The stream's pace from the newest :data:`PACE_READINGS` readings, once they agree with
        themselves: the LP line's slope (module docstring) over their newer half and over their
        newest quarter within :data:`PACE_SNAP`. Until then a queue is still draining (a service that
        starts late reads one at once, and a loaded host drains it at its own speed: a steeper stream
        for seconds), and the line does not judge. Under the points, not through them: a loaded host's
        clumps and stalls only add points above it (a median of windows' spacings was 4-6 % off with
        100 ms clumps at 400 readings/s); a loss or a duplicate moves it by one part in the readings'
        count. Held when it is near a whole :data:`PACE_STEP`, else the line's slope stays free;
        ``final``: what the newer half says, agreeing or not."""
        pts = list(self._firsts)
        half, quarter = _lp_slope(pts[len(pts) // 2 :]), _lp_slope(pts[3 * len(pts) // 4 :])
        if not (half > 0 and quarter > 0) or (abs(quarter / half - 1.0) > PACE_SNAP and not final):
            return
        self._paced_tried = True
        self._firsts.clear()
        self._hull.clear()  # the provisional line: made again of the readings as they are judged
        self._n, self._sum_j = 0, 0.0
        self._paced = self._snap(half)
        # until the judged readings reach them, the line is also under the readings the pace came from
        # (the oldest waiting ones may be a queue drained: alone, they would make the line late)
        self._slope = self._paced or half
        newer = pts[len(pts) // 2 :]
        self._seed = min(newer, key=lambda p: p[1] - self._slope * p[0])
        self._offset = self._seed[1] - self._slope * self._seed[0]
        if self._paced is None:
            log.warning(
                "arrival clock: the stream runs at %.3fx the profile's rate, not a multiple of %g: "
                "its period is not held",
                self.nominal_s / half,
                PACE_STEP,
            )

    def _snap(self, spacing: float) -> float | None:
        if not spacing > 0:
            return None
        pace = self.nominal_s / spacing
        snapped = round(pace / PACE_STEP) * PACE_STEP
        if snapped > 0 and abs(pace / snapped - 1.0) < PACE_SNAP:
            return self.nominal_s / snapped
        above = math.ceil(pace / PACE_STEP) * PACE_STEP  # losses only slow the readings down
        if pace / above > 1.0 - PACE_LOSS:
            return self.nominal_s / above
        return None

    def _fit(self) -> None:
        """The LP's line: the hull edge across the mean index (one point: the nominal slope through it)."""
        h = self._hull
        if self._seed is not None and h[-1][0] >= self._seed[0] + self._unit * self.losses:
            self._seed = None  # the judged readings reached the pace's: they are in the line
        if len(h) == 1:
            self._slope = self._paced or self.nominal_s
            self._offset = h[0][1] - self._slope * h[0][0]
            self._under_seed()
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
        lo, hi = self._slope_range()  # paced: losses not found yet tilt the newest edges; a clock only drifts
        slope = (y2 - y1) / (x2 - x1)
        if lo <= slope <= hi:
            self._slope, self._offset = slope, y1 - slope * x1
        else:  # the LP with its slope bounded: the line at the bound under the hull (through the vertex it touches)
            self._slope = min(max(slope, lo), hi)
            xs, ys = self._support(self._slope)
            self._offset = ys - self._slope * xs
        self._under_seed()

    def _under_seed(self) -> None:
        """The line under the pace's least-delayed reading too, while the judged readings have not
        reached it (its index with the losses found so far: if more were lost before it, the line is
        later than the clock, and judges fewer losses, not more)."""
        if self._seed is not None:
            b, y = self._seed
            self._offset = min(self._offset, y - self._slope * (b + self._unit * self.losses))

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
        if not self._paced_tried and (last is None or base > last[0]):
            self._firsts.append((base, y))
            self._pace_seen += 1
            if len(self._firsts) == PACE_READINGS and self._pace_seen % PACE_RECHECK == 0:
                self._try_pace(final=self._pace_seen >= PACE_GIVE_UP * PACE_READINGS)
            if not self._paced_tried and self._pace_seen % YOUNG_RECHECK == 0:
                newest = list(self._history)
                long = newest and newest[-1][1] - newest[0][1] >= YOUNG_SPAN_S
                self._young_ok = bool(long) and self._spans() and _young_agrees(self._slope, newest)
        if not self._paced_tried:
            self._provisional(base, y, last)
        self._last = (base, y)
        self._push(base, y)
        r = self._recent
        if r and y < r[-1]:
            self._recent_sorted = False
        r.append(y)
        while r[0] < y - self.window_s:
            r.popleft()
        hist = self._history
        hist.append((base, y))
        keep = y - 1.25 * max(2.0 * self.window_s, YOUNG_SPAN_S)
        if self._pending:  # (and what came just before the oldest pending reading: a least delay's fall)
            keep = min(keep, self._pending[0][1] - FELL_SPAN[0] * self.window_s)
        while hist[0][1] < keep:
            hist.popleft()
        self._confirm(y)
        j = base + unit * self.losses
        d = y - (self._offset + self._slope * j)
        self.last_delay_s = d
        self.max_delay_s = max(self.max_delay_s, d)
        return j

    def _provisional(self, base: int, y: float, last: tuple[int, float] | None) -> None:
        """Until the pace is tried the line is provisional: every reading is a point as it comes (the
        one before once this one says it was not a queue's), nothing is judged lost. The line judges
        early readings (each point under it, the newest too), and the readings wait for the pace."""
        if last is None or base <= last[0]:
            return
        if y - last[1] >= PERIOD_RANGE[0] * self.nominal_s * (base - last[0]):
            if not self._hull or last[0] > self._hull[-1][0]:
                self._add_point(*last)

    def _push(self, base: int, y: float) -> None:
        self._pending.append((base, y))
        if not self._reorder():
            self._push_min(base, y)

    def _reorder(self) -> bool:
        """The pending readings' order by delay made again when the slope moved by more than
        :data:`REBUILD_PERIODS` over them (True then): a least delay by a stale slope is not the least."""
        P, pend = self._slope, self._pending
        if not pend or abs(P - self._p_used) * (pend[-1][0] - pend[0][0]) <= REBUILD_PERIODS * P:
            return False
        self._p_used = P
        self._mins.clear()
        for b, yy in pend:
            self._push_min(b, yy)
        return True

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
        # what the clock says, once the pace was tried (before, the line's slope may be a burst's: the
        # window is judged by its own mean, or a wrong slope would keep every window unsteady)
        expected = W / self._slope if self._paced_tried else float(len(r))
        if not lo * expected <= len(r) <= hi * expected or r[0] > now - (1.0 - QUARTER) * W:
            return False
        q = QUARTER * W
        if self._recent_sorted:  # each quarter's count where its readings begin (as the loop below counts)
            ends = [_first_within(r, now, q, k) for k in (2, 1, 0)]
            counts = [len(r) - ends[2], ends[2] - ends[1], ends[1] - ends[0], ends[0]]
        else:  # (an arrival earlier than the one before: the host's clock stepped back)
            counts = [0, 0, 0, 0]
            for y in r:
                counts[min(3, int((now - y) / q))] += 1
        return min(counts) >= lo * QUARTER * expected

    def _confirm(self, now: float, end: float | None = None) -> None:
        pend, mins = self._pending, self._mins
        W = self.window_s
        if not self._paced_tried:
            return  # the readings wait for the pace (the line is provisional: a queue drained may be in it)
        full = end is not None or (bool(pend) and now - pend[0][1] > MAX_WAIT_WINDOWS * W)
        steady = None
        draining, drain_for = False, -1
        ref = now if end is None else end  # the newest arrival the readings after it are judged by
        while pend and now - pend[0][1] >= W:
            base, y = pend[0]
            self._reorder()  # (a point added below may have moved the slope)
            if steady is None:
                steady = self._steady(now)
            if self.ready and not steady and not full:
                return  # what came after it says nothing yet
            if self.ready:
                _, y_min, b_min = mins[0]  # the least delay over this reading and every later one
                unit_s = self._unit * self._slope
                late = y_min - (self._offset + self._slope * (b_min + self._unit * self.losses))
                found = max(0, math.floor(late / unit_s + LINE_SLACK))  # whole periods late: the rest is delay
                if found > 0 and drain_for != b_min:  # (judged again for another least delay)
                    drain_for = b_min
                    draining = y_min >= ref - NEWEST_SHARE * W or self._draining(ref) or self._fell_into(b_min, y_min)
                if found > 0 and draining:
                    if not full:
                        return  # perhaps a queue still draining: what comes next tells
                    found = 0  # made final while a queue drains: late, not lost (a loss shows in later readings)
                if found:
                    log.debug(
                        "arrival clock: %d lost before the reading at %.3f s (least delay %.4f s at %.3f s)",
                        found * self._unit,
                        y,
                        late,
                        y_min,
                    )
                self.losses += found
                if found:
                    self.found.append((base, found))
            pend.popleft()
            self.judged = base
            if mins[0][2] == base:
                mins.popleft()
            if pend and pend[0][1] - y < self._slope_range()[0] * (pend[0][0] - base):
                continue  # the next came sooner than the IMU can send it: this one was late (a burst's)
            self._add_point(base + self._unit * self.losses, y)

    def _draining(self, ref: float) -> bool:
        """True when the least delay still falls: over the newest :data:`NEWEST_SHARE` of a window
        before ``ref`` it is under the least delay a window earlier (over the window before the last)
        by :data:`DRAIN_UNITS` of a unit. A queue that a loaded host drains at little more than the
        stream's rate keeps the least delay up for seconds, falling slowly under its clumps' noise; a
        loss is a step, after which the least delay stays up. Judged again every
        :data:`DRAIN_RECHECK` of a window at most (it costs the readings of two windows)."""
        W = self.window_s
        cached = self._drain_cache
        if cached is not None and 0.0 <= ref - cached[0] < DRAIN_RECHECK * W:
            return cached[1]
        newest = older = math.inf
        c0, P, L = self._offset, self._slope, self._unit * self.losses
        for b, y in reversed(self._history):
            if y > ref:
                continue
            if y < ref - 2.0 * W:
                break
            d = y - (c0 + P * (b + L))
            if y >= ref - NEWEST_SHARE * W:
                newest = min(newest, d)
            elif y < ref - W:
                older = min(older, d)
        falling = older < math.inf and newest < older - DRAIN_UNITS * self._unit * P
        self._drain_cache = (ref, falling)
        return falling

    def _fell_into(self, b_min: int, y_min: float) -> bool:
        """True when the least delay (at ``y_min``, of reading ``b_min``) is the end of a fall: the
        readings :data:`FELL_SPAN` of a window before it were all later by :data:`FELL_UNITS` of a unit
        or more.
        A loaded host's slow drain cut by a stall leaves its least delay just before the stall; a loss
        is a step, and the readings before the least delay were at its level or under it."""
        cached = self._fell_cache
        if cached is not None and cached[0] == b_min:
            return cached[1]
        c0, P, L = self._offset, self._slope, self._unit * self.losses
        since, until = y_min - FELL_SPAN[0] * self.window_s, y_min - FELL_SPAN[1] * self.window_s
        before = math.inf
        pend = self._pending
        if pend and since < pend[0][1]:  # (the readings before the oldest pending one are in the history)
            for b, y in self._history:
                if y >= pend[0][1]:
                    break
                if since <= y < until:
                    before = min(before, y - (c0 + P * (b + L)))
        for b, y in pend:
            if y >= until or b >= b_min:
                break
            if y >= since:
                before = min(before, y - (c0 + P * (b + L)))
        d_min = y_min - (c0 + P * (b_min + L))
        fell = before < math.inf and before > d_min + FELL_UNITS * self._unit * P
        self._fell_cache = (b_min, fell)
        return fell

    def flush(self) -> int:
        """The end of the stream: the readings still pending are made final now, when the newest
        window is a steady stream (a burst at the end says nothing of what was lost in it). Returns
        the losses found, in units."""
        if not self._pending:
            return self.losses
        paced_now = False
        if not self._paced_tried and len(self._firsts) >= 2 * MIN_SPAN_SAMPLES:
            self._try_pace(final=True)  # a stream shorter than the pace's readings: what they say
            paced_now = self._paced_tried
        now = self._pending[-1][1]
        if (self.ready or paced_now) and self._steady(now):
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


def _lp_slope(pts: list[tuple[int, float]]) -> float:
    """The slope of the LP line (module docstring) under ``pts`` ``(j, y)``, j increasing, s per sample:
    the edge of their lower convex hull across their mean ``j``."""
    h: list[tuple[int, float]] = []
    for j, y in pts:
        while len(h) >= 2 and (h[-1][0] - h[-2][0]) * (y - h[-2][1]) - (h[-1][1] - h[-2][1]) * (j - h[-2][0]) <= 0:
            h.pop()
        h.append((j, y))
    mean_j = sum(j for j, _ in pts) / len(pts)
    for (x1, y1), (x2, y2) in pairwise(h):
        if x2 > mean_j:
            return (y2 - y1) / (x2 - x1)
    (x1, y1), (x2, y2) = h[-2], h[-1]
    return (y2 - y1) / (x2 - x1)


def _young_agrees(slope: float, newest: list[tuple[int, float]]) -> bool:
    """True when a young line's ``slope`` (s per sample) is the one of the ``newest`` readings'
    ``(base, y)`` and of their newer half, each within :data:`YOUNG_AGREE` (their LP lines'; at
    least :data:`MIN_SPAN_SAMPLES` of them): a queue drained in them (a late start's) makes the two
    differ, and a line made of it differs from both once it is gone."""
    half = [p for p in newest if p[1] >= 0.5 * (newest[0][1] + newest[-1][1])]
    if len(half) < MIN_SPAN_SAMPLES or half[-1][0] - half[0][0] < MIN_SPAN_SAMPLES:
        return False
    slopes = (slope, _lp_slope(newest), _lp_slope(half))
    return max(slopes) < (1.0 + YOUNG_AGREE) * min(slopes)


def _first_within(r: deque[float], now: float, q: float, k: int) -> int:
    """The first index of sorted arrivals ``r`` whose quarter ``int((now - y) / q)`` is ``k`` or less
    (the loop's count in :meth:`ArrivalClock._steady`): bisected on ``y > now - (k + 1) q``, then moved
    to where that quarter's own test says (the two round differently at the boundary)."""
    i = bisect.bisect_right(r, now - (k + 1) * q)
    while i > 0 and int((now - r[i - 1]) / q) <= k:
        i -= 1
    while i < len(r) and int((now - r[i]) / q) > k:
        i += 1
    return i
