"""The line under a stream's arrival points: the IMU's clock on the host's (:mod:`.arrival_clock`
says why a lower envelope, and how a loss, a stall and a duplicate look against it).

:class:`ClockLine` keeps the lower convex hull of the points ``(j, a_j)`` and the LP line across it
(Moon, Skelly and Towsley's), finds the stream's pace, and judges early readings;
:class:`~.arrival_clock.ArrivalClock` adds the losses, which it finds against this line.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from itertools import pairwise

log = logging.getLogger(__name__)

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
STEADY = (0.5, 1.5)  # readings in the newest window, as a share of what the clock says: a steady stream
RESTART_WINDOWS = 4.0  # a steady stream kept out of the line for this many windows: the line starts again


class ClockLine:
    """The line under the arrival points (the module docstring); the losses found against it (in
    units: :attr:`losses`, of :attr:`_unit` samples each) are its subclass's, :class:`~.arrival_clock.ArrivalClock`.

    Parameters are :class:`~.arrival_clock.ArrivalClock`'s.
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
        self.max_delay_s = 0.0
        self.last_delay_s = 0.0
        self.losses = 0  # found by place(), in units
        self._unit = 1

    # -- the line -----------------------------------------------------------------------------------
    @property
    def period_s(self) -> float:
        """The IMU's period on the host's clock, s."""
        return self._slope

    @property
    def ready(self) -> bool:
        """True once the line can judge a reading: its points span enough samples and arrival time, and
        its slope is the stream's: the pace was tried (:data:`PACE_READINGS`), or until then the
        newest readings agree with it (:func:`young_agrees`); or its points' indices are known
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


def young_agrees(slope: float, newest: list[tuple[int, float]]) -> bool:
    """True when a young line's ``slope`` (s per sample) is the one of the ``newest`` readings'
    ``(base, y)`` and of their newer half, each within :data:`YOUNG_AGREE` (their LP lines'; at
    least :data:`MIN_SPAN_SAMPLES` of them): a queue drained in them (a late start's) makes the two
    differ, and a line made of it differs from both once it is gone."""
    half = [p for p in newest if p[1] >= 0.5 * (newest[0][1] + newest[-1][1])]
    if len(half) < MIN_SPAN_SAMPLES or half[-1][0] - half[0][0] < MIN_SPAN_SAMPLES:
        return False
    slopes = (slope, _lp_slope(newest), _lp_slope(half))
    return max(slopes) < (1.0 + YOUNG_AGREE) * min(slopes)
