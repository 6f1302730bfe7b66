"""Samples in sensor axes and SI to a serial profile's datagrams: the emulator's side of
:mod:`.codec` (rounded to counts, an increment's remainder carried to the next sample as an IMU that
integrates inside does, saturated at the field's range and counted).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..feeds.encode import rotvec_to_quaternion
from ..feeds.profile import FloatArray, Instrument
from .codec import SAMPLE_TIME_FIELD, SAMPLE_TIME_TICK_S
from .layout import FIELD_TYPES
from .profile import FLOAT_TYPES, SerialProfile


class SerialEncoder:
    """Samples in sensor axes and SI in, a serial profile's datagrams out (module docstring).

    Attributes
    ----------
    saturated : int
        Values clipped to their field's range.
    """

    def __init__(self, profile: SerialProfile) -> None:
        self.profile = profile
        self.saturated = 0
        self._carry = {"gyro": np.zeros(3), "accel": np.zeros(3)}
        self._total: dict[str, Any] = {}  # an integrated instrument's running sum, whole counts (wrapped)
        self._raw_counter = 0
        self._n = 0  # datagrams made
        self._fields = {f.name: f for f in profile.layout.fields}

    def _counts(self, kind: str, inst: Instrument, value: FloatArray) -> list[Any]:
        v = np.asarray(value, dtype=float)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise ValueError(f"{kind} must be three finite numbers (sensor axes, SI), got {value!r}")
        if inst.quantity == "delta_quaternion":
            q = rotvec_to_quaternion(v) / inst.to_si
            if self._fields[inst.signals[0].signal].type in FLOAT_TYPES:
                return [float(x) for x in q]
            want = q.copy()
            want[1:] += self._carry[kind]  # (the vector part carries its remainder; w is what it leaves)
            counts = np.round(want)
            self._carry[kind] = np.asarray(want - counts, dtype=float)[1:]
            return [int(c) for c in counts]
        if inst.quantity == "integrated":
            return [int(c) for c in self._integrated(kind, inst, v[None, :])[0]]
        want = v / inst.to_si
        if self._fields[inst.signals[0].signal].type in FLOAT_TYPES:
            return [float(x) for x in want]  # (a float field carries the value; its rounding is the float's)
        if inst.quantity == "increment":
            want = want + self._carry[kind]
        counts = np.round(want)
        out: list[Any] = []
        for ref, c in zip(inst.signals, counts, strict=True):
            size, _, signed = FIELD_TYPES[self._fields[ref.signal].type]
            lo, hi = (-(1 << (8 * size - 1)), (1 << (8 * size - 1)) - 1) if signed else (0, (1 << (8 * size)) - 1)
            if not lo <= c <= hi:
                self.saturated += 1
            out.append(int(min(max(c, lo), hi)))
        if inst.quantity == "increment":
            self._carry[kind] = want - np.array(out, dtype=float)
        return out

    def _counts_many(self, kind: str, inst: Instrument, v: FloatArray) -> Any:
        """:meth:`_counts` of ``m`` samples at once, (m, 3) (or (m, 4) quaternions): the same counts, the
        remainder carried through them; sample by sample where a count saturates or a quaternion is
        carried in integers."""
        is_float = self._fields[inst.signals[0].signal].type in FLOAT_TYPES
        if inst.quantity == "integrated":
            return self._integrated(kind, inst, v)
        if v.shape[0] == 1:  # (one datagram: the scalar arithmetic, the same counts, no numpy overhead)
            return np.array([self._counts(kind, inst, v[0])])
        if inst.quantity == "delta_quaternion":
            if not is_float:
                return np.array([self._counts(kind, inst, row) for row in v])
            angle = np.linalg.norm(v, axis=1)
            small = angle < 1e-12
            half = np.where(small, 0.5, np.sin(angle / 2) / np.where(small, 1.0, angle))
            return np.column_stack([np.where(small, 1.0, np.cos(angle / 2)), half[:, None] * v]) / inst.to_si
        want = v / inst.to_si
        if is_float:
            return want  # (a float field carries the value; its rounding is the float's)
        size, _, signed = FIELD_TYPES[self._fields[inst.signals[0].signal].type]
        lo, hi = (-(1 << (8 * size - 1)), (1 << (8 * size - 1)) - 1) if signed else (0, (1 << (8 * size)) - 1)
        if inst.quantity == "increment":  # c_k = round(S_k) - round(S_k-1), S the carried running sum
            run = self._carry[kind] + np.cumsum(want, axis=0)
            whole = np.round(run)
            counts = np.diff(np.vstack([np.zeros(3), whole]), axis=0)
            if counts.min() < lo or counts.max() > hi:
                return np.array([self._counts(kind, inst, row) for row in v])
            self._carry[kind] = run[-1] - whole[-1]
            return counts.astype(np.int64)
        counts = np.round(want)
        self.saturated += int(np.count_nonzero((counts < lo) | (counts > hi)))
        return np.clip(counts, lo, hi).astype(np.int64)

    def _integrated(self, kind: str, inst: Instrument, v: FloatArray) -> Any:
        """``m`` samples' increments (m, 3) as the running sum's counts after each, wrapped into the
        field's range (``wrap``): ``round(S_k)`` of the sum ``S`` since the start, kept exactly in whole
        counts and a carried remainder."""
        signed = FIELD_TYPES[self._fields[inst.signals[0].signal].type][2]
        wrap = round(inst.wrap_si / inst.to_si)
        run = self._carry[kind] + np.cumsum(v / inst.to_si, axis=0)
        whole = np.round(run)
        total = self._total.get(kind, np.zeros(3, dtype=np.int64))
        counts = (total + whole.astype(np.int64)) % wrap
        if signed:
            counts = np.where(counts >= wrap // 2, counts - wrap, counts)
        self._total[kind] = (total + whole[-1].astype(np.int64)) % wrap
        self._carry[kind] = run[-1] - whole[-1]
        return counts

    def datagram(
        self,
        gyro: FloatArray,
        accel: FloatArray,
        *,
        status: int = 0,
        latency_us: int = 0,
        invalid: bool = False,
        **extra: int,
    ) -> bytes:
        """The next datagram: ``gyro`` and ``accel`` (sensor axes, SI in the instruments' quantities),
        every status field set to ``status``, the counter advanced by its step; ``extra``: any other
        field's raw value (0 by default). ``invalid``: the status says both groups are invalid (the
        lowest of the profile's invalid bits set, the valid bits cleared)."""
        g, a = (np.asarray(x, dtype=float).reshape(1, -1) for x in (gyro, accel))
        inv = np.array([invalid])
        return self.datagrams(g, a, status=status, latency_us=latency_us, invalid=inv, **extra)[0]

    def datagrams(
        self,
        gyro: FloatArray,
        accel: FloatArray,
        *,
        status: int = 0,
        latency_us: int = 0,
        invalid: ArrayLike | None = None,
        **extra: int,
    ) -> list[bytes]:
        """The next ``m`` datagrams: :meth:`datagram` of each row of ``gyro`` and ``accel`` (m, 3), at
        once; ``invalid`` (m,) bool, or None for none."""
        p = self.profile
        g, a = np.asarray(gyro, dtype=float), np.asarray(accel, dtype=float)
        m = g.shape[0] if g.ndim == 2 else -1
        for kind, v in (("gyro", g), ("accel", a)):
            if v.shape != (m, 3) or not np.all(np.isfinite(v)):
                raise ValueError(f"{kind} must be three finite numbers a sample (sensor axes, SI), got {v!r}")
        bad = np.zeros(m, dtype=bool) if invalid is None else np.asarray(invalid, dtype=bool).reshape(m)
        values: dict[str, Any] = {f.name: 0 for f in p.layout.fields}
        for inst, kind, v in ((p.gyro, "gyro", g), (p.accel, "accel", a)):
            counts = self._counts_many(kind, inst, v)
            for i, ref in enumerate(inst.signals):
                values[ref.signal] = counts[:, i]
        valid_all = p.gyro_valid_bits | p.accel_valid_bits
        flagged = (status & ~valid_all) | (p.invalid_bits & -p.invalid_bits)  # (the lowest invalid bit)
        for s in (p.gyro_status, p.accel_status):
            if s is not None:
                values[s] = np.full(m, status, dtype=np.int64)
        for s, valid in ((p.gyro_status, p.gyro_valid_bits), (p.accel_status, p.accel_valid_bits)):
            if s is not None:  # (a group's valid bits set: its reading is good; one field may hold both groups')
                values[s] = np.where(bad, flagged, values[s] | valid)
        for f in p.layout.fields:
            if f.name.endswith("_status") and f.name not in (p.gyro_status, p.accel_status):
                values[f.name] = status
        if "latency_us" in values:
            values["latency_us"] = latency_us
        n = self._n + np.arange(m)
        if SAMPLE_TIME_FIELD in values:  # (the sample's time in the device's ticks, from 0)
            values[SAMPLE_TIME_FIELD] = np.round(n * (p.period_s / SAMPLE_TIME_TICK_S)).astype(np.int64) % (1 << 32)
        self._n += m
        if p.counter_field is not None:
            wrap = p.counter_modulo * p.counter_step
            raw = (self._raw_counter + p.counter_step * np.arange(m)) % wrap
            values[p.counter_field] = raw
            self._raw_counter = (self._raw_counter + p.counter_step * m) % wrap
        values.update(extra)
        if m == 1:
            return [p.layout.pack({k: (v[0] if isinstance(v, np.ndarray) else v) for k, v in values.items()})]
        return p.layout.pack_many(values, m)
