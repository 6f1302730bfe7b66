"""Emulator scenarios: TOML files with units in the keys, validated, shipped for every paper case.

A scenario file has top-level keys and the tables ``[misalignment]``, ``[sway]``, ``[rocking.east]``,
``[rocking.north]``, ``[rocking.twist]``, ``[vibration]``, ``[imu]`` and ``[faults]``; every key is
optional (the defaults are the paper baseline on a still pad) and unknown keys are refused.

>>> s = load_scenario("baseline")
>>> s.mode, s.rate_hz, s.sway.tau_s, s.misalignment.beta_deg
('paper', 100.0, 200.0, 0.5)
>>> load_scenario("pad-default").rocking.east.sigma_deg
0.1
>>> Scenario.from_mapping({"sway": {"tau_s": 0}})
Traceback (most recent call last):
...
ValueError: scenario: [sway] tau_s must be > 0 s, got 0.0
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any, cast

from sdins.protocol.fields import check_fields, num

TABLES = frozenset({"[misalignment]", "[sway]", "[rocking.*]", "[vibration]", "[imu]", "[faults]"})
SCENARIO_NAMES = ("baseline", "large-tilt", "fn-0.2", "tau-20", "wiener", "pad-default")


class _Section:
    """Validation shared by every table: each numeric field's unit and bounds (:func:`num`)."""

    _table = ""

    def __post_init__(self) -> None:
        check_fields(self, where=f"scenario: [{self._table}] " if self._table else "scenario: ")


@dataclass(frozen=True)
class Misalignment(_Section):
    """Initial body angles from local level, exactly as docs/model.md defines them."""

    _table = "misalignment"
    alpha_deg: float = num(0.5, "deg", ge=-180.0, le=180.0)
    beta_deg: float = num(0.5, "deg", ge=-20.0, le=20.0)
    gamma_deg: float = num(0.5, "deg", ge=-20.0, le=20.0)
    random_sigma_deg: float = num(0.0, "deg", ge=0.0, le=10.0)  # > 0: draw the angles N(0, sigma) per seed


@dataclass(frozen=True)
class Sway(_Section):
    """Translational sway velocity of the IMU (eq. 16-24): v1 on z (north), v2 on y (east)."""

    _table = "sway"
    sigma_mps: float = num(0.5, "m/s", ge=0.0, le=10.0)
    freq_hz: float = num(0.25, "Hz", ge=0.0, le=500.0)
    tau_s: float = num(200.0, "s", gt=0.0)


@dataclass(frozen=True)
class Rocking(_Section):
    """Angular sway about one axis of frame 0 (a damped-harmonic rotation angle)."""

    _table = "rocking"
    sigma_deg: float = num(0.0, "deg", ge=0.0, le=5.0)
    freq_hz: float = num(0.25, "Hz", ge=0.0, le=500.0)
    tau_s: float = num(10.0, "s", gt=0.0)


@dataclass(frozen=True)
class RockingSet:
    east: Rocking = field(default_factory=Rocking)  # about y0 (east): moves beta
    north: Rocking = field(default_factory=Rocking)  # about z0 (north): moves gamma
    twist: Rocking = field(default_factory=Rocking)  # about x0 (up): moves alpha


@dataclass(frozen=True)
class Vibration(_Section):
    """Band-limited translational vibration velocity (a sum of random-phase tones), on every axis."""

    _table = "vibration"
    rms_mps: float = num(0.0, "m/s", ge=0.0, le=10.0)
    low_hz: float = num(20.0, "Hz", gt=0.0)
    high_hz: float = num(40.0, "Hz", gt=0.0)
    tones: int = num(16, "", ge=1, le=1000, integer=True)


