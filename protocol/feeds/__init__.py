"""Feed profiles: how a real IMU's CAN frames become samples (and how the emulator sends them).

A profile is a TOML file next to the DBC it names (shipped: ``j1939``, ``xsens-mti``,
``xsens-mti-rates``, ``bosch-mm7``; a user's by path). It says which signals carry the gyro and the
accelerometer (rates, increments or a delta quaternion, in the units it names), how a sample's frames
are grouped (on arrival, by a counter, after a timestamp frame), the time base (the device's sample
time, or arrival with its jitter), the E2E it has (counters, CRC), the sensor axes and the default
mounting (``body = mount . sensor``), and the IMU's error figures (``[grade]``).

- :mod:`.profile`: the data model; :mod:`.profile_toml`: the TOML/DBC loading, validated;
- :mod:`.decode`: frames to :class:`~.decode.Reading` (sensor axes, SI), every frame counted;
- :mod:`.encode`: samples to frames, for the emulator.

Sensor axes are the profile's; the service turns them into body axes with the mounting. The native
feed (``sdins.dbc``'s pulse counts) is not a profile: it is the default, as before.
"""

from typing import TYPE_CHECKING, Any

from .names import NATIVE, SHIPPED

# the rest loads on first use (PEP 562): the command line's help needs only the names
_EXPORTS = {
    "FeedDecoder": "decode",
    "Reading": "reading",
    "FeedEncoder": "encode",
    "FeedProfile": "profile",
    "load_profile": "profile_toml",
    "parse_mount": "profile_toml",
}

if TYPE_CHECKING:
    from .decode import FeedDecoder
    from .encode import FeedEncoder
    from .profile import FeedProfile
    from .profile_toml import load_profile, parse_mount
    from .reading import Reading


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["NATIVE", "SHIPPED", "FeedDecoder", "FeedEncoder", "FeedProfile", "Reading", "load_profile", "parse_mount"]
