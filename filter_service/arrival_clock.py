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

from sdins.protocol.json_types import JsonObject

from .clock_line import (
    MIN_SPAN_SAMPLES,
    PACE_GIVE_UP,
    PACE_READINGS,
    PACE_RECHECK,
    PERIOD_RANGE,
    STEADY,
    YOUNG_RECHECK,
    YOUNG_SPAN_S,
    ClockLine,
    young_agrees,
)

log = logging.getLogger(__name__)

LINE_SLACK = 0.1  # of a period: how far the line may sit above the floor when losses are counted
NEWEST_SHARE = 0.25  # a least delay in this newest share of the window may be a queue still draining
DRAIN_UNITS = 0.5  # ... and so is a least delay this many units under the one a window before
DRAIN_RECHECK = 1.0 / 16.0  # (judged again after this share of a window)
FELL_SPAN = (0.5, 0.125)  # ... and so is one the readings from this to this share of a window before were over
FELL_UNITS = 0.25  # ... by this many units
MAX_WAIT_WINDOWS = 16.0  # ... for at most this many windows' worth of readings (a bound on what is kept)
REBUILD_PERIODS = 0.01  # the pending readings' order is made again when the slope moved this much over them
QUARTER = 0.25


class ArrivalClock(ClockLine):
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
        super().__init__(period_s, window_s, late_s)
        self._last: tuple[int, float] | None = None
        #: ``(base, units)``: losses found before the reading ``base``, in order (a sampler takes them).
        self.found: deque[tuple[int, int]] = deque()
        self.judged = -1  # the readings up to this base are final (their losses found)
        self._pending: deque[tuple[int, float]] = deque()  # (base, y) not yet final
        self._mins: deque[tuple[float, float, int]] = deque()  # (y - p_used base, y, base): increasing
        self._p_used = period_s
        self._recent: deque[float] = deque()  # arrivals of the newest window
        self._recent_sorted = True  # ... in order (as a host's clock gives them, unless it steps back)
        self._history: deque[tuple[int, float]] = deque()  # (base, y) of the newest two windows (or YOUNG_SPAN_S)
        self._drain_cache: tuple[float, bool] | None = None
        self._fell_cache: tuple[int, bool] | None = None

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
                self._young_ok = bool(long) and self._spans() and young_agrees(self._slope, newest)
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

    def state(self) -> JsonObject:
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
