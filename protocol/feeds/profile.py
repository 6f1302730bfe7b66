"""Feed profiles, the data model: what an IMU's frames mean, as validated values.

A profile is data only: :mod:`.profile_toml` reads and validates it from a TOML file and the DBC it
names; :mod:`.decode` turns frames into readings with it and :mod:`.encode` does the reverse for the
emulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from ..units import DEG_TO_RAD, STANDARD_GRAVITY_MPS2

FloatArray = NDArray[np.floating[Any]]

#: Physical units a profile may give, and what one of them is in SI (rad, rad/s, m/s, m/s^2).
UNITS: dict[str, dict[str, float]] = {
    "rate": {"deg/s": DEG_TO_RAD, "rad/s": 1.0},
    "increment_gyro": {"deg": DEG_TO_RAD, "rad": 1.0},
    "rate_accel": {"m/s^2": 1.0, "g": STANDARD_GRAVITY_MPS2},
    "increment_accel": {"m/s": 1.0},
}
UNITS["integrated_gyro"], UNITS["integrated_accel"] = UNITS["increment_gyro"], UNITS["increment_accel"]
QUANTITIES = {
    "gyro": ("rate", "increment", "delta_quaternion", "integrated"),
    "accel": ("rate", "increment", "integrated"),
}
#: What an IMU on a launch pad can read, per axis, unless its profile says otherwise: a reading beyond
#: is no reading (a corrupted or foreign frame) and is refused, counted ``beyond_limits``.
DEFAULT_LIMITS = {"rate_deg_s": 20.0, "accel_mps2": 2.0 * STANDARD_GRAVITY_MPS2}


@dataclass(frozen=True)
class SignalRef:
    """One signal of one message of the profile's DBC."""

    message: str
    signal: str

    def __str__(self) -> str:
        return f"{self.message}.{self.signal}"


@dataclass(frozen=True)
class Instrument:
    """How one instrument's sample is carried.

    Attributes
    ----------
    quantity : {"rate", "increment", "delta_quaternion", "integrated"}
        A rate (deg/s, rad/s, m/s^2, g) over the sample, an increment over it (rad, deg, m/s), a
        rotation increment as a quaternion (w, x, y, z), or the running sum of the increments since the
        device started (rad, deg, m/s; it wraps every ``wrap_si``): a lost sample then costs nothing,
        the next reading brings what it held.
    signals : tuple of SignalRef
        The x, y, z components (w, x, y, z for a quaternion), sensor axes.
    to_si : float
        One unit of the signals in SI.
    exponent : SignalRef or None
        A per-frame exponent ``e``: the value is ``signal * 2**-e``.
    resolution_si : float
        One count in SI (rad/s, rad, m/s^2 or m/s): what the quantization noise of the filter is built on.
    wrap_si : float
        ``integrated``: the span after which the running sum wraps, SI (0: it does not).
    """

    quantity: str
    signals: tuple[SignalRef, ...]
    unit: str
    to_si: float
    exponent: SignalRef | None
    resolution_si: float
    wrap_si: float = 0.0


class Profile(Protocol):
    """What every feed profile says, CAN (:class:`FeedProfile`) or serial
    (:class:`~sdins.protocol.serial.profile.SerialProfile`): what the sampler, the coarse levelling and
    the service read of it; a front end reads the rest of its own kind."""

    @property
    def name(self) -> str: ...
    @property
    def link(self) -> str:
        """What the IMU speaks (``"can"``, ``"serial"``): the front end the service reads it with."""
        ...

    @property
    def period_s(self) -> float: ...
    @property
    def time(self) -> str:
        """``"device"`` (a device time in the readings) or ``"arrival"``."""
        ...

    @property
    def arrival_jitter_s(self) -> float: ...
    @property
    def counter_modulo(self) -> int:
        """A sample counter's modulo (0 or 1: none)."""
        ...

    @property
    def gyro(self) -> Instrument: ...
    @property
    def accel(self) -> Instrument: ...
    @property
    def mount(self) -> FloatArray:
        """Shape (3, 3): ``body = mount @ sensor``."""
        ...

    @property
    def grade(self) -> dict[str, float]: ...
    @property
    def max_rate_rad_s(self) -> float: ...
    @property
    def max_accel_mps2(self) -> float: ...


@dataclass(frozen=True)
class Crc:
    """A CRC-8 in each frame (over every other byte, in order)."""

    signal: str
    poly: int
    init: int
    xorout: int


@dataclass(frozen=True)
class FeedProfile:
    """A validated feed profile (see the README's "Using a real IMU" for every key)."""

    name: str
    path: Path
    description: str
    db: Any  # cantools.database.Database
    ids: str  # "standard", "extended" or "j1939"
    period_s: float
    time: str  # "arrival" or "device"
    arrival_jitter_s: float
    group: str  # "arrival", "counter" or "timestamp"
    axes: str
    mount: FloatArray  # shape (3, 3): body = mount @ sensor
    gyro: Instrument
    accel: Instrument
    time_signal: SignalRef | None = None
    tick_s: float = 0.0
    time_modulo: int = 0
    counter_signal: str | None = None
    counter_modulo: int = 0
    crc: Crc | None = None
    j1939_source: int = 0x80
    j1939_priority: dict[str, int] = field(default_factory=dict)
    grade: dict[str, float] = field(default_factory=dict)
    max_rate_rad_s: float = DEFAULT_LIMITS["rate_deg_s"] * DEG_TO_RAD  # [limits] rate_deg_s, per axis
    max_accel_mps2: float = DEFAULT_LIMITS["accel_mps2"]  # [limits] accel_mps2, per axis
    invalid: dict[SignalRef, frozenset[int]] = field(default_factory=dict)  # [invalid]: raw values that mean none
    link: str = "can"  # what the IMU speaks: the service reads it with the front end registered for it

    @property
    def messages(self) -> tuple[str, ...]:
        """The messages a sample is made of, in the order the emulator sends them."""
        names: list[str] = []
        if self.time_signal is not None:
            names.append(self.time_signal.message)
        for ref in (*self.accel.signals, *self.gyro.signals):
            if ref.message not in names:
                names.append(ref.message)
        return tuple(names)
