"""A feed's start: the coarse window levelled, and the fine filter's config that follows from it.

The first ``coarse_level_s`` of a feed's samples give the tilt (the accelerometers' mean), the heading
(given, or gyrocompassed where the gyros allow it) and the gyros' bias (:func:`~.feed_setup.coarse_level`).
How the first readings round decides the wire's noise on the filter (:func:`~.feed_setup.with_wire_noise`);
the coarse answer's sigmas become the fine filter's prior. :func:`feed_summary` is the JSON's ``feed``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from sdins.protocol.json_types import JsonObject
from sdins.protocol.units import ARCSEC_TO_RAD, DEG_TO_RAD, EARTH_RATE_RAD_S, MERU_TO_RAD_S, RAD_TO_DEG

from .config import ErectionConfig
from .feed_setup import BIAS_REMOVAL_MERU, Coarse, FeedSetup, coarse_level, with_wire_noise
from .samples import Sample

if TYPE_CHECKING:
    from .fronts import FeedFront

MAX_COARSE_TILT_SIGMA_DEG = 45.0  # the fine filter's prior at most (ErectionConfig.sigma_misalignment_deg's bound)


@dataclass(frozen=True)
class Levelled:
    """What the coarse window gave.

    Attributes
    ----------
    config : ErectionConfig
        The fine filter's: the feed's grade, the wire's noise, and (levelled) the coarse sigmas.
    coarse : Coarse or None
        None when the window could not be levelled (then ``problem`` says why).
    tilt_floor_rad : float, rad
        The level's sigma floor of accelerometers standing on a count.
    rounding : dict
        How the first readings round, per instrument, and the rounding's time constants (s).
    problem : str or None
    """

    config: ErectionConfig
    coarse: Coarse | None
    tilt_floor_rad: float
    rounding: dict[str, Any]
    problem: str | None = None


def level(window: list[Sample], feed_config: ErectionConfig, setup: FeedSetup, front: FeedFront) -> Levelled:
    """Level coarsely on the window's samples; the fine filter's config for what follows.

    Parameters
    ----------
    window : list of Sample
        The coarse window's samples (body axes).
    feed_config : ErectionConfig
        The filter's config for the feed's grade, before the wire's noise.
    setup : FeedSetup
    front : FeedFront
        Its sampler saw the first readings (how they round).
    """
    f_b = np.sum([s.dv for s in window], axis=0)
    up_b = f_b / (float(np.linalg.norm(f_b)) or 1.0)
    sampler = front.sampler
    rounding = {"gyro": sampler.rounding("gyro"), "accel": sampler.rounding("accel", up_b)}
    tau = {"gyro": sampler.rounding_time_s("gyro"), "accel": sampler.rounding_time_s("accel", up_b)}
    info = {**rounding, "gyro_s": round(tau["gyro"], 6), "accel_s": round(tau["accel"], 6)}
    cfg, tilt_floor = with_wire_noise(feed_config, setup.profile, rounding, tau)
    remove = setup.remove_gyro_bias
    if remove is None:
        remove = cfg.sigma_drift_meru > BIAS_REMOVAL_MERU
    try:
        coarse = coarse_level(window, cfg, setup, remove)
    except ValueError as exc:
        return Levelled(cfg, None, tilt_floor, info, str(exc))
    sigma_drift = cfg.sigma_drift_meru
    if coarse.heading == "unknown":  # the horizontal earth rate is then removed along a wrong north
        omega_h = EARTH_RATE_RAD_S * math.cos(cfg.latitude_deg * DEG_TO_RAD)
        sigma_drift = math.hypot(sigma_drift, omega_h / MERU_TO_RAD_S)
    tilt_deg = max(coarse.sigma_tilt_rad * RAD_TO_DEG, 1e-6)
    if not tilt_deg <= MAX_COARSE_TILT_SIGMA_DEG:  # (a NaN too): the window's readings level nothing
        why = (
            f"the coarse window's tilt is known to {tilt_deg:.3g} deg (1 sigma), beyond "
            f"{MAX_COARSE_TILT_SIGMA_DEG:g} deg: its readings do not level the body (a wrong --rate or "
            "profile, or a pad moving too much)"
        )
        return Levelled(cfg, None, tilt_floor, info, why)
    az_deg = min(coarse.sigma_heading_rad * RAD_TO_DEG, 180.0) if coarse.heading != "unknown" else tilt_deg
    cfg = cfg.replace(sigma_misalignment_deg=tilt_deg, sigma_azimuth_deg=az_deg, sigma_drift_meru=sigma_drift)
    return Levelled(cfg, coarse, tilt_floor, info)


class CoarseWindow:
    """A feed's first samples, gathered until they span ``seconds``, then levelled (:func:`level`).

    Parameters
    ----------
    seconds : float, s
    feed_config : ErectionConfig
        The filter's config for the feed's grade, before the wire's noise.
    setup : FeedSetup
    front : FeedFront
    """

    def __init__(self, seconds: float, feed_config: ErectionConfig, setup: FeedSetup, front: FeedFront) -> None:
        self.seconds = seconds
        self.feed_config = feed_config
        self.setup, self.front = setup, front
        self.samples: list[Sample] = []
        self._span_s = 0.0  # the window's samples' durations, summed in their order (s)

    def add(self, samples: list[Sample]) -> bool:
        """Samples into the window; True once it is full."""
        self.samples += samples
        for s in samples:
            self._span_s += s.duration_s
        return self._span_s >= self.seconds

    def level(self) -> tuple[Levelled, list[Sample]]:
        """Level on the window's samples (however many came); the window starts again empty."""
        window, self.samples = self.samples, []
        self._span_s = 0.0
        return level(window, self.feed_config, self.setup, self.front), window


def feed_summary(front: FeedFront, levelled: Levelled | None) -> JsonObject:
    """The feed's counts and the coarse levelling's answer (in every epoch's JSON ``feed``)."""
    out = front.summary()
    c = None if levelled is None else levelled.coarse
    if levelled is not None and c is not None:
        out["heading"] = c.heading
        out["rounding"] = levelled.rounding
        out["coarse"] = {
            "window_s": round(c.window_s, 6),
            "sigma_tilt_arcsec": c.sigma_tilt_rad / ARCSEC_TO_RAD,
            "sigma_heading_deg": c.sigma_heading_rad * RAD_TO_DEG,
            "gyro_bias_deg_s": (c.gyro_bias_b * RAD_TO_DEG).tolist(),
        }
    return out
