"""A feed's reading: one sample as the IMU sent it (sensor axes, SI), and the rotation vector of a
delta quaternion."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.floating[Any]]


def has_nan(v: FloatArray) -> bool:
    """True when a 1-D array holds a NaN (an axis whose frame was lost). ``np.isnan(v).any()`` in a
    tenth of its time on a 3-vector (a ufunc and a reduction: 2.3 us; here 0.3 us), checked on every
    sample's instruments several times on the way in.

    >>> has_nan(np.array([0.0, math.nan, 1.0])), has_nan(np.array([0.0, math.inf, 1.0]))
    (True, False)
    """
    return any(map(math.isnan, v.tolist()))


def quaternion_to_rotvec(q: FloatArray) -> FloatArray:
    """The rotation vector (rad) of a quaternion (w, x, y, z), normalised first.

    >>> [round(v, 12) for v in quaternion_to_rotvec(np.array([math.cos(0.05), 0.0, 0.0, math.sin(0.05)])).tolist()]
    [0.0, 0.0, 0.1]
    """
    q = q / np.linalg.norm(q)
    if q[0] < 0:
        q = -q
    v = q[1:]
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        return 2.0 * v
    return (2.0 * math.atan2(s, float(q[0])) / s) * v


@dataclass(slots=True)
class Reading:
    """One sample as the feed sent it, sensor axes, SI.

    Attributes
    ----------
    arrival_s : float, s
        Receive time of the frame that completed (or ended) the sample.
    device_s : float or None, s
        The device's sample time (unwrapped), where the feed carries one.
    gyro : ndarray, shape (3,), or None
        Rate (rad/s) or increment (rad; a delta quaternion as its rotation vector); None when its
        frames did not come, NaN on an axis whose frame did not (an instrument over several frames).
    accel : ndarray, shape (3,), or None
        Specific force (m/s^2) or velocity increment (m/s); None or NaN as ``gyro``.
    counter : int or None
        The sample's rolling counter (``group = "counter"``: ``0 .. modulo - 1``), else None.
    """

    arrival_s: float
    device_s: float | None
    gyro: FloatArray | None
    accel: FloatArray | None
    counter: int | None = None

    @property
    def complete(self) -> bool:
        """Both instruments came, every axis (an axis whose frame was lost is NaN)."""
        g, a = self.gyro, self.accel
        return g is not None and a is not None and not (has_nan(g) or has_nan(a))
