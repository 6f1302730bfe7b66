"""A feed profile's set-up and its coarse levelling: what the service needs before the fine erection.

- :class:`FeedSetup`: the profile, its mounting, heading and J1939 source as the service takes them;
- :func:`feed_filter_config` and :func:`with_wire_noise`: the filter's config for the feed's grade,
  with what the wire's resolution does to the readings (from how the first readings round);
- :func:`coarse_level`: the first window's tilt from the accelerometers' mean, the heading from the
  gyros' (gyrocompassing) where the pad and the gyros allow it, and the gyros' mean bias.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sdins.protocol.attitude import earth_rate_0, mat_0b_from_angles
from sdins.protocol.feeds.load import AnyProfile
from sdins.protocol.feeds.profile import Profile
from sdins.protocol.units import (
    ARCSEC_TO_RAD,
    DEG_TO_RAD,
    EARTH_RATE_RAD_S,
    GRAVITY_MPS2,
    MERU_TO_RAD_S,
    SQRT_SECONDS_PER_HOUR,
)

from .config import ErectionConfig
from .samples import Sample

FloatArray = NDArray[np.floating[Any]]

BIAS_REMOVAL_MERU = 10_000.0  # a drift prior above this: the coarse stage removes the gyros' mean bias
GYROCOMPASS_MAX_SIGMA_RAD = 0.15  # a coarse heading less certain than this (8.6 deg) is "unknown"
MIN_UP_COMPONENT = 0.5  # the body's x axis must be within 60 deg of up (else the mounting is wrong)


@dataclass(frozen=True)
class FeedSetup:
    """A feed profile's stream as the service is to take it.

    Parameters
    ----------
    profile : Profile
        A CAN or serial feed profile.
    mount : ndarray, shape (3, 3), optional
        ``body = mount @ sensor`` (the profile's by default); the body's x axis is up.
    heading_deg : float, optional, deg
        The azimuth of the body's z axis, clockwise from north, when the user knows it.
    heading_sigma_deg : float, deg
        Its 1-sigma.
    j1939_source : int, optional
        J1939: the only source address to take (default: the first one seen).
    remove_gyro_bias : bool, optional
        Remove the gyros' mean over the coarse window (their bias, less the earth rate); by default
        when the filter's drift prior exceeds ``BIAS_REMOVAL_MERU`` (a consumer gyro drifts by degrees).
    """

    profile: AnyProfile
    mount: FloatArray | None = None
    heading_deg: float | None = None
    heading_sigma_deg: float = 0.5
    j1939_source: int | None = None
    remove_gyro_bias: bool | None = None

    def __post_init__(self) -> None:
        if self.heading_deg is not None and not (math.isfinite(self.heading_deg) and -360 <= self.heading_deg <= 360):
            raise ValueError(f"heading_deg must be a finite angle in [-360, 360] deg, got {self.heading_deg!r}")
        if not (math.isfinite(self.heading_sigma_deg) and 0 < self.heading_sigma_deg <= 180):
            raise ValueError(f"heading_sigma_deg must be in (0, 180] deg, got {self.heading_sigma_deg!r}")


def feed_filter_config(profile: Profile, overrides: Mapping[str, object] | None = None) -> ErectionConfig:
    """The filter's configuration for a feed: the profile's ``[grade]``, then the user's keys over it."""
    base = {**profile.grade, **(overrides or {})}
    return ErectionConfig.from_mapping(base, where=f"feed {profile.name!r} config")


def with_wire_noise(
    config: ErectionConfig,
    profile: Profile,
    rounding: dict[str, str] | None = None,
    rounding_time_s: dict[str, float] | None = None,
) -> tuple[ErectionConfig, float]:
    """Add what the feed's resolution does to the readings (``rounding``: :meth:`~.feed.FeedSampler.rounding`
    per instrument; "mixed" when not known yet).

    A rate quantum ``q`` rounded per sample of ``T``: where the readings move, the rounding errors are a
    noise of ``q^2 tau / 12`` per second on the increments' sum (an angle or velocity random walk), with
    ``tau`` how long one lasts (``rounding_time_s``, :meth:`~.feed.FeedSampler.rounding_time_s`; ``T`` when
    the readings jump by noise and the errors are independent); where they stand on a count the error
    is a constant within ``q / 2``: for
    the gyros a drift (the drift prior grows by ``q / sqrt(12)``), for the accelerometers a tilt no
    reading can tell from a real one (a floor ``q / (sqrt(12) g)`` under the reported sigma). A gyro
    moving smoothly over a few counts has errors that last: both. An accelerometer moving over counts
    within a sample has errors that do not: the random walk.
    Increments carry their remainder, so their rounding stays within a count: the reading's quantum
    (R) is one count of the velocity increment.

    Returns
    -------
    config : ErectionConfig
    tilt_floor_rad : float, rad
        What the accelerometers' standing rounding leaves in the level (0 when dithered).
    """
    rounding = rounding or {}
    tau = rounding_time_s or {}
    T = profile.period_s
    arw = config.gyro_arw_deg_rt_h * DEG_TO_RAD / SQRT_SECONDS_PER_HOUR  # rad/sqrt(s)
    vrw = config.accel_vrw_mps_rt_h / SQRT_SECONDS_PER_HOUR  # m/s/sqrt(s)
    sigma_drift = config.sigma_drift_meru
    floor = 0.0
    if profile.gyro.quantity == "rate":
        q = profile.gyro.resolution_si
        if rounding.get("gyro", "mixed") != "standing":
            arw = math.hypot(arw, q * math.sqrt(max(T, tau.get("gyro", T)) / 12.0))
        if rounding.get("gyro", "mixed") != "white":
            sigma_drift = math.hypot(sigma_drift, q / math.sqrt(12.0) / MERU_TO_RAD_S)
    if profile.accel.quantity == "rate":
        q = profile.accel.resolution_si
        if rounding.get("accel", "mixed") != "standing":
            vrw = math.hypot(vrw, q * math.sqrt(max(T, tau.get("accel", T)) / 12.0))
        else:
            floor = q / math.sqrt(12.0) / GRAVITY_MPS2
        quantum = q * T
    else:
        quantum = profile.accel.resolution_si
    out = config.replace(
        gyro_arw_deg_rt_h=arw / DEG_TO_RAD * SQRT_SECONDS_PER_HOUR,
        accel_vrw_mps_rt_h=vrw * SQRT_SECONDS_PER_HOUR,
        sigma_drift_meru=sigma_drift,
        quantum_mps=quantum,
    )
    return out, floor


@dataclass(frozen=True)
class Coarse:
    """The coarse levelling's answer.

    Attributes
    ----------
    mat_0b : ndarray, shape (3, 3)
        The body's attitude at t = 0 (body to frame 0: up, east, north).
    heading : {"given", "gyrocompass", "unknown"}
    sigma_tilt_rad, sigma_heading_rad : float, rad
        1-sigma of the tilt (each axis) and of alpha (pi when unknown).
    gyro_bias_b : ndarray, shape (3,), rad/s
        Removed from every gyro increment (zeros when not removed).
    window_s : float, s
    """

    mat_0b: FloatArray
    heading: str
    sigma_tilt_rad: float
    sigma_heading_rad: float
    gyro_bias_b: FloatArray
    window_s: float


def coarse_level(samples: list[Sample], config: ErectionConfig, setup: FeedSetup, remove_bias: bool) -> Coarse:
    """Level coarsely from a window of samples: tilt from the accelerometers' mean, heading from the
    user or from the gyros' mean (where the drift prior and the pad's motion allow), and the gyros'
    bias (less the earth rate) where asked.

    Raises
    ------
    ValueError
        When the window is empty or the body's x axis is not up (the mounting is wrong).
    """
    if not samples:
        raise ValueError("coarse levelling needs samples")
    dth = np.array([s.dtheta for s in samples])
    dv = np.array([s.dv for s in samples])
    d = np.array([s.duration_s for s in samples])
    T_c = float(d.sum())
    f_b = dv.sum(axis=0) / T_c
    g = float(np.linalg.norm(f_b))
    if not g > 0:
        raise ValueError("coarse levelling: the accelerometers read no specific force")
    up_b = f_b / g
    if up_b[0] < MIN_UP_COMPONENT:
        raise ValueError(
            f"coarse levelling: the body's x axis is {math.degrees(math.acos(max(-1.0, min(1.0, up_b[0])))):.1f} deg "
            f"from up (up in body axes {np.round(up_b, 3).tolist()}): set --mount so that body x is up"
        )
    beta, gamma = float(up_b[2]), -float(up_b[1])
    w_b = dth.sum(axis=0) / T_c
    # the body's motion over the window, from the gyros: its angle about the mean rate
    angle = np.cumsum(dth - np.outer(d, w_b), axis=0)
    sigma_rock = float(np.sqrt(np.mean(np.sum((angle - angle.mean(axis=0)) ** 2, axis=1)) / 3.0))
    sigma_v = config.sigma_sway_mps
    vrw = config.accel_vrw_mps_rt_h / SQRT_SECONDS_PER_HOUR
    sigma_tilt = math.sqrt(
        (math.sqrt(2.0) * sigma_v / (g * T_c)) ** 2
        + (vrw / (g * math.sqrt(T_c))) ** 2
        + sigma_rock**2
        + (2.0 * ARCSEC_TO_RAD) ** 2
    )
    lat = config.latitude_deg * DEG_TO_RAD
    omega_h = EARTH_RATE_RAD_S * math.cos(lat)
    mat_level = mat_0b_from_angles(0.0, beta, gamma)
    heading = "unknown"
    alpha = 0.0
    sigma_alpha = math.pi
    if setup.heading_deg is not None:
        alpha = -setup.heading_deg * DEG_TO_RAD  # alpha: the azimuth of body y from east; heading: of body z
        heading = "given"
        sigma_alpha = setup.heading_sigma_deg * DEG_TO_RAD
    else:
        w_c = mat_level @ w_b
        arw = config.gyro_arw_deg_rt_h * DEG_TO_RAD / SQRT_SECONDS_PER_HOUR
        sigma_w = math.sqrt(
            (config.sigma_drift_meru * MERU_TO_RAD_S) ** 2 + arw**2 / T_c + (math.sqrt(2.0) * sigma_rock / T_c) ** 2
        )
        if omega_h > 0 and sigma_w / omega_h < GYROCOMPASS_MAX_SIGMA_RAD:
            alpha = math.atan2(float(w_c[1]), float(w_c[2]))
            heading = "gyrocompass"
            sigma_alpha = sigma_w / omega_h
    alpha = math.remainder(alpha, 2.0 * math.pi)
    mat_0b = mat_0b_from_angles(alpha, beta, gamma)
    bias = np.zeros(3)
    if remove_bias:
        w0 = earth_rate_0(lat)
        if heading == "unknown":  # only the vertical part of the earth rate is known
            w0 = np.array([w0[0], 0.0, 0.0])
        bias = w_b - mat_0b.T @ w0
    return Coarse(mat_0b, heading, sigma_tilt, sigma_alpha, bias, T_c)
