"""The one contract between the sdins emulator and the filter service.

Frames
------
All frames are right-handed and orthonormal; a vector in frame ``a`` is written ``v_a`` and the matrix
that takes frame-``b`` components to frame-``a`` components is ``mat_ab`` (``v_a = mat_ab @ v_b``).
The paper's ``[D_2^1]`` (frame (2) to frame (1)) is ``mat_12``.

- ``0``: launch-site local level, earth fixed: x0 up (vertical), y0 east, z0 north.
- ``1``: the computational reference frame; the body frame at the first sample, then carried by the
  gyro increments with earth-rate compensation (paper eq. 8).
- ``2`` (``b``): the IMU body (measurement) frame.

Angles of a frame (alpha, beta, gamma) are defined exactly, not as small-angle sums: beta and gamma
are the horizontal components of the unit up vector expressed in that frame's axes,
``up = (sqrt(1 - beta**2 - gamma**2), -gamma, beta)``; alpha is the azimuth of the frame's y axis,
``atan2(north, east)`` of the y axis expressed in frame 0.

Units
-----
SI and radians everywhere inside (m, s, m/s, rad, rad/s). Conversions happen at the edges only, with
the named constants of :mod:`protocol.units` (arcsec on the wire and in reports, meru for gyro drift,
degrees in configuration files).

The names a library user needs load from here: the contract's :class:`Codec` and its errors, the
``--bus`` specs and :func:`open_bus`, record and replay, the exact angles.
"""

from typing import TYPE_CHECKING, Any

# the public names load on first use (PEP 562): ``sdins CMD --help`` does not pay for cantools
_EXPORTS = {
    "Codec": "codec",
    "MessageCodec": "codec",
    "DecodeError": "errors",
    "EncodeError": "errors",
    "BusSpec": "transport",
    "open_bus": "transport",
    "parse_bus_spec": "transport",
    "record": "record",
    "replay": "record",
    "mat_0b_from_angles": "attitude",
    "angles_from_mat_0b": "attitude",
}

if TYPE_CHECKING:
    from .attitude import angles_from_mat_0b, mat_0b_from_angles
    from .codec import Codec, MessageCodec
    from .errors import DecodeError, EncodeError
    from .record import record, replay
    from .transport import BusSpec, open_bus, parse_bus_spec


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "BusSpec",
    "Codec",
    "DecodeError",
    "EncodeError",
    "MessageCodec",
    "angles_from_mat_0b",
    "mat_0b_from_angles",
    "open_bus",
    "parse_bus_spec",
    "record",
    "replay",
]
