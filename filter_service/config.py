"""The erection filter's configuration: one typed, validated record with units in its field names.

>>> cfg = ErectionConfig()
>>> cfg.latitude_deg, cfg.dt_s, cfg.drift_model
(36.5, 1.0, 'constant')
>>> preset("tau-20").sway_tau_s
20.0
>>> ErectionConfig(sway_tau_s=0.0)
Traceback (most recent call last):
...
ValueError: sway_tau_s must be > 0 s, got 0.0
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Literal, cast

from sdins.protocol.contract import ERECT_CONTROL_ID
from sdins.protocol.fields import check_fields, num, read_toml

DriftModel = Literal["constant", "wiener"]
DRIFT_MODELS: tuple[str, ...] = ("constant", "wiener")
SwayModel = Literal["given", "adaptive"]
SWAY_MODELS: tuple[str, ...] = ("given", "adaptive")


def unit_key(unit: str) -> str:
    """The suffix a field's name carries for ``unit`` (``"m/s"`` -> ``"mps"``)."""
    return {"Hz": "hz", "s": "s", "m/s": "mps"}[unit]


@dataclass(frozen=True)
class ErectionConfig:
    """Parameters of the paper's 12-state erection model (section 3.1 defaults).

    Parameters
    ----------
    latitude_deg : float, deg
        Geodetic latitude of the pad, in [-90, 90].
    sigma_misalignment_deg : float, deg
        Initial 1-sigma of alpha, beta and gamma.
    sigma_drift_meru : float, meru
        Initial 1-sigma of each gyro drift component (and the scale of the Wiener drift's noise).
    sigma_sway_mps : float, m/s
        RMS sway velocity sigma_v of eq. 16.
    quantum_mps : float, m/s
        Velocity-integrator readout quantum q (eq. 45-47), > 0.
    sway_freq_hz : float, Hz
        Central frequency fn of the sway spectrum (wn = 2 pi fn), >= 0.
    sway_tau_s : float, s
        Correlation time tau of the sway shaping processes, > 0.
    dt_s : float, s
        Filter epoch (sampling) period, > 0.
    drift_model : {"constant", "wiener"}
        Gyro drift as a random constant, or a Wiener process with E{w w} = sigma_d^2/100 per second.
    gyro_arw_deg_rt_h : float, deg/sqrt(h)
        Angle random walk of the gyros (white rate noise, and a rate feed's quantization), on alpha,
        beta and gamma; 0 in the paper's model.
    sigma_azimuth_deg : float, deg
        Initial 1-sigma of alpha when it differs from the tilt's (a heading from a coarse gyrocompass);
        0: ``sigma_misalignment_deg``.
    accel_vrw_mps_rt_h : float, m/s/sqrt(h)
        Velocity random walk of the accelerometers (white noise, and the rounding of increments that
        carry no remainder), on m1 and m2; 0 in the paper's model.
    sway_model : {"given", "adaptive"}
        ``given``: the filter is told ``sway_freq_hz``, ``sway_tau_s`` and ``sigma_sway_mps`` (the
        paper). ``adaptive``: it is told only the ranges below and finds the sway from the readings
        (:mod:`filter_service.adaptive`).
    adaptive_fn_min_hz, adaptive_fn_max_hz : float, Hz
        Range of the sway's centre frequency (folded below the Nyquist frequency ``1/(2 dt)``).
    adaptive_tau_min_s, adaptive_tau_max_s : float, s
        Range of its correlation time.
    adaptive_sigma_min_mps, adaptive_sigma_max_mps : float, m/s
        Range of its RMS velocity.
    adaptive_fn_step_hz : float, Hz
        Spacing of the bank's models in fn.
    adaptive_per_decade : float
        Models per decade of tau and of sigma_v.
    accel_bias_ug : float, micro-g
        1-sigma of the accelerometers' bias (the IMU's figure). The model has no state for it: a bias
        b is a tilt b/g that no reading separates, so the reported level sigma includes that floor
        (root-sum-square); 0: not included.
    """

    latitude_deg: float = num(36.5, "deg", ge=-90.0, le=90.0)
    sigma_misalignment_deg: float = num(0.5, "deg", gt=0.0, le=45.0)
    sigma_drift_meru: float = num(0.1, "meru", ge=0.0)
    sigma_sway_mps: float = num(0.5, "m/s", ge=0.0)
    quantum_mps: float = num(0.02, "m/s", gt=0.0)
    sway_freq_hz: float = num(0.25, "Hz", ge=0.0)
    sway_tau_s: float = num(200.0, "s", gt=0.0)
    dt_s: float = num(1.0, "s", gt=0.0)
    drift_model: DriftModel = "constant"
    gyro_arw_deg_rt_h: float = num(0.0, "deg/sqrt(h)", ge=0.0)
    sigma_azimuth_deg: float = num(0.0, "deg", ge=0.0, le=180.0)
    accel_vrw_mps_rt_h: float = num(0.0, "m/s/sqrt(h)", ge=0.0)
    sway_model: SwayModel = "given"
    adaptive_fn_min_hz: float = num(0.05, "Hz", ge=0.0)
    adaptive_fn_max_hz: float = num(0.6, "Hz", ge=0.0)
    adaptive_tau_min_s: float = num(10.0, "s", gt=0.0)
    adaptive_tau_max_s: float = num(1000.0, "s", gt=0.0)
    adaptive_sigma_min_mps: float = num(0.05, "m/s", gt=0.0)
    adaptive_sigma_max_mps: float = num(2.0, "m/s", gt=0.0)
    adaptive_fn_step_hz: float = num(0.0125, "Hz", gt=0.0)
    adaptive_per_decade: float = num(3.5, "", gt=0.0, le=20.0)
    accel_bias_ug: float = num(0.0, "micro-g", ge=0.0)

    def __post_init__(self) -> None:
        check_fields(self)
        if self.drift_model not in DRIFT_MODELS:
            raise ValueError(
                f"drift_model must be one of {', '.join(DRIFT_MODELS)} (no unit), got {self.drift_model!r}"
            )
        if self.sway_model not in SWAY_MODELS:
            raise ValueError(f"sway_model must be one of {', '.join(SWAY_MODELS)} (no unit), got {self.sway_model!r}")
        for name, unit in (("fn", "Hz"), ("tau", "s"), ("sigma", "m/s")):
            lo_name, hi_name = f"adaptive_{name}_min_{unit_key(unit)}", f"adaptive_{name}_max_{unit_key(unit)}"
            lo, hi = getattr(self, lo_name), getattr(self, hi_name)
            if lo > hi:
                raise ValueError(f"{lo_name} must be <= {hi_name}, got {lo} > {hi} {unit}")

    def replace(self, **changes: object) -> ErectionConfig:
        """Return a copy with ``changes`` applied (validated like the constructor)."""
        return dataclasses.replace(self, **cast("dict[str, Any]", changes))  # (the fields check their values)

    @classmethod
    def from_mapping(cls, data: Mapping[str, object], *, where: str = "config") -> ErectionConfig:
        """Build a config from a mapping, refusing unknown keys.

        Raises
        ------
        ValueError
            For an unknown key (naming it and the known ones) or an out-of-range value.
        """
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(
                f"unknown key(s) {', '.join(map(repr, unknown))} in {where}; "
                f"expected some of: {', '.join(sorted(known))}"
            )
        return cls(**cast("dict[str, Any]", data))  # (each value checked by the fields: check_fields)

    @classmethod
    def from_toml(cls, path: str | Path, base: ErectionConfig | None = None) -> ErectionConfig:
        """Load a config from a TOML file: top-level keys, or an ``[erection]`` table.

        The keys override ``base`` (the paper baseline by default; a feed profile's grade with a
        feed); a ``preset = "NAME"`` key starts from that preset instead.
        """
        path = Path(path)
        data = read_toml(path, "the config")
        data.pop("service", None)  # (the service's own table: its control key, read by sdins filter)
        if "erection" in data:
            extra = sorted(set(data) - {"erection"})
            if extra:
                raise ValueError(f"unknown key(s) {', '.join(map(repr, extra))} in {path}")
            table = data["erection"]
            if not isinstance(table, dict):
                raise ValueError(f"{path}: [erection] must be a table")
            data = table
        data = dict(data)
        base = cls() if base is None else base
        if "preset" in data:
            base = preset(str(data.pop("preset")))
        merged = {**dataclasses.asdict(base), **data}
        return cls.from_mapping(merged, where=str(path))


