"""An integrated feed's readings (``quantity = "integrated"``: the running sums of the increments since
the device started, wrapping every ``wrap_si``) as increments: each reading's step since the last one
that came, its wrap undone by the step the last readings expect. A step over a hole (the readings
between lost) is the hole's total and the reading's own: nothing is lost. The first reading's own
increment is not known (the sums started before the reader did): it is bridged from the next, once.

>>> import numpy as np
>>> from sdins.protocol.serial.profile import load_serial_profile
>>> sums = RunningSums(load_serial_profile("stim300-integrated"))
>>> wrap = sums.profile.accel.wrap_si  # 4 m/s: the 24-bit sum of 2^-22 m/s counts
>>> sums.step("accel", np.array([0.0, 0.0, 1.9]), 0)[0] is None  # the first: a baseline
True
>>> d, spans, _ = sums.step("accel", np.array([0.0, 0.0, 1.9 + 0.0049 - wrap]), 1)  # wrapped past +2 m/s
>>> round(float(d[2]), 6), spans
(0.0049, False)
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from sdins.protocol.feeds.profile import Profile

FloatArray = NDArray[np.floating[Any]]


class RunningSums:
    """A profile's integrated instruments' last sums (module docstring).

    Parameters
    ----------
    profile : Profile
    """

    def __init__(self, profile: Profile) -> None:
        self.profile = profile
        self.on = (profile.gyro.quantity == "integrated", profile.accel.quantity == "integrated")
        self._last: dict[str, tuple[FloatArray, int, FloatArray | None]] = {}  # last sum, its index, the step

    def step(self, kind: str, total: FloatArray, index: int) -> tuple[FloatArray | None, bool, bool]:
        """The running sum ``total`` (SI, sensor axes) of instrument ``kind`` at sample ``index``: the
        increment since the last sum (None: the first, or a step no IMU on a pad makes); True when it
        spans a hole (the samples before it lost); True when it was beyond the profile's limits."""
        last = self._last.get(kind)
        if last is None:
            self._last[kind] = (total.copy(), index, None)
            return None, False, False
        s0, j0, step = last
        n = max(1, index - j0)
        p = self.profile
        inst = p.gyro if kind == "gyro" else p.accel
        d = total - s0
        W = inst.wrap_si
        if W > 0:
            expect = 0.0 if step is None else step * n
            d = d + W * np.round((expect - d) / W)
        limit = (p.max_rate_rad_s if kind == "gyro" else p.max_accel_mps2) * n * p.period_s
        if not bool(np.all(np.abs(d) <= limit)):
            return None, False, True
        self._last[kind] = (total.copy(), index, d / n)
        return d, n > 1, False
