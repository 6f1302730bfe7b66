"""Samples in, a feed profile's frames out: what the emulator sends to speak like a real IMU.

Values are rounded to the signals' counts here (``raw = round((value - offset) / scale)``, saturated
at the signal's range and counted); increments (``quantity = "increment"`` and delta quaternions)
carry the rounding remainder to the next sample, so that their sum stays within one count of the
truth, as an IMU that integrates internally does. Rates are rounded per sample.

>>> from .profile_toml import load_profile
>>> enc = FeedEncoder(load_profile("j1939"))
>>> [(hex(i), d.hex()) for i, d, ext in enc.frames(0, 0.01, np.zeros(3), np.array([0.0, 0.0, 9.81]))]
[('0x8f02d80', '007d007dd5800000'), ('0xcf02a80', '007d007d007d0000')]
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..crc import crc8
from .profile import FeedProfile, Instrument

FloatArray = NDArray[np.floating[Any]]
J1939_DEFAULT_PRIORITY = 6
EXPONENT_MAX = 40


def rotvec_to_quaternion(v: FloatArray) -> FloatArray:
    """Quaternion (w, x, y, z) of a rotation vector (rad)."""
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.array([1.0, *(0.5 * v)])
    return np.array([math.cos(angle / 2), *(math.sin(angle / 2) / angle * v)])


class FeedEncoder:
    """Encodes samples into a profile's frames (sensor axes, SI in; raw counts on the wire).

    Parameters
    ----------
    profile : FeedProfile
    source : int, optional
        J1939 source address (the profile's by default).
    """

    def __init__(self, profile: FeedProfile, source: int | None = None) -> None:
        self.profile = profile
        self.source = profile.j1939_source if source is None else source
        self.saturated = 0
        self._carry = {"gyro": np.zeros(4), "accel": np.zeros(3)}
        self._total: dict[str, Any] = {}  # an integrated instrument's running sum, whole counts (wrapped)
        self._ids: dict[str, int] = {}
        for name in profile.messages:
            m = profile.db.get_message_by_name(name)
            fid = m.frame_id
            if profile.ids == "j1939":
                prio = profile.j1939_priority.get(name, J1939_DEFAULT_PRIORITY)
                fid = (prio << 26) | (fid & 0x03FFFF00) | self.source
            self._ids[name] = fid
        self._counter = 0

    def _raw(self, msg: Any, signal: str, value: float) -> int:
        s = msg.get_signal_by_name(signal)
        raw = round((value - s.offset) / s.scale)
        lo = -(1 << (s.length - 1)) if s.is_signed else 0
        hi = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
        if not lo <= raw <= hi:
            self.saturated += 1
            raw = min(max(raw, lo), hi)
        return raw

    def _counts(self, kind: str, inst: Instrument, value: FloatArray) -> tuple[list[float], int | None]:
        """Values (in the signals' units, rounded to counts) and the exponent chosen, for one instrument."""
        p = self.profile
        if inst.quantity == "delta_quaternion":
            q = rotvec_to_quaternion(value)
            scale = p.db.get_message_by_name(inst.signals[0].message).get_signal_by_name(inst.signals[0].signal).scale
            want = q / scale + self._carry[kind]
            want[0] = q[0] / scale  # w is what the vector part leaves; no carry on it
            counts = np.round(want)
            self._carry[kind][1:] = (want - counts)[1:]
            return (counts * scale).tolist(), None
        v = value / inst.to_si
        exponent = None
        scale = p.db.get_message_by_name(inst.signals[0].message).get_signal_by_name(inst.signals[0].signal).scale
        if inst.exponent is not None:  # the finest exponent whose counts fit in the int16s
            biggest = float(np.max(np.abs(v))) or 1e-300
            exponent = max(0, min(EXPONENT_MAX, math.floor(math.log2(32767.0 / biggest))))
            scale = 2.0**-exponent
        if inst.quantity == "integrated":  # the running sum's counts, wrapped (the carry: what is not a count yet)
            carry = self._carry[kind]
            run = v / scale + carry[:3]
            whole = np.round(run)
            carry[:3] = run - whole
            wrap = round(inst.wrap_si / inst.to_si / scale)
            total = (self._total.get(kind, np.zeros(3, dtype=np.int64)) + whole.astype(np.int64)) % wrap
            self._total[kind] = total
            s0 = p.db.get_message_by_name(inst.signals[0].message).get_signal_by_name(inst.signals[0].signal)
            signed = np.where(total >= wrap // 2, total - wrap, total) if s0.is_signed else total
            return (signed * scale).tolist(), exponent
        if inst.quantity == "increment":  # the remainder is carried in the signals' unit (the exponent may change)
            carry = self._carry[kind]
            want = v + carry[:3]
            counts = np.round(want / scale)
            carry[:3] = want - counts * scale
            return (counts * scale if inst.exponent is None else counts).tolist(), exponent
        return v.tolist(), exponent

    def frames(self, k: int, t_end_s: float, gyro: FloatArray, accel: FloatArray) -> list[tuple[int, bytes, bool]]:
        """The frames of sample ``k`` ending at ``t_end_s`` (device time), in sending order.

        Parameters
        ----------
        gyro : ndarray, shape (3,)
            Rate over the sample (rad/s), or its rotation increment (rad) for increment feeds.
        accel : ndarray, shape (3,)
            Mean specific force over the sample (m/s^2), or its velocity increment (m/s).

        Returns
        -------
        list of (arbitration_id, data, is_extended_id)
        """
        p = self.profile
        values: dict[str, dict[str, float]] = {name: {} for name in p.messages}
        v: float | None
        for kind, inst, value in (("gyro", p.gyro, gyro), ("accel", p.accel, accel)):
            vals, exponent = self._counts(kind, inst, np.asarray(value, dtype=float))
            for ref, v in zip(inst.signals, vals, strict=True):
                values[ref.message][ref.signal] = v
            if inst.exponent is not None and exponent is not None:
                values[inst.exponent.message][inst.exponent.signal] = exponent
        if p.time_signal is not None:
            ticks = round(t_end_s / p.tick_s) % p.time_modulo
            values[p.time_signal.message][p.time_signal.signal] = ticks
        out: list[tuple[int, bytes, bool]] = []
        counter = k % p.counter_modulo if p.counter_signal is not None else None
        for name in p.messages:
            msg = p.db.get_message_by_name(name)
            raw: dict[str, int] = {}
            for s in msg.signals:
                v = values[name].get(s.name)
                if s.name == p.counter_signal and counter is not None:
                    raw[s.name] = counter
                elif v is None:  # a signal the receiver does not read (FOM, latency, CRC): zero
                    raw[s.name] = 0
                elif (
                    s.name == (p.time_signal.signal if p.time_signal else None)
                    or (p.gyro.exponent is not None and s.name == p.gyro.exponent.signal)
                    or (p.accel.exponent is not None and s.name == p.accel.exponent.signal)
                ):
                    raw[s.name] = int(v)
                else:
                    raw[s.name] = self._raw(msg, s.name, v)
            data = bytearray(msg.encode(raw, scaling=False, padding=False, strict=False))
            if p.crc is not None:
                b = msg.get_signal_by_name(p.crc.signal).start // 8
                data[b] = crc8(bytes(data[:b] + data[b + 1 :]), p.crc.poly, p.crc.init, p.crc.xorout)
            out.append((self._ids[name], bytes(data), p.ids != "standard"))
        return out
