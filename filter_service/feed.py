"""A feed profile's readings to the service's samples: increments in body axes on the feed's time base.

Rates become increments over the sample's duration (``dtheta = omega T``); increments are taken as
they are, a delta quaternion as its rotation vector, running sums as their steps (:mod:`.sums`). Body
axes are ``mount @ sensor``. The time base (docs/feeds.md has the whole story):

- ``time = "device"``: the device's sample time; a step of more than 1.5 periods is a gap. A device
  time that jumps is not believed until the next sample continues from it (``time_jump``,
  ``time_rebased``); a reading whose time frame was lost or jumped alone is placed between its
  neighbours when they leave it room (``time_inferred``).
- ``time = "arrival"``: the IMU's clock is the lower envelope of the arrival times
  (:mod:`.arrival_clock`): delays never lose a sample; a loss is found once the least delay over a
  window has stayed a period up, and the readings later than the line allows wait for its word, so a
  loss is placed where it was. A reading earlier than the clock allows is a duplicate (``early``). A
  rolling counter (``group = "counter"``) counts losses at once (the clock only its whole cycles); a
  repeated or older sample is dropped (``repeated``, ``out_of_order``).

What did not come (an instrument, an axis, a sample) is NaN until the :class:`~.bridge.Bridge` fills it
from both sides and says what it owes the filter (``imputed_dv``/``imputed_dtheta``, ``bridge_var``).

>>> from sdins.protocol.feeds import Reading, load_profile
>>> s = FeedSampler(load_profile("j1939"))
>>> out = s.add(Reading(0.01, None, np.zeros(3), np.array([0.0, 0.0, 9.81])))
>>> out[0].index, out[0].duration_s, out[0].dv.round(6).tolist()
(0, 0.01, [0.0981, 0.0, 0.0])
>>> [x.index for x in s.add(Reading(0.3, None, np.zeros(3), np.array([0.0, 0.0, 9.81])))]  # late: not lost
[1]
"""

from __future__ import annotations

import math
from collections import Counter, deque
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sdins.protocol.feeds import Reading
from sdins.protocol.feeds.arrival import MeanStep
from sdins.protocol.feeds.profile import Profile
from sdins.protocol.feeds.reading import has_nan
from sdins.protocol.json_types import JsonObject

from .arrival_clock import ArrivalClock
from .bridge import Bridge, bridge_floor
from .clock_line import PERIOD_RANGE
from .rounding import rounding_kind, rounding_time_s
from .samples import Sample
from .sums import RunningSums

FloatArray = NDArray[np.floating[Any]]
GAP_PERIODS = 1.5  # a device-time step longer than this many periods is a gap
LOSS_WINDOW_MIN_S = 0.5  # the arrival clock's window: a delay that lasts this long (at least) is a loss
LOSS_WINDOW_JITTERS = 10.0  # ... and this many times the profile's arrival jitter
DUPLICATE_PERIODS = 0.1  # an incomplete reading this soon after one with its instrument: a duplicate
STEP_READINGS = 20  # a burst's reading near the last is the next sample once the mean step is over this many
GAP_SLACK_SAMPLES = 2.0  # a device-time gap may exceed what the arrivals allow by this many samples
DITHER_WINDOW = 100_000  # readings kept to tell dithered rounding from a reading standing on a count
MAX_UNTIMED = 4  # readings without a time (their time frame lost or corrupted) placed between two timed ones
HOLD_PERIODS = 0.5  # an arrival this many units (periods; a counter's cycles) late: held until the clock judged it


def _step(a: FloatArray, b: FloatArray) -> float:
    """``float(np.abs(a - b).sum())`` of two 3-vectors, bit for bit (numpy sums three left to right), in a
    fifth of its time."""
    x0, x1, x2 = a.tolist()
    y0, y1, y2 = b.tolist()
    return abs(x0 - y0) + abs(x1 - y1) + abs(x2 - y2)


