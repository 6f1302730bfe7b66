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

from cantools.database.can import Message

from .profile import FeedProfile

#: SAE J1939-71's largest valid raw value of an 8-, 16- and 32-bit parameter; above it the ranges mean
#: "parameter specific" and reserved (0xFB..0xFD), "error indicator" (0xFE..) and "not available" (0xFF..)
J1939_VALID_MAX = {8: 0xFA, 16: 0xFAFF, 32: 0xFAFFFFFF}


class FrameJudge:
    """The judge of one profile's frames (:meth:`why`).

    Parameters
    ----------
    profile : FeedProfile
    """

    def __init__(self, profile: FeedProfile) -> None:
        self.profile = profile
        self._checks: dict[str, list[tuple[str, int, str, float, float, str | None]]] = {}

    def _checks_for(self, m: Message) -> list[tuple[str, int, str, float, float, str | None]]:
        """The measurement signals of message ``m`` to judge: (signal, bit length, instrument quantity,
        to SI per unit, the limit in SI per second, the exponent signal in the same frame or None)."""
        checks = self._checks.get(m.name)
        if checks is None:
            p = self.profile
            checks = []
            for inst, limit in ((p.gyro, p.max_rate_rad_s), (p.accel, p.max_accel_mps2)):
                exp = inst.exponent.signal if inst.exponent is not None and inst.exponent.message == m.name else None
                for ref in inst.signals:
                    if ref.message == m.name:
                        length = m.get_signal_by_name(ref.signal).length
                        checks.append((ref.signal, length, inst.quantity, inst.to_si, limit, exp))
            self._checks[m.name] = checks
        return checks

    def why(self, m: Message, raw: Mapping[str, float], values: Mapping[str, float]) -> str | None:
        """Why a decoded frame of the profile's is no reading, or None: a J1939 parameter in its
        reserved ranges (SAE J1939-71: ``error_indicator``, ``not_available``, ``reserved_value``), one
        of the profile's ``[invalid]`` raw values (``invalid_value``), or a value beyond what an IMU on
        a pad can read (``[limits]``: ``beyond_limits``). ``raw`` are the frame's raw integers (not
        scaled, choices not decoded), ``values`` the same scaled to physical units."""
        p = self.profile
        checks = self._checks_for(m)
        if p.ids == "j1939":
            for sig, length, *_ in checks:
                if length in J1939_VALID_MAX and int(raw[sig]) > J1939_VALID_MAX[length]:
                    top = int(raw[sig]) >> (length - 8)  # the parameter's most significant byte
                    return "not_available" if top == 0xFF else "error_indicator" if top == 0xFE else "reserved_value"
        if p.invalid:
            for ref, bad in p.invalid.items():
                if ref.message == m.name and int(raw[ref.signal]) in bad:
                    return "invalid_value"
        for sig, _, quantity, to_si, limit, exp in checks:
            if quantity == "integrated":
                continue  # a running sum may be anything: the sampler judges its steps
            v = float(values[sig]) * to_si
            if exp is not None:
                v *= 2.0 ** -float(values[exp])
            if quantity == "increment":
                v /= p.period_s
            elif quantity == "delta_quaternion":
                v = 2.0 * v / p.period_s if sig != p.gyro.signals[0].signal else 0.0  # the vector part: a rate
            if not abs(v) <= limit:
                return "beyond_limits"
        return None