#: The paper's cases (figures 6-16) as filter configurations. ``large-tilt`` differs from the
#: baseline only in the truth (beta0 = -2 deg, gamma0 = 4 deg); the filter is the same.
PRESETS: dict[str, ErectionConfig] = {
    "baseline": ErectionConfig(),
    "large-tilt": ErectionConfig(),
    "fn-0.2": ErectionConfig(sway_freq_hz=0.2),
    "tau-20": ErectionConfig(sway_tau_s=20.0),
    "wiener": ErectionConfig(drift_model="wiener"),
    # not told the sway: finds fn, tau and sigma_v within the ranges from the readings
    "adaptive": ErectionConfig(sway_model="adaptive"),
}


def preset(name: str) -> ErectionConfig:
    """Return the named preset; ``ValueError`` listing the known names otherwise."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; expected one of: {', '.join(PRESETS)}") from None


@dataclass(frozen=True)
class ServiceConfig:
    """Settings of the service around the filter.

    Parameters
    ----------
    converged_arcsec : float
        CONVERGED when the body's sigma of beta and gamma are at or under this.
    nis_probability : float
        FAULT when the NIS exceeds this chi-square(2) quantile ...
    nis_epochs : int
        ... for this many epochs in a row.
    stale_s : float, s
        FAULT when no sample came for this long.
    max_bad_fraction : float
        FAULT when more than this fraction of an epoch's frames were rejected.
    control_id : int
        The only ID whose ERECT_Control frames are obeyed.
    autostart : bool
        Start aligning on the first sample (else wait for START).
    gap_attitude_sigma_deg : float, deg
        Attitude uncertainty added per axis after a long gap (rotation the gyros did not report).
    max_index_jump_s : float, s
        An ``IMU_Status`` whose SampleIndex jumps further ahead than this is refused as implausible
        (a corrupted frame that passed the 8-bit CRC would otherwise open a gap of billions of
        samples); a real jump that long needs a RESET.
    azimuth_converged_ratio : float
        The azimuth is converged (``ERECT_AzimuthState.AzimuthConverged``) when its sigma is within this
        factor of the floor it is heading to (the east drift's sigma over the horizontal earth rate).
    coarse_level_s : float, s
        A feed profile's stream is levelled coarsely over its first this long (the accelerometers'
        mean, the gyros' mean for a heading where the grade allows it) before the fine erection runs
        over the same samples from t = 0; the first epochs come out then.
    """

    converged_arcsec: float = num(10.0, "arcsec", gt=0.0)
    nis_probability: float = num(0.999, "", gt=0.5, le=0.999999)
    nis_epochs: int = num(3, "", ge=1, integer=True)
    stale_s: float = num(0.5, "s", gt=0.0)
    max_bad_fraction: float = num(0.5, "", gt=0.0, le=1.0)
    control_id: int = num(ERECT_CONTROL_ID, "", ge=0, le=0x7FF, integer=True)
    autostart: bool = True
    gap_attitude_sigma_deg: float = num(0.05, "deg", ge=0.0)
    max_index_jump_s: float = num(60.0, "s", gt=0.0)
    coarse_level_s: float = num(10.0, "s", gt=0.0, le=600.0)
    azimuth_converged_ratio: float = num(1.5, "", gt=1.0)

    def __post_init__(self) -> None:
        check_fields(self)

    @functools.cached_property
    def nis_bound(self) -> float:
        """The NIS's chi-square(2) quantile at ``nis_probability``: ``-2 ln(1 - p)``, chi-square with two
        degrees of freedom being the exponential of mean 2 (no scipy.stats on the start-up's path: it
        took 0.5-1.6 s to import; tests/test_config.py checks it against scipy's ``chi2.ppf``)."""
        return -2.0 * math.log1p(-self.nis_probability)
