"""The pipeline's core type: one IMU sample, increments in body axes, as every front end gives it.

A front end (the contract's :mod:`.front_native`, a feed's :mod:`.front_feed` or :mod:`.front_serial`)
makes :class:`Sample` s; the service counts them into the open epoch (:mod:`.ledger`), cuts them where
epochs end and carries frame (1) over them (:mod:`.epochs`, :mod:`.strapdown`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.floating[Any]]


@dataclass(slots=True)
class Sample:
    """One IMU sample: increments over its period, body axes.

    Attributes
    ----------
    index : int
        The stream's sample number.
    dtheta : ndarray, shape (3,), rad
    dv : ndarray, shape (3,), m/s
    imputed_dtheta, imputed_dv : bool
        The instrument's increment (or some of its axes) did not come: it was filled in.
    gap : int
        For an imputed sample: the length of the run of samples lost around it.
    synced : bool
        The contract's stream: the IMU's running sums were matched here (lost data recovered).
    baseline : bool
        The contract's stream: the first sums seen mid-stream (what was imputed before stays lost).
    duration_s : float, s
        What it spans (a feed profile's samples; 0: the stream's fixed period).
    span : int
        The stream's samples it stands for (a feed's sample over a hole: the hole's).
    bridge_var : ndarray, shape (6,), or None
        A feed's bridged sample (:mod:`.bridge`): the variance of what the bridge could not know, body
        axes: the angle increment's (rad^2, x y z), then the velocity increment's ((m/s)^2).
    persists : bool
        True: the bridge's error stays in the stream for good (an increment or a rate lost); False:
        the device's running sums take it back at the next ``recovers`` sample.
    recovers : bool
        A running sum's sample that ends a hole: what the bridge spread before it is exact again.
    carrier : bool
        A running sum's reading right after a hole: its increments are the hole's and its own.
    """

    index: int
    dtheta: FloatArray  # rad
    dv: FloatArray  # m/s
    imputed_dtheta: bool = False
    imputed_dv: bool = False
    gap: int = 0
    synced: bool = False
    baseline: bool = False
    duration_s: float = 0.0
    span: int = 1
    bridge_var: FloatArray | None = None
    persists: bool = True
    recovers: bool = False
    carrier: bool = False
