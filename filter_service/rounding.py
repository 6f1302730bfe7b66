"""How a feed's first readings round: the wire's resolution as noise (independent from sample to sample)
or as a constant (readings that stand on a count), and how long a rounding error lasts
(:func:`~.feed_setup.with_wire_noise` turns these into the filter's noise).

>>> import numpy as np
>>> q = 0.01
>>> still = np.full((100, 3), 0.5 * q)  # readings that never move
>>> noisy = np.random.default_rng(2).normal(0.0, 3 * q, (100, 3))
>>> rounding_kind(still, q, np.eye(3)), rounding_kind(noisy, q, np.eye(3))
('standing', 'white')
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.floating[Any]]

DITHER_COUNTS = 0.5  # readings whose spread is under half a count stand on it
WHITE_COUNTS = 2.0 / 3.0  # readings moving by this many counts per sample on average: independent errors
LEVEL_WITHIN_DEG = 60.0  # an accelerometer axis this near level is one whose rounding tilts


def _level(mount: FloatArray, up_b: FloatArray) -> NDArray[np.bool_]:
    """The sensor axes within :data:`LEVEL_WITHIN_DEG` of level, for a body whose up is ``up_b``."""
    out: NDArray[np.bool_] = np.abs(mount.T @ np.asarray(up_b, dtype=float)) < math.cos(
        math.radians(90.0 - LEVEL_WITHIN_DEG)
    )
    return out


def rounding_kind(values: FloatArray, q: float, mount: FloatArray, up_b: FloatArray | None = None) -> str:
    """How readings ``values`` (n, 3) of resolution ``q`` round, on every axis that matters:

    - ``"white"``: they move by about a count or more from sample to sample (noise): the rounding
      errors are independent;
    - ``"standing"``: they stay within half a count: the error is a constant within ``q / 2``;
    - ``"mixed"``: neither (a smooth motion over a few counts, axes that differ, or no data).

    For the accelerometers with ``up_b`` (up in body axes) only the axes within 60 deg of level
    matter: a vertical one's rounding scales g, it does not tilt."""
    if values.shape[0] < 3:
        return "mixed"
    # a smooth reading crossing counts jumps by one count now and then: its mean step is its slope
    white = np.mean(np.abs(np.diff(values, axis=0)), axis=0) >= WHITE_COUNTS * q
    standing = np.std(values, axis=0) < DITHER_COUNTS * q
    if up_b is not None:
        level = _level(mount, up_b)
        white, standing = white[level], standing[level]
        if white.size == 0:
            return "mixed"
    return "white" if white.all() else ("standing" if standing.all() else "mixed")


def rounding_time_s(
    values: FloatArray, q: float, period_s: float, mount: FloatArray, up_b: FloatArray | None = None
) -> float:
    """How long a rounding error lasts, s: the time the reading takes to move by one count,
    ``q / mean|d reading / dt|`` over the readings ``values`` (n, 3) (the worst moving axis; for the
    accelerometers with ``up_b`` the level ones), at least one period ``period_s``.
    Independent errors (noise) last one sample; a smooth motion's last longer, and their sum grows
    with it (``q^2 tau / 12`` per second)."""
    T = period_s
    if values.shape[0] < 3:
        return T
    # the mean step is the slope of the reading below the rounding (a step of one count now and then)
    slope = np.mean(np.abs(np.diff(values, axis=0)), axis=0) / T  # per second, per axis
    span = values.shape[0] * T
    moving = np.std(values, axis=0) >= DITHER_COUNTS * q  # standing axes: a bias
    if up_b is not None:
        moving &= _level(mount, up_b)
    if not moving.any():
        return T
    tau = q / np.maximum(slope[moving], 1e-300)
    return float(np.clip(np.max(tau), T, span))