class FeedSampler:
    """Readings in, samples out (body axes, in order, with their durations).

    Parameters
    ----------
    profile : Profile
        A CAN or serial feed profile.
    mount : ndarray, shape (3, 3), optional
        ``body = mount @ sensor``; the profile's by default.
    """

    def __init__(self, profile: Profile, mount: FloatArray | None = None) -> None:
        self.profile = profile
        self.mount = np.array(profile.mount if mount is None else mount, dtype=float)
        self.period_s = profile.period_s
        self.stats: Counter[str] = Counter()
        self.reset()

    def reset(self) -> None:
        self.next_index = 0
        p = self.profile
        window = max(LOSS_WINDOW_MIN_S, LOSS_WINDOW_JITTERS * p.arrival_jitter_s)
        late = max(p.arrival_jitter_s, 2.0 * p.period_s)  # a point this late is a stall's: out of the line
        self.clock = ArrivalClock(p.period_s, window, late)  # the IMU's clock on the host's, from arrivals
        self._last_arrival: float | None = None  # device: the last placed sample's arrival
        self._last_reading: Reading | None = None  # arrival: the last reading taken
        self._steps = MeanStep(STEP_READINGS)  # each instrument's mean |change| between readings, SI
        self._base = -1  # arrival: the last reading's index as if nothing were lost (counted: the counter's steps)
        self._slot_next = 0  # arrival: the index the clock would give the next reading
        self._placed: deque[tuple[int, Reading]] = deque()  # arrival: readings held until the clock judged them
        self._found_units = 0  # arrival: the clock's losses given out as samples
        self._jumped: Reading | None = None  # device: a reading whose time jumped, until the next confirms it
        self._untimed: list[Reading] = []  # device: readings without a time to believe, until the next timed one
        self._counter: int | None = None  # arrival: the last placed sample's rolling counter
        self._last_device: float | None = None
        self.start_s: float | None = None  # device time of sample 0's start
        self._first: dict[str, list[FloatArray]] = {"gyro": [], "accel": []}  # the first readings (sensor axes)
        self.sums = RunningSums(p)  # an integrated feed's sums to increments
        self._integrated = self.sums.on
        self.bridge = Bridge(p.period_s, bridge_floor(p), self._integrated)  # lost increments filled from both sides
        self._mount_sq = self.mount * self.mount  # a sensor-axis variance's diagonal in body axes

    def _increment(self, kind: str, value: FloatArray | None, duration: float) -> tuple[FloatArray, bool]:
        """(increment in sensor axes over ``duration``, NaN where it did not come; imputed?)"""
        if value is None:
            return np.full(3, np.nan), True
        missing = has_nan(value)  # (a reading of some axes: a frame of three lost)
        first = self._first[kind]
        if len(first) < DITHER_WINDOW and not missing:
            first.append(value)
        inst = self.profile.gyro if kind == "gyro" else self.profile.accel
        if inst.quantity == "rate":
            return value * duration, missing
        return value, missing

    def _sample(
        self, index: int, duration: float, gyro: FloatArray | None, accel: FloatArray | None, gap: int = 0
    ) -> Sample:
        """A sample in sensor axes (mounted once the bridge lets it go: :meth:`_mounted`)."""
        carrier = False
        if self._integrated[0] and gyro is not None:
            gyro, carrier = self._step("gyro", gyro, index)
        if self._integrated[1] and accel is not None:
            accel, c = self._step("accel", accel, index)
            carrier = carrier or c
        dth, imp_th = self._increment("gyro", gyro, duration)
        dv, imp_v = self._increment("accel", accel, duration)
        if imp_th or imp_v:
            self.stats["imputed"] += 1
        g = gap if gap else int(imp_th or imp_v)
        span = max(1, g) if imp_th and imp_v else 1  # a hole's imputed sample stands for the hole
        if carrier:
            return Sample(index, dth, dv, imp_th, imp_v, g, duration_s=duration, span=span, carrier=True)
        return Sample(index, dth, dv, imp_th, imp_v, g, duration_s=duration, span=span)

    def _step(self, kind: str, total: FloatArray, index: int) -> tuple[FloatArray | None, bool]:
        """An integrated reading's running sum as the increment since the last (:class:`~.sums.RunningSums`)."""
        d, spans, beyond = self.sums.step(kind, total, index)
        if beyond:
            self.stats["beyond_limits"] += 1
        return d, spans

    def _mounted(self, samples: list[Sample]) -> list[Sample]:
        """Samples the bridge let go, turned into body axes (their bridge's variances too)."""
        m = self.mount
        if len(samples) == 1:
            s = samples[0]
            s.dtheta, s.dv = m @ s.dtheta, m @ s.dv
        elif samples:
            mat_T = m.T
            dth = np.array([s.dtheta for s in samples]) @ mat_T  # (body = mount @ sensor, a row per sample)
            dv = np.array([s.dv for s in samples]) @ mat_T
            for s, a, b in zip(samples, dth, dv, strict=True):
                s.dtheta, s.dv = a, b
        for s in samples:
            if s.bridge_var is not None:
                v = s.bridge_var
                s.bridge_var = np.concatenate([self._mount_sq @ v[:3], self._mount_sq @ v[3:]])
        return samples

    def rounding(self, kind: str, up_b: FloatArray | None = None) -> str:
        """How an instrument's first readings round (:func:`~.rounding.rounding_kind`)."""
        inst = self.profile.gyro if kind == "gyro" else self.profile.accel
        return rounding_kind(np.asarray(self._first[kind]), inst.resolution_si, self.mount, up_b)

    def rounding_time_s(self, kind: str, up_b: FloatArray | None = None) -> float:
        """How long an instrument's rounding error lasts, s (:func:`~.rounding.rounding_time_s`)."""
        inst = self.profile.gyro if kind == "gyro" else self.profile.accel
        return rounding_time_s(np.asarray(self._first[kind]), inst.resolution_si, self.period_s, self.mount, up_b)

    def clock_state(self) -> JsonObject:
        """The arrival clock (:meth:`ArrivalClock.state`): offset, period, the largest delay, s."""
        return self.clock.state()

    def add(self, r: Reading) -> list[Sample]:
        """One reading; returns the samples it lets go, body axes (a sample with something lost, and
        those after it, wait for the samples after the hole: :class:`~.bridge.Bridge`)."""
        raw = self._place(r)
        if not raw:
            return raw
        if len(raw) == 1:
            return self._mounted(self.bridge.push(raw[0]))
        return self._mounted(self.bridge.push_many(raw))

    def _place(self, r: Reading) -> list[Sample]:
        """One reading's samples on the time base, sensor axes (an imputed one first where a gap was seen)."""
        if r.gyro is None and r.accel is None:
            return []
        if not math.isfinite(r.arrival_s):
            self.stats["no_time"] += 1
            return []
        if self.profile.time == "device":
            return self._add_device(r)
        if self._duplicate(r):
            self.stats["early"] += 1
            return []
        return self._add_arrival(r)

    def add_many(self, readings: list[Reading]) -> list[Sample]:
        """:meth:`add` of each reading of ``readings`` (one read's), in order: the same samples, the mount
        turning them into body axes at once (a matrix product per read, not two per sample)."""
        if len(readings) < 2:
            return [s for r in readings for s in self.add(r)]
        raw = [s for r in readings for s in self._place(r)]
        return self._mounted(self.bridge.push_many(raw))

    def _duplicate(self, r: Reading) -> bool:
        """An uncounted feed's reading that is part of one that came just before: incomplete, within
        :data:`DUPLICATE_PERIODS` of the last reading, with an instrument that one already had (a frame
        sent again or by a node on the feed's address, after its sample was whole). Known without the
        clock, so also in the first second, before the clock knows the stream. In a stall's burst
        (the clock says the reading is late) and before the clock knows the stream (a late start's
        queue, read at once) time does not tell: a reading whose shared instrument is within
        :data:`NEXT_STEPS` mean steps of the last one's (and not the same) is the next sample, the rest
        of it lost."""
        last, self._last_reading = self._last_reading, r
        if last is None or self.profile.counter_modulo > 1:
            return False
        steps: dict[str, float] = {}
        for k, a, b in (("gyro", r.gyro, last.gyro), ("accel", r.accel, last.accel)):
            if a is not None and b is not None and (step := _step(a, b)) == step:  # (an axis lost: NaN)
                steps[k] = step
        if not r.complete and steps and r.arrival_s - last.arrival_s < DUPLICATE_PERIODS * self.profile.period_s:
            # late: in a burst (and before the clock knows the stream: a late start's queue may be one)
            late = not self.clock.ready or self.clock.delay(self._slot_next, r.arrival_s) > 0.5 * self.clock.period_s
            if not (late and all(0.0 < d and self._steps.near(k, d) for k, d in steps.items())):
                self._last_reading = last
                return True  # (in a burst a reading near the last is the next sample, the rest of it lost)
        for k, d in steps.items():  # the mean step between readings, per instrument
            self._steps.add(k, d)
        return False

    def flush(self) -> list[Sample]:
        """The end of the stream: an arrival-timed feed's last losses, found now (an imputed sample),
        and every sample the bridge holds, bridged with what came after its hole."""
        out: list[Sample] = []
        if self.profile.time != "device" and self._base >= 0:
            M = self.profile.counter_modulo
            unit = M if M > 1 else 1
            j = self._base + unit * self.clock.flush()
            raw = self._release_placed(final=True)
            if j >= self.next_index:
                raw.append(self._lost(j + 1 - self.next_index, (j + 1 - self.next_index) * self.period_s))
            out += self.bridge.push_many(raw)
        return self._mounted(out + self.bridge.flush())

    def _lost(self, lost: int, duration: float) -> Sample:
        """The imputed sample over ``lost`` samples of which nothing came."""
        self.stats["lost"] += lost
        s = self._sample(self.next_index, duration, None, None, gap=lost)
        self.next_index += lost
        return s

    def _add_device(self, r: Reading) -> list[Sample]:
        T = self.period_s
        t, a = r.device_s, r.arrival_s
        out: list[Sample] = []
        if t is None or not math.isfinite(t):
            if t is None and self._last_device is not None and len(self._untimed) < MAX_UNTIMED:
                self._untimed.append(r)  # its time frame lost: placed by the samples around it
                return out
            self.stats["no_time"] += 1
            return out
        if self._last_device is None:
            self._last_device = t - T
            self.start_s = t - T
        d = t - self._last_device
        if not 0.0 < d <= self._believable_s(a):
            jumped, self._jumped = self._jumped, None
            if jumped is None or not 0.0 < t - float(jumped.device_s or 0.0) <= GAP_PERIODS * T:
                self._jumped = r  # not believed until the next sample continues from it
                self.stats["time_jump"] += 1
                return out
            # the stream goes on from the jumped time: a new time base, the gap as long as the arrivals say
            self.stats["time_rebased"] += 1
            self.stats["time_jump"] -= 1
            went = jumped.arrival_s - (self._last_arrival or jumped.arrival_s)
            ahead = max(0, round(went / self.clock.period_s) - 1)
            self._last_device = float(jumped.device_s or 0.0) - T * (ahead + 1)
            out += self._add_device(jumped)
            d = t - self._last_device
        if self._jumped is not None and len(self._untimed) < MAX_UNTIMED:
            self._untimed.append(self._jumped)  # a lone jump: its time was wrong, perhaps not its data
        self._jumped = None  # the stream went on from where it was
        if d > GAP_PERIODS * T:  # a gap: readings without a time fill it where they fit, else it is bridged
            lost = max(1, round(d / T) - 1)
            untimed, self._untimed = self._untimed, []
            last_a = self._last_arrival if self._last_arrival is not None else -math.inf
            if len(untimed) == lost and all(last_a <= u.arrival_s <= a for u in untimed):
                for u in untimed:
                    out.append(self._sample(self.next_index, T, u.gyro, u.accel))
                    self.clock.add(self.next_index, u.arrival_s)
                    self.next_index += 1
                self.stats["time_inferred"] += lost
                d -= lost * T
            else:
                self.stats["no_time"] += len(untimed)
                out.append(self._lost(lost, d - T))
                d = T
        elif self._untimed:  # no room for them: not this stream's samples
            self.stats["no_time"] += len(self._untimed)
            self._untimed = []
        j = self.next_index
        out.append(self._sample(j, d, r.gyro, r.accel))
        self.next_index += 1
        self._last_device = t
        self._last_arrival = a
        self.clock.add(j, a)
        return out

    def _believable_s(self, a: float) -> float:
        """The longest device-time step the arrivals allow since the last sample, s (a live link: no
        more samples than the host's clock saw go by; a replay: its recorded arrivals)."""
        if self._last_arrival is None:
            return math.inf
        T = self.period_s
        per = self.clock.period_s if self.clock.ready else T * PERIOD_RANGE[0]  # at most 8x real time
        went_by = (a - self._last_arrival + self.profile.arrival_jitter_s) / per
        return T * (max(0.0, went_by) + GAP_SLACK_SAMPLES)

    def _add_arrival(self, r: Reading) -> list[Sample]:
        a = r.arrival_s
        clock = self.clock
        M = self.profile.counter_modulo
        unit = M if M > 1 else 1
        counted = r.counter is not None and self._counter is not None and M > 1
        if counted:
            assert r.counter is not None and self._counter is not None
            d = (r.counter - self._counter) % M  # the counter counts the losses
            if d == 0:  # the same sample again
                self.stats["repeated"] += 1
                return []
            if d > M // 2 and self._slot_next - 1 + d > clock.slot(a) + 0.5:  # behind, and too
                self.stats["out_of_order"] += 1  # early for that many losses: an older sample, late
                return []
            base = self._base + d
        else:
            base = self._base + 1
            if clock.is_early(self._slot_next, a):  # before the clock lets the next sample come: never sent
                self.stats["early"] += 1
                return []
        if r.counter is not None:
            self._counter = r.counter
        self._base = base
        j = clock.place(base, a, unit)  # with what the clock found lost so far
        self._slot_next = j + 1
        out = self._release_placed()
        # a reading later than the line allows (a loss the clock has not found yet, or a stall's): held
        # until the clock has judged it, so that a loss found before it is bridged where it was, not where
        # it was found (a counter finds its own losses at once: only its whole cycles are the clock's)
        if self._placed or (clock.ready and clock.delay(j, a) > HOLD_PERIODS * unit * clock.period_s):
            self._placed.append((base, r))
            return out
        return out + self._emit_arrival(base, r)

    def _release_placed(self, final: bool = False) -> list[Sample]:
        """The held readings the clock has judged (``final``: every one), in order."""
        out: list[Sample] = []
        placed = self._placed
        while placed and (final or placed[0][0] <= self.clock.judged):
            base, r = placed.popleft()
            out += self._emit_arrival(base, r)
        return out

    def _emit_arrival(self, base: int, r: Reading) -> list[Sample]:
        """Reading ``base``'s sample, after a sample for the losses found before it (the clock's)."""
        found = self.clock.found
        while found and found[0][0] <= base:
            self._found_units += found.popleft()[1]
        M = self.profile.counter_modulo
        j = base + (M if M > 1 else 1) * self._found_units
        out: list[Sample] = []
        if j > self.next_index:  # slots with nothing: lost samples
            out.append(self._lost(j - self.next_index, (j - self.next_index) * self.period_s))
        out.append(self._sample(j, self.period_s, r.gyro, r.accel))
        self.next_index = j + 1
        return out
