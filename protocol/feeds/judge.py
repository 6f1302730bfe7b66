"""A feed's frames judged before they are believed: what a decoded frame of the profile's says that no
reading may take (each refusal a kind the decoder counts).

- SAE J1939-71's reserved ranges of a parameter: above :data:`J1939_VALID_MAX` for its length, the
  most significant byte says "not available" (0xFF: a sensor not ready), "error indicator" (0xFE) or
  reserved (0xFB..0xFD);
- the profile's own ``[invalid]`` raw values;
- a value beyond what an IMU on a pad can read: the profile's ``[limits]`` (per axis, as a rate).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

from cantools.database.can import Message

from .profile import FeedProfile

#: SAE J1939-71's largest valid raw value of an 8-, 16- and 32-bit parameter; above it the ranges mean
#: "parameter specific" and reserved (0xFB..0xFD), "error indicator" (0xFE..) and "not available" (0xFF..)
J1939_VALID_MAX = {8: 0xFA, 16: 0xFAFF, 32: 0xFAFFFFFF}


#: How a measurement signal's value becomes the rate its limit is for (:meth:`FrameJudge.why`)
AS_IS, PER_PERIOD, QUATERNION_VECTOR, QUATERNION_SCALAR = 0, 1, 2, 3


class _Checks(NamedTuple):
    """One message's checks, found once (:meth:`FrameJudge._checks_for`)."""

    reserved: list[tuple[str, int, int]]  # J1939: (signal, bit length, its largest valid raw value)
    invalid: list[tuple[str, frozenset[int]]]  # the profile's [invalid] raw values of its signals
    limits: list[tuple[str, float, str | None, int, float]]  # (signal, to SI, exponent signal, how, limit)


class FrameJudge:
    """The judge of one profile's frames (:meth:`why`).

    Parameters
    ----------
    profile : FeedProfile
    """

    def __init__(self, profile: FeedProfile) -> None:
        self.profile = profile
        self._checks: dict[str, _Checks] = {}

    def _checks_for(self, m: Message) -> _Checks:
        """Message ``m``'s checks: its J1939 parameters' reserved ranges, the profile's invalid raw values
        of its signals, and its measurement signals' limits (a running sum's are the sampler's)."""
        checks = self._checks.get(m.name)
        if checks is None:
            p = self.profile
            reserved: list[tuple[str, int, int]] = []
            limits: list[tuple[str, float, str | None, int, float]] = []
            for inst, limit in ((p.gyro, p.max_rate_rad_s), (p.accel, p.max_accel_mps2)):
                exp = inst.exponent.signal if inst.exponent is not None and inst.exponent.message == m.name else None
                for ref in inst.signals:
                    if ref.message != m.name:
                        continue
                    length = m.get_signal_by_name(ref.signal).length
                    if p.ids == "j1939" and length in J1939_VALID_MAX:
                        reserved.append((ref.signal, length, J1939_VALID_MAX[length]))
                    if inst.quantity == "integrated":
                        continue  # a running sum may be anything: the sampler judges its steps
                    how = AS_IS
                    if inst.quantity == "increment":
                        how = PER_PERIOD
                    elif inst.quantity == "delta_quaternion":  # the vector part: a rate
                        how = QUATERNION_SCALAR if ref.signal == p.gyro.signals[0].signal else QUATERNION_VECTOR
                    limits.append((ref.signal, inst.to_si, exp, how, limit))
            invalid = [(ref.signal, bad) for ref, bad in p.invalid.items() if ref.message == m.name]
            checks = self._checks[m.name] = _Checks(reserved, invalid, limits)
        return checks

    def why(self, m: Message, raw: Mapping[str, float], values: Mapping[str, float]) -> str | None:
        """Why a decoded frame of the profile's is no reading, or None: a J1939 parameter in its
        reserved ranges (SAE J1939-71: ``error_indicator``, ``not_available``, ``reserved_value``), one
        of the profile's ``[invalid]`` raw values (``invalid_value``), or a value beyond what an IMU on
        a pad can read (``[limits]``: ``beyond_limits``). ``raw`` are the frame's raw integers (not
        scaled, choices not decoded), ``values`` the same scaled to physical units."""
        checks = self._checks.get(m.name) or self._checks_for(m)
        for sig, length, valid_max in checks.reserved:
            if (r := int(raw[sig])) > valid_max:
                top = r >> (length - 8)  # the parameter's most significant byte
                return "not_available" if top == 0xFF else "error_indicator" if top == 0xFE else "reserved_value"
        for sig, bad in checks.invalid:
            if int(raw[sig]) in bad:
                return "invalid_value"
        period_s = self.profile.period_s
        for sig, to_si, exp, how, limit in checks.limits:
            v = float(values[sig]) * to_si
            if exp is not None:
                v *= 2.0 ** -float(values[exp])
            if how == PER_PERIOD:
                v /= period_s
            elif how == QUATERNION_VECTOR:
                v = 2.0 * v / period_s
            elif how == QUATERNION_SCALAR:
                v = 0.0
            if not abs(v) <= limit:
                return "beyond_limits"
        return None