@dataclass(frozen=True)
class Imu(_Section):
    """The IMU error model and its pulse quantization (with carry) on both instruments."""

    _table = "imu"
    gyro_drift_model: str = "constant"
    gyro_drift_sigma_meru: float = num(0.1, "meru", ge=0.0, le=1e6)
    gyro_arw_deg_rt_h: float = num(0.0, "deg/sqrt(h)", ge=0.0, le=100.0)
    gyro_quantum_rad: float = num(1e-7, "rad", gt=0.0, le=1e-2)
    accel_bias_ug: tuple[float, float, float] = (0.0, 0.0, 0.0)
    accel_vrw_mps_rt_h: float = num(0.0, "m/s/sqrt(h)", ge=0.0, le=100.0)
    accel_scale_ppm: float = num(0.0, "ppm", ge=-1e5, le=1e5)
    accel_quantum_mps: float = num(0.02, "m/s", gt=0.0, le=10.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.gyro_drift_model not in ("constant", "wiener"):
            raise ValueError(
                f"scenario: [imu] gyro_drift_model must be 'constant' or 'wiener', got {self.gyro_drift_model!r}"
            )
        if len(self.accel_bias_ug) != 3:
            raise ValueError(f"scenario: [imu] accel_bias_ug must be 3 numbers (micro-g), got {self.accel_bias_ug!r}")
        for b in self.accel_bias_ug:
            if isinstance(b, bool) or not isinstance(b, (int, float)) or not math.isfinite(b) or abs(b) > 1e5:
                raise ValueError(f"scenario: [imu] accel_bias_ug must be finite numbers within 1e5 micro-g, got {b!r}")


@dataclass(frozen=True)
class Window(_Section):
    _table = "faults"
    at_s: float = num(0.0, "s", ge=0.0)
    duration_s: float = num(1.0, "s", gt=0.0)


@dataclass(frozen=True)
class Stuck(_Section):
    _table = "faults"
    axis: str = "DV_Z"
    at_s: float = num(0.0, "s", ge=0.0)
    duration_s: float = num(1.0, "s", gt=0.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.axis not in STUCK_AXES:
            raise ValueError(f"scenario: [faults] stuck axis must be one of {', '.join(STUCK_AXES)}, got {self.axis!r}")


STUCK_AXES = ("DV_X", "DV_Y", "DV_Z", "DTH_X", "DTH_Y", "DTH_Z")


@dataclass(frozen=True)
class Faults(_Section):
    """Faults on the wire (random ones seeded): rates are per frame, windows in emulator time."""

    _table = "faults"
    drop_rate: float = num(0.0, "", ge=0.0, le=1.0)
    duplicate_rate: float = num(0.0, "", ge=0.0, le=1.0)
    reorder_rate: float = num(0.0, "", ge=0.0, le=1.0)
    bad_crc_rate: float = num(0.0, "", ge=0.0, le=1.0)
    burst: tuple[Window, ...] = ()  # every frame of the samples in the window lost
    silence: tuple[Window, ...] = ()  # the IMU sends nothing in the window (samples keep counting)
    stuck: tuple[Stuck, ...] = ()  # one axis repeats its last count in the window
    restart_s: tuple[float, ...] = ()  # IMU restarts: sample index and alive counters back to 0
    # a serial line's own (per datagram; bad_crc_rate flips one of its bytes after the header)
    byte_drop_rate: float = num(0.0, "", ge=0.0, le=1.0)  # one byte of the datagram lost
    byte_insert_rate: float = num(0.0, "", ge=0.0, le=1.0)  # a stray byte inside it
    cut_short_rate: float = num(0.0, "", ge=0.0, le=1.0)  # the datagram ends early
    power_up_noise_bytes: int = num(0, "bytes", ge=0, le=1_000_000, integer=True)  # before the first datagram
    status_invalid: tuple[Window, ...] = ()  # the IMU says its sensors are invalid in the window

    @property
    def serial_any(self) -> bool:
        """A serial line's own faults are asked for."""
        return bool(self.byte_drop_rate or self.byte_insert_rate or self.cut_short_rate or self.power_up_noise_bytes)

    @property
    def any(self) -> bool:
        return bool(
            self.serial_any
            or self.status_invalid
            or self.drop_rate
            or self.duplicate_rate
            or self.reorder_rate
            or self.bad_crc_rate
            or self.burst
            or self.silence
            or self.stuck
            or self.restart_s
        )


@dataclass(frozen=True)
class Scenario(_Section):
    """A whole scenario.

    Attributes
    ----------
    mode : {"paper", "pad"}
        ``paper``: the body held at its initial misalignment, sway on body z and y (the paper's
        assumptions). ``pad``: a rigid body rocking on the pad, sway in the level frame.
    """

    name: str = "custom"
    mode: str = "paper"
    latitude_deg: float = num(36.5, "deg", ge=-90.0, le=90.0)
    rate_hz: float = num(100.0, "Hz", ge=1.0, le=2000.0)  # (a STIM300 runs at up to 2000 Hz)
    truth_rate_hz: float = num(10.0, "Hz", ge=1.0, le=1000.0)
    accum_rate_hz: float = num(10.0, "Hz", ge=1.0, le=1000.0)  # IMU_VelocityAccum / IMU_AngleAccum
    duration_s: float = num(120.0, "s", gt=0.0)
    misalignment: Misalignment = field(default_factory=Misalignment)
    sway: Sway = field(default_factory=Sway)
    rocking: RockingSet = field(default_factory=RockingSet)
    vibration: Vibration = field(default_factory=Vibration)
    imu: Imu = field(default_factory=Imu)
    faults: Faults = field(default_factory=Faults)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.mode not in ("paper", "pad"):
            raise ValueError(f"scenario: mode must be 'paper' or 'pad', got {self.mode!r}")
        for name in ("truth_rate_hz", "accum_rate_hz"):
            sub_rate = getattr(self, name)
            if sub_rate > self.rate_hz:
                raise ValueError(f"scenario: {name} must be <= rate_hz ({self.rate_hz:g} Hz), got {sub_rate!r}")
            ratio = self.rate_hz / sub_rate
            if abs(ratio - round(ratio)) > 1e-9:
                raise ValueError(
                    f"scenario: rate_hz / {name} must be a whole number, got {self.rate_hz:g} / {sub_rate:g} Hz"
                )

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def truth_every(self) -> int:
        """Samples between truth frames."""
        return round(self.rate_hz / self.truth_rate_hz)

    @property
    def accum_every(self) -> int:
        """Samples between accumulated-count frames."""
        return round(self.rate_hz / self.accum_rate_hz)

    def replace(self, **changes: object) -> Scenario:
        return dataclasses.replace(self, **cast("dict[str, Any]", changes))  # (the fields check their values)

    def at_rate(self, rate_hz: float) -> Scenario:
        """The scenario at another sample rate (``--rate``); the truth and accumulated-count frames keep
        their rates where ``rate_hz`` is a whole multiple of them, else the nearest lower one that is.

        >>> load_scenario("pad-default").at_rate(125.0).truth_rate_hz
        5.0
        """

        def sub(want: float) -> float:
            if rate_hz <= want:
                return rate_hz
            n = math.ceil(rate_hz / want - 1e-9)  # samples between frames: at least rate / want
            while abs(rate_hz / n - round(rate_hz / n)) > 1e-9 and n < rate_hz:
                n += 1
            return rate_hz / n

        return self.replace(
            rate_hz=rate_hz, truth_rate_hz=sub(self.truth_rate_hz), accum_rate_hz=sub(self.accum_rate_hz)
        )

    @classmethod
    def from_mapping(cls, data: Mapping[str, object], *, name: str = "custom", where: str = "scenario") -> Scenario:
        """Build a scenario from parsed TOML, refusing unknown keys (named with their table)."""
        data = dict(data)

        def take(section_cls: type, table: str, raw: Any) -> Any:
            if not isinstance(raw, dict):
                raise ValueError(f"{where}: [{table}] must be a table, got {raw!r}")
            known = {f.name for f in fields(section_cls)}
            unknown = sorted(set(raw) - known)
            if unknown:
                raise ValueError(
                    f"{where}: unknown key(s) {', '.join(map(repr, unknown))} in [{table}]; "
                    f"expected some of: {', '.join(sorted(known))}"
                )
            return raw

        kwargs: dict[str, Any] = {"name": data.pop("name", name)}
        for key, section_cls in (("misalignment", Misalignment), ("sway", Sway), ("vibration", Vibration)):
            if key in data:
                kwargs[key] = section_cls(**take(section_cls, key, data.pop(key)))
        if "imu" in data:
            raw = dict(take(Imu, "imu", data.pop("imu")))
            if "accel_bias_ug" in raw:
                raw["accel_bias_ug"] = tuple(raw["accel_bias_ug"])
            kwargs["imu"] = Imu(**raw)
        if "rocking" in data:
            rock = take(RockingSet, "rocking", data.pop("rocking"))
            kwargs["rocking"] = RockingSet(
                **{axis: Rocking(**take(Rocking, f"rocking.{axis}", v)) for axis, v in rock.items()}
            )
        if "faults" in data:
            raw = dict(take(Faults, "faults", data.pop("faults")))
            for key in ("burst", "silence", "status_invalid"):
                if key in raw:
                    raw[key] = tuple(Window(**take(Window, f"faults.{key}", w)) for w in raw[key])
            if "stuck" in raw:
                raw["stuck"] = tuple(Stuck(**take(Stuck, "faults.stuck", w)) for w in raw["stuck"])
            if "restart_s" in raw:
                raw["restart_s"] = tuple(float(x) for x in raw["restart_s"])
                if any(not math.isfinite(x) or x < 0 for x in raw["restart_s"]):
                    raise ValueError(f"{where}: [faults] restart_s must be times >= 0 s, got {raw['restart_s']!r}")
            kwargs["faults"] = Faults(**raw)
        top = {f.name for f in fields(cls)} - {
            "misalignment",
            "sway",
            "vibration",
            "imu",
            "rocking",
            "faults",
        }
        unknown = sorted(set(data) - top)
        if unknown:
            raise ValueError(
                f"{where}: unknown key(s) {', '.join(map(repr, unknown))}; expected some of: "
                f"{', '.join(sorted(top | TABLES))}"
            )
        kwargs.update(data)
        return cls(**kwargs)


def scenario_path(name: str) -> Path:
    return Path(str(resources.files("sdins.emulator") / "scenarios" / f"{name}.toml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A shipped scenario by name, or a TOML file by path.

    Raises
    ------
    ValueError
        Unknown name, unreadable or invalid TOML, unknown keys, out-of-range values.
    """
    text = str(name_or_path)
    if text in SCENARIO_NAMES:
        path = scenario_path(text)
    else:
        path = Path(text)
        if not path.exists():
            raise ValueError(
                f"scenario {text!r}: no such file, and not a shipped scenario ({', '.join(SCENARIO_NAMES)})"
            )
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{path}: cannot read the scenario: {exc}") from exc
    try:
        return Scenario.from_mapping(data, name=path.stem, where=str(path.name))
    except TypeError as exc:  # a table where a number belongs, and the like
        raise ValueError(f"{path.name}: {exc}") from exc
