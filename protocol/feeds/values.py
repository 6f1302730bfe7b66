"""A feed sample's frames' values to its :class:`~.reading.Reading`: the device time unwrapped, the
instruments scaled to SI in sensor axes, and what cannot be a reading counted (``no_time``,
``incomplete``, ``bad_value`` in the decoder's counts; :mod:`.decode` assembles the frames).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .profile import FeedProfile, Instrument
from .reading import Reading, has_nan, quaternion_to_rotvec

FloatArray = NDArray[np.floating[Any]]
#: A frame's values by signal, physical units (cantools' ``decode``, choices not decoded)
Values = Mapping[str, float]


class SampleValues:
    """Readings from the values of a sample's frames (one profile's).

    Parameters
    ----------
    profile : FeedProfile
    counts : Counter
        The decoder's counts, where what cannot be a reading is counted.
    """

    def __init__(self, profile: FeedProfile, counts: Counter[str]) -> None:
        self.profile = profile
        self.counts = counts
        self.ticks: int | None = None  # the last raw device time (None before the first)
        self._device_s = 0.0

    def follows(self, new: Values, old: Values) -> bool:
        """True when the time frame ``new`` is the sample after ``old``'s (its time a period on, within
        half a period): a new sample, however soon it came (a burst), not a second time for this one."""
        p = self.profile
        assert p.time_signal is not None
        sig = p.time_signal.signal
        step = (int(new[sig]) - int(old[sig])) % p.time_modulo
        per = p.period_s / p.tick_s
        return abs(step - per) <= 0.5 * per

    def closer_time(self, new: Values, old: Values) -> bool:
        """True when the time frame ``new`` is nearer the next sample's time than ``old`` (the last
        sample's time plus a period; without one, the first is kept)."""
        p = self.profile
        assert p.time_signal is not None
        if self.ticks is None:
            return False
        due = self.ticks + p.period_s / p.tick_s

        def off(v: Values) -> float:
            d = (int(v[p.time_signal.signal]) - due) % p.time_modulo  # type: ignore[union-attr]
            return min(d, p.time_modulo - d)

        return off(new) < off(old)

    def reading(self, group: Mapping[str, Values], arrival_s: float, counter: int | None) -> list[Reading]:
        p = self.profile
        device_s = None
        if p.time_signal is not None:
            tv = group.get(p.time_signal.message)
            if tv is None and self.ticks is None:
                self.counts["no_time"] += 1
                return []
            # (None: a sample whose time frame was lost; the sampler places it between its neighbours)
            device_s = None if tv is None else self.unwrap(int(tv[p.time_signal.signal]))
        gyro = self._vector(p.gyro, group)
        accel = self._vector(p.accel, group)
        if gyro is None and accel is None:  # not one instrument whole: nothing to place, counted
            self.counts["incomplete"] += 1
            return []
        if gyro is None or accel is None or has_nan(gyro) or has_nan(accel):
            self.counts["incomplete"] += 1
        self.counts["samples"] += 1
        return [Reading(arrival_s, device_s, gyro, accel, counter)]

    def unwrap(self, ticks: int) -> float:
        """The device time unwrapped, s: each step taken as the signed one within half the counter's
        cycle, so that one corrupted time (a step of anything) is undone by the next true one (the
        same step back) instead of carrying the stream's time away with it."""
        p = self.profile
        if self.ticks is None:
            self._device_s = ticks * p.tick_s
        else:
            half = p.time_modulo // 2
            self._device_s += ((ticks - self.ticks + half) % p.time_modulo - half) * p.tick_s
        self.ticks = ticks
        return self._device_s

    def _vector(self, inst: Instrument, group: Mapping[str, Values]) -> FloatArray | None:
        """An instrument's value in SI (sensor axes); None when none of its frames came, NaN on the axes
        whose frame did not (an instrument spread over several frames keeps the axes that came)."""
        try:
            scale = 1.0
            if inst.exponent is not None:
                scale = 2.0 ** -float(group[inst.exponent.message][inst.exponent.signal])
        except KeyError:
            return None
        if inst.quantity != "delta_quaternion" and any(r.message not in group for r in inst.signals):
            if not any(r.message in group for r in inst.signals):
                return None
            part = np.array(
                [float(group[r.message][r.signal]) if r.message in group else math.nan for r in inst.signals]
            )
            came = np.array([r.message in group for r in inst.signals])
            if not np.isfinite(part[came]).all():
                self.counts["bad_value"] += 1
                return None
            out: FloatArray = part * (inst.to_si * scale)
            return out
        try:
            raw = [float(group[r.message][r.signal]) for r in inst.signals]
        except KeyError:
            return None
        if inst.quantity == "delta_quaternion":
            q = np.array(raw)
            norm = float(np.linalg.norm(q))
            if not abs(norm - 1.0) < 1e-3:  # 4 counts of 1/32767 at most: not a unit quaternion
                self.counts["bad_value"] += 1
                return None
            return quaternion_to_rotvec(q)
        k = inst.to_si * scale
        value = [v * k for v in raw]  # (each a float64 product, as numpy's of the array would be)
        if not all(map(math.isfinite, value)):
            self.counts["bad_value"] += 1
            return None
        return np.array(value)
